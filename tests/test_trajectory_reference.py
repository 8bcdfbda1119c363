"""ReferenceTrajectory: pose and feed-forward against finite differences and the path itself."""

import numpy as np
import pytest

from robotino_gym.trajectory import (
    CurvatureLimitedProfile,
    RampProfile,
    ReferenceTrajectory,
    SinoidProfile,
    SplinePath,
    TrajectorySample,
)

AROUND_M9 = [[3.36, 3.1], [3.5, 4.5], [4.4, 4.6], [4.5, 3.4], [3.36, 3.36]]
LANE_CHANGE = [[0.6, 1.12], [1.8, 1.0], [2.4, 1.6], [3.0, 2.24], [4.4, 2.24]]


def references():
    for reparam in ("exact", "thesis"):
        path = SplinePath(AROUND_M9, reparam=reparam, intermediate_points=0)
        for profile in (
            SinoidProfile(path.length, 0.5, 0.35),
            RampProfile(path.length, 0.5, 0.35),
            CurvatureLimitedProfile(path, 0.5, 0.35),
        ):
            yield pytest.param(
                ReferenceTrajectory(path, profile), id=f"{reparam}-{type(profile).__name__}"
            )


@pytest.mark.parametrize("ref", list(references()))
def test_velocity_is_the_time_derivative_of_the_pose(ref):
    dt = 1e-4
    t = np.arange(0.0, ref.duration, dt)
    pose = ref.pose(t)
    velocity = ref.velocity(t)
    fd = np.gradient(pose, dt, axis=0)
    # central differences: off by (jump of the second derivative) * dt / 4 at kinks - where the
    # ramp's acceleration jumps, and at the knots, where the spline's third derivative (so the
    # rate of curvature) jumps
    tol = 2e-4 if isinstance(ref.profile, RampProfile) else 5e-5
    np.testing.assert_allclose(fd[1:-1], velocity[1:-1], atol=tol)
    assert np.max(np.abs(np.diff(pose[:, 2]))) < 0.01  # heading continuous


@pytest.mark.parametrize("ref", list(references()))
def test_ends_and_outside(ref):
    start, goal = ref.path.waypoints[0], ref.path.waypoints[-1]
    np.testing.assert_allclose(ref.pose(0.0)[:2], start, atol=1e-12)
    assert ref.pose(0.0)[2] == pytest.approx(float(ref.path.heading(0.0)))
    for t in (ref.duration, ref.duration + 3.0):
        np.testing.assert_allclose(ref.pose(t)[:2], goal, atol=1e-12)
        np.testing.assert_array_equal(ref.velocity(t), 0.0)
    np.testing.assert_array_equal(ref.pose(-2.0), ref.pose(0.0))
    np.testing.assert_array_equal(ref.velocity(-2.0), 0.0)
    assert ref.arc_length(ref.duration) == ref.path.length


def test_exact_feed_forward_is_speed_along_the_tangent():
    path = SplinePath(LANE_CHANGE)
    ref = ReferenceTrajectory(path, SinoidProfile(path.length, 0.5, 0.35))
    t = np.linspace(0.0, ref.duration, 501)
    s, v = ref.arc_length(t), ref.profile.v(t)
    vel = ref.velocity(t)
    np.testing.assert_allclose(np.hypot(vel[:, 0], vel[:, 1]), v, atol=1e-12)
    np.testing.assert_allclose(
        np.arctan2(vel[:, 1], vel[:, 0])[v > 0],
        np.arctan2(np.sin(ref.pose(t)[:, 2]), np.cos(ref.pose(t)[:, 2]))[v > 0],
        atol=1e-12,
    )
    np.testing.assert_allclose(vel[:, 2], v * path.curvature(s), atol=1e-12)  # (4.10) corrected


def test_thesis_yaw_feed_forward_uses_the_heading_rate():
    # in the re-fitted parametrisation |r'| != 1: s_dot * kappa would be off (SPEC 6.6)
    path = SplinePath(LANE_CHANGE, reparam="thesis", intermediate_points=0)
    ref = ReferenceTrajectory(path, SinoidProfile(path.length, 0.5, 0.35))
    t = np.linspace(1.0, ref.duration - 1.0, 2001)
    s, v = ref.arc_length(t), ref.profile.v(t)
    yaw_rate = ref.velocity(t)[:, 2]
    np.testing.assert_allclose(yaw_rate, v * path.heading_rate(s), atol=1e-12)
    wrong = v * path.curvature(s)
    assert np.max(np.abs(wrong - yaw_rate)) > 0.1 * np.max(np.abs(yaw_rate))


@pytest.mark.parametrize("dt", [0.02, 0.01, 0.0333])
def test_sample_on_the_control_grid(dt):
    path = SplinePath(AROUND_M9)
    ref = ReferenceTrajectory(path, CurvatureLimitedProfile(path, 0.5, 0.35))
    smp = ref.sample(dt)
    assert isinstance(smp, TrajectorySample)
    k = len(smp.t)
    np.testing.assert_allclose(smp.t, np.arange(k) * dt, rtol=0, atol=1e-12)
    assert smp.t[-1] >= ref.duration * (1 - 1e-12) and smp.t[-2] < ref.duration
    assert smp.pose.shape == smp.velocity.shape == (k, 3)
    assert smp.s.shape == smp.s_dot.shape == smp.s_ddot.shape == (k,)
    np.testing.assert_array_equal(smp.pose, ref.pose(smp.t))
    np.testing.assert_array_equal(smp.velocity, ref.velocity(smp.t))
    np.testing.assert_array_equal(smp.s_ddot, ref.profile.a(smp.t))
    np.testing.assert_allclose(smp.pose[-1, :2], path.waypoints[-1], atol=1e-9)
    assert smp.s_dot[0] == 0.0 and abs(smp.s_dot[-1]) < 1e-9
    with pytest.raises(AttributeError):
        smp.t = None


def test_sample_ends_exactly_when_dt_divides_the_duration():
    path = SplinePath([[0.0, 0.0], [2.0, 0.0]])
    profile = SinoidProfile(path.length, 0.5, 0.25)  # t_b = 4 s, duration = 8 s
    assert profile.duration == 8.0
    smp = ReferenceTrajectory(path, profile).sample(0.5)
    assert len(smp.t) == 17 and smp.t[-1] == 8.0 and smp.s[-1] == path.length


def test_bad_inputs():
    path = SplinePath(LANE_CHANGE)
    with pytest.raises(ValueError, match=r"profile\.length"):
        ReferenceTrajectory(path, SinoidProfile(path.length + 0.1, 0.5, 0.35))
    ref = ReferenceTrajectory(path, SinoidProfile(path.length, 0.5, 0.35))
    for dt in (0.0, -0.02, np.nan, np.inf, "fast", None, 1e-9):
        with pytest.raises(ValueError, match="dt"):
            ref.sample(dt)
    for bad in (np.nan, np.inf):
        with pytest.raises(ValueError, match="t must be finite"):
            ref.pose(bad)
        with pytest.raises(ValueError, match="t must be finite"):
            ref.velocity(bad)


def test_shapes():
    path = SplinePath(LANE_CHANGE)
    ref = ReferenceTrajectory(path, SinoidProfile(path.length, 0.5, 0.35))
    t = np.linspace(0.0, ref.duration, 12).reshape(4, 3)
    assert ref.pose(t).shape == ref.velocity(t).shape == (4, 3, 3)
    assert ref.arc_length(t).shape == (4, 3)
    assert ref.pose(1.0).shape == (3,)
