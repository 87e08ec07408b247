"""SICK Ranger E55 profiles saved as an iCon buffer (``.dat`` data + ``.xml`` layout), and their conversion
into a ROS 2 MCAP bag of ``sensor_msgs/PointCloud2`` profiles.

The ``.xml`` describes one line (profile) of the buffer: its subcomponents (here ``Intensity``, BYTE, and
``Range``, WORD, each 1,536 columns) and, for an uncalibrated ("Hi3D", ``sensorrangetraits``) buffer, how
the values map onto the sensor: ``column = x * scale x + origin x`` and ``row = range * scale z + origin z``
(here ``row = 510.875 - 0.0625 * range``; range 0 means no laser line found in that column).

Layout. With ``layout SUBCOMPONENT`` the ``.dat`` holds each subcomponent for *all* lines as one block, in
the order of the ``.xml`` (all intensity lines, then all range lines), as SICK's iCon format note and its
reader describe; ``SCAN`` interleaves the subcomponents line by line. (Reading the SUBCOMPONENT file line by
line instead puts intensity bytes into the first ~171 "profiles" and mis-aligns the rest, so the data then
looks as if its quality varied along the file; read as blocks, all 512 profiles are alike.)

Geometry (an assumption: the buffer is uncalibrated, so the file gives sensor pixels, not millimetres):
``RangerGeometry`` maps sensor columns to lateral y and sensor rows to height z in the seam sensor's
measuring frame, with a pitch per column and per row (default 0.1 mm each, i.e. a 153.6 mm wide field of
view) and origins at the middle of the field of view given by the ``.xml``. The ``.xml``'s z increases with
the row value it computes, which we take as height (away from the workpiece). Capture times are not in the
buffer (no mark data): profiles are stamped at a given rate.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import RecordingError
from .msgtypes import POINT_CLOUD2
from .rosmsgs import McapBagWriter, point_cloud

_VALUE_TYPES = {"BYTE": "u1", "WORD": "<u2", "INT": "<i4", "FLOAT": "<f4"}


class RangerFormatError(RecordingError):
    """An iCon buffer (.dat/.xml) that cannot be read."""


@dataclass(frozen=True)
class Subcomponent:
    name: str
    dtype: str
    width: int

    @property
    def size(self) -> int:
        return np.dtype(self.dtype).itemsize * self.width


@dataclass(frozen=True)
class IconFormat:
    """What the .xml says about one line of the buffer."""
    line_size: int
    layout: str                      # SUBCOMPONENT or SCAN
    subcomponents: tuple[Subcomponent, ...]
    origin_x: float
    scale_x: float
    origin_z: float
    scale_z: float
    fov_x: tuple[float, float]       # in x units (columns)
    fov_z: tuple[float, float]       # in range units

    @classmethod
    def from_xml(cls, path: Path) -> "IconFormat":
        try:
            root = ET.parse(path).getroot()
        except (ET.ParseError, OSError) as err:
            raise RangerFormatError(f"{path}: not a readable iCon .xml: {err}") from None
        if root.tag != "icon_data_format":
            raise RangerFormatError(f"{path}: not an iCon .xml (root element {root.tag!r})")
        params = {p.get("name"): (p.text or "").strip() for p in root.findall("parameter")}
        comps = root.findall("component")
        if len(comps) != 1:
            raise RangerFormatError(f"{path}: {len(comps)} components; one range component expected")
        comp = comps[0]
        traits = comp.find("sensorrangetraits")
        if traits is None:
            kind = "calibrated (worldrangetraits)" if comp.find("worldrangetraits") is not None else "unknown"
            raise RangerFormatError(f"{path}: {kind} range data; only uncalibrated Hi3D (sensorrangetraits) is read")
        t = {p.get("name"): (p.text or "").strip() for p in traits.findall("parameter")}
        subs = []
        for s in comp.findall("subcomponent"):
            vt = s.get("valuetype")
            if vt not in _VALUE_TYPES:
                raise RangerFormatError(f"{path}: subcomponent {s.get('name')!r} has unknown valuetype {vt!r}")
            sp = {p.get("name"): (p.text or "").strip() for p in s.findall("parameter")}
            subs.append(Subcomponent(s.get("name"), _VALUE_TYPES[vt], _int(sp, "width", path)))
        try:
            fmt = cls(_int(params, "size", path), params.get("layout", "SUBCOMPONENT").upper(), tuple(subs),
                      float(t["origin x"]), float(t["scale x"]), float(t["origin z"]), float(t["scale z"]),
                      (float(t["fov x0"]), float(t["fov x1"])), (float(t["fov z0"]), float(t["fov z2"])))
        except (KeyError, ValueError) as err:
            raise RangerFormatError(f"{path}: sensorrangetraits lacks or garbles {err}") from None
        if fmt.layout not in ("SUBCOMPONENT", "SCAN"):
            raise RangerFormatError(f"{path}: unknown layout {fmt.layout!r}")
        if sum(s.size for s in subs) != fmt.line_size:
            raise RangerFormatError(f"{path}: subcomponents add up to {sum(s.size for s in subs)} bytes, "
                                    f"not the line size {fmt.line_size}")
        if not any(s.name.lower() in ("range", "range r") for s in subs):
            raise RangerFormatError(f"{path}: no Range subcomponent")
        return fmt


def _int(d: dict, key: str, path: Path) -> int:
    try:
        return int(d[key])
    except (KeyError, ValueError):
        raise RangerFormatError(f"{path}: parameter {key!r} missing or not an integer") from None


@dataclass(frozen=True)
class RangerScan:
    """The profiles of an iCon buffer: ``range`` (lines × columns, raw units, 0 = none), ``intensity``."""
    path: Path
    fmt: IconFormat
    range: np.ndarray
    intensity: np.ndarray | None

    @property
    def lines(self) -> int:
        return self.range.shape[0]

    def sensor_rows(self) -> np.ndarray:
        """Sensor row of the laser line per column (float), NaN where there is none."""
        r = self.range.astype(float)
        rows = r * self.fmt.scale_z + self.fmt.origin_z
        return np.where(self.range == 0, np.nan, rows)

    def sensor_columns(self) -> np.ndarray:
        return np.arange(self.range.shape[1]) * self.fmt.scale_x + self.fmt.origin_x


def read_ranger(path: "str | Path") -> RangerScan:
    """Read an iCon buffer, given its .dat or .xml (the other is found beside it)."""
    path = Path(path)
    dat, xml = path.with_suffix(".dat"), path.with_suffix(".xml")
    for p in (dat, xml):
        if not p.exists():
            raise RangerFormatError(f"{p}: no such file (an iCon buffer is a .dat and a .xml side by side)")
    fmt = IconFormat.from_xml(xml)
    raw = dat.read_bytes()
    if len(raw) == 0 or len(raw) % fmt.line_size:
        raise RangerFormatError(f"{dat}: {len(raw)} bytes is not a whole number of {fmt.line_size}-byte lines")
    lines = len(raw) // fmt.line_size
    blocks, offset = {}, 0
    for s in fmt.subcomponents:
        if fmt.layout == "SUBCOMPONENT":       # each subcomponent for all lines, one block after the other
            block = np.frombuffer(raw, s.dtype, lines * s.width, offset).reshape(lines, s.width)
            offset += lines * s.size
        else:                                  # SCAN: line by line, subcomponents side by side
            rows = np.frombuffer(raw, np.uint8).reshape(lines, fmt.line_size)[:, offset:offset + s.size]
            block = np.ascontiguousarray(rows).view(s.dtype).reshape(lines, s.width)
            offset += s.size
        blocks[s.name.lower()] = block
    rng = blocks.get("range", blocks.get("range r"))
    lo, hi = fmt.fov_z
    bad = (rng != 0) & ((rng < lo) | (rng > hi))
    if bad.any():
        line = int(np.flatnonzero(bad.any(axis=1))[0])
        raise RangerFormatError(f"{dat}: line {line} has range values outside the .xml's field of view "
                                f"{lo:g}..{hi:g} ({int(bad.sum())} in all): layout or .xml do not match the data")
    return RangerScan(dat, fmt, rng, blocks.get("intensity"))


@dataclass(frozen=True)
class RangerGeometry:
    """Sensor pixels to the measuring frame (m). Uncalibrated data: these are assumptions, see the module doc."""
    column_pitch: float = 0.1e-3       # m per sensor column (lateral)
    row_pitch: float = 0.1e-3          # m per sensor row (height)
    center_column: float | None = None  # column at lateral 0; None: middle of the .xml's x field of view
    center_row: float | None = None     # row at height 0; None: middle of the .xml's z field of view
    flip_lateral: bool = False          # columns increase to the right instead of the left
    flip_height: bool = False           # rows increase towards the workpiece instead of away

    def to_frame(self, scan: RangerScan) -> tuple[np.ndarray, np.ndarray]:
        """(y, z), each lines × columns, in m; NaN where there is no laser line."""
        fmt = scan.fmt
        c0 = self.center_column if self.center_column is not None else 0.5 * sum(fmt.fov_x)
        r0 = self.center_row if self.center_row is not None else 0.5 * sum(fmt.fov_z) * fmt.scale_z + fmt.origin_z
        y = (scan.sensor_columns() - c0) * self.column_pitch * (-1 if self.flip_lateral else 1)
        z = (scan.sensor_rows() - r0) * self.row_pitch * (-1 if self.flip_height else 1)
        return np.broadcast_to(y, z.shape), z


def write_profile_bag(out: "str | Path", scan: RangerScan, geometry: RangerGeometry | None = None, *,
                      rate_hz: float = 100.0, start_s: float = 1.0, topic: str = "/ranger/profile",
                      frame_id: str = "ranger_e55") -> Path:
    """Write the scan as a ROS 2 MCAP bag: one PointCloud2 (x = 0, y, z, intensity) per profile.

    Profile i is stamped (header and log time) at ``start_s + i / rate_hz``: the buffer has no times.
    """
    geometry = geometry or RangerGeometry()
    if not rate_hz > 0:
        raise RangerFormatError(f"rate {rate_hz!r} Hz: must be positive")
    if not start_s >= 0:
        raise RangerFormatError(f"start {start_s!r} s: must not be negative")
    y, z = geometry.to_frame(scan)
    inten = scan.intensity.astype(np.float32) if scan.intensity is not None else np.zeros(z.shape, np.float32)
    t0 = round(start_s * 1e9)
    period = 1e9 / rate_hz
    with McapBagWriter(Path(out)) as bag:
        bag.set_custom_data("hil.source", f"{scan.path.name}: SICK Ranger E55 iCon buffer, {scan.lines} profiles")
        bag.set_custom_data("hil.geometry", repr(geometry))
        bag.add(topic, POINT_CLOUD2)
        for i in range(scan.lines):
            ns = t0 + round(i * period)
            valid = np.isfinite(z[i])
            cols = {"x": np.where(valid, 0.0, np.nan), "y": np.where(valid, y[i], np.nan), "z": z[i],
                    "intensity": np.where(valid, inten[i], np.nan)}
            bag.write(topic, ns, point_cloud(ns, frame_id, cols))
    return Path(out)
