"""Calibration: the motor plant reproduces the identified closed loop k / (1 + T s) (4.7)."""

import numpy as np
import pytest

from robotino_gym.model import FirmwareController, fit_first_order, make_plant, step_response

# linear range (SPEC 4): forward and sideways 0.3 m/s, rotation 2 rad/s
STEPS = [("forward", 0.3), ("sideways", 0.3), ("rotation", 2.0)]


def test_fit_recovers_synthetic_response():
    t = np.linspace(0, 0.5, 101)
    y = 0.87 * 0.4 * (1 - np.exp(-t / 0.043))
    k, tc = fit_first_order(t, y, 0.4)
    assert k == pytest.approx(0.87, rel=1e-6)
    assert tc == pytest.approx(0.043, rel=1e-6)
    noisy = y + np.random.default_rng(0).normal(0, 0.002, size=t.shape)
    k, tc = fit_first_order(t, noisy, 0.4)
    assert k == pytest.approx(0.87, abs=0.01) and tc == pytest.approx(0.043, abs=0.003)


def test_fit_and_step_response_validation():
    with pytest.raises(ValueError, match="step"):
        fit_first_order([0, 1, 2], [0, 1, 1], 0.0)
    with pytest.raises(ValueError, match="equal length"):
        fit_first_order([0, 1, 2], [0, 1], 1.0)
    with pytest.raises(ValueError, match="axis"):
        step_response(make_plant("kinematic"), "up", 1.0)
    with pytest.raises(ValueError, match="dt"):
        step_response(make_plant("kinematic"), 0, 1.0, duration=0.1, dt=0.2)


@pytest.mark.parametrize(("axis", "amplitude"), STEPS)
def test_motor_plant_calibrated_to_identified_response(axis, amplitude):
    t, y = step_response(make_plant("motor"), axis, amplitude, duration=0.5, dt=0.02)
    k, tc = fit_first_order(t, y, amplitude)
    assert k == pytest.approx(0.90, abs=0.03)
    assert tc == pytest.approx(0.05, abs=0.01)


@pytest.mark.parametrize(("axis", "amplitude"), STEPS)
def test_first_order_plant_fit_is_exact(axis, amplitude):
    t, y = step_response(make_plant("first_order"), axis, amplitude, duration=0.5, dt=0.01)
    k, tc = fit_first_order(t, y, amplitude)
    assert k == pytest.approx(0.9, rel=1e-9) and tc == pytest.approx(0.05, rel=1e-9)


def test_per_wheel_gains_make_rotation_faster():
    plant = make_plant("motor", controller=FirmwareController.calibrated(per_mode=False))
    t, y = step_response(plant, "rotation", 2.0, duration=0.5, dt=0.01)
    _k, tc = fit_first_order(t, y, 2.0)
    assert tc == pytest.approx(0.024, abs=0.002)
    t, y = step_response(plant, "forward", 0.3, duration=0.5, dt=0.01)
    assert fit_first_order(t, y, 0.3)[1] == pytest.approx(0.05, abs=0.002)


def test_large_step_shows_voltage_limit():
    t, y = step_response(make_plant("motor"), "forward", 1.0, duration=0.5, dt=0.01)
    _k, tc = fit_first_order(t, y, 1.0)
    assert tc > 0.06  # slower than the linear loop: voltage saturated during the rise


def test_randomised_robots_spread_around_calibration():
    params = make_plant("motor").params.randomised(np.random.default_rng(1), 0.1, size=8)
    t, y = step_response(make_plant("motor", params=params), "forward", 0.3, 0.5, 0.02)
    assert y.shape == (8, t.size)
    fits = np.array([fit_first_order(t, row, 0.3) for row in y])
    assert np.ptp(fits[:, 1]) > 1e-3  # robots differ
    assert np.all(np.abs(fits[:, 1] - 0.05) < 0.02)


def test_calibration_report_within_identified_band():
    from robotino_gym.model.calibration import calibration_report

    rows = calibration_report()
    assert [r["axis"] for r in rows] == ["forward", "sideways", "rotation"]
    for r in rows:
        assert abs(r["k"] - 0.90) <= 0.03 and abs(r["T_s"] - 0.05) <= 0.01
