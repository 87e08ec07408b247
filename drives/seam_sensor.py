"""The seam sensor: a CANopen node on the plant's bus that sends one seam frame per laser profile.

    from drives.seam_sensor import SeamSensor, Playback
    from drives.sensors import SensorDescription, WorldSeam, DEFAULT_SENSOR
    desc = SensorDescription.from_yaml(DEFAULT_SENSOR)
    sensor = SeamSensor(desc, WorldSeam(points, valid, quality), plant.robot, tool=tcp_tool).attach(plant)
    # or open loop: SeamSensor(desc, Playback.from_track(track), plant.robot).attach(plant)

Closed loop (operating mode 0): at each capture the sensor takes the plant's TRUE link angles (plant.q,
interpolated to the capture instant between two physics steps), puts its measuring frame there through
FK, the tool and its mounting, cuts the world seam with its laser plane and reports the cut in its
frame, plus its own noise floor. A correction the controller makes moves the arm and so changes what
the sensor sees next. Open loop (mode 1): the recorded frames as recorded, on the recording's timing
from ``begin()`` (by default the moment the sensor starts measuring).

Timing is the sensor's own, on plant time: a profile every 0x2001 µs (the description's rate) while the
node is OPERATIONAL and the laser is on (0x2004), not tied to SYNC; each frame goes out ``latency``
after its capture (at the first plant step at or after that instant), as event-driven TPDOs.

The frame on the wire (EDS drives/eds/seam_sensor.eds, default mapping)::

    TPDO1 0x180+node  lateral INT16 µm | height INT16 µm | quality U8 % | status U8 | sequence U16
    TPDO2 0x280+node  capture time U32 µs (sensor clock, 0x1013) | sequence U16 | gap U16 µm

status: bit 0 seam valid, bit 1 measuring, bit 2 out of view, bit 3 playback, bits 4..7 joint type
(SeamFrame JOINT_*). Invalid frames carry -32768 ("no value") in lateral and height, quality 0.
INTEGER16 in µm spans ±32.767 mm at 1 µm: wider than any field of view of a torch-mounted line sensor
(tens of mm) and finer than their resolution (10-50 µm), so the wire adds nothing to the error.
The sensor clock counts µs of plant time since power-on; a write of 0x1013 sets it (the master writes
its own time so that capture times read directly on its clock); it wraps after 2³² µs (71.6 min).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drives.device import Device
from drives.od import OdModel
from drives.sensors import Cut, SensorDescription, WorldSeam
from gateway.protocol import nmt
from robots import Pose

SEAM_SENSOR_EDS = Path(__file__).with_name("eds") / "seam_sensor.eds"

MEASUREMENT = 0x2100
NO_VALUE = -32768
STATUS_VALID, STATUS_MEASURING, STATUS_OUT_OF_VIEW, STATUS_PLAYBACK = 0x01, 0x02, 0x04, 0x08
JOINT_SHIFT = 4
MODE_CLOSED_LOOP, MODE_PLAYBACK = 0, 1
REASON_CODES = {"": 0, "dropout": 1, "out of view": 2, "no seam in the laser plane": 3, "recorded invalid": 4}


class SeamSensorError(ValueError):
    """A seam sensor that cannot be set up as asked; one line."""


@dataclass(frozen=True)
class Capture:
    """One profile as the sensor evaluated it (plant time, SI), for tests and diagnostics."""
    seq: int
    t: float                    # s, plant time of the capture
    send_t: float               # s, plant time the frame is due on the bus
    frame: Pose | None          # measuring frame in the world at capture (closed loop)
    valid: bool
    lateral: float              # m (nan if invalid)
    height: float
    quality: float
    gap: float
    joint_type: int
    reason: str = ""


class Playback:
    """Recorded frames for the open-loop mode: capture times (s, recording clock), latency (s) and the
    values as recorded. ``from_track`` takes a gateway.recordings.SeamTrack (or anything with its fields)."""

    def __init__(self, t, latency, lateral, height, quality, valid, joint_type, gap, seq=None, *, t_ref=None):
        self.t = np.asarray(t, dtype=float).reshape(-1)
        n = len(self.t)
        if n == 0:
            raise SeamSensorError("playback: no frames")
        if n > 1 and not (np.diff(self.t) >= 0).all():
            i = int(np.flatnonzero(np.diff(self.t) < 0)[0]) + 1
            raise SeamSensorError(f"playback: capture times go back at frame {i}")
        cols = {"latency": latency, "lateral": lateral, "height": height, "quality": quality, "valid": valid,
                "joint_type": joint_type, "gap": gap}
        for name, a in cols.items():
            a = np.asarray(a)
            if a.shape != (n,):
                raise SeamSensorError(f"playback: {name} has shape {a.shape}, expected ({n},)")
        self.latency = np.clip(np.nan_to_num(np.asarray(latency, dtype=float)), 0.0, None)
        self.lateral = np.asarray(lateral, dtype=float)
        self.height = np.asarray(height, dtype=float)
        self.quality = np.asarray(quality, dtype=float)
        self.valid = np.asarray(valid, dtype=bool) & np.isfinite(self.lateral) & np.isfinite(self.height)
        self.joint_type = np.asarray(joint_type, dtype=int)
        self.gap = np.nan_to_num(np.asarray(gap, dtype=float))
        self.seq = np.arange(n) if seq is None else np.asarray(seq, dtype=np.int64)
        self.t_ref = float(self.t[0] if t_ref is None else t_ref)

    def __len__(self) -> int:
        return len(self.t)

    @classmethod
    def from_track(cls, track, t_ref: float | None = None) -> "Playback":
        """``t_ref``: the recording time (s) that ``SeamSensor.begin`` maps to; default the first capture."""
        return cls(track.t, track.latency, track.lateral, track.height, track.quality, track.valid,
                   track.joint_type, track.gap, track.seq, t_ref=t_ref)


class SeamSensor:
    """The sensor node: its description (constant), its source (a WorldSeam or a Playback) and the run's state."""

    def __init__(self, description: SensorDescription, source: "WorldSeam | Playback", robot, *,
                 tool: Pose | None = None, log_size: int = 10_000):
        if not isinstance(source, (WorldSeam, Playback)):
            raise SeamSensorError(f"seam sensor source must be a WorldSeam or a Playback, not {type(source).__name__}")
        self.description = description
        self.source = source
        self.mode = MODE_PLAYBACK if isinstance(source, Playback) else MODE_CLOSED_LOOP
        self.robot = robot
        self.tool = robot.tool if tool is None else tool
        self._kin = robot.kinematics()
        self._flange_to_meas = self.tool * description.tcp_to_measuring(self.tool)
        self._rng = np.random.default_rng(description.seed)
        self.od = OdModel.from_eds(SEAM_SENSOR_EDS)
        self.log: deque[Capture] = deque(maxlen=log_size)     # the latest profiles (all of a short run)
        self.dev: Device | None = None
        self.plant = None
        self._measuring = False
        self._begin_us: int | None = None
        self._next_us = 0
        self._k = 0                    # profiles since measuring started (closed loop)
        self._i = 0                    # next recorded frame (playback)
        self._seq = 0
        self._hint = -1
        self._pending: list[tuple[int, Capture]] = []
        self._last_send_us = -1
        self._prev_us: int | None = None
        self._q_prev = None
        self._clock_offset_us = 0

    # ---- set-up -------------------------------------------------------------------------------------------
    @property
    def node_id(self) -> int:
        return self.description.node_id

    @property
    def cob_ids(self) -> tuple[int, int]:
        """(TPDO1, TPDO2) COB-IDs as configured now."""
        v = self.dev.values if self.dev is not None else {}
        return tuple(v.get((0x1800 + k, 1), 0x180 + 0x100 * k + self.node_id) & 0x7FF for k in (0, 1))

    def factory(self) -> dict:
        d = self.description
        fov = d.field_of_view
        um = lambda x: int(round(x * 1e6))       # noqa: E731
        return {(0x2001, 0): d.period_us, (0x2002, 0): d.latency_us, (0x2003, 0): um(d.look_ahead),
                (0x2005, 1): um(fov.lateral[0]), (0x2005, 2): um(fov.lateral[1]),
                (0x2005, 3): um(fov.height[0]), (0x2005, 4): um(fov.height[1]),
                (0x2006, 0): self.mode, (0x1018, 4): 0x53534E00 + self.node_id}

    def attach(self, plant) -> "SeamSensor":
        """Put the sensor on a started plant's bus: its own node on the plant's router, stepped with the
        plant (``plant.peripherals``), powered on (boot-up frame, PRE-OPERATIONAL)."""
        if plant.router is None:
            raise SeamSensorError("attach the seam sensor to a started plant (plant.start() first)")
        if any(d.node_id == self.node_id for d in plant.router.devices):
            raise SeamSensorError(f"node {self.node_id} is already on the plant's bus: choose another "
                                  f"node_id for the seam sensor")
        self.plant = plant
        # the plant's own transmit: frames stamped like the drives' (simulated time in lockstep)
        self.dev = Device(self.od, self.node_id, plant._transmit, factory=self.factory(), clock=lambda: plant.time)
        self.dev.on_write[(0x1013, 0)] = self._set_clock
        self.dev.on_read[(0x1013, 0)] = lambda: self.clock_us(plant.time_us)
        self.dev.on_write[(0x2001, 0)] = self._set_period
        plant.router.add(self.dev)
        plant.peripherals.append(self)
        self.dev.power_on()
        return self

    def begin(self, at: float | None = None) -> None:
        """Restart the capture schedule at plant time ``at`` (s; default now): the first profile, and in
        playback the recording's ``t_ref``, fall on that instant."""
        if self.plant is None:
            raise SeamSensorError("begin() before attach(): the sensor runs on a plant's time")
        us = self.plant.time_us if at is None else int(round(at * 1e6))
        self._begin_us = us
        self._restart(us)

    # ---- the sensor clock ---------------------------------------------------------------------------------
    def clock_us(self, plant_us: int) -> int:
        return (plant_us + self._clock_offset_us) & 0xFFFFFFFF

    def _set_clock(self, value: int) -> None:
        self._clock_offset_us = int(value) - self.plant.time_us

    def _set_period(self, value: int) -> None:
        if self._measuring and self.mode == MODE_CLOSED_LOOP:
            # the next profile one new period after the last one
            self._next_us = self._next_us - self.dev.values[(0x2001, 0)] + int(value)

    # ---- stepping (called by the plant) ---------------------------------------------------------------------
    def on_sync(self, counter, plant) -> None:
        """Nothing on SYNC: the sensor runs on its own rate."""

    def on_cycle(self, plant) -> None:
        """After each physics step: profiles captured since the last step, frames due, the node's timers."""
        now = plant.time_us
        q = plant.q
        dev = self.dev
        measuring = dev.nmt_state == nmt.OPERATIONAL and dev.values.get((0x2004, 0), 1) == 1
        if measuring and not self._measuring:
            self._restart(self._begin_us if self._begin_us is not None and self._begin_us >= now else now)
        elif not measuring and self._measuring:
            self._pending.clear()
        self._measuring = measuring
        if measuring:
            if self.mode == MODE_CLOSED_LOOP:
                self._capture_closed(now, q)
            else:
                self._capture_playback(now)
            self._send_due(now)
        dev.tick(plant.time)
        self._prev_us, self._q_prev = now, q

    def _restart(self, start_us: int) -> None:
        self._next_us = start_us
        self._k = 0
        self._hint = -1
        self._pending.clear()
        if self.mode == MODE_PLAYBACK:
            pb = self.source
            self._cap_us = start_us + np.round((pb.t - pb.t_ref) * 1e6).astype(np.int64)
            self._i = int(np.searchsorted(self._cap_us, start_us, side="left"))

    def _capture_closed(self, now: int, q: np.ndarray) -> None:
        period = self.dev.values[(0x2001, 0)]
        latency = self.dev.values[(0x2002, 0)]
        prev, q_prev = self._prev_us, self._q_prev
        while self._next_us <= now:
            t_us = self._next_us
            if prev is not None and now > prev and t_us > prev:
                f = (t_us - prev) / (now - prev)
                q_c = q_prev + f * (q - q_prev)
            else:
                q_c = q
            self._queue(self._measure(t_us, q_c, t_us + latency))
            self._next_us += period

    def _measure(self, t_us: int, q: np.ndarray, send_us: int) -> Capture:
        frame = self._kin.fk_flange(q) * self._flange_to_meas
        seam: WorldSeam = self.source
        cut: Cut = seam.cut(frame, self.description.field_of_view, self._hint)
        if cut.index >= 0:
            self._hint = cut.index
        lat, h = cut.lateral, cut.height
        if cut.valid:
            d = self.description
            lat += d.noise_lateral * self._rng.normal()
            h += d.noise_height * self._rng.normal()
        return Capture(self._seq, t_us * 1e-6, send_us * 1e-6, frame, cut.valid, lat, h, cut.quality, cut.gap,
                       seam.joint_type, cut.reason)

    def _capture_playback(self, now: int) -> None:
        pb: Playback = self.source
        cap = self._cap_us
        while self._i < len(pb) and cap[self._i] <= now:
            i = self._i
            valid = bool(pb.valid[i])
            c = Capture(int(pb.seq[i]), cap[i] * 1e-6, (cap[i] + int(round(pb.latency[i] * 1e6))) * 1e-6, None,
                        valid, float(pb.lateral[i]) if valid else math.nan,
                        float(pb.height[i]) if valid else math.nan, float(pb.quality[i]) if valid else 0.0,
                        float(pb.gap[i]) if valid else 0.0, int(pb.joint_type[i]), "" if valid else "recorded invalid")
            self._queue(c)
            self._i += 1

    def _queue(self, c: Capture) -> None:
        # one sensor link delivers in order: never before the frame ahead of it
        send_us = max(int(round(c.send_t * 1e6)), self._last_send_us)
        self._last_send_us = send_us
        self._pending.append((send_us, c))
        self._seq = (c.seq + 1) if self.mode == MODE_PLAYBACK else self._seq + 1
        stats = self.dev.values
        stats[(0x2010, 1)] = (stats[(0x2010, 1)] + 1) & 0xFFFFFFFF
        if c.valid:
            stats[(0x2010, 2)] = (stats[(0x2010, 2)] + 1) & 0xFFFFFFFF
        else:
            stats[(0x2010, 3)] = (stats[(0x2010, 3)] + 1) & 0xFFFFFFFF
            stats[(0x2010, 4)] = REASON_CODES.get(c.reason, 0)
        self.log.append(c)

    def _send_due(self, now: int) -> None:
        v = self.dev.values
        while self._pending and self._pending[0][0] <= now:
            _, c = self._pending.pop(0)
            status = STATUS_MEASURING | (int(c.joint_type) & 0x0F) << JOINT_SHIFT
            if self.mode == MODE_PLAYBACK:
                status |= STATUS_PLAYBACK
            if c.valid:
                status |= STATUS_VALID
                v[(MEASUREMENT, 1)] = _int16_um(c.lateral)
                v[(MEASUREMENT, 2)] = _int16_um(c.height)
                v[(MEASUREMENT, 3)] = int(round(min(max(c.quality, 0.0), 1.0) * 100))
                v[(MEASUREMENT, 7)] = min(max(int(round(c.gap * 1e6)), 0), 0xFFFF)
            else:
                if c.reason == "out of view":
                    status |= STATUS_OUT_OF_VIEW
                v[(MEASUREMENT, 1)] = v[(MEASUREMENT, 2)] = NO_VALUE
                v[(MEASUREMENT, 3)] = 0
                v[(MEASUREMENT, 7)] = 0
            v[(MEASUREMENT, 4)] = status
            v[(MEASUREMENT, 5)] = c.seq & 0xFFFF
            stamp = self.clock_us(int(round(c.t * 1e6)))
            v[(MEASUREMENT, 6)] = stamp
            v[(0x1013, 0)] = stamp
            self.dev.tpdo_event()


def _int16_um(x: float) -> int:
    # a value beyond the wire's range is clipped to it, never wrapped into the opposite sign
    return min(max(int(round(x * 1e6)), -32767), 32767)
