"""Extractors on synthetic profiles with known seams, noise and spatter; and the profiles they refuse."""
import numpy as np
import pytest

from gateway.recordings import FilletExtractor, GrooveExtractor, GrooveParams, JointType

Y = np.linspace(-0.02, 0.02, 800)          # 40 mm profile, 0.05 mm pitch


def spatter(z, rng, rate=0.02, amplitude=3e-3):
    z = z.copy()
    hit = rng.random(len(z)) < rate
    z[hit] += rng.uniform(-amplitude, amplitude, hit.sum())
    return z


def fillet_profile(corner, left_deg, right_deg):
    """Two plates rising from the corner: to the left at left_deg, to the right at right_deg above y."""
    y0, z0 = corner
    return np.where(Y < y0, z0 + (y0 - Y) * np.tan(np.radians(left_deg)),
                    z0 + (Y - y0) * np.tan(np.radians(right_deg)))


def v_profile(root_y, top_width, half_angle_deg, surface=0.0):
    depth = top_width / 2 / np.tan(np.radians(half_angle_deg))
    inside = np.abs(Y - root_y) < top_width / 2
    z = np.full_like(Y, surface)
    z[inside] = surface - (depth - np.abs(Y[inside] - root_y) / np.tan(np.radians(half_angle_deg)))
    return z, depth


@pytest.mark.parametrize("corner,left,right", [((0.003, -0.002), 45, 45), ((-0.004, 0.001), 30, 60),
                                               ((0.0, 0.0), 60, 20)])
def test_fillet_corner_with_noise_and_spatter(corner, left, right):
    rng = np.random.default_rng(11)
    errors = []
    for _ in range(10):
        z = spatter(fillet_profile(corner, left, right) + rng.normal(0, 50e-6, len(Y)), rng)
        r = FilletExtractor()(Y, z)
        assert r.valid, r.reason
        assert r.joint_type == JointType.FILLET and r.gap == 0.0
        assert 0.3 < r.quality <= 1.0
        errors.append((r.lateral - corner[0], r.height - corner[1]))
        # the plates' included angle is what the geometry says
        assert r.detail["included_angle_deg"] == pytest.approx(180 - left - right, abs=1.0)
    e = np.array(errors)
    assert np.all(np.abs(e.mean(axis=0)) < 20e-6)
    assert np.all(e.std(axis=0) < 30e-6)


def test_fillet_quality_falls_with_noise():
    rng = np.random.default_rng(3)
    base = fillet_profile((0.0, 0.0), 45, 45)
    quiet = FilletExtractor()(Y, base + rng.normal(0, 20e-6, len(Y)))
    loud = FilletExtractor()(Y, spatter(base + rng.normal(0, 150e-6, len(Y)), rng, rate=0.2))
    assert quiet.valid and loud.valid
    assert loud.quality < quiet.quality


@pytest.mark.parametrize("shape,reason", [
    (lambda: np.zeros_like(Y), "one surface"),
    (lambda: -np.abs(Y) * 1.0, "outside edge"),
    (lambda: 0.05 * Y, "one surface"),
])
def test_fillet_refuses_profiles_without_an_inside_corner(shape, reason):
    rng = np.random.default_rng(5)
    r = FilletExtractor()(Y, shape() + rng.normal(0, 30e-6, len(Y)))
    assert not r.valid and reason in r.reason
    assert np.isnan(r.lateral) and r.quality == 0.0


def test_fillet_refuses_too_few_points():
    z = fillet_profile((0.0, 0.0), 45, 45)
    z[10:] = np.nan
    r = FilletExtractor()(Y, z)
    assert not r.valid and "fewer than" in r.reason


