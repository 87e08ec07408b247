"""SeamDescription: what a made seam recording shows. The seam's true deviation from the nominal path as
a sum of components in the path position s, the joint, and the sensor model (noise, spatter, dropouts,
latency, quality). Loaded from YAML with every error naming the file and line.

Example (all lengths m, times s, rates per frame)::

    seed: 7
    joint: v_groove            # fillet, butt, v_groove, lap
    gap: 0.0015                # m, reported on valid frames (0 for fillet and lap)
    lateral:                   # summed; each a function of s (m along the nominal path)
      - {kind: sine, amplitude: 0.002, wavelength: 0.25, phase: 0.0}
      - {kind: step, at: 0.10, delta: 0.001}
    height:
      - {kind: ramp, start: 0.05, end: 0.15, delta: 0.0005}
      - {kind: polyline, points: [[0.0, 0.0], [0.2, 0.0008]]}
    sensor:
      frame_id: seam_sensor
      noise: {lateral: 5.0e-5, height: 5.0e-5}        # Gaussian sigma, m
      outliers: {rate: 0.01, amplitude: 0.003}         # spatter: rate per frame; offset 0.5..1 x amplitude
      dropouts: {rate: 0.01, intervals: [[0.12, 0.14]]} # random frames, and stretches of s (m)
      latency: {mean: 0.004, jitter: 0.0005}           # s (or a number): log time - capture stamp
      quality: {mean: 0.9, spread: 0.05}

Components: ``sine`` (amplitude, wavelength, phase rad = 0, start/end m: zero outside), ``step`` (at,
delta: delta from s >= at on), ``ramp`` (start, end, delta: 0 before, linear, delta after), ``polyline``
(points [[s, value], ...], s increasing; linear between, held outside).

Spatter frames keep a normal quality and valid = true, as a real sensor reports them (it cannot tell);
dropped frames have valid = false, quality 0 and NaN lateral/height.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import yaml

from robots.yaml_text import Located, compose, read_text

from .errors import SeamDescriptionError
from .msgtypes import JointType
from .track import SanityLimits

_LIMITS = SanityLimits()


# -- components --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Sine:
    amplitude: float
    wavelength: float
    phase: float = 0.0
    start: float = -math.inf
    end: float = math.inf
    kind = "sine"

    def __call__(self, s: np.ndarray) -> np.ndarray:
        v = self.amplitude * np.sin(2 * np.pi * s / self.wavelength + self.phase)
        return np.where((s >= self.start) & (s <= self.end), v, 0.0)


@dataclass(frozen=True)
class Step:
    at: float
    delta: float
    kind = "step"

    def __call__(self, s: np.ndarray) -> np.ndarray:
        return np.where(s >= self.at, self.delta, 0.0)


@dataclass(frozen=True)
class Ramp:
    start: float
    end: float
    delta: float
    kind = "ramp"

    def __call__(self, s: np.ndarray) -> np.ndarray:
        return self.delta * np.clip((s - self.start) / (self.end - self.start), 0.0, 1.0)


@dataclass(frozen=True)
class Polyline:
    points: tuple[tuple[float, float], ...]
    kind = "polyline"

    def __call__(self, s: np.ndarray) -> np.ndarray:
        p = np.asarray(self.points, dtype=float)
        return np.interp(s, p[:, 0], p[:, 1])


Component = Sine | Step | Ramp | Polyline


# -- the description ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class SensorModel:
    frame_id: str = "seam_sensor"
    noise_lateral: float = 0.0            # m, Gaussian sigma
    noise_height: float = 0.0
    outlier_rate: float = 0.0             # per frame
    outlier_amplitude: float = 0.0        # m: offsets of 0.5..1 x this, random sign, on lateral and height
    dropout_rate: float = 0.0             # per frame
    dropout_intervals: tuple[tuple[float, float], ...] = ()   # path positions s (m) where the seam is not seen
    latency: float = 0.0                  # s, mean of log time - capture stamp
    latency_jitter: float = 0.0           # s, sigma of |normal| added to the latency
    quality_mean: float = 0.9
    quality_spread: float = 0.0


@dataclass(frozen=True)
class SeamDescription:
    lateral: tuple[Component, ...] = ()
    height: tuple[Component, ...] = ()
    joint: JointType = JointType.UNKNOWN
    gap: float = 0.0
    sensor: SensorModel = field(default_factory=SensorModel)
    seed: int = 0
    source: str = "<description>"

    def lateral_at(self, s) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        return sum((c(s) for c in self.lateral), np.zeros_like(s))

    def height_at(self, s) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        return sum((c(s) for c in self.height), np.zeros_like(s))

    @classmethod
    def from_yaml(cls, path: "str | Path") -> "SeamDescription":
        return cls.from_text(read_text(path, SeamDescriptionError), str(path))

    @classmethod
    def from_text(cls, text: str, source: str = "<text>") -> "SeamDescription":
        node = compose(text, source, SeamDescriptionError)
        if node is None:
            raise SeamDescriptionError(f"{source}: empty seam description")
        return _parse(_Y(node, "", source), source)

    @classmethod
    def from_dict(cls, data: dict, source: str = "<dict>") -> "SeamDescription":
        return _parse(_Y(data, "", source), source)

    def to_dict(self) -> dict:
        def comp(c):
            d = {"kind": c.kind, **asdict(c)}
            if isinstance(c, Polyline):
                d["points"] = [list(p) for p in c.points]
            return {k: v for k, v in d.items() if not (isinstance(v, float) and math.isinf(v))}
        m = self.sensor
        return {"seed": self.seed, "joint": self.joint.name.lower(), "gap": self.gap,
                "lateral": [comp(c) for c in self.lateral], "height": [comp(c) for c in self.height],
                "sensor": {"frame_id": m.frame_id, "noise": {"lateral": m.noise_lateral, "height": m.noise_height},
                           "outliers": {"rate": m.outlier_rate, "amplitude": m.outlier_amplitude},
                           "dropouts": {"rate": m.dropout_rate, "intervals": [list(i) for i in m.dropout_intervals]},
                           "latency": {"mean": m.latency, "jitter": m.latency_jitter},
                           "quality": {"mean": m.quality_mean, "spread": m.quality_spread}}}

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)


# -- validation with line numbers ------------------------------------------------------------------

class _Y(Located):
    """A seam description's entry, for one-line errors."""

    error = SeamDescriptionError

    def get(self, key: str) -> "_Y | None":
        """The entry under key of a mapping (None if absent or not a mapping)."""
        if self.is_node:
            if isinstance(self.node, yaml.MappingNode):
                for k, v in self.node.value:
                    if isinstance(k, yaml.ScalarNode) and k.value == key:
                        return self.child(v, key)
            return None
        return self.child(self.node[key], key) if isinstance(self.node, dict) and key in self.node else None

    def is_mapping(self) -> bool:
        return isinstance(self.node, yaml.MappingNode) if self.is_node else isinstance(self.node, dict)

    def sequence(self) -> list["_Y"]:
        if self.is_node:
            if not isinstance(self.node, yaml.SequenceNode):
                raise self.fail("expected a list")
            items = self.node.value
        else:
            if not isinstance(self.node, (list, tuple)):
                raise self.fail("expected a list")
            items = self.node
        return [self.child(v, f"[{i}]") for i, v in enumerate(items)]

    def number(self, lo: float | None = None, hi: float | None = None, *, positive: bool = False,
               unit: str = "", mm_hint: bool = False) -> float:
        v = self.value()
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.fail(f"expected a finite number{' in ' + unit if unit else ''}, not {v!r}")
        v = float(v)
        if positive and v <= 0:
            raise self.fail(f"{v:g}{' ' + unit if unit else ''} must be positive")
        if lo is not None and v < lo or hi is not None and v > hi:
            rng = f"{lo:g}..{hi:g}" if lo is not None and hi is not None else (f">= {lo:g}" if lo is not None else f"<= {hi:g}")
            hint = ": millimetres written as metres?" if mm_hint and abs(v) > (hi or 0) else ""
            raise self.fail(f"{v:g}{' ' + unit if unit else ''} outside {rng}{' ' + unit if unit else ''}{hint}")
        return v

    def integer(self, lo: int = 0) -> int:
        v = self.value()
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise self.fail(f"expected an integer >= {lo}, not {v!r}")
        return int(v)

    def string(self) -> str:
        v = self.value()
        if not isinstance(v, str) or not v:
            raise self.fail(f"expected a non-empty string, not {v!r}")
        return v


