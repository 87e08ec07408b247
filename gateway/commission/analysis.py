"""Step-response figures, the frequency response identified from steps, and the inertia seen by the motor.

Pure arithmetic on sampled records (one sample per SYNC, the TPDO answering it), no bus. Sample ``k`` of a
record is the drive's state at SYNC ``k``; a set-point sent with SYNC ``k0`` acts over the cycle that follows,
so the first sample that can show it is ``k0 + 1`` and the step's time origin is sample ``k0``.

- ``step_figures``: rise time (10-90 %), overshoot, settling time (2 % band) and steady-state error of one
  normalised step, or of the average of several (steps up and down, both directions: friction and gravity
  act differently on each, the average is the loop's).
- ``frequency_response``: the closed loop's response from steps, without a model. The first difference of a
  step response is the response to a unit pulse, whose spectrum is flat; so the ratio of the discrete-time
  Fourier transforms of the differenced response and the differenced command is the frequency response at
  every frequency up to Nyquist, provided the response has settled inside the window (no leakage). Summing
  the transforms of several steps before dividing averages them (an H1 estimate). ``bandwidth`` is the
  lowest frequency where its magnitude falls to -3 dB of the static gain: what a sine sweep would measure.
- ``inertia_from_step``: momentum. Over a velocity step the torque that accelerates the axis integrates to
  J·Δv whatever the gear's twist does meanwhile (the spring gives back what it stored once both sides turn
  at the new speed); the torque that does not accelerate (friction, gravity) is fitted on the settled parts
  before and after the step as a + b·v + c·θ and taken off. No derivative of a noisy velocity is needed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SETTLING_BAND = 0.02
RISE_LOW, RISE_HIGH = 0.1, 0.9
HALF_POWER = 1.0 / math.sqrt(2.0)
FINAL_FRACTION = 0.2         # the last part of a dwell taken as settled (final value, friction baseline)


class AnalysisError(ValueError):
    """A record the figures cannot be computed from (too short, no step in it); one line."""


@dataclass(frozen=True)
class StepWindow:
    """One step inside a record: the command changes at sample ``start`` (the step's time origin) and holds
    until sample ``end`` (exclusive); ``before`` samples ahead of it are settled at the old value."""

    start: int
    end: int
    before: int
    amplitude: float          # commanded change, in the record's units

    def __post_init__(self):
        if self.before < 2 or self.end - self.start < 10:
            raise AnalysisError(f"step at sample {self.start}: window too short ({self.before} samples before, "
                                f"{self.end - self.start} after)")
        if self.amplitude == 0:
            raise AnalysisError(f"step at sample {self.start}: zero amplitude")


@dataclass(frozen=True)
class StepFigures:
    """Figures of a step response, times in s from the step, errors in the record's units."""

    amplitude: float          # commanded change
    rise_time: float          # 10 % → 90 % of the final change
    overshoot: float          # fraction of the final change beyond it (0 when none)
    settling_time: float      # until it stays within ±2 % of the final change; nan if it never does
    steady_state_error: float  # commanded final value − measured final value (signed as the step)
    settled: bool

    def as_dict(self) -> dict:
        return {"amplitude": self.amplitude, "rise_time_s": self.rise_time, "overshoot": self.overshoot,
                "settling_time_s": _num(self.settling_time), "steady_state_error": self.steady_state_error,
                "settled": self.settled}


def normalised(y: np.ndarray, w: StepWindow) -> tuple[np.ndarray, float, float]:
    """The response of ``w`` scaled to 0 → 1 (from the settled value before to the final value), with the
    value before and the final value."""
    y = np.asarray(y, dtype=float)
    if w.start - w.before < 0 or w.end > len(y):
        raise AnalysisError(f"step at sample {w.start}: the record has {len(y)} samples, the window needs "
                            f"{w.start - w.before}..{w.end}")
    y0 = float(np.mean(y[w.start - w.before:w.start + 1]))
    seg = y[w.start:w.end]
    tail = max(3, int(round(FINAL_FRACTION * len(seg))))
    y1 = float(np.mean(seg[-tail:]))
    change = y1 - y0
    if change == 0 or change * w.amplitude <= 0 or abs(change) < 0.2 * abs(w.amplitude):
        raise AnalysisError(f"step at sample {w.start}: the response moved {change:.4g} for a commanded "
                            f"{w.amplitude:.4g}")
    return (seg - y0) / change, y0, y1


def mean_normalised(y, windows: list[StepWindow]) -> np.ndarray:
    """The average of the normalised responses of ``windows`` (sample 0 = the steps' time origin), as long
    as the shortest."""
    if not windows:
        raise AnalysisError("no step to measure")
    curves = [normalised(y, w)[0] for w in windows]
    length = min(len(c) for c in curves)
    return np.mean([c[:length] for c in curves], axis=0)


def step_figures(y, windows: list[StepWindow], cycle: float) -> StepFigures:
    """Figures of the average normalised response of ``windows``. Steady-state error: the mean over the steps
    of commanded − measured change, signed as each step."""
    if not windows:
        raise AnalysisError("no step to measure")
    errors = []
    for w in windows:
        _, y0, y1 = normalised(y, w)
        errors.append((w.amplitude - (y1 - y0)) * math.copysign(1.0, w.amplitude))
    amp = float(np.mean([abs(w.amplitude) for w in windows]))
    return figures_of(mean_normalised(y, windows), cycle, amp, float(np.mean(errors)))


def figures_of(n: np.ndarray, cycle: float, amplitude: float, steady_state_error: float) -> StepFigures:
    """Figures of one normalised response ``n`` (sample 0 = the step's time origin)."""
    t = np.arange(len(n)) * cycle
    t10 = _first_crossing(n, t, RISE_LOW)
    t90 = _first_crossing(n, t, RISE_HIGH)
    overshoot = max(0.0, float(np.max(n)) - 1.0)
    outside = np.nonzero(np.abs(n - 1.0) > SETTLING_BAND)[0]
    tail = max(3, int(round(FINAL_FRACTION * len(n))))
    if len(outside) == 0:
        settling = 0.0
    elif outside[-1] >= len(n) - tail:
        settling = math.nan                      # still outside the band in the part taken as final
    else:
        k = int(outside[-1])
        # into the band between sample k (outside) and k + 1 (inside, for good)
        a, b = abs(n[k] - 1.0), abs(n[k + 1] - 1.0)
        settling = t[k] + cycle * (a - SETTLING_BAND) / (a - b) if a != b else t[k + 1]
    return StepFigures(amplitude=amplitude, rise_time=t90 - t10, overshoot=overshoot, settling_time=settling,
                       steady_state_error=steady_state_error, settled=not math.isnan(settling))


def _first_crossing(n: np.ndarray, t: np.ndarray, level: float) -> float:
    above = np.nonzero(n >= level)[0]
    if len(above) == 0:
        raise AnalysisError(f"the response never reaches {level:.0%} of its final change")
    k = int(above[0])
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (t[k] - t[k - 1]) * (level - n[k - 1]) / (n[k] - n[k - 1]))


