"""Torch-to-seam figures against hand-computed cases."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from gateway.tracking import ErrorFigures, MetricsError, TrueSeam


def test_figures_by_hand():
    f = ErrorFigures.of([3.0, -4.0, 0.0, 1.0])
    assert f.rms == pytest.approx(math.sqrt((9 + 16 + 0 + 1) / 4))
    assert f.max == 4.0
    # 95th percentile of |e| = 0, 1, 3, 4 by linear interpolation: rank 0.95 × 3 = 2.85 -> 3 + 0.85 × 1
    assert f.p95 == pytest.approx(3.85)
    assert f.n == 4
    assert f.to_dict() == {"rms": pytest.approx(f.rms * 1e3), "max": 4000.0, "p95": pytest.approx(3850.0), "n": 4}
    empty = ErrorFigures.of([])
    assert empty.n == 0 and math.isnan(empty.rms)


def straight_seam(n=101):
    # along world x from 0 to 0.1 m, measuring axes = world axes (y lateral, z height)
    pts = np.column_stack([np.linspace(0, 0.1, n), np.zeros(n), np.zeros(n)])
    return TrueSeam(pts, np.repeat(np.eye(3)[None], n, axis=0))


def test_lateral_and_height_split_along_the_seam_axes():
    seam = straight_seam()
    x = np.linspace(0.01, 0.09, 9)
    lat = np.array([0.1, -0.2, 0.3, 0.0, 0.05, -0.05, 0.2, 0.1, 0.0]) * 1e-3
    hei = np.array([0.0, 0.1, -0.1, 0.2, 0.0, 0.0, -0.3, 0.1, 0.05]) * 1e-3
    e = seam.errors(np.arange(9.0), np.column_stack([x, lat, hei]))
    assert np.allclose(e.lateral, lat, atol=1e-15) and np.allclose(e.height, hei, atol=1e-15)
    assert np.allclose(e.s, x) and e.coverage == 1.0
    f = e.figures()
    assert f["lateral"].max == pytest.approx(0.3e-3)
    assert f["height"].rms == pytest.approx(math.sqrt(np.mean(hei ** 2)))
    assert f["total"].max == pytest.approx(math.hypot(-0.3e-3, 0.2e-3))


def test_samples_beyond_the_truth_and_outside_the_mask_are_left_out():
    seam = straight_seam()
    p = np.array([[-0.01, 1e-4, 0], [0.05, 2e-4, 0], [0.11, 3e-4, 0], [0.07, 9e-3, 0]])
    e = seam.errors([0, 1, 2, 3], p, mask=[True, True, True, False])
    assert e.index.tolist() == [1]
    assert e.lateral.tolist() == pytest.approx([2e-4])
    assert e.coverage == pytest.approx(1 / 3)
    with pytest.raises(MetricsError, match="no samples to judge"):
        seam.errors([0.0], p[:1], mask=[False])


def test_axes_from_the_polyline_and_an_up_vector():
    # a seam along world +y: x along it, z up, y = z × x = world -x (left of travel)
    pts = np.column_stack([np.zeros(11), np.linspace(0, 0.1, 11), np.zeros(11)])
    seam = TrueSeam.from_points(pts)
    assert np.allclose(seam.axes[5], np.column_stack([[0, 1, 0], [-1, 0, 0], [0, 0, 1]]))
    e = seam.errors([0.0], [[-2e-4, 0.05, 1e-4]])
    assert e.lateral[0] == pytest.approx(2e-4) and e.height[0] == pytest.approx(1e-4)


def test_axes_from_the_recorded_sensor_poses():
    # measuring frames turned 90° about z (quaternion x y z w = 0 0 sin45 cos45): lateral is world -x
    n = 11
    s45 = math.sqrt(0.5)
    pose = np.column_stack([np.zeros(n), np.linspace(0, 0.1, n), np.zeros(n), np.zeros(n), np.zeros(n),
                            np.full(n, s45), np.full(n, s45)])
    track = SimpleNamespace(path="made", truth=SimpleNamespace(world=pose[:, :3].copy()), pose=pose)
    seam = TrueSeam.from_track(track)
    e = seam.errors([0.0], [[-3e-4, 0.02, 0.0]])
    assert e.lateral[0] == pytest.approx(3e-4)
    with pytest.raises(MetricsError, match="no ground truth"):
        TrueSeam.from_track(SimpleNamespace(path="field.bag", truth=None, pose=None))


def test_a_wavy_torch_against_a_curved_seam():
    # circle of radius 0.2 m in the plane; the torch 0.1 mm outside it: lateral = -0.1 mm (outwards is -y
    # for travel anticlockwise, y = z × x points to the centre)
    a = np.linspace(0, 1.0, 2001)
    pts = 0.2 * np.column_stack([np.cos(a), np.sin(a), np.zeros_like(a)])
    seam = TrueSeam.from_points(pts)
    b = np.linspace(0.1, 0.9, 50)
    torch = (0.2 + 1e-4) * np.column_stack([np.cos(b), np.sin(b), np.zeros_like(b)])
    e = seam.errors(b, torch)
    assert np.allclose(e.lateral, -1e-4, atol=1e-8) and np.allclose(e.height, 0.0, atol=1e-12)