_ML = _LIMITS.max_lateral


def _parse(y: _Y, source: str) -> SeamDescription:
    top = y.mapping(("seed", "joint", "gap", "lateral", "height", "sensor"))
    seed = top["seed"].integer() if "seed" in top else 0
    joint = JointType.UNKNOWN
    if "joint" in top:
        name = top["joint"].value()
        try:
            joint = JointType.parse(name)
        except (KeyError, ValueError):
            raise top["joint"].fail(f"unknown joint {name!r} (fillet, butt, v_groove, lap)") from None
    gap = top["gap"].number(0.0, _LIMITS.max_gap, unit="m", mm_hint=True) if "gap" in top else 0.0
    lateral = tuple(_component(c) for c in top["lateral"].sequence()) if "lateral" in top else ()
    height = tuple(_component(c) for c in top["height"].sequence()) if "height" in top else ()
    sensor = _sensor(top["sensor"]) if "sensor" in top else SensorModel()
    return SeamDescription(lateral, height, joint, gap, sensor, seed, source)


def _component(y: _Y) -> Component:
    kinds = ("sine", "step", "ramp", "polyline")
    kind_y = y.get("kind")
    if kind_y is None:
        raise y.fail(f"a component needs a 'kind' ({', '.join(kinds)})")
    kind = kind_y.value()
    if kind not in kinds:
        raise kind_y.fail(f"unknown component kind {kind!r} ({', '.join(kinds)})")
    dist = dict(unit="m")
    if kind == "sine":
        m = y.mapping(("kind", "amplitude", "wavelength", "phase", "start", "end"), ("amplitude", "wavelength"))
        start = m["start"].number(unit="m") if "start" in m else -math.inf
        end = m["end"].number(unit="m") if "end" in m else math.inf
        if end <= start:
            raise m["end"].fail(f"end {end:g} m must lie after start {start:g} m")
        return Sine(m["amplitude"].number(-_ML, _ML, mm_hint=True, **dist),
                    m["wavelength"].number(positive=True, **dist),
                    m["phase"].number(unit="rad") if "phase" in m else 0.0, start, end)
    if kind == "step":
        m = y.mapping(("kind", "at", "delta"), ("at", "delta"))
        return Step(m["at"].number(**dist), m["delta"].number(-_ML, _ML, mm_hint=True, **dist))
    if kind == "ramp":
        m = y.mapping(("kind", "start", "end", "delta"), ("start", "end", "delta"))
        start, end = m["start"].number(**dist), m["end"].number(**dist)
        if end <= start:
            raise m["end"].fail(f"end {end:g} m must lie after start {start:g} m")
        return Ramp(start, end, m["delta"].number(-_ML, _ML, mm_hint=True, **dist))
    m = y.mapping(("kind", "points"), ("points",))
    points = []
    for item in m["points"].sequence():
        pair = item.sequence()
        if len(pair) != 2:
            raise item.fail("expected a pair [s, value]")
        points.append((pair[0].number(**dist), pair[1].number(-_ML, _ML, mm_hint=True, **dist)))
        if len(points) > 1 and points[-1][0] <= points[-2][0]:
            raise item.fail(f"s {points[-1][0]:g} m does not increase (after {points[-2][0]:g} m)")
    if not points:
        raise m["points"].fail("a polyline needs at least one point")
    return Polyline(tuple(points))


