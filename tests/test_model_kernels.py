"""The compiled per-robot plant step against the plants' public API, row by row and robot by
robot, and the same kernels run as plain Python."""

import dataclasses
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from robotino_gym.model import DiscretePID, RobotinoParams, kernels, make_plant, randomise_plant

_PID = DiscretePID(kp=2.0, ki=np.array([10.0, 20.0, 30.0]), kd=0.02)

CASES = [
    ("kinematic", {}, False),
    ("first_order", {}, False),
    ("first_order", {"panel": 0.004}, False),
    ("motor", {}, False),
    ("motor", {"coulomb": True}, False),
    ("motor", {"slip": True, "coulomb": True}, False),
    ("motor", {"controller": _PID}, False),
    ("motor", {"controller": _PID, "slip": True}, False),
    ("motor", {}, True),
    ("motor", {"slip": True, "controller": _PID}, True),
]


def _batch(name, options, n=4, seed=0):
    """A plant of ``n`` robots with different parameters, states and inputs."""
    rng = np.random.default_rng(seed)
    plant = randomise_plant(
        make_plant(name, **options), rng, 0.1, battery_voltage=(20.0, 24.0), size=n
    )
    twist = rng.uniform(-1, 1, (n, 3)) * [0.4, 0.4, 2.0]
    state = plant.initial_state(rng.uniform(-2, 2, (n, 3)), twist)
    command = rng.uniform(-1, 1, (n, 3)) * [0.6, 0.6, 3.0]
    return plant, state, command


def _robot(plant, j):
    """Robot ``j`` of a plant whose parameters are per-robot arrays, as a plant of its own."""
    params = plant.params
    rows = {
        f.name: np.asarray(getattr(params, f.name))[j]
        for f in dataclasses.fields(params)
        if np.ndim(getattr(params, f.name)) > 0
    }
    one = dataclasses.replace(plant, params=dataclasses.replace(params, **rows))
    if plant.name == "first_order":
        return dataclasses.replace(
            one,
            time_constant=np.asarray(plant.time_constant)[j],
            gain=np.asarray(plant.gain)[j],
        )
    return one


def _step(plant, state, command, voltage, dt):
    if voltage:
        return plant.step_voltage(state, 30.0 * command, dt)
    return plant.step(state, command, dt)


@pytest.mark.parametrize(("name", "options", "voltage"), CASES)
@pytest.mark.parametrize("dt", [0.02, 0.0137, 0.3])
def test_plant_step_equals_plant_api_row(name, options, voltage, dt):
    """``plant_step`` on one robot's row equals that row of ``Plant.step`` bit for bit."""
    plant, state, command = _batch(name, options)
    expected = _step(plant, state, command, voltage, dt)
    # per-robot rows (the kinematic plant's geometry is not randomised: one row for all)
    vectors = np.broadcast_to(kernels.plant_vector(plant), (4, kernels.PLANT_VECTOR_SIZE))
    code = kernels.plant_code(plant)
    inputs = 30.0 * command if voltage else command
    vectors = np.array(vectors)  # the kernel fills its step constants into it
    for j in range(4):
        out = np.full((4, plant.state_size), np.nan)
        u, v, w = inputs[j]
        kernels.plant_step(code, vectors, state.copy(), u, v, w, voltage, dt, out, j)
        np.testing.assert_array_equal(out[j], expected[j])


@pytest.mark.parametrize(("name", "options", "voltage"), CASES)
def test_batch_equals_each_robot_alone(name, options, voltage):
    """A batch of robots with different parameters equals each robot alone bit for bit, over
    repeated steps: nothing in a robot's step depends on the others."""
    plant, state, command = _batch(name, options, seed=1)
    alone = [_robot(plant, j) for j in range(4)]
    vectors = np.broadcast_to(kernels.plant_vector(plant), (4, kernels.PLANT_VECTOR_SIZE))
    for single, row in zip(alone, vectors, strict=True):
        np.testing.assert_array_equal(kernels.plant_vector(single), row)
    rows = [state[j] for j in range(4)]
    for _ in range(5):
        state = _step(plant, state, command, voltage, 0.02)
        rows = [_step(alone[j], rows[j], command[j], voltage, 0.02) for j in range(4)]
    np.testing.assert_array_equal(np.stack(rows), state)