# ---- frequency response ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class FrequencyResponse:
    """Measured closed-loop response, command → measured value, normalised to its static gain.

    The phase includes the cycle of transport delay between a set-point and the TPDO that shows it."""

    frequency: np.ndarray     # Hz
    response: np.ndarray      # complex
    static_gain: float

    @property
    def magnitude(self) -> np.ndarray:
        return np.abs(self.response)

    def bandwidth(self) -> float:
        """Lowest frequency [Hz] where the magnitude falls to 1/√2; nan when it stays above up to the last."""
        return crossing_below(self.frequency, self.magnitude, HALF_POWER)

    def peak(self) -> tuple[float, float]:
        """(frequency Hz, magnitude) of the largest magnitude below the bandwidth: the loop's peaking."""
        bw = self.bandwidth()
        m = self.magnitude
        mask = self.frequency <= (bw if math.isfinite(bw) else self.frequency[-1])
        k = int(np.argmax(np.where(mask, m, -np.inf)))
        return float(self.frequency[k]), float(m[k])

    def notch(self, depth: float = 0.3) -> float:
        """Frequency [Hz] of the deepest dip above the bandwidth when it falls below ``depth`` and the
        magnitude rises again to twice the dip after it (a two-mass anti-resonance); nan when none."""
        bw = self.bandwidth()
        if not math.isfinite(bw):
            return math.nan
        m, f = self.magnitude, self.frequency
        above = np.nonzero(f > bw)[0]
        if len(above) < 3:
            return math.nan
        k = int(above[0] + np.argmin(m[above]))
        if m[k] < depth and k < len(m) - 1 and np.max(m[k:]) > 2.0 * m[k]:
            return float(f[k])
        return math.nan