def _sensor(y: _Y) -> SensorModel:
    m = y.mapping(("frame_id", "noise", "outliers", "dropouts", "latency", "quality"))
    kw = {}
    if "frame_id" in m:
        kw["frame_id"] = m["frame_id"].string()
    if "noise" in m:
        n = m["noise"].mapping(("lateral", "height"))
        for k in n:
            kw[f"noise_{k}"] = n[k].number(0.0, 0.01, unit="m", mm_hint=True)
    if "outliers" in m:
        o = m["outliers"].mapping(("rate", "amplitude"))
        if "rate" in o:
            kw["outlier_rate"] = o["rate"].number(0.0, 1.0)
        if "amplitude" in o:
            kw["outlier_amplitude"] = o["amplitude"].number(0.0, _ML, unit="m", mm_hint=True)
    if "dropouts" in m:
        d = m["dropouts"].mapping(("rate", "intervals"))
        if "rate" in d:
            kw["dropout_rate"] = d["rate"].number(0.0, 1.0)
        if "intervals" in d:
            spans = []
            for item in d["intervals"].sequence():
                pair = item.sequence()
                if len(pair) != 2:
                    raise item.fail("expected an interval [s_start, s_end] in m")
                a, b = pair[0].number(unit="m"), pair[1].number(unit="m")
                if b <= a:
                    raise item.fail(f"interval end {b:g} m must lie after its start {a:g} m")
                spans.append((a, b))
            kw["dropout_intervals"] = tuple(spans)
    if "latency" in m:
        lat = m["latency"]
        if lat.is_mapping():
            lm = lat.mapping(("mean", "jitter"))
            if "mean" in lm:
                kw["latency"] = lm["mean"].number(0.0, 1.0, unit="s")
            if "jitter" in lm:
                kw["latency_jitter"] = lm["jitter"].number(0.0, 1.0, unit="s")
        else:
            kw["latency"] = lat.number(0.0, 1.0, unit="s")
    if "quality" in m:
        q = m["quality"].mapping(("mean", "spread"))
        if "mean" in q:
            kw["quality_mean"] = q["mean"].number(0.0, 1.0)
        if "spread" in q:
            kw["quality_spread"] = q["spread"].number(0.0, 1.0)
    return SensorModel(**kw)
