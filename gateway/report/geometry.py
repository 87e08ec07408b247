"""Vector geometry for the report: nearest points on a polyline, distances from a line, seam frames.

All in numpy over whole runs (N cycles at once); lengths in m, angles in rad.
"""
from __future__ import annotations

import numpy as np


def rotation_angles(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Angle (rad) of Raᵀ·Rb for stacks of rotations (N, 3, 3); the atan2 form stays exact for tiny angles."""
    D = np.einsum("nji,njk->nik", Ra, Rb)
    s = 0.5 * np.sqrt((D[:, 2, 1] - D[:, 1, 2]) ** 2 + (D[:, 0, 2] - D[:, 2, 0]) ** 2 + (D[:, 1, 0] - D[:, 0, 1]) ** 2)
    c = 0.5 * (D[:, 0, 0] + D[:, 1, 1] + D[:, 2, 2] - 1.0)
    return np.arctan2(s, c)


def line_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of each point from the infinite line through a and b (from a alone if a == b)."""
    d = b - a
    L2 = float(d @ d)
    r = points - a
    if L2 == 0.0:
        return np.linalg.norm(r, axis=1)
    k = (r @ d) / L2
    return np.linalg.norm(r - k[:, None] * d, axis=1)


def nearest_on_polyline(points: np.ndarray, poly: np.ndarray, window: int = 64, block: int = 256):
    """For each point (N, 3) the nearest point on the polyline poly (M ≥ 2, 3).

    Returns (foot (N, 3), segment index (N,), u (N,) in [0, 1] along that segment). The points are taken
    to advance along the polyline (a torch along its seam): each block of points searches the segments
    around the previous block's answer, widening to the whole polyline when the answer sits at the edge.
    """
    P = np.asarray(points, float)
    V = np.asarray(poly, float)
    A, B = V[:-1], V[1:]
    D = B - A
    L2 = np.maximum(np.einsum("ij,ij->i", D, D), 1e-300)
    M = len(A)
    N = len(P)
    seg = np.zeros(N, dtype=np.int64)
    u = np.zeros(N)
    center = None
    for i0 in range(0, N, block):
        Q = P[i0:i0 + block]
        lo, hi = (0, M) if center is None else (max(0, center - window), min(M, center + window + 1))
        while True:
            j, uu, _ = _nearest_segments(Q, A[lo:hi], D[lo:hi], L2[lo:hi])
            j += lo
            at_edge = (lo > 0 and j.min() == lo) or (hi < M and j.max() == hi - 1)
            if not at_edge or (lo == 0 and hi == M):
                break
            lo, hi = 0, M
        seg[i0:i0 + block] = j
        u[i0:i0 + block] = uu
        center = int(j[-1])
    foot = A[seg] + u[:, None] * D[seg]
    return foot, seg, u


def _nearest_segments(Q, A, D, L2):
    # (q, m) projections of every point on every candidate segment, clamped to the segment
    R = Q[:, None, :] - A[None, :, :]
    uu = np.clip(np.einsum("qmk,mk->qm", R, D) / L2[None, :], 0.0, 1.0)
    E = R - uu[..., None] * D[None, :, :]
    d2 = np.einsum("qmk,qmk->qm", E, E)
    j = np.argmin(d2, axis=1)
    rows = np.arange(len(Q))
    return j, uu[rows, j], d2[rows, j]


def seam_frames(tangent: np.ndarray, tool_z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit axes (x along the seam, y lateral to the left, z height away from the workpiece) per row.

    As SeamFrame.msg's measuring frame: x is the direction of travel; z is the torch axis turned away from
    the workpiece (−tool z) made perpendicular to x; y = z × x.
    """
    x = tangent / np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-300)
    zr = -tool_z
    z = zr - np.einsum("ij,ij->i", zr, x)[:, None] * x
    z /= np.maximum(np.linalg.norm(z, axis=1, keepdims=True), 1e-300)
    y = np.cross(z, x)
    return x, y, z
