"""Odometry: exact without slip (up to quantisation), drifts with slip; laser corrections."""

import dataclasses
import math

import numpy as np
import pytest

from robotino_gym.model import (
    WHEEL_ANGLES,
    LaserLocalisation,
    RobotinoParams,
    dead_reckoning,
    encoder_counts,
    make_plant,
    motor_speeds,
    odometry_displacement,
    odometry_step,
)


def test_encoder_counts_quantise_down():
    angles = np.array([0.0, 2 * math.pi, -1e-9, 2 * math.pi * 1.2345e-3 + 1e-12])
    np.testing.assert_array_equal(encoder_counts(angles), [0, 2000, -1, 2])
    assert encoder_counts(np.zeros((4, 3))).dtype == np.int64
    assert encoder_counts(math.pi, resolution=2048) == 1024
    with pytest.raises(ValueError, match="resolution"):
        encoder_counts(0.0, resolution=0)
    exact = encoder_counts(angles, exact=True)
    np.testing.assert_allclose(exact, angles * 2000 / (2 * math.pi))


def test_odometry_displacement_is_measured_twist():
    twist = np.array([0.3, -0.2, 1.1])
    counts = encoder_counts(motor_speeds(twist) * 0.02, exact=True)
    np.testing.assert_allclose(odometry_displacement(np.zeros(3), counts) / 0.02, twist)


def test_odometry_step_pure_forward():
    # 1 m forward: motor angles (i / r) T (1, 0, 0)
    angles = motor_speeds([1.0, 0.0, 0.0]) * 1.0
    counts = encoder_counts(angles)
    pose = odometry_step(np.array([0.5, 0.5, math.pi / 2]), np.zeros(3, dtype=int), counts)
    resolution_m = 2 * math.pi / 2000 * 0.04 / 16  # wheel travel of one increment
    np.testing.assert_allclose(pose, [0.5, 1.5, math.pi / 2], atol=3 * resolution_m)


def drive(plant, steps=250, dt=0.02):
    """True final pose and the odometry estimate over a curved drive."""
    s = plant.initial_state([1.0, 1.0, 0.3])
    est = s[:3].copy()
    counts = encoder_counts(s[WHEEL_ANGLES])
    for k in range(steps):
        t = k * dt
        cmd = np.array([0.5, 0.2 * math.sin(t), 1.5 * math.cos(0.7 * t)])
        s = plant.step(s, cmd, dt)
        now = encoder_counts(s[WHEEL_ANGLES])
        est = odometry_step(est, counts, now, plant.params)
        counts = now
    return s[:3], est


@pytest.mark.parametrize("name", ["kinematic", "first_order", "motor"])
def test_odometry_exact_without_slip(name):
    true, est = drive(make_plant(name))
    assert np.hypot(*(true[:2] - est[:2])) < 1e-3  # 5 s, about 2.5 m of driving
    assert abs(true[2] - est[2]) < 1e-3


def test_odometry_drifts_with_slip():
    plant = make_plant("motor", params=dataclasses.replace(RobotinoParams(), mu=0.3), slip=True)
    true, est = drive(plant)
    assert np.hypot(*(true[:2] - est[:2])) > 0.01


def test_laser_localisation_schedule_and_noise():
    laser = LaserLocalisation(rate=10.0, noise_std=(0.02, 0.02, 0.01))
    due = [laser.is_due(k * 0.02, 0.02) for k in range(1, 51)]
    assert sum(due) == 10 and due[4] and not due[3]  # every fifth 20 ms step
    fixes = laser.measure(np.zeros((20000, 3)), np.random.default_rng(0))
    np.testing.assert_allclose(fixes.std(axis=0), [0.02, 0.02, 0.01], rtol=0.03)
    again = laser.measure(np.zeros((20000, 3)), np.random.default_rng(0))
    np.testing.assert_array_equal(fixes, again)


def test_laser_correction_blends_and_wraps():
    est = np.array([1.0, 1.0, math.pi - 0.05])
    fix = np.array([1.2, 0.8, -math.pi + 0.05])
    reset = LaserLocalisation(blend=1.0).correct(est, fix)
    np.testing.assert_allclose(reset[:2], fix[:2])
    assert reset[2] == pytest.approx(math.pi + 0.05)  # continuous heading, shortest way
    half = LaserLocalisation(blend=0.5).correct(est, fix)
    np.testing.assert_allclose(half, [1.1, 0.9, math.pi])


def test_laser_bounds_slip_drift():
    plant = make_plant("motor", params=dataclasses.replace(RobotinoParams(), mu=0.3), slip=True)
    laser = LaserLocalisation(noise_std=(0.005, 0.005, 0.005))
    rng = np.random.default_rng(2)
    s = plant.initial_state(np.zeros(3))
    est = s[:3].copy()
    counts = encoder_counts(s[WHEEL_ANGLES])
    for k in range(1, 251):
        cmd = np.array([0.6, 0.3 * math.sin(0.1 * k), 2.0 * math.cos(0.05 * k)])
        s = plant.step(s, cmd, 0.02)
        now = encoder_counts(s[WHEEL_ANGLES])
        est = odometry_step(est, counts, now, plant.params)
        counts = now
        if laser.is_due(k * 0.02, 0.02):
            est = laser.update(est, s[:3], rng)
    assert np.hypot(*(s[:2] - est[:2])) < 0.03


def test_laser_validation():
    with pytest.raises(ValueError, match="rate"):
        LaserLocalisation(rate=0.0)
    with pytest.raises(ValueError, match="blend"):
        LaserLocalisation(blend=0.0)
    with pytest.raises(ValueError, match="noise_std"):
        LaserLocalisation(noise_std=(0.1, -0.1, 0.1))


def test_dead_reckoning_with_a_calibration_error():
    """A wheel radius 1 % larger than assumed: the odometry sees 1 % longer increments; on a
    straight drive the estimated displacement is 1 % longer, the heading unchanged."""
    rng = np.random.default_rng(0)
    prev = rng.integers(-1000, 1000, 3).astype(float)
    now = prev + np.array([-500.0, 0.0, 500.0])  # pure x: wheels 1 and 3 opposite, 2 still
    pose = np.array([0.5, -0.2, 0.3])
    exact, d_exact = dead_reckoning(pose, prev, now)
    np.testing.assert_array_equal(exact, odometry_step(pose, prev, now))
    _, d_scaled = dead_reckoning(pose, prev, now, scale=np.full(3, 1.01))
    np.testing.assert_allclose(d_scaled, 1.01 * d_exact, rtol=1e-14, atol=1e-18)
    assert d_exact[0] > 0 and abs(d_exact[1]) < 1e-15 and abs(d_exact[2]) < 1e-15
