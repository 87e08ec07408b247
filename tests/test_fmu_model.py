"""The pure servo model (fmu/src/model.c) compiled on its own into a tiny harness library, called via ctypes:
its variable table against modelDescription.xml and the Python mirrors, the LuGre update against the exact
solution and against explicit Euler, the drive-train propagator against the matrix exponential."""
from __future__ import annotations

import ctypes
import math
import shutil
import subprocess
from ctypes import POINTER, Structure, c_char_p, c_double, c_int, c_uint
import numpy as np
import pytest
from fmpy import read_model_description

import fmu.variables as variables
from fmu import ServoParams
from fmu.build_cache import SOURCE_DIR as SRC


class ServoVariable(Structure):
    _fields_ = [("name", c_char_p), ("vr", c_uint), ("kind", c_int), ("start", c_double)]


class ServoLugre(Structure):
    _fields_ = [(n, c_double) for n in ("sigma0", "sigma1", "viscous", "coulomb", "stiction", "stribeck_velocity")]


class ServoLugreStep(Structure):
    _fields_ = [("z", c_double), ("friction", c_double)]


class ServoOscillator(Structure):
    _fields_ = [("m11", c_double), ("m12", c_double), ("m21", c_double), ("m22", c_double)]


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    cc = shutil.which("gcc") or shutil.which("cc")
    assert cc, "a C compiler is needed to build the harness (the FMU build needs one too)"
    lib = tmp_path_factory.mktemp("harness") / "libservo_model.so"
    subprocess.run([cc, "-shared", "-fPIC", "-O2", "-DSERVO_API=", str(SRC / "model.c"), "-o", str(lib), "-lm"],
                   check=True, capture_output=True)
    so = ctypes.CDLL(str(lib))
    so.servo_lugre_step.restype = ServoLugreStep
    so.servo_lugre_step.argtypes = [POINTER(ServoLugre), c_double, c_double, c_double]
    so.servo_lugre_steady.restype = c_double
    so.servo_lugre_steady.argtypes = [POINTER(ServoLugre), c_double]
    so.servo_oscillator.restype = ServoOscillator
    so.servo_oscillator.argtypes = [c_double, c_double, c_double]
    return so


def lugre_of(p: ServoParams) -> ServoLugre:
    return ServoLugre(p.lugre_sigma0, p.lugre_sigma1, p.viscous, p.coulomb, p.static_friction, p.stribeck_velocity)


def stribeck(p: ServoParams, v):
    return p.coulomb + (p.static_friction - p.coulomb) * np.exp(-(np.asarray(v) / p.stribeck_velocity) ** 2)


# ---- the variable table: C, modelDescription.xml and Python agree -------------------------------------------

def test_variable_table_matches_model_description_and_python(model):
    n = c_int.in_dll(model, "servo_n_variables").value
    table = (ServoVariable * n).in_dll(model, "servo_variables")
    kinds = {0: "fixed", 1: "tunable", 2: "input", 3: "output"}
    c_side = [(v.name.decode(), v.vr, kinds[v.kind], v.start) for v in table]

    md = read_model_description(str(SRC / "modelDescription.xml"))
    xml = [(v.name, v.valueReference, v.variability if v.causality == "parameter" else v.causality,
            float(v.start) if v.start is not None else 0.0) for v in md.modelVariables]
    assert c_side == xml

    params = [(name, start) for name, _, kind, start in xml if kind in ("fixed", "tunable")]
    assert [name for name, _ in params] == list(ServoParams.names())
    defaults = ServoParams()
    assert [float(getattr(defaults, name)) for name, _ in params] == [start for _, start in params]
    assert ServoParams.TUNABLE == {name for name, _, kind, _ in xml if kind == "tunable"}

    inputs = [name for name, _, kind, _ in xml if kind == "input"]
    outputs = [name for name, _, kind, _ in xml if kind == "output"]
    assert list(variables.INPUT_NAMES) == inputs
    assert list(variables.OUTPUT_NAMES) == outputs
    for i, name in enumerate(inputs):
        assert getattr(variables, "IN_" + name.upper()) == i
    for i, name in enumerate(outputs):
        assert getattr(variables, "OUT_" + name.upper()) == i


def test_glue_guid_matches_model_description():
    md = read_model_description(str(SRC / "modelDescription.xml"))
    glue = (SRC / "fmi2_glue.c").read_text()
    assert f'#define SERVO_GUID "{md.guid}"' in glue


# ---- LuGre -----------------------------------------------------------------------------------------------------

