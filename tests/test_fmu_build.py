"""Building the servo FMU: the content-keyed cache, concurrent builds, fmpy's validation, the FMI surface."""
from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

import fmu
from fmu.build_cache import SOURCE_DIR, SOURCE_FILES

REPO = Path(fmu.__file__).resolve().parent.parent

MODEL_EXCHANGE = ("fmi2EnterEventMode", "fmi2NewDiscreteStates", "fmi2EnterContinuousTimeMode",
                  "fmi2CompletedIntegratorStep", "fmi2SetTime", "fmi2SetContinuousStates", "fmi2GetDerivatives",
                  "fmi2GetEventIndicators", "fmi2GetContinuousStates", "fmi2GetNominalsOfContinuousStates")


@pytest.fixture(scope="module")
def built() -> Path:
    return fmu.build()


def _copy_sources(dest: Path) -> Path:
    dest.mkdir()
    for name in SOURCE_FILES:
        shutil.copyfile(SOURCE_DIR / name, dest / name)
    return dest


def test_build_is_cached_and_a_changed_source_rebuilds_also_when_two_processes_race(tmp_path, monkeypatch):
    monkeypatch.setenv("HIL_CACHE", str(tmp_path / "cache"))
    src = _copy_sources(tmp_path / "src")

    first = fmu.build(sources=src)
    assert first.is_file() and first.parent == tmp_path / "cache" / "fmu"
    stamp = first.stat()
    again = fmu.build(sources=src)
    assert again == first
    assert (again.stat().st_ino, again.stat().st_mtime_ns) == (stamp.st_ino, stamp.st_mtime_ns)  # not rebuilt

    # a changed source is a new build; two processes asking for it at once both get one whole file
    with open(src / "model.c", "a") as f:
        f.write("\n/* changed */\n")
    code = ("import sys, fmu; from pathlib import Path; "
            "print(fmu.build(sources=Path(sys.argv[1])))")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    racers = [subprocess.Popen([sys.executable, "-c", code, str(src)], env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [r.communicate(timeout=240) for r in racers]
    assert [r.returncode for r in racers] == [0, 0], [err for _, err in results]
    paths = {Path(out.strip()) for out, _ in results}
    assert len(paths) == 1
    changed = paths.pop()
    assert changed != first and changed.is_file()
    with zipfile.ZipFile(changed) as zf:
        assert zf.testzip() is None
        assert "/* changed */" in zf.read("sources/model.c").decode()
    assert validate_fmu(str(changed)) == []
    leftovers = [p.name for p in changed.parent.iterdir() if p.name.startswith(".build-")]
    assert leftovers == []

    rebuilt = fmu.build(force=True, sources=src)
    assert rebuilt == changed and rebuilt.stat().st_ino != stamp.st_ino


def test_missing_source_is_a_build_error(tmp_path, monkeypatch):
    monkeypatch.setenv("HIL_CACHE", str(tmp_path / "cache"))
    src = _copy_sources(tmp_path / "src")
    (src / "model.h").unlink()
    with pytest.raises(fmu.FmuBuildError, match="model.h"):
        fmu.build(sources=src)


def test_fmu_validates_declares_cosimulation_only_and_exports_model_exchange_stubs(built, tmp_path):
    assert validate_fmu(str(built)) == []
    md = read_model_description(str(built), validate_variable_names=True, validate_model_structure=True)
    assert md.coSimulation is not None and md.modelExchange is None
    unzipped = extract(str(built), str(tmp_path / "x"))
    library = ctypes.CDLL(str(Path(unzipped) / "binaries" / "linux64" / "servo_drive.so"))
    for name in MODEL_EXCHANGE:
        function = getattr(library, name)  # AttributeError if the symbol is missing
        function.restype = ctypes.c_int
    assert library.fmi2GetDerivatives(None, None, ctypes.c_size_t(0)) == 3  # fmi2Error


def test_wrong_guid_is_refused(built, tmp_path):
    unzipped = extract(str(built), str(tmp_path / "x"))
    slave = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=unzipped,
                      modelIdentifier="servo_drive", instanceName="bad")
    with pytest.raises(Exception, match="instantiate"):
        slave.instantiate()
    slave.freeLibrary()


def test_plain_fmpy_simulation_runs_it(built):
    # fmpy's own co-simulation loop, as any importer would: velocity mode, brake released
    signals = np.array([(0.0, 2.0, 50.0, 0.0), (0.2, 2.0, 50.0, 0.0)],
                       dtype=[("time", float), ("mode", float), ("target_velocity", float), ("brake", float)])
    result = simulate_fmu(str(built), stop_time=0.2, step_size=1e-3, output_interval=1e-3, input=signals,
                          output=["motor_velocity", "velocity_actual", "link_velocity"])
    assert result["time"][-1] == pytest.approx(0.2)
    assert result["motor_velocity"][-1] == pytest.approx(50.0, rel=1e-3)
    assert result["link_velocity"][-1] == pytest.approx(0.5, rel=1e-3)  # through the 100:1 gear


def test_fmu_state_round_trip_continues_bit_identically(built, tmp_path):
    md = read_model_description(str(built))
    unzipped = extract(str(built), str(tmp_path / "x"))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier="servo_drive", instanceName="s")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.setReal([vr["mode"], vr["target_velocity"], vr["brake"]], [2.0, 30.0, 0.0])
    outputs = [vr[n] for n in fmu.OUTPUT_NAMES]
    t = 0.0
    for _ in range(20):
        slave.doStep(t, 1e-3)
        t += 1e-3
    state = slave.serializeFMUstate(slave.getFMUstate())
    first = []
    for k in range(20):
        slave.doStep(t + k * 1e-3, 1e-3)
        first.append(slave.getReal(outputs))
    slave.setFMUstate(slave.deSerializeFMUstate(state))
    second = []
    for k in range(20):
        slave.doStep(t + k * 1e-3, 1e-3)
        second.append(slave.getReal(outputs))
    assert first == second
    slave.terminate()
    slave.freeInstance()