def test_plant_vector_layout():
    """Named entries are distinct, inside the vector, and carry the plant's values (the other
    upper-case names are plant codes, the size, Numba options and the series' bound)."""
    codes = ("KINEMATIC", "FIRST_ORDER", "MOTOR", "FIRMWARE", "PID", "PLANT_VECTOR_SIZE",
             "UNCOUNTED", "COUNTED", "CONTRACT", "SMALL_ANGLE")  # fmt: skip
    names = [n for n in dir(kernels) if n.isupper() and n[0] != "_" and n not in codes]
    used = []
    for name in names:
        value = getattr(kernels, name)
        if isinstance(value, slice):
            used += list(range(value.start, value.stop))
        else:
            used.append(value)
    assert sorted(used) == list(range(kernels.PLANT_VECTOR_SIZE))
    p = RobotinoParams(mass=np.array([10.0, 12.0]))
    motor = kernels.plant_vector(make_plant("motor", p, slip=True, controller=_PID))
    assert motor.shape == (2, kernels.PLANT_VECTOR_SIZE)
    np.testing.assert_array_equal(motor[:, kernels.INV_MASS], 1.0 / p.mass)
    np.testing.assert_array_equal(motor[:, kernels.PID_KI], [[10.0, 20.0, 30.0]] * 2)
    assert np.all(motor[:, kernels.SLIP] == 1.0) and np.all(motor[:, kernels.CONTROLLER] == 1)
    first = kernels.plant_vector(make_plant("first_order", time_constant=[[0.04, 0.05, 0.06]]))
    assert first.shape == (1, kernels.PLANT_VECTOR_SIZE)
    np.testing.assert_array_equal(first[0, kernels.TIME_CONSTANT], [0.04, 0.05, 0.06])
    np.testing.assert_array_equal(first[0, kernels.GAIN], [0.9] * 3)


_SCRIPT = """
import json, sys
import numpy as np
from robotino_gym.model import kernels
from tests.test_model_kernels import CASES, _batch
out = []
for name, options, voltage in CASES:
    plant, state, command = _batch(name, options, n=2)
    vectors = np.array(np.broadcast_to(kernels.plant_vector(plant), (2, kernels.PLANT_VECTOR_SIZE)))
    code = kernels.plant_code(plant)
    inputs = 30.0 * command if voltage else command
    for j in range(2):
        s = state.copy()
        for dt in (0.02, 0.0137):
            new = np.empty_like(s)
            u, v, w = inputs[j]
            kernels.plant_step(code, vectors, s, u, v, w, voltage, dt, new, j)
            s = new
        out.append(s[j].tolist())
json.dump(out, sys.stdout)
"""


def test_kernels_run_as_python_without_jit():
    """Under ``NUMBA_DISABLE_JIT=1`` the same kernels run as Python and agree to 1e-12."""
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env["PYTHONPATH"] = os.pathsep.join([root, env.get("PYTHONPATH", "")])
    python = subprocess.run(
        [sys.executable, "-c", _SCRIPT], env=env, cwd=root, capture_output=True, text=True
    )
    assert python.returncode == 0, python.stderr
    assert kernels.plant_step.__class__.__name__ != "function"  # compiled here
    got = json.loads(python.stdout)
    k = 0
    for name, options, voltage in CASES:
        plant, state, command = _batch(name, options, n=2)
        inputs = 30.0 * command if voltage else command
        s = state
        for dt in (0.02, 0.0137):
            s = plant.step_voltage(s, inputs, dt) if voltage else plant.step(s, inputs, dt)
        for j in range(2):
            np.testing.assert_allclose(got[k], s[j], rtol=0, atol=1e-12)
            k += 1


def test_small_turns_by_series_agree_with_libm():
    """``kernels.turn`` sums series below ``SMALL_ANGLE``: within two ulps of libm's sine and
    cosine there and on either side of the switch, its sinc within two ulps of ``sin x / x``."""
    rng = np.random.default_rng(0)
    a = kernels.SMALL_ANGLE
    edges = np.nextafter(a, 0.0) * np.array([1.0, -1.0])
    x = np.concatenate([rng.uniform(-a, a, 20000), np.linspace(-a, a, 2001), edges,
                        [0.0, -0.0, 1e-300, a, -a, 1.0, -3.0]])  # fmt: skip
    for xi in x.tolist():
        s, c, ratio = kernels.turn(xi)
        assert abs(s - math.sin(xi)) <= 2 * np.spacing(abs(math.sin(xi))), xi
        assert abs(c - math.cos(xi)) <= 2 * np.spacing(abs(math.cos(xi))), xi
        exact = math.sin(xi) / xi if xi != 0.0 else 1.0
        assert abs(ratio - exact) <= 2 * np.spacing(1.0), xi
