"""SensorDescription: what a seam sensor is (rate, latency, look-ahead, mounting, field of view, noise,
node id), read from a YAML file in shop units (mm, ms, Hz, deg) and kept in SI. Every mistake in the
file is one line naming the file and the line: ``laser.yaml:7: look_ahead: -4 mm must be > 0``.

The measuring frame (as SeamFrame.msg defines it): it lies in the laser plane at the look-ahead, x along
the direction of travel, y lateral (to the left), z away from the workpiece; its origin is the nominal
seam point. Here it is the mounting frame (the travel frame at the torch, fixed to the TCP or the flange)
moved ``look_ahead`` along its own x. The laser plane is the measuring frame's y-z plane.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from robots import Pose
from robots.yaml_text import Located, compose, read_text

WIRE_LIMIT = 32.767e-3        # m: lateral/height travel as INTEGER16 in µm on the bus
REFERENCES = ("tcp", "flange")


class SensorDescriptionError(ValueError):
    """A sensor description that cannot be used; one line naming the file and line."""


@dataclass(frozen=True)
class Mounting:
    relative_to: str          # "tcp" or "flange"
    pose: Pose                # the travel frame at the torch, in that frame (m)


@dataclass(frozen=True)
class FieldOfView:
    lateral: tuple[float, float]      # m, along the measuring frame's y
    height: tuple[float, float]       # m, along its z

    def contains(self, lateral: float, height: float) -> bool:
        return self.lateral[0] <= lateral <= self.lateral[1] and self.height[0] <= height <= self.height[1]


@dataclass(frozen=True)
class SensorDescription:
    name: str
    node_id: int
    rate: float                       # Hz, profiles per second
    latency: float                    # s, capture -> frame on the bus
    look_ahead: float                 # m
    mounting: Mounting
    field_of_view: FieldOfView
    noise_lateral: float = 0.0        # m, 1 sigma, the sensor's own repeatability
    noise_height: float = 0.0
    seed: int = 0
    source: str = "<description>"

    @property
    def period_us(self) -> int:
        """Profile period in whole µs (the sensor's clock ticks in µs)."""
        return int(round(1e6 / self.rate))

    @property
    def latency_us(self) -> int:
        return int(round(self.latency * 1e6))

    def tcp_to_measuring(self, tool: Pose) -> Pose:
        """The measuring frame seen from the TCP, for a tool ``tool`` (flange -> TCP). Constant."""
        ahead = Pose._trusted(np.array([self.look_ahead, 0.0, 0.0]), np.eye(3))
        m = self.mounting.pose * ahead
        return m if self.mounting.relative_to == "tcp" else tool.inverse() * m

    # ---- loading ----------------------------------------------------------------------------------------
    @classmethod
    def from_yaml(cls, path) -> "SensorDescription":
        return cls.from_text(read_text(path, SensorDescriptionError), str(path))

    @classmethod
    def from_text(cls, text: str, source: str = "<text>") -> "SensorDescription":
        node = compose(text, source, SensorDescriptionError)
        if node is None:
            raise SensorDescriptionError(f"{source}: empty sensor description")
        return _parse(_Node(node, "", source), source)


# ---- validation with line numbers -----------------------------------------------------------------------

class _Node(Located):
    """A sensor description's entry, for one-line errors."""

    error = SensorDescriptionError

    def number(self, unit: str, lo: float | None = None, hi: float | None = None, *,
               positive: bool = False) -> float:
        v = self.value()
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.fail(f"expected a finite number in {unit}, not {v!r}")
        v = float(v)
        if positive and v <= 0:
            raise self.fail(f"{v:g} {unit} must be > 0")
        if lo is not None and v < lo or hi is not None and v > hi:
            raise self.fail(f"{v:g} {unit} outside {lo:g}..{hi:g} {unit}")
        return v

    def numbers(self, n: int, unit: str) -> list[float]:
        if not isinstance(self.node, yaml.SequenceNode) or len(self.node.value) != n:
            raise self.fail(f"expected a list of {n} numbers in {unit}")
        return [self.child(v, f"[{i}]").number(unit) for i, v in enumerate(self.node.value)]

    def integer(self, lo: int, hi: int) -> int:
        v = self.value()
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise self.fail(f"expected an integer {lo}..{hi}, not {v!r}")
        return int(v)

    def string(self) -> str:
        v = self.value()
        if not isinstance(v, str) or not v.strip():
            raise self.fail(f"expected a non-empty string, not {v!r}")
        return v


_KEYS = ("name", "node_id", "rate", "latency", "look_ahead", "mounting", "field_of_view", "noise", "seed")


def _parse(y: _Node, source: str) -> SensorDescription:
    top = y.mapping(_KEYS, ("node_id", "rate", "latency", "look_ahead", "mounting", "field_of_view"))
    name = top["name"].string() if "name" in top else Path(source).stem
    node_id = top["node_id"].integer(1, 127)
    rate = top["rate"].number("Hz", 1.0, 2000.0)
    latency = top["latency"].number("ms", 0.0, 500.0) * 1e-3
    look_ahead = top["look_ahead"].number("mm", hi=300.0, positive=True) * 1e-3
    m = top["mounting"].mapping(("relative_to", "xyz", "rpy"), ("relative_to",))
    ref = m["relative_to"].string()
    if ref not in REFERENCES:
        raise m["relative_to"].fail(f"{ref!r}: expected one of {', '.join(REFERENCES)}")
    xyz = np.array(m["xyz"].numbers(3, "mm")) * 1e-3 if "xyz" in m else np.zeros(3)
    rpy = np.radians(m["rpy"].numbers(3, "deg")) if "rpy" in m else np.zeros(3)
    mounting = Mounting(ref, Pose.from_xyz_rpy(xyz, rpy))
    fov_y = top["field_of_view"].mapping(("lateral", "height"), ("lateral", "height"))
    fov = FieldOfView(_range(fov_y["lateral"]), _range(fov_y["height"]))
    noise = {"lateral": 0.0, "height": 0.0}
    if "noise" in top:
        for k, v in top["noise"].mapping(("lateral", "height")).items():
            noise[k] = v.number("mm", 0.0, 1.0) * 1e-3
    seed = top["seed"].integer(0, 2**32 - 1) if "seed" in top else 0
    return SensorDescription(name, node_id, rate, latency, look_ahead, mounting, fov, noise["lateral"],
                             noise["height"], seed, source)


def _range(y: _Node) -> tuple[float, float]:
    lo, hi = (v * 1e-3 for v in y.numbers(2, "mm"))
    if not lo < 0.0 < hi:
        raise y.fail(f"[{lo * 1e3:g}, {hi * 1e3:g}] mm must run from below 0 to above 0 (0 is the nominal seam)")
    if max(-lo, hi) > WIRE_LIMIT:
        raise y.fail(f"[{lo * 1e3:g}, {hi * 1e3:g}] mm goes beyond +-{WIRE_LIMIT * 1e3:g} mm, what the frame "
                     "carries (INTEGER16 in µm)")
    return lo, hi
