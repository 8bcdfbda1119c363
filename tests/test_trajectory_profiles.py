"""Velocity profiles against closed forms, quadrature, finite differences and the robot's limits."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from robotino_gym.trajectory import (
    CurvatureLimitedProfile,
    RampProfile,
    SinoidProfile,
    SplinePath,
    VelocityProfile,
)

V_M, A_M = 0.5, 0.35  # [m/s], [m/s^2] thesis 6.2

LANE_CHANGE = [[0.6, 1.12], [1.8, 1.0], [2.4, 1.6], [3.0, 2.24], [4.4, 2.24]]
INSERTION_TO_DELIVERY = [
    [1.0, 5.25],
    [1.12, 4.48],
    [2.24, 4.48],
    [2.24, 3.36],
    [2.24, 1.12],
    [2.8, 0.75],
]
SLALOM = [[0.0, 0.0], [0.5, 0.0], [0.5, 0.5], [0.0, 0.5], [0.0, 1.0], [0.5, 1.0]]  # radii ~0.2 m

# Robot kinematics of SPEC section 2 as an independent oracle: wheel speeds q = T (u, v, w).
L_WHEEL = 0.132  # [m]
T_WHEELS = np.array(
    [[-math.sqrt(3) / 2, 0.5, L_WHEEL], [0.0, -1.0, L_WHEEL], [math.sqrt(3) / 2, 0.5, L_WHEEL]]
)


def check_consistent(profile, dt=2e-5):
    """v = ds/dt and a = dv/dt by central differences; s, v, a without jumps anywhere."""
    t = np.arange(-0.5, profile.duration + 0.5, dt)
    s, v, a = profile.s(t), profile.v(t), profile.a(t)
    # central differences are good to dt^2/6 times the third derivative, here < 1e-6
    np.testing.assert_allclose((s[2:] - s[:-2]) / (2 * dt), v[1:-1], atol=1e-6)
    np.testing.assert_allclose((v[2:] - v[:-2]) / (2 * dt), a[1:-1], atol=1e-6)
    assert np.max(np.abs(np.diff(s))) <= profile.v_peak * dt + 1e-12
    return t, s, v, a


def check_rest_outside(profile):
    t = np.array([-5.0, -1e-9, 0.0, profile.duration, profile.duration + 1e-9, 1e6])
    end = profile.length
    np.testing.assert_array_equal(profile.s(t), [0.0, 0.0, 0.0, end, end, end])
    np.testing.assert_array_equal(profile.v(t), 0.0)
    np.testing.assert_array_equal(profile.a(np.delete(t, 2)), 0.0)  # the ramp jumps at t = 0


# ------------------------------------------------------------------------------- sinoid
def test_sinoid_closed_forms():
    p = SinoidProfile(3.0, V_M, A_M)
    t_b = 2 * V_M / A_M  # (3.38)
    assert p.v_peak == V_M
    assert p.accel_time == pytest.approx(t_b)
    assert p.duration == pytest.approx(3.0 / V_M + t_b)  # (3.39)
    t = np.linspace(0.0, t_b, 101)
    np.testing.assert_allclose(p.a(t), A_M * np.sin(np.pi * t / t_b) ** 2, atol=1e-15)  # (3.41)
    assert p.v(t_b) == pytest.approx(V_M, abs=1e-15)
    assert p.s(t_b) == pytest.approx(V_M * t_b / 2, abs=1e-14)
    cruise = np.linspace(t_b, p.duration - t_b, 50)
    np.testing.assert_allclose(p.v(cruise), V_M, atol=1e-15)
    np.testing.assert_allclose(p.a(cruise), 0.0, atol=1e-15)
    # braking mirrors accelerating: s(t_e - t) = s_e - s(t)
    t = np.linspace(0.0, p.duration, 997)
    np.testing.assert_allclose(p.s(p.duration - t), 3.0 - p.s(t), atol=1e-13)
    np.testing.assert_allclose(p.v(p.duration - t), p.v(t), atol=1e-13)
    np.testing.assert_allclose(p.a(p.duration - t), -p.a(t), atol=1e-13)
    assert p.s(p.duration) == 3.0


@pytest.mark.parametrize("length", [0.05, 0.4, 3.0, 9.7])
def test_sinoid_kernel_is_the_numpy_closed_forms_bit_for_bit(length):
    # the compiled profile against (3.41)-(3.48) written out in NumPy, every phase and the
    # rest on both sides, on short paths (speed lowered, no cruise) and long ones
    p = SinoidProfile(length, V_M, A_M)
    a, v, t_b, t_e = A_M, p.v_peak, p.accel_time, p.duration
    t_v, w = t_e - t_b, 2.0 * np.pi / t_b
    t = np.concatenate([np.linspace(-0.5, t_e + 0.5, 1001), [0.0, t_b, t_v, t_e]])
    tc = np.minimum(np.maximum(t, 0.0), t_e)
    cos, sin = np.vectorize(math.cos), np.vectorize(math.sin)  # libm's, as the kernel's
    acc = a * (0.25 * tc**2 + t_b**2 / (8.0 * np.pi**2) * (cos(w * tc) - 1.0))
    cruise = v * (tc - t_b) + 0.25 * a * t_b**2
    brake = (0.5 * a) * (
        t_e * (tc + t_b)
        - 0.5 * (tc**2 + t_e**2 + 2.0 * t_b**2)
        + t_b**2 / (4.0 * np.pi**2) * (1.0 - cos(w * (tc - t_v)))
    )
    s = np.where(tc <= t_b, acc, np.where(tc <= t_v, cruise, brake))
    assert np.array_equal(p.s(t), np.where(tc >= t_e, length, s))

    def ramp(x):
        return a * (0.5 * x - t_b / (4.0 * np.pi) * sin(w * x))

    speed = np.where(tc <= t_b, ramp(tc), np.where(tc <= t_v, v, v - ramp(tc - t_v)))
    assert np.array_equal(p.v(t), np.where(tc >= t_e, 0.0, speed))
    pulse = a * sin(np.pi / t_b * tc) ** 2
    braking = -a * sin(np.pi / t_b * (tc - t_v)) ** 2
    accel = np.where(tc <= t_b, pulse, np.where(tc <= t_v, 0.0, braking))
    assert np.array_equal(p.a(t), np.where(tc >= t_e, 0.0, accel))
    assert p.s(t.reshape(5, -1)).shape == (5, 201) and p.v(1.0).shape == ()


def test_sinoid_integrates_to_itself():
    p = SinoidProfile(2.2, V_M, A_M)
    kinks = [p.accel_time, p.duration - p.accel_time]
    for t in (0.7, p.accel_time, 3.1, p.duration - 1.0, p.duration):
        points = [k for k in kinks if k < t]
        assert p.v(t) == pytest.approx(quad(p.a, 0.0, t, points=points or None)[0], abs=1e-12)
        assert p.s(t) == pytest.approx(quad(p.v, 0.0, t, points=points or None)[0], abs=1e-12)


def test_sinoid_speed_reduction_on_short_paths():
    length = 0.4
    p = SinoidProfile(length, V_M, A_M)
    v_red = math.sqrt(length * A_M / 2)  # (3.52)
    assert v_red < V_M
    assert p.v_peak == pytest.approx(v_red)
    assert p.duration == pytest.approx(2 * p.accel_time)  # no cruise left
    _, s, v, _ = check_consistent(p)
    assert v.max() <= v_red * (1 + 1e-12)
    assert v.max() == pytest.approx(v_red, rel=1e-6)
    assert s[-1] == length
    assert np.all(np.diff(s) >= -1e-15)
    # exactly at the limit nothing is reduced and nothing jumps
    q = SinoidProfile(length, v_red, A_M)
    assert q.duration == pytest.approx(p.duration)
    check_consistent(q)


@pytest.mark.parametrize("length", [0.05, 0.4, 1.43, 3.0, 12.0])
def test_sinoid_is_consistent_and_rests_outside(length):
    p = SinoidProfile(length, V_M, A_M)
    _, _, v, a = check_consistent(p)
    assert v.min() >= 0.0 and v.max() <= p.v_peak * (1 + 1e-12)
    assert np.abs(a).max() <= A_M * (1 + 1e-12)
    check_rest_outside(p)


# ------------------------------------------------------------------------------- ramp
def test_ramp_closed_forms():
    p = RampProfile(3.0, V_M, A_M)
    t_b = V_M / A_M
    assert p.accel_time == pytest.approx(t_b)
    assert p.duration == pytest.approx(3.0 / V_M + t_b)
    t = np.linspace(0.0, t_b, 50)
    np.testing.assert_allclose(p.v(t), A_M * t, atol=1e-15)
    np.testing.assert_allclose(p.s(t), 0.5 * A_M * t**2, atol=1e-15)
    assert p.a(0.5 * t_b) == A_M and p.a(p.duration - 0.5 * t_b) == -A_M
    assert p.a(0.5 * p.duration) == 0.0
    np.testing.assert_allclose(p.s(p.duration - t), 3.0 - 0.5 * A_M * t**2, atol=1e-13)
    check_rest_outside(p)
    # v = ds/dt everywhere; the acceleration jumps at t_b and t_v (unbounded jerk)
    dt = 1e-4
    tt = np.arange(0.0, p.duration, dt)
    # exact away from the kinks of v, off by at most a_m dt / 4 across them
    np.testing.assert_allclose(np.gradient(p.s(tt), tt)[1:-1], p.v(tt)[1:-1], atol=A_M * dt / 4)


def test_ramp_speed_reduction():
    p = RampProfile(0.2, V_M, A_M)
    assert p.v_peak == pytest.approx(math.sqrt(0.2 * A_M))
    assert p.duration == pytest.approx(2 * p.v_peak / A_M)
    t = np.linspace(0.0, p.duration, 10001)
    assert p.v(t).max() <= p.v_peak * (1 + 1e-12)
    assert p.s(p.duration) == 0.2


@pytest.mark.parametrize("cls", [SinoidProfile, RampProfile])
@pytest.mark.parametrize("arg", ["length", "v_max", "a_max"])
@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf, "fast", None])
def test_profiles_reject_bad_arguments(cls, arg, bad):
    kwargs = {"length": 2.0, "v_max": V_M, "a_max": A_M, arg: bad}
    with pytest.raises(ValueError, match=arg):
        cls(**kwargs)


@pytest.mark.parametrize("cls", [SinoidProfile, RampProfile])
def test_profiles_reject_non_finite_times_and_keep_shapes(cls):
    p = cls(2.0, V_M, A_M)
    for bad in (np.nan, np.inf, [1.0, -np.inf]):
        for f in (p.s, p.v, p.a):
            with pytest.raises(ValueError, match="t must be finite"):
                f(bad)
    t = np.linspace(0, p.duration, 12).reshape(3, 4)
    assert p.s(t).shape == p.v(t).shape == p.a(t).shape == (3, 4)
    assert np.shape(p.s(1.0)) == ()
    assert isinstance(p, VelocityProfile)


@settings(max_examples=80, deadline=None)
@given(
    length=st.floats(1e-3, 50.0),
    v_max=st.floats(0.01, 3.0),
    a_max=st.floats(0.01, 5.0),
    cls=st.sampled_from([SinoidProfile, RampProfile]),
)
def test_random_profiles_keep_invariants(length, v_max, a_max, cls):
    p = cls(length, v_max, a_max)
    assert p.v_peak <= v_max
    assert p.s(p.duration) == length
    t = np.linspace(0.0, p.duration, 2001)
    s, v = p.s(t), p.v(t)
    assert np.all(np.diff(s) >= -1e-12 * length)
    assert v.max() <= p.v_peak * (1 + 1e-12) and v.min() >= -1e-12 * p.v_peak
    assert np.abs(p.a(t)).max() <= a_max * (1 + 1e-12)
    # the speed is v_peak for the cruise; the mean speed fits the duration
    assert p.duration >= length / p.v_peak


# ------------------------------------------------------------------------------- curvature
def ramp_world_time(limit, length, a_eff, n=20001):
    """Fastest time under the limit curve with constant acceleration a_eff (forward/backward)."""
    s = np.linspace(0.0, length, n)
    ds = s[1] - s[0]
    v = limit(s).tolist()
    v[0] = v[-1] = 0.0
    for i in range(1, n):
        v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + 2 * a_eff * ds))
    for i in range(n - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * a_eff * ds))
    v = np.asarray(v)
    return float(np.sum(2 * ds / (v[1:] + v[:-1])))


def check_bounds(profile, path, dt=2e-3):
    t = np.arange(0.0, profile.duration, dt)
    s, v, a = profile.s(t), profile.v(t), profile.a(t)
    _, tangent, _ = path.derivatives(s)
    speed = v * np.linalg.norm(tangent, axis=-1)  # world speed
    kappa = path.curvature(s)
    yaw_rate = v * path.heading_rate(s)
    twist = np.stack([speed, np.zeros_like(speed), yaw_rate], axis=-1)  # heading along the path
    wheels = twist @ T_WHEELS.T
    tol = 1 + 1e-9
    assert np.all(v <= profile.speed_limit(s) * tol)
    assert np.all(speed <= profile.v_max * tol)
    assert np.all(speed**2 * np.abs(kappa) <= profile.a_lat_max * tol)
    assert np.all(np.abs(wheels) <= profile.wheel_speed_max * tol)
    assert np.all(np.abs(yaw_rate) <= profile.yaw_rate_max * tol)
    assert np.all(np.abs(a) <= profile.a_max * tol)
    assert v.min() >= 0.0
    return {
        "lateral": float(np.max(speed**2 * np.abs(kappa)) / profile.a_lat_max),
        "wheel": float(np.max(np.abs(wheels)) / profile.wheel_speed_max),
        "yaw": float(np.max(np.abs(yaw_rate)) / profile.yaw_rate_max),
        "limit": float(np.max(v / profile.speed_limit(s))),
    }


def check_segments_continuous(profile):
    edges = profile.segment_times
    eps = 1e-9
    for f, tol in ((profile.s, 1e-8), (profile.v, 1e-8), (profile.a, 1e-5)):
        np.testing.assert_allclose(f(edges - eps), f(edges + eps), atol=tol)


@pytest.mark.parametrize("length", [0.3, 2.0, 6.0])
def test_curvature_profile_equals_sinoid_on_a_straight_line(length):
    line = SplinePath([[1.0, 1.0], [1.0 + 0.6 * length, 1.0 + 0.8 * length]])
    clp = CurvatureLimitedProfile(line, V_M, A_M)
    sin = SinoidProfile(line.length, V_M, A_M)
    assert clp.duration == pytest.approx(sin.duration, rel=1e-12)
    assert clp.v_peak == pytest.approx(sin.v_peak, rel=1e-12)
    t = np.linspace(-1.0, sin.duration + 1.0, 3001)
    np.testing.assert_allclose(clp.s(t), sin.s(t), atol=1e-12)
    np.testing.assert_allclose(clp.v(t), sin.v(t), atol=1e-12)
    np.testing.assert_allclose(clp.a(t), sin.a(t), atol=1e-12)
    # collinear waypoints are a straight line too
    pts = [[0.0, 0.0], [1.0, 0.5], [2.0, 1.0], [3.0, 1.5]]
    straight = SplinePath(pts)
    clp = CurvatureLimitedProfile(straight, V_M, A_M)
    assert clp.duration == pytest.approx(SinoidProfile(straight.length, V_M, A_M).duration)


@pytest.mark.parametrize("waypoints", [SLALOM, INSERTION_TO_DELIVERY])
def test_curvature_profile_obeys_its_bounds_on_tight_paths(waypoints):
    path = SplinePath(waypoints)
    clp = CurvatureLimitedProfile(path, V_M, A_M)
    sin = SinoidProfile(path.length, V_M, A_M)
    assert clp.length == path.length
    used = check_bounds(clp, path)
    assert used["lateral"] > 0.95  # the lateral limit binds here
    assert used["limit"] > 0.95
    check_consistent(clp)
    check_segments_continuous(clp)
    check_rest_outside(clp)
    assert clp.s(clp.duration) == path.length
    # slower than the thesis' profile, which ignores curvature, ...
    sin_t = np.linspace(0.0, sin.duration, 20001)
    assert np.max(sin.v(sin_t) ** 2 * np.abs(path.curvature(sin.s(sin_t)))) > clp.a_lat_max
    assert clp.duration > sin.duration
    # ... but close to the fastest profile with the same mean acceleration a_max / 2
    fastest = ramp_world_time(clp.speed_limit, path.length, A_M / 2)
    assert fastest < clp.duration < 1.03 * fastest


def test_curvature_profile_each_bound_can_bind():
    path = SplinePath(SLALOM)
    wheel = CurvatureLimitedProfile(path, V_M, A_M, a_lat_max=10.0, wheel_speed_max=0.4)
    used = check_bounds(wheel, path)
    assert used["wheel"] > 0.97 and used["lateral"] < 1.0
    yaw = CurvatureLimitedProfile(path, V_M, A_M, a_lat_max=10.0, yaw_rate_max=1.0)
    used = check_bounds(yaw, path)
    assert used["yaw"] > 0.97
    assert yaw.duration > wheel.duration > SinoidProfile(path.length, V_M, A_M).duration
    # a wider wheel base, different wheel directions: the bound follows its parameters
    other = CurvatureLimitedProfile(
        path,
        V_M,
        A_M,
        a_lat_max=10.0,
        wheel_speed_max=0.4,
        wheel_distance=0.2,
        wheel_directions=(90.0, 210.0, 330.0),
    )
    assert other.duration != wheel.duration
    s = np.linspace(0.0, path.length, 1001)
    kappa = path.curvature(s)
    worst = np.max(np.abs(np.cos(np.deg2rad([90.0, 210.0, 330.0]))[:, None] + 0.2 * kappa), axis=0)
    np.testing.assert_allclose(np.minimum(other.speed_limit(s), 0.4 / worst), other.speed_limit(s))


def test_curvature_profile_plans_within_the_robot_limits_by_default():
    """The default limits are the robot's (RobotinoParams), not copies: where the wheels bind,
    the planned wheel speeds reach the model's 0.942 m/s and no more (copies of 1.0 m/s and
    7.0 rad/s once let the profile plan wheels 6 % faster than the robot can drive them)."""
    from robotino_gym.model import RobotinoParams

    p = RobotinoParams()
    path = SplinePath(SLALOM)
    profile = CurvatureLimitedProfile(path, 1.0, 5.0, a_lat_max=20.0)
    assert profile.wheel_speed_max == float(p.max_wheel_speed)
    assert profile.yaw_rate_max == float(p.max_yaw_rate)
    used = check_bounds(profile, path)
    assert 0.99 < used["wheel"] <= 1.0 + 1e-9


def test_curvature_profile_on_a_thesis_reparametrised_path():
    path = SplinePath(INSERTION_TO_DELIVERY, reparam="thesis", intermediate_points=0)
    clp = CurvatureLimitedProfile(path, V_M, A_M)
    check_bounds(clp, path)  # world speed s_dot |r'| and yaw rate s_dot phi' bounded
    check_consistent(clp)


def test_curvature_profile_resolution_trades_time():
    path = SplinePath(SLALOM)
    coarse = CurvatureLimitedProfile(path, V_M, A_M, speed_resolution=0.2)
    fine = CurvatureLimitedProfile(path, V_M, A_M, speed_resolution=0.02)
    assert fine.duration < coarse.duration
    check_bounds(coarse, path)
    check_bounds(fine, path)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"v_max": 0.0}, "v_max"),
        ({"a_max": -1.0}, "a_max"),
        ({"a_max": np.nan}, "a_max"),
        ({"a_lat_max": 0.0}, "a_lat_max"),
        ({"wheel_speed_max": np.inf}, "wheel_speed_max"),
        ({"yaw_rate_max": -2.0}, "yaw_rate_max"),
        ({"wheel_distance": 0.0}, "wheel_distance"),
        ({"wheel_directions": ()}, "wheel_directions"),
        ({"wheel_directions": (0.0, np.nan)}, "wheel_directions"),
        ({"speed_resolution": 0.0}, "speed_resolution"),
        ({"speed_resolution": 0.8}, "speed_resolution"),
        ({"grid_step": -0.01}, "grid_step"),
    ],
)
def test_curvature_profile_rejects_bad_arguments(kwargs, match):
    args = {"v_max": V_M, "a_max": A_M, **kwargs}
    with pytest.raises(ValueError, match=match):
        CurvatureLimitedProfile(SplinePath(LANE_CHANGE), **args)


field_points = st.lists(
    st.tuples(st.floats(0.0, 5.6), st.floats(0.0, 5.6)), min_size=2, max_size=8
).map(np.array)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(wp=field_points, v_max=st.floats(0.1, 1.2), a_max=st.floats(0.1, 1.0))
def test_random_paths_keep_the_bounds(wp, v_max, a_max):
    assume(np.all(np.linalg.norm(np.diff(wp, axis=0), axis=-1) > 0.3))
    try:
        path = SplinePath(wp)
    except ValueError as exc:
        assert "cusp" in str(exc)
        assume(False)
    clp = CurvatureLimitedProfile(path, v_max, a_max)
    check_bounds(clp, path, dt=5e-3)
    assert clp.s(clp.duration) == path.length
    assert clp.duration >= SinoidProfile(path.length, min(v_max, clp.v_peak), a_max).duration * (
        1 - 1e-9
    )
    check_segments_continuous(clp)