def frequency_response(u, y, windows: list[StepWindow], cycle: float, f_max: float | None = None,
                       points: int = 600) -> FrequencyResponse:
    """The frequency response from command ``u`` to response ``y`` identified from the steps in ``windows``
    on a log grid from 1/(window length) to ``f_max`` (default 0.4 / cycle, below Nyquist)."""
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    length = min(w.end - w.start for w in windows) - 1     # differences need one sample beyond
    f_lo = 1.0 / (length * cycle)
    f_hi = f_max if f_max is not None else 0.4 / cycle
    f = np.geomspace(f_lo, f_hi, points)
    k = np.arange(length)
    z = np.exp(-2j * math.pi * np.outer(f, k) * cycle)
    num = np.zeros(len(f), complex)
    den = np.zeros(len(f), complex)
    dc_num = dc_den = 0.0
    for w in windows:
        # differences over [start, start + length): the command's step is at the first, the response follows
        sign = math.copysign(1.0, w.amplitude)       # steps down count as steps up
        dy = sign * np.diff(y[w.start:w.start + length + 1])
        du = sign * np.diff(u[w.start - 1:w.start + length])
        num += z @ dy
        den += z @ du
        dc_num += float(dy.sum())
        dc_den += float(du.sum())
    if dc_den == 0:
        raise AnalysisError("the steps add up to no command change")
    gain = dc_num / dc_den
    if not gain > 0:
        raise AnalysisError(f"static gain {gain:.3g}: the response does not follow the command")
    return FrequencyResponse(f, num / den / gain, gain)


def crossing_below(f: np.ndarray, m: np.ndarray, level: float) -> float:
    """Lowest f where m falls below level (linear interpolation between grid points); nan if never."""
    below = np.nonzero(m < level)[0]
    if len(below) == 0:
        return math.nan
    k = int(below[0])
    if k == 0:
        return float(f[0])
    return float(f[k - 1] + (f[k] - f[k - 1]) * (m[k - 1] - level) / (m[k - 1] - m[k]))


# ---- inertia --------------------------------------------------------------------------------------------

def inertia_from_step(velocity, torque, angle, w: StepWindow, cycle: float) -> float:
    """Motor-side inertia [kg·m²] from one velocity step: ∫(τ − τ_base) dt / Δv (see the module's note).

    ``velocity`` rad/s, ``torque`` N·m (motor), ``angle`` rad (motor) per sample."""
    v = np.asarray(velocity, dtype=float)
    tq = np.asarray(torque, dtype=float)
    th = np.asarray(angle, dtype=float)
    tail = max(3, int(round(FINAL_FRACTION * (w.end - w.start))))
    settled = np.r_[np.arange(w.start - w.before, w.start + 1), np.arange(w.end - tail, w.end)]
    a = np.c_[np.ones(len(settled)), v[settled], th[settled] - th[w.start]]
    coef, *_ = np.linalg.lstsq(a, tq[settled], rcond=None)
    span = slice(w.start + 1, w.end)
    base = coef[0] + coef[1] * v[span] + coef[2] * (th[span] - th[w.start])
    impulse = float(np.sum(tq[span] - base)) * cycle
    dv = float(np.mean(v[w.end - tail:w.end]) - np.mean(v[w.start - w.before:w.start + 1]))
    if abs(dv) < 1e-9:
        raise AnalysisError(f"step at sample {w.start}: the velocity did not change")
    return impulse / dv


def _num(x: float):
    return None if not math.isfinite(x) else x
