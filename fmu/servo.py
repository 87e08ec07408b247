"""One servo axis: an instance of the servo FMU driven through fmpy's FMU2Slave, stepped cheaply.

A cycle is three C calls (fmi2SetReal of all inputs, fmi2DoStep, fmi2GetReal of all outputs) on ctypes
arrays allocated once; ``inputs`` and ``outputs`` are numpy views of those arrays, so writing
``fmu.inputs[IN_TARGET_POSITION] = x`` is what the next ``step`` sends.

Every instance of the same ``.fmu`` loads the same shared library (unpacked once into the cache), so six
axes in one process really share one binary, as the FMU's no-global-state design intends.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import tempfile
import threading
import weakref
import zipfile
from ctypes import c_double, c_int, c_size_t, c_uint, c_void_p
from dataclasses import dataclass
from pathlib import Path

import fmpy
import numpy as np
from fmpy import calloc, free, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

from .build_cache import build, cache_dir
from .errors import FmuError, ServoParameterError, ServoStepError
from .params import ServoParams
from .variables import INPUT_NAMES, OUTPUT_NAMES, OUT_TIME

@dataclass(frozen=True)
class _Unit:
    """An unpacked FMU: where it is and its variables' value references (shared by all instances)."""

    unzip_dir: str
    guid: str
    model_identifier: str
    vr: dict[str, int]
    kind: dict[str, str]  # "fixed", "tunable", "input", "output"
    library: ctypes.CDLL  # held for the process's life, so closing the last instance never unmaps the code


_units: dict[tuple[str, int, int], _Unit] = {}
_units_lock = threading.Lock()


def _unit(fmu_path: Path) -> _Unit:
    try:
        st = fmu_path.stat()
    except OSError as e:
        raise FmuError(f"servo FMU {fmu_path}: {e.strerror}") from None
    key = (str(fmu_path.resolve()), st.st_mtime_ns, st.st_size)
    with _units_lock:
        unit = _units.get(key)
        if unit is None:
            unit = _units[key] = _unpack(fmu_path)
        return unit


def _unpack(fmu_path: Path) -> _Unit:
    data = fmu_path.read_bytes()
    root = cache_dir() / "fmu"
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise FmuError(f"cannot create the FMU cache folder {root}: {e.strerror}") from None
    folder = root / f"unpacked-{hashlib.sha256(data).hexdigest()[:20]}"
    if not folder.is_dir():  # unpack beside, then rename: another process may be doing the same
        tmp = tempfile.mkdtemp(dir=root, prefix=".unpack-")
        try:
            with zipfile.ZipFile(fmu_path) as zf:
                zf.extractall(tmp)
        except (zipfile.BadZipFile, OSError) as e:
            raise FmuError(f"servo FMU {fmu_path}: cannot unpack it ({e})") from None
        try:
            os.rename(tmp, folder)
        except OSError:  # someone else won the race; theirs is identical
            shutil.rmtree(tmp, ignore_errors=True)
    try:
        md = read_model_description(str(folder))
    except Exception as e:  # fmpy raises plain Exception with the schema's complaint
        raise FmuError(f"servo FMU {fmu_path}: bad modelDescription.xml ({str(e).splitlines()[0]})") from None
    vr, kind = {}, {}
    for v in md.modelVariables:
        vr[v.name] = v.valueReference
        kind[v.name] = v.variability if v.causality == "parameter" else v.causality
    missing = [n for n in (*ServoParams.names(), *INPUT_NAMES, *OUTPUT_NAMES) if n not in vr]
    if missing:
        raise FmuError(f"servo FMU {fmu_path}: lacks the variables {', '.join(missing)} (another FMU?)")
    identifier = md.coSimulation.modelIdentifier
    binary = folder / "binaries" / fmpy.platform / (identifier + fmpy.sharedLibraryExtension)
    try:
        library = ctypes.CDLL(str(binary))
    except OSError as e:
        raise FmuError(f"servo FMU {fmu_path}: cannot load {binary.name} for this platform ({e})") from None
    return _Unit(str(folder), md.guid, identifier, vr, kind, library)