@pytest.mark.parametrize("sigma,bias,spread", [(50e-6, 25e-6, 40e-6), (200e-6, 150e-6, 120e-6)])
def test_v_groove_root_with_noise_and_spatter(sigma, bias, spread):
    rng = np.random.default_rng(7)
    z0, depth = v_profile(0.002, 0.004, 30)
    errs = []
    for _ in range(20):
        r = GrooveExtractor()(Y, spatter(z0 + rng.normal(0, sigma, len(Y)), rng))
        assert r.valid, r.reason
        assert r.joint_type == JointType.V_GROOVE
        errs.append((r.lateral - 0.002, r.height + depth, r.gap - 0.004))
    e = np.array(errs)
    assert np.all(np.abs(e.mean(axis=0)[:2]) < bias)
    assert np.all(e.std(axis=0)[:2] < spread)
    assert abs(e[:, 2].mean()) < 3 * bias            # top width: edges where the flanks meet the plates


def test_v_groove_with_offset_plates_hilo():
    rng = np.random.default_rng(8)
    z, depth = v_profile(-0.003, 0.005, 35)
    z[Y > -0.003 + 0.0025] += 0.0006                  # right plate 0.6 mm higher
    r = GrooveExtractor()(Y, z + rng.normal(0, 40e-6, len(Y)))
    assert r.valid, r.reason
    assert len(r.detail["plates"]) == 2
    assert r.lateral == pytest.approx(-0.003, abs=60e-6)
    assert r.height == pytest.approx(-depth, abs=60e-6)


def test_butt_gap_is_the_centre_between_the_edges():
    rng = np.random.default_rng(9)
    z = 0.001 + rng.normal(0, 30e-6, len(Y))
    gap_lo, gap_hi = -0.0018, -0.0002                 # no returns from the open gap
    z[(Y > gap_lo) & (Y < gap_hi)] = np.nan
    r = GrooveExtractor()(Y, z)
    assert r.valid, r.reason
    assert r.joint_type == JointType.BUTT
    pitch = Y[1] - Y[0]
    assert r.lateral == pytest.approx((gap_lo + gap_hi) / 2, abs=pitch)
    assert r.height == pytest.approx(0.001, abs=20e-6)
    assert r.gap == pytest.approx(gap_hi - gap_lo, abs=2 * pitch)


def test_groove_window_picks_the_seam_over_a_deeper_neighbour():
    rng = np.random.default_rng(10)
    z, _ = v_profile(0.001, 0.003, 30)
    z2, _ = v_profile(0.014, 0.004, 30)
    prof = np.minimum(z, z2) + rng.normal(0, 30e-6, len(Y))
    assert GrooveExtractor()(Y, prof).lateral == pytest.approx(0.014, abs=1e-4)   # the larger one wins
    near = GrooveExtractor(GrooveParams(window=0.008))(Y, prof)
    assert near.valid and near.lateral == pytest.approx(0.001, abs=1e-4)


@pytest.mark.parametrize("make,reason", [
    (lambda: np.zeros_like(Y), "no groove"),
    (lambda: np.where(Y < 0.0195, 0.0, -0.002), "no groove"),     # dip at the very edge: no plate beyond it
    (lambda: np.where(np.abs(Y) < 0.00018, -0.001, 0.0), "narrower"),  # 7 points: survives the median
    (lambda: np.where(np.abs(Y) < 0.018, -0.002, 0.0), "plate"),  # nearly all groove: no plate beside it
])
def test_groove_refuses_profiles_without_a_groove(make, reason):
    rng = np.random.default_rng(12)
    r = GrooveExtractor()(Y, make() + rng.normal(0, 20e-6, len(Y)))
    assert not r.valid
    assert reason in r.reason


def test_extractors_are_deterministic():
    rng = np.random.default_rng(13)
    z = spatter(fillet_profile((0.001, 0.0), 45, 45) + rng.normal(0, 80e-6, len(Y)), rng, rate=0.1)
    a, b = FilletExtractor()(Y, z), FilletExtractor()(Y, z)
    assert (a.lateral, a.height, a.quality) == (b.lateral, b.height, b.quality)
