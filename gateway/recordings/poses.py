"""Sensor poses from a recording, interpolated at capture stamps: a PoseStamped topic, or a tf chain.

Poses are N×7 arrays ``(x, y, z, qx, qy, qz, qw)`` (m; unit quaternion, ROS order) of the sensor's
measuring frame in the world frame. Positions are interpolated linearly and orientations by slerp;
a stamp outside the poses' time span (by more than half their median interval) gets a NaN row.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (…×4, x y z w) quaternions."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (…×3) by unit quaternions q (…×4)."""
    u, w = q[..., :3], q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def slerp(q0: np.ndarray, q1: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Spherical interpolation between rows of q0 and q1 (N×4) at fractions f (N), the short way round."""
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[:, None] < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    small = theta < 1e-6
    s = np.sin(theta)
    w0 = np.where(small, 1.0 - f, np.sin((1.0 - f) * theta) / np.where(small, 1.0, s))
    w1 = np.where(small, f, np.sin(f * theta) / np.where(small, 1.0, s))
    q = w0[:, None] * q0 + w1[:, None] * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


@dataclass(frozen=True)
class PoseSeries:
    """Poses sampled at times (ns, increasing); one sample means constant (a static transform)."""
    t_ns: np.ndarray
    pose: np.ndarray          # N×7

    def __post_init__(self):
        order = np.argsort(self.t_ns, kind="stable")
        object.__setattr__(self, "t_ns", np.asarray(self.t_ns, dtype=np.int64)[order])
        p = np.asarray(self.pose, dtype=float)[order]
        p[:, 3:] /= np.linalg.norm(p[:, 3:], axis=1, keepdims=True)
        object.__setattr__(self, "pose", p)

    def at(self, stamps_ns: np.ndarray) -> np.ndarray:
        stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        n = len(self.t_ns)
        if n == 1:
            return np.repeat(self.pose, len(stamps_ns), axis=0)
        t = self.t_ns - self.t_ns[0]                 # relative, so float64 keeps ns resolution
        s = stamps_ns - self.t_ns[0]
        k = np.clip(np.searchsorted(t, s, side="right") - 1, 0, n - 2)
        span = (t[k + 1] - t[k]).astype(float)
        f = np.clip(np.where(span > 0, (s - t[k]) / np.where(span > 0, span, 1.0), 0.0), 0.0, 1.0)
        p0, p1 = self.pose[k], self.pose[k + 1]
        out = np.empty((len(s), 7))
        out[:, :3] = p0[:, :3] + f[:, None] * (p1[:, :3] - p0[:, :3])
        out[:, 3:] = slerp(p0[:, 3:], p1[:, 3:], f)
        slack = 0.5 * float(np.median(np.diff(t)))
        outside = (s < -slack) | (s > t[-1] + slack)
        out[outside] = np.nan
        return out


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose a∘b (N×7 each): b expressed in a's parent frame."""
    out = np.empty_like(b)
    out[:, :3] = a[:, :3] + quat_rotate(a[:, 3:], b[:, :3])
    out[:, 3:] = quat_mul(a[:, 3:], b[:, 3:])
    return out


class TfTree:
    """Transforms parent -> child collected from tf2_msgs/TFMessage messages (/tf and /tf_static)."""

    def __init__(self):
        self._samples: dict[tuple[str, str], tuple[list[int], list[list[float]]]] = {}
        self.parent: dict[str, str] = {}
        self.conflicts: list[str] = []

    def add(self, tf_message, static: bool = False) -> None:
        for tr in tf_message.transforms:
            parent, child = tr.header.frame_id.lstrip("/"), tr.child_frame_id.lstrip("/")
            have = self.parent.setdefault(child, parent)
            if have != parent:
                self.conflicts.append(f"{child} has two parents ({have}, {parent})")
                continue
            ts = 0 if static else int(tr.header.stamp.sec) * 1_000_000_000 + int(tr.header.stamp.nanosec)
            t, r = tr.transform.translation, tr.transform.rotation
            times, poses = self._samples.setdefault((parent, child), ([], []))
            if static:
                times.clear(), poses.clear()
            times.append(ts)
            poses.append([t.x, t.y, t.z, r.x, r.y, r.z, r.w])

    def chain(self, frame: str, world: str | None = None) -> list[tuple[str, str]] | None:
        """Edges (parent, child) from the world (default: the root above frame) down to frame."""
        frame = frame.lstrip("/")
        edges, node, seen = [], frame, set()
        while node in self.parent and node != world:
            if node in seen:
                return None
            seen.add(node)
            edges.append((self.parent[node], node))
            node = self.parent[node]
        if world is not None and node != world:
            return None
        return list(reversed(edges)) if edges else None

    def root(self, frame: str) -> str:
        node = frame.lstrip("/")
        while node in self.parent:
            node = self.parent[node]
        return node

    def pose_at(self, frame: str, stamps_ns: np.ndarray, world: str | None = None) -> np.ndarray | None:
        edges = self.chain(frame, world)
        if edges is None:
            return None
        out = None
        for edge in edges:
            times, poses = self._samples[edge]
            p = PoseSeries(np.array(times), np.array(poses)).at(stamps_ns)
            out = p if out is None else compose(out, p)
        return out