def _callbacks(messages: list[str]) -> tuple[fmi2CallbackFunctions, object]:
    """FMI callbacks whose logger appends to ``messages`` (the FMU passes its text as the format)."""

    def logger(env, instance_name, status, category, message):
        text = (message or b"").decode("utf-8", "replace").replace("%%", "%")
        messages.append(text)
        del messages[:-20]

    cb = fmi2CallbackFunctions()
    keep = fmi2CallbackLoggerTYPE(logger)
    cb.logger = keep
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    return cb, keep


assert OUT_TIME == 0  # the fast step reads it as out[0]


class ServoFmu:
    """One simulated servo axis.

    ``params``: the SI parameters (default ``ServoParams()``); ``name``: the instance name, used in messages;
    ``fmu_path``: a servo ``.fmu`` (default: ``build()``, the cached build of the package's sources);
    ``start_time``: simulated time at the start [s].

    ``inputs`` / ``outputs``: float64 views indexed by ``IN_*`` / ``OUT_*`` (``fmu.variables``). Write inputs,
    call ``step(h)``, read outputs. ``h`` must be a whole number of internal steps ``params.dt``
    (1e-3 and 2e-3 are, for the allowed dt of 50 and 62.5 µs); otherwise ``ServoStepError``.
    """

    def __init__(self, params: ServoParams | None = None, name: str = "servo", fmu_path: Path | str | None = None,
                 *, start_time: float = 0.0):
        self.name = name
        self._params = params if params is not None else ServoParams()
        if not isinstance(self._params, ServoParams):
            raise ServoParameterError(f"servo {name!r}: params must be a ServoParams, not {type(params).__name__}")
        self._start_time = float(start_time)
        self._unit = _unit(Path(fmu_path) if fmu_path is not None else build())
        self._messages: list[str] = []
        self._cb, self._logger_ref = _callbacks(self._messages)
        self._closed = True
        self._slave = FMU2Slave(guid=self._unit.guid, unzipDirectory=self._unit.unzip_dir,
                                modelIdentifier=self._unit.model_identifier, instanceName=name)
        try:
            self._slave.instantiate(callbacks=self._cb, loggingOn=False)
        except Exception:
            self._slave.freeLibrary()
            raise FmuError(f"servo {name!r}: fmi2Instantiate failed: {self._last_message()}") from None
        self._closed = False
        dll = self._slave.dll
        self._component = c_void_p(self._slave.component)
        # Fresh function objects (dll[...] is not cached): set/get without argtypes take the ctypes objects
        # as they are, which saves most of ctypes' per-call conversion cost.
        self._set_real = dll["fmi2SetReal"]
        self._get_real = dll["fmi2GetReal"]
        self._do_step = dll["fmi2DoStep"]
        self._do_step.argtypes = [c_void_p, c_double, c_double, c_int]
        vr = self._unit.vr
        n_in, n_out = len(INPUT_NAMES), len(OUTPUT_NAMES)
        self._vr_in = (c_uint * n_in)(*(vr[n] for n in INPUT_NAMES))
        self._vr_out = (c_uint * n_out)(*(vr[n] for n in OUTPUT_NAMES))
        self._n_in, self._n_out = c_size_t(n_in), c_size_t(n_out)
        self._in = (c_double * n_in)()
        self._out = (c_double * n_out)()
        self.inputs = np.ctypeslib.as_array(self._in)
        outputs = np.ctypeslib.as_array(self._out)
        outputs.flags.writeable = False
        self.outputs = outputs
        try:
            self._initialise()
        except Exception:
            self.close()
            raise
        self.step = self._fast_step()

    # ---- the cycle -------------------------------------------------------------------------------------

    def step(self, h: float) -> None:
        """Advance by ``h`` seconds: send ``inputs``, run the FMU, fill ``outputs``.

        (Each instance replaces this method by an equivalent closure over its ctypes objects.)"""
        self._fast_step()(h)

    def _fast_step(self):
        set_real, do_step, get_real = self._set_real, self._do_step, self._get_real
        c, vr_in, n_in, buf_in = self._component, self._vr_in, self._n_in, self._in
        vr_out, n_out, out = self._vr_out, self._n_out, self._out
        failed = weakref.WeakMethod(self._step_failed)

        def step(h: float) -> None:
            # out[0] is OUT_TIME, the FMU's own clock; after close() c is NULL, which the FMU refuses, so a
            # reference to step kept beyond close() cannot crash
            if set_real(c, vr_in, n_in, buf_in) or do_step(c, out[0], h, 1) or get_real(c, vr_out, n_out, out):
                failed()(h)

        step.__doc__ = ServoFmu.step.__doc__
        return step

    def _step_failed(self, h: float) -> None:
        if self._closed:
            raise FmuError(f"servo {self.name!r}: step() after close()")
        why = self._last_message().removeprefix("fmi2DoStep: ")
        raise ServoStepError(f"servo {self.name!r} at t = {self._out[OUT_TIME]:.9g} s, step {h!r} s: {why}")

    # ---- parameters and values ---------------------------------------------------------------------------

    @property
    def params(self) -> ServoParams:
        """The parameters as currently set (construction plus ``set_parameter`` changes)."""
        return self._params

    @property
    def library_path(self) -> Path:
        """The shared library this instance runs in (the same file for every instance of one ``.fmu``)."""
        return Path(self._unit.library._name)

    @property
    def time(self) -> float:
        return float(self._out[OUT_TIME])

    def set_parameter(self, name: str, value: float) -> None:
        """Change a tunable parameter (``ServoParams.TUNABLE``) while running; SI units as in ServoParams."""
        self._check_open()
        kind = self._unit.kind.get(name)
        if kind not in ("fixed", "tunable"):
            raise ServoParameterError(f"servo {self.name!r}: {name!r} is not a servo parameter")
        if kind != "tunable":
            raise ServoParameterError(f"servo {self.name!r}: parameter {name} is fixed; give it in ServoParams "
                                      "when the axis is created")
        number = _number(self.name, name, value)
        self._set(name, number)
        self._params = self._params.replace(**{name: type(getattr(self._params, name))(number)})

    def get(self, name: str) -> float:
        """The FMU's value of any variable by name: parameter, input (as last sent) or output."""
        self._check_open()
        vr = self._unit.vr.get(name)
        if vr is None:
            raise ServoParameterError(f"servo {self.name!r}: no variable named {name!r}")
        value = (c_double * 1)()
        if self._get_real(self._component, (c_uint * 1)(vr), c_size_t(1), value):
            raise FmuError(f"servo {self.name!r}: reading {name}: {self._last_message()}")
        return value[0]

    def reset(self) -> None:
        """Back to the initial state at ``start_time``: at rest, inputs at their start values. The parameters
        stay as currently set (including ``set_parameter`` changes)."""
        self._check_open()
        try:
            self._slave.reset()
        except Exception:
            raise FmuError(f"servo {self.name!r}: fmi2Reset failed: {self._last_message()}") from None
        self._initialise()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._slave.terminate()
        self._slave.freeInstance()  # also drops this instance's reference on the shared library
        self._component.value = None

    def __enter__(self) -> "ServoFmu":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    # ---- internals -------------------------------------------------------------------------------------------

    def _initialise(self) -> None:
        names = ServoParams.names()
        values = [_number(self.name, n, getattr(self._params, n)) for n in names]
        vrs = (c_uint * len(names))(*(self._unit.vr[n] for n in names))
        if self._set_real(self._component, vrs, c_size_t(len(names)), (c_double * len(names))(*values)):
            raise ServoParameterError(f"servo {self.name!r}: {self._last_message()}")
        try:
            self._slave.setupExperiment(startTime=self._start_time)
            self._slave.enterInitializationMode()
            self._slave.exitInitializationMode()
        except Exception:
            raise ServoParameterError(f"servo {self.name!r}: {self._last_message()}") from None
        if (self._get_real(self._component, self._vr_in, self._n_in, self._in)
                or self._get_real(self._component, self._vr_out, self._n_out, self._out)):
            raise FmuError(f"servo {self.name!r}: reading the initial values: {self._last_message()}")

    def _set(self, name: str, value: float) -> None:
        if self._set_real(self._component, (c_uint * 1)(self._unit.vr[name]), c_size_t(1), (c_double * 1)(value)):
            raise ServoParameterError(f"servo {self.name!r}: {self._last_message().removeprefix('fmi2SetReal: ')}")

    def _check_open(self) -> None:
        if self._closed:
            raise FmuError(f"servo {self.name!r} is closed")

    def _last_message(self) -> str:
        return self._messages[-1] if self._messages else "no message from the FMU"


def _number(servo: str, name: str, value) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ServoParameterError(f"servo {servo!r}: parameter {name} = {value!r} is not a number") from None
    return number
