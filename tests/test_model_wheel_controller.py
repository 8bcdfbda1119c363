"""Inner wheel-speed loop: bilinear PID against scipy's discretisation, firmware P+FF design."""

import numpy as np
import pytest
from scipy import signal

from robotino_gym.model import (
    DiscretePID,
    FirmwareController,
    PIDState,
    RobotinoParams,
    body_twist,
    wheel_speeds,
)


def _run(pid, errors, limits=(-np.inf, np.inf)):
    state = PIDState.zeros(errors.shape[1:])
    out = []
    for e in errors:
        y, state = pid.step(state, e, limits)
        out.append(y)
    return np.array(out), state


def test_pid_equals_bilinear_discretisation_of_transfer_function():
    kp, ki, kd, tf, dt = 2.0, 5.0, 0.3, 0.01, 0.002
    pid = DiscretePID(kp=kp, ki=ki, kd=kd, dt=dt, derivative_filter=tf)
    # C(s) = kp + ki / s + kd s / (1 + tf s) = num / (s (1 + tf s))
    num = np.polyadd(
        np.polyadd(kp * np.array([tf, 1.0, 0.0]), ki * np.array([tf, 1.0])), [kd, 0, 0]
    )
    den = np.array([tf, 1.0, 0.0])
    numd, dend, _ = signal.cont2discrete((num, den), dt, method="bilinear")
    errors = np.random.default_rng(0).normal(size=200)
    expected = signal.lfilter(numd.ravel(), dend, errors)
    got, _ = _run(pid, errors[:, None])
    np.testing.assert_allclose(got[:, 0], expected, atol=1e-9)


def test_filtered_derivative_does_not_ring():
    # pure Tustin differentiator (5.5) alternates sign after a step; the filtered one decays
    pid = DiscretePID(kd=1.0, dt=0.01)
    got, _ = _run(pid, np.ones((20, 1)))
    d = got[:, 0]
    assert d[0] > 0 and np.all(d >= 0) and np.all(np.diff(d) <= 0)
    assert 0 < pid.coefficients[1] < 1


def test_integral_trapezoid_of_constant_error():
    pid = DiscretePID(ki=3.0, dt=0.01)
    _got, state = _run(pid, np.full((100, 1), 2.0))
    # first sample sees e_prev = 0 (trapezoid from zero), afterwards ki e dt per sample
    assert state.integral[0] == pytest.approx(3.0 * 2.0 * 0.01 * 99.5)


def test_anti_windup_clamps_integral():
    pid = DiscretePID(kp=1.0, ki=50.0, dt=0.01)
    errors = np.concatenate([np.full(300, 5.0), np.full(50, -1.0)])[:, None]
    got, _ = _run(pid, errors, limits=(-2.0, 2.0))
    assert np.all(np.abs(got) <= 2.0)
    # without anti-windup the integral would hold ~ 50*5*3 = 750 and keep the output saturated
    # long after the error reversed; with clamping the output leaves saturation within 4 samples
    after = got[300:, 0]
    assert np.all(after[4:] < 2.0)


def test_pid_vectorised_per_wheel_gains():
    pid = DiscretePID(kp=np.array([1.0, 2.0, 3.0]), ki=0.5, dt=0.01)
    y, _ = pid.step(PIDState.zeros((7, 3)), np.ones((7, 3)))
    assert y.shape == (7, 3)
    np.testing.assert_allclose(y[0], [1.0025, 2.0025, 3.0025])  # ki dt / 2 (e + 0)


def test_pid_validation():
    with pytest.raises(ValueError, match="kp"):
        DiscretePID(kp=-1.0)
    with pytest.raises(ValueError, match="dt"):
        DiscretePID(dt=0.0)
    with pytest.raises(ValueError, match="derivative_filter"):
        DiscretePID(derivative_filter=-1.0)


def test_calibrated_firmware_matches_identified_response_exactly():
    ctrl = FirmwareController.calibrated()
    k, t = ctrl.predicted_response()
    np.testing.assert_allclose(k, 0.9, rtol=1e-12)
    np.testing.assert_allclose(t, 0.05, rtol=1e-12)


def test_calibration_reproduces_spec_4_numbers():
    # SPEC 4: translation needs g K = 1.27 and a feed-forward of 0.77 of the steady voltage
    p = RobotinoParams()
    ctrl = FirmwareController.calibrated(p, rate=1e6)  # continuous limit
    assert ctrl.kp[0] / p.volts_per_speed == pytest.approx(1.27, abs=0.005)
    assert ctrl.feedforward[0] / p.volts_per_speed == pytest.approx(0.77, abs=0.005)
    # identical gains on the three wheels: rotation answers at about 0.024 s
    same = FirmwareController.calibrated(p, per_mode=False)
    k, t = same.predicted_response(p)
    assert t[2] == pytest.approx(0.024, abs=0.001)
    assert k[2] == pytest.approx(0.9, abs=0.01)


def test_equal_mode_gains_are_the_per_wheel_law():
    ctrl = FirmwareController.calibrated(per_mode=False)
    rng = np.random.default_rng(4)
    ref, twist = rng.normal(size=(2, 10, 3))
    q_ref, q = wheel_speeds(ref), wheel_speeds(twist)
    expected = ctrl.kp[0] * (q_ref - q) + ctrl.feedforward[0] * q_ref
    np.testing.assert_allclose(ctrl.voltages(ref, q), expected, atol=1e-12)


def test_per_mode_gains_act_per_mode():
    ctrl = FirmwareController.calibrated()
    ref = np.array([0.0, 0.0, 2.0])
    volts = ctrl.voltages(ref, wheel_speeds(np.zeros(3)))
    # a pure rotation set-point gives equal wheel voltages l (kp_w + ff_w) w_ref
    np.testing.assert_allclose(volts, 0.132 * (ctrl.kp[2] + ctrl.feedforward[2]) * 2.0)
    np.testing.assert_allclose(body_twist(volts)[:2], 0.0, atol=1e-12)


def test_ea05_defaults_are_faster_than_identified():
    k, t = FirmwareController.ea05_defaults().predicted_response()
    assert t[0] < 0.02 and k[0] > 0.9


def test_firmware_validation():
    with pytest.raises(ValueError, match="kp"):
        FirmwareController(kp=1.0, feedforward=np.zeros(3))
    with pytest.raises(ValueError, match="rate"):
        FirmwareController.calibrated(rate=0.0)
    with pytest.raises(ValueError, match="kp"):
        FirmwareController(kp=np.full(3, -1e3), feedforward=np.zeros(3)).predicted_response()