def test_lugre_exact_update_is_stable_at_100us_where_explicit_euler_diverges(model):
    p = ServoParams()
    f = lugre_of(p)
    dt, v = 100e-6, 5.0  # a few rad/s at the motor: the bristle rate sigma0 |v| / g is ~2e5 1/s
    g = float(stribeck(p, v))
    rate = p.lugre_sigma0 * abs(v) / g
    assert rate * dt > 2.0  # the regime where explicit Euler is unstable

    z_exact, z_euler = 0.0, 0.0
    for n in range(1, 31):
        step = model.servo_lugre_step(ctypes.byref(f), z_exact, v, dt)
        z_exact = step.z
        z_euler = z_euler + dt * (v - rate * z_euler)  # explicit Euler of dz/dt = v - rate z
        analytic = (v / rate) * (1.0 - math.exp(-rate * n * dt))
        assert z_exact == pytest.approx(analytic, rel=1e-12, abs=0)
    assert abs(z_euler) > 1e20 * abs(z_exact)  # |1 - rate dt|^30 growth
    # at steady sliding the friction is the Stribeck curve plus viscous, whatever dt
    assert step.friction == pytest.approx(g + p.viscous * v, rel=1e-9)


def test_lugre_steady_friction_has_the_stribeck_shape(model):
    p = ServoParams()
    f = lugre_of(p)
    speeds = np.geomspace(1e-3, 200.0, 60)
    steady = []
    for v in speeds:
        rate = p.lugre_sigma0 * v / float(stribeck(p, v))
        dt = 0.125 / rate  # 400 steps = 50 bristle time constants, whatever the speed
        z = 0.0
        for _ in range(400):
            s = model.servo_lugre_step(ctypes.byref(f), z, v, dt)
            z = s.z
        steady.append(s.friction)
    steady = np.array(steady)
    expected = stribeck(p, speeds) + p.viscous * speeds
    np.testing.assert_allclose(steady, expected, rtol=1e-6)
    np.testing.assert_allclose([model.servo_lugre_steady(ctypes.byref(f), v) for v in speeds], expected, rtol=1e-12)
    assert model.servo_lugre_steady(ctypes.byref(f), -3.0) == pytest.approx(-model.servo_lugre_steady(ctypes.byref(f), 3.0))

    # shape: breakaway F_s at standstill, a falling (Stribeck) branch to a minimum, then the viscous rise
    i_min = int(np.argmin(steady))
    assert steady[0] == pytest.approx(p.static_friction, rel=1e-3)
    assert 0 < i_min < len(speeds) - 1
    falling = (speeds >= 0.2 * p.stribeck_velocity) & (speeds <= speeds[i_min])
    assert np.all(np.diff(steady[falling]) < 0) and np.all(np.diff(steady[i_min:]) > 0)
    assert p.stribeck_velocity < speeds[i_min] < 10 * p.stribeck_velocity
    assert steady[i_min] < p.static_friction and steady[i_min] > p.coulomb


def test_no_dry_friction_leaves_only_viscous(model):
    p = ServoParams(coulomb=0.0, static_friction=0.0)
    s = model.servo_lugre_step(ctypes.byref(lugre_of(p)), 0.0, 7.0, 50e-6)
    assert (s.z, s.friction) == (0.0, p.viscous * 7.0)


# ---- the drive-train propagator ---------------------------------------------------------------------------------

def expm2(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with a long Taylor series (independent of the C closed form)."""
    squarings = max(0, int(math.ceil(math.log2(max(np.abs(a).sum(axis=1).max(), 1e-300)))) + 4)
    b = a / 2.0 ** squarings
    term, total = np.eye(2), np.eye(2)
    for k in range(1, 30):
        term = term @ b / k
        total = total + term
    for _ in range(squarings):
        total = total @ total
    return total


@pytest.mark.parametrize("a0, a1", [
    (2e5 / 0.89, 50 / 0.89),        # default gear with a 2 kg m^2 link: lightly damped, ~75 Hz
    (1e9 / 0.89, 50 / 0.89),        # a very stiff gear: several radians of phase per tick
    (400.0, 40.0),                  # critically damped (a1^2 = 4 a0)
    (400.0, 40.0 + 1e-9),           # a hair away from critical
    (100.0, 1e5),                   # heavily overdamped
])
def test_oscillator_is_the_matrix_exponential(model, a0, a1):
    dt = 50e-6
    o = model.servo_oscillator(a0, a1, dt)
    got = np.array([[o.m11, o.m12], [o.m21, o.m22]])
    want = expm2(np.array([[0.0, 1.0], [-a0, -a1]]) * dt)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-15)
