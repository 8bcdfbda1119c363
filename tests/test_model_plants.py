"""Plants against closed forms, an independent ODE solution and physical invariants."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from robotino_gym.model import (
    POSE,
    TWIST,
    WHEEL_ANGLES,
    DiscretePID,
    FirstOrderPlant,
    MotorPlant,
    RobotinoParams,
    body_to_world,
    integrate_pose,
    make_plant,
    motor_speeds,
    randomise_plant,
    rigid_body_derivative,
    wheel_speeds,
)

P = RobotinoParams()


def kinetic_energy(state, p=P):
    u, v, w = state[..., 3], state[..., 4], state[..., 5]
    return 0.5 * p.m_t * (u**2 + v**2) + 0.5 * p.J_t * w**2


# --- interface ------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["kinematic", "first_order", "motor"])
def test_interface(name):
    plant = make_plant(name)
    assert plant.name == name
    s = plant.initial_state(np.zeros((5, 3)))
    assert s.shape == (5, plant.state_size)
    s2 = plant.step(s, np.array([0.2, 0.0, 0.5]), 0.02)
    assert s2.shape == s.shape and s2.dtype == np.float64
    assert np.all(np.isfinite(s2))
    with pytest.raises(dataclasses.FrozenInstanceError):
        plant.params = P


@pytest.mark.parametrize("name", ["kinematic", "first_order", "motor"])
@pytest.mark.parametrize("dt", [0.0, -0.02, math.nan, math.inf, "0.02", None, True])
def test_bad_dt(name, dt):
    plant = make_plant(name)
    with pytest.raises(ValueError, match="dt"):
        plant.step(plant.initial_state(np.zeros(3)), np.zeros(3), dt)


def test_bad_state_command_and_options():
    plant = make_plant("first_order")
    s = plant.initial_state(np.zeros(3))
    with pytest.raises(ValueError, match="state"):
        plant.step(s[:5], np.zeros(3), 0.02)
    with pytest.raises(ValueError, match="command"):
        plant.step(s, np.zeros(2), 0.02)
    with pytest.raises(ValueError, match="command"):
        plant.step(s, [np.nan, 0, 0], 0.02)
    with pytest.raises(ValueError, match="name"):
        make_plant("dynamic")
    with pytest.raises(ValueError, match="options"):
        make_plant("kinematic", time_constant=0.1)
    with pytest.raises(ValueError, match="time_constant"):
        FirstOrderPlant(time_constant=0.0)
    with pytest.raises(ValueError, match="inner_rate"):
        MotorPlant(inner_rate=-1.0)
    with pytest.raises(ValueError, match="battery_voltage"):
        make_plant("motor", battery_voltage=-3.0)


def test_initial_state_with_twist():
    plant = make_plant("motor")
    twist = np.array([0.3, -0.1, 1.0])
    s = plant.initial_state([1.0, 2.0, 0.5], twist)
    np.testing.assert_array_equal(s[POSE], [1.0, 2.0, 0.5])
    np.testing.assert_array_equal(s[TWIST], twist)
    np.testing.assert_array_equal(s[WHEEL_ANGLES], 0.0)
    np.testing.assert_allclose(s[MotorPlant.WHEEL_SPEEDS], wheel_speeds(twist))


# --- kinematic ------------------------------------------------------------------------------
def test_kinematic_pose_exact_for_constant_twist():
    plant = make_plant("kinematic")
    twist = np.array([0.4, 0.1, 1.2])
    pose0 = np.array([1.0, 1.0, 0.3])
    s = plant.initial_state(pose0)
    for _ in range(50):
        s = plant.step(s, twist, 0.02)
    # circle: centre and radius of the arc in closed form
    speed = math.hypot(0.4, 0.1)
    radius = speed / 1.2
    centre = pose0[:2] + radius * np.array(
        [-math.sin(0.3 + math.atan2(0.1, 0.4)), math.cos(0.3 + math.atan2(0.1, 0.4))]
    )
    heading = 0.3 + math.atan2(0.1, 0.4) + 1.2 * 1.0
    expected = centre + radius * np.array([math.sin(heading), -math.cos(heading)])
    np.testing.assert_allclose(s[:2], expected, atol=1e-12)
    assert s[2] == pytest.approx(0.3 + 1.2)
    np.testing.assert_allclose(s[TWIST], twist)
    np.testing.assert_allclose(s[WHEEL_ANGLES], motor_speeds(twist) * 1.0, rtol=1e-12)


def test_kinematic_straight_line_and_zero_rotation():
    plant = make_plant("kinematic")
    s = plant.step(plant.initial_state([0.0, 0.0, math.pi / 2]), [1.0, 0.0, 0.0], 0.5)
    np.testing.assert_allclose(s[:3], [0.0, 0.5, math.pi / 2], atol=1e-15)


# --- first order ----------------------------------------------------------------------------
@pytest.mark.parametrize("dt", [0.001, 0.005, 0.02, 0.05, 0.1])
def test_first_order_equals_analytic_step_response(dt):
    plant = make_plant("first_order")
    cmd = np.array([0.3, -0.2, 1.5])
    s = plant.initial_state(np.zeros(3))
    n = round(0.4 / dt)
    for k in range(1, n + 1):
        s = plant.step(s, cmd, dt)
        expected = 0.9 * cmd * (1.0 - np.exp(-k * dt / 0.05))
        np.testing.assert_allclose(s[TWIST], expected, atol=1e-13)
    # heading in closed form: integral of the yaw rate
    t = n * dt
    phi = 0.9 * 1.5 * (t - 0.05 * (1.0 - math.exp(-t / 0.05)))
    assert s[2] == pytest.approx(phi, abs=1e-12)


def test_first_order_composition():
    plant = make_plant("first_order")
    s0 = plant.initial_state([0.5, 1.0, 0.2], [0.1, 0.3, -2.0])
    cmd = np.array([0.5, -0.1, 3.0])
    for dt in (0.002, 0.02, 0.1, 0.37):
        one = plant.step(s0, cmd, dt)
        two = plant.step(plant.step(s0, cmd, dt / 2), cmd, dt / 2)
        np.testing.assert_allclose(one, two, atol=1e-11)


def test_first_order_pose_against_ode():
    plant = make_plant("first_order")
    s0 = plant.initial_state([0.5, 1.0, 0.2], [0.1, 0.3, -2.0])
    cmd = np.array([0.5, -0.1, 3.0])

    def rhs(_t, z):
        twist = z[3:6]
        return np.concatenate([body_to_world(twist, z[2]), (0.9 * cmd - twist) / 0.05])

    for dt in (0.02, 0.1, 0.5):
        sol = solve_ivp(rhs, (0, dt), s0[:6], rtol=1e-12, atol=1e-13, method="DOP853")
        got = plant.step(s0, cmd, dt)
        np.testing.assert_allclose(got[:6], sol.y[:, -1], atol=1e-10)


def test_first_order_per_axis_and_per_robot_parameters():
    tc = np.array([[0.05, 0.05, 0.05], [0.08, 0.06, 0.04]])
    gain = np.array([0.9, 0.9, 0.95])
    plant = FirstOrderPlant(time_constant=tc, gain=gain)
    s = plant.step(plant.initial_state(np.zeros((2, 3))), np.ones(3), 0.03)
    np.testing.assert_allclose(s[:, TWIST], gain * (1 - np.exp(-0.03 / tc)), atol=1e-14)


# --- motor: physics -------------------------------------------------------------------------
def test_derivative_energy_balance_and_coriolis():
    # with zero voltage dE/dt equals minus the damping power: the Coriolis terms do no work
    rng = np.random.default_rng(5)
    twist = rng.normal(size=(20, 3)) * [0.5, 0.5, 3.0]
    acc = rigid_body_derivative(twist, np.zeros(3))
    m = np.array([P.m_t, P.m_t, P.J_t])
    power = np.sum(m * twist * acc, axis=-1)
    damping = P.beta * (1.5 * twist[:, 0] ** 2 + 1.5 * twist[:, 1] ** 2)
    damping += P.beta * 3 * 0.132**2 * twist[:, 2] ** 2
    np.testing.assert_allclose(power, -damping, rtol=1e-12)


@pytest.mark.parametrize("options", [{}, {"slip": True}, {"coulomb": True}])
def test_kinetic_energy_decays_with_zero_voltage(options):
    plant = make_plant("motor", **options)
    s = plant.initial_state(np.zeros(3), [0.6, -0.4, 4.0])
    energies = [kinetic_energy(s)]
    for _ in range(40):
        s = plant.step_voltage(s, np.zeros(3), 0.01)
        energies.append(kinetic_energy(s))
    assert np.all(np.diff(energies) < 0)
    assert energies[-1] < 0.05 * energies[0]


def test_coulomb_friction_stops_the_robot_sooner():
    plain, rough = make_plant("motor"), make_plant("motor", coulomb=True)
    s0 = plain.initial_state(np.zeros(3), [0.5, 0.0, 0.0])
    a = plain.step_voltage(s0, np.zeros(3), 0.3)
    b = rough.step_voltage(s0, np.zeros(3), 0.3)
    assert kinetic_energy(b) < 0.5 * kinetic_energy(a)


def test_steady_speed_at_full_voltage():
    plant = make_plant("motor")
    s = plant.step_voltage(plant.initial_state(np.zeros(3)), [-24.0, 0.0, 24.0], 1.5)
    assert s[3] == pytest.approx(1.28, abs=0.005)
    assert s[4] == pytest.approx(0.0, abs=1e-12) and s[5] == pytest.approx(0.0, abs=1e-12)
    # voltages above the supply are clipped
    s2 = plant.step_voltage(plant.initial_state(np.zeros(3)), [-50.0, 0.0, 50.0], 1.5)
    np.testing.assert_allclose(s2, s)
    np.testing.assert_allclose(s2[MotorPlant.VOLTAGES], [-24.0, 0.0, 24.0])


def test_battery_below_nominal_scales_voltage():
    plant = make_plant("motor", battery_voltage=22.8)
    s = plant.step_voltage(plant.initial_state(np.zeros(3)), [-24.0, 0.0, 24.0], 1.5)
    assert s[3] == pytest.approx(1.28 * 22.8 / 24.0, abs=0.005)
    nominal = make_plant("motor")
    a = nominal.step(nominal.initial_state(np.zeros(3)), [0.3, 0, 0], 0.5)
    b = plant.step(plant.initial_state(np.zeros(3)), [0.3, 0, 0], 0.5)
    assert b[3] < a[3]


def test_motor_agrees_with_independent_ode_solution():
    # the exponential integrator against DOP853 on SPEC 3's equations, voltages held per period
    plant = make_plant("motor")
    ctrl = plant.controller
    cmd = np.array([0.4, 0.2, 2.5])
    s = plant.initial_state([0.0, 0.0, 0.3], [0.1, 0.0, -1.0])
    z = s[:6].copy()
    h = 1.0 / 900.0

    def rhs(_t, zz, volts):
        return np.concatenate(
            [body_to_world(zz[3:6], zz[2]), rigid_body_derivative(zz[3:6], volts)]
        )

    for _ in range(90):
        volts = np.clip(ctrl.voltages(cmd, wheel_speeds(z[3:6])), -24, 24)
        z = solve_ivp(rhs, (0, h), z, args=(volts,), rtol=1e-11, atol=1e-12, method="DOP853").y[
            :, -1
        ]
    for _ in range(5):
        s = plant.step(s, cmd, 0.02)
    np.testing.assert_allclose(s[3:6], z[3:6], atol=1e-6)
    np.testing.assert_allclose(s[:3], z[:3], atol=1e-7)


def test_motor_voltage_limit_for_large_steps():
    plant = make_plant("motor")
    s = plant.initial_state(np.zeros(3))
    s_small = plant.step(s, [0.3, 0, 0], 0.02)
    s_large = plant.step(s, [1.0, 0, 0], 0.02)
    np.testing.assert_allclose(np.abs(s_large[MotorPlant.VOLTAGES][[0, 2]]), 24.0)
    assert np.all(np.abs(s_small[MotorPlant.VOLTAGES]) < 24.0)
    # saturated: the large step rises by less than 1.0/0.3 times the small one
    assert s_large[3] < 0.8 * (1.0 / 0.3) * s_small[3]


def test_motor_encoder_angles_follow_the_wheels_without_slip():
    plant = make_plant("motor")
    s = plant.initial_state(np.zeros(3))
    s = plant.step(s, [0.3, 0.0, 0.0], 1.0)
    # after the transient the angle rate equals the motor speed; wheel 2 stands still
    assert abs(s[7]) < 1e-9
    s2 = plant.step(s, [0.3, 0.0, 0.0], 0.1)
    rate = (s2[WHEEL_ANGLES] - s[WHEEL_ANGLES]) / 0.1
    np.testing.assert_allclose(rate, motor_speeds(s[TWIST]), rtol=1e-6, atol=1e-9)


def test_slip_with_huge_friction_equals_rolling_model():
    stick = make_plant("motor", params=dataclasses.replace(P, mu=100.0), slip=True)
    roll = make_plant("motor")
    a = stick.initial_state(np.zeros(3))
    b = roll.initial_state(np.zeros(3))
    for _ in range(25):
        a = stick.step(a, [0.4, 0.2, 2.0], 0.02)
        b = roll.step(b, [0.4, 0.2, 2.0], 0.02)
    # the contact model is first order (semi-implicit Euler): agreement to about 1 %
    np.testing.assert_allclose(a[:6], b[:6], rtol=0.01, atol=2e-3)
    np.testing.assert_allclose(a[WHEEL_ANGLES], b[WHEEL_ANGLES], rtol=0.01, atol=0.1)  # [rad]


def test_slip_limits_traction_and_spins_wheels():
    plant = make_plant("motor", slip=True)
    s = plant.initial_state(np.zeros(3))
    dt = 0.005
    s1 = plant.step(s, [0.6, 0.0, 0.0], dt)
    # body force limited: forward acceleration at most sqrt(3) mu m g / 3 / m
    accel = (s1[3] - s[3]) / dt
    assert accel <= math.sqrt(3) * P.traction_limit / P.mass * (1 + 1e-9)
    # the wheels run ahead of the body: their speed differs from T (u, v, w)
    q = s1[MotorPlant.WHEEL_SPEEDS]
    assert np.max(np.abs(q - wheel_speeds(s1[TWIST]))) > 0.01
    # once the speed is reached, the wheels roll again
    s2 = plant.step(s1, [0.6, 0.0, 0.0], 1.0)
    np.testing.assert_allclose(s2[MotorPlant.WHEEL_SPEEDS], wheel_speeds(s2[TWIST]), atol=1e-9)


def test_pid_controller_option():
    plant = make_plant("motor", controller=DiscretePID.for_wheel_loop())
    assert plant.state_size == 24
    s = plant.step(plant.initial_state(np.zeros(3)), [0.3, 0.0, 0.0], 0.5)
    assert s[3] == pytest.approx(0.3, abs=1e-3)  # integral action: no steady-state error
    # voltage mode leaves the controller state alone
    s2 = plant.step_voltage(s, np.zeros(3), 0.02)
    np.testing.assert_array_equal(s2[MotorPlant.PID_STATE], s[MotorPlant.PID_STATE])


def test_currents_at_stall():
    plant = make_plant("motor")
    s = plant.step_voltage(plant.initial_state(np.zeros(3)), [24.0, 24.0, 24.0], 1e-4)
    np.testing.assert_allclose(plant.currents(s), 24.0 / 5.95, rtol=0.02)


# --- batch ------------------------------------------------------------------------------------
_PID = DiscretePID(kp=2.0, ki=30.0, dt=1 / 900)


@pytest.mark.parametrize(
    ("name", "options", "voltage"),
    [
        ("kinematic", {}, False),
        ("first_order", {}, False),
        ("motor", {}, False),
        ("motor", {"slip": True, "coulomb": True}, False),
        ("motor", {"coulomb": True, "controller": _PID}, False),
        ("motor", {}, True),
        ("motor", {"slip": True, "coulomb": True}, True),
    ],
)
def test_per_robot_parameters_equal_scalar_rows(name, options, voltage):
    """Robot j of a batch equals a plant of robot j's parameters bit for bit: nothing in the
    step depends on the other robots (e.g. a branch on a batch-wide maximum)."""
    masses = np.array([9.0, 11.0, 13.0, 17.0])
    batch_params = RobotinoParams(mass=masses, J_r=masses * 0.15 / 11)
    batch = make_plant(name, params=batch_params, **options)
    pose = np.array([[0, 0, 0], [1, 1, 0.5], [2, 0, -1], [0, 3, 3]], dtype=float)
    # small and large turns per step, and a robot at rest: both sides of every case split
    cmd = np.array([[0.5, 0, 0], [0.3, 0.3, 1], [-0.4, 0.1, -2], [0, 0, 0]])
    if voltage:
        cmd = np.array([[24.0, -24.0, 0.0], [3.0, 2.0, 1.0], [-20.0, 5.0, 24.0], [0, 0, 0]])
    step = "step_voltage" if voltage else "step"
    s = batch.initial_state(pose)
    for _ in range(10):
        s = getattr(batch, step)(s, cmd, 0.02)
    for j in range(4):
        single = make_plant(name, params=batch_params.select(j), **options)
        r = single.initial_state(pose[j])
        for _ in range(10):
            r = getattr(single, step)(r, cmd[j], 0.02)
        np.testing.assert_array_equal(s[j], r)


def test_heavier_robots_answer_more_slowly():
    # the firmware gains are the nominal ones, so a payload slows the response down
    plant = make_plant("motor", params=RobotinoParams(mass=np.array([11.0, 14.0, 17.0])))
    s = plant.step(plant.initial_state(np.zeros(3)), [0.3, 0.0, 0.0], 0.05)
    assert np.all(np.diff(s[:, 3]) < 0)


def test_batch_shape_broadcasting():
    plant = make_plant("motor")
    s = plant.initial_state(np.zeros((2, 3, 3)))
    s = plant.step(s, np.array([0.2, 0.0, 0.0]), 0.02)
    assert s.shape == (2, 3, plant.state_size)
    np.testing.assert_allclose(s[0, 0], s[1, 2])


def test_integrate_pose_shared_with_kinematic_plant():
    plant = make_plant("kinematic")
    s = plant.step(plant.initial_state([0.1, 0.2, 0.3]), [0.3, 0.1, -0.7], 0.25)
    np.testing.assert_allclose(s[POSE], integrate_pose([0.1, 0.2, 0.3], [0.3, 0.1, -0.7], 0.25))


def test_randomise_plant():
    rng = np.random.default_rng(7)
    motor = randomise_plant(make_plant("motor"), rng, 0.1, battery_voltage=(22.5, 24.0))
    assert isinstance(motor.params.mass, float) and motor.params.mass != P.mass
    assert 22.5 <= motor.params.battery_voltage <= 24.0
    assert motor.params.k_e == motor.params.k_t
    batch = randomise_plant(make_plant("motor"), rng, 0.1, size=16)
    assert batch.params.batch_shape == (16,)
    assert np.all(batch.params.battery_voltage == P.battery_voltage)
    first = randomise_plant(make_plant("first_order"), rng, 0.2)
    assert np.shape(first.time_constant) == (3,)
    assert np.all(np.abs(np.asarray(first.time_constant) / 0.05 - 1) <= 0.2)
    assert np.all(np.abs(np.asarray(first.gain) / 0.9 - 1) <= 0.2)
    with pytest.raises(ValueError, match="spread"):
        randomise_plant(make_plant("motor"), rng, 1.5)
    with pytest.raises(ValueError, match="battery_voltage"):
        randomise_plant(make_plant("motor"), rng, 0.1, battery_voltage=(24.0, 22.0))


@pytest.mark.parametrize("name", ["kinematic", "first_order", "motor"])
def test_unchecked_step_equals_checked_step(name):
    """``check=False`` (the environments' inner calls) skips the checks, nothing else."""
    plant = make_plant(name)
    s = plant.initial_state(np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]]))
    cmd = np.array([[0.4, -0.1, 1.0], [0.0, 0.3, -2.0]])
    np.testing.assert_array_equal(plant.step(s, cmd, 0.02, check=False), plant.step(s, cmd, 0.02))
    with pytest.raises(ValueError, match="command must be finite"):
        plant.step(s, np.full((2, 3), np.nan), 0.02)
