"""The baseline policy: design helpers, hand-computed commands per action mode, closed loops."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import robotino_gym
from baselines.policy import (
    BaselineGains,
    CascadePolicy,
    closed_loop_damping,
    closed_loop_poles,
    design_gain,
)
from robotino_gym.control import CascadeGains
from robotino_gym.envs.core import Scales
from robotino_gym.model import RobotinoParams

P = RobotinoParams()
SCALES = Scales(position=0.25, speed=P.max_speed, yaw_rate=P.max_yaw_rate)
TWIST_SCALE = np.array([P.max_speed, P.max_speed, P.max_yaw_rate])
OBS_DIM = 24  # 6 + 3 K + 3 + 3 + n with K = 5 preview points, n = 3
S3 = math.sqrt(3.0)
L = 0.132  # [m] REC controld2.conf rb


def make_obs(error=(0.0, 0.0, 0.0), feedforward=(0.0, 0.0, 0.0), measured=(0.0, 0.0, 0.0)):
    """An observation with the given body-frame error [m, m, rad], feed-forward and measured
    twist [m/s, m/s, rad/s]; everything else (preview, path error, progress) is noise that the
    policy must ignore."""
    rng = np.random.default_rng(1)
    obs = rng.uniform(-1, 1, OBS_DIM)
    obs[0:3] = np.array(error) / np.array([0.25, 0.25, np.pi])
    obs[3:6] = np.array(feedforward) / TWIST_SCALE
    obs[6:9] = np.array(measured) / TWIST_SCALE
    return obs.astype(np.float32)


def rec_wheel_speeds(u, v, w):
    """Wheel surface speeds by REC's OmniDriveModel lines (SPEC 2), an independent oracle."""
    return np.array([-S3 / 2 * u + 0.5 * v + L * w, -v + L * w, S3 / 2 * u + 0.5 * v + L * w])


def as_float32(x):
    return np.asarray(x, dtype=np.float32).astype(float)


# --------------------------------------------------------------------------- design helpers
def test_design_gain_aperiodic_case():
    assert design_gain(1.0) == pytest.approx(1 / (4 * 0.05 * 0.9))
    assert round(float(design_gain(1.0)), 2) == 5.56


def test_double_pole_at_minus_ten():
    poles = closed_loop_poles(design_gain(1.0))
    np.testing.assert_allclose(poles, [-10.0, -10.0], atol=1e-6)


def test_poles_with_rounded_gain():
    poles = np.sort_complex(closed_loop_poles(5.56))
    np.testing.assert_allclose(poles.real, [-10.0, -10.0], atol=1e-9)
    np.testing.assert_allclose(np.abs(poles.imag), [0.28, 0.28], atol=0.005)
    # s^2 T + s + k_p k = 0: discriminant 1 - 4 T k_p k = -0.0008 -> imag part sqrt(8e-4)/(2 T)
    assert abs(poles[0].imag) == pytest.approx(math.sqrt(4 * 0.05 * 5.56 * 0.9 - 1) / 0.1)


def test_thesis_gain_damping():
    assert round(float(closed_loop_damping(8.0)), 2) == 0.83
    gains = BaselineGains()
    assert gains.k_p == 8.0 == CascadeGains().k_p
    assert gains.damping == pytest.approx(1 / (2 * math.sqrt(8 * 0.9 * 0.05)))


def test_gains_from_damping():
    gains = BaselineGains.from_damping(1.0, inner="firmware")
    assert gains.k_p == pytest.approx(5.5556, abs=1e-4)
    assert gains.inner == "firmware"
    np.testing.assert_allclose(gains.poles, [-10, -10], atol=1e-6)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"k_p": 0.0}, "k_p"),
        ({"k_p": float("nan")}, "k_p"),
        ({"inner": "lqr"}, "inner must be one of"),
        ({"k_p_heading": -1.0}, "k_p_heading"),
        ({"inner_time_constant": 0.0}, "inner_time_constant"),
    ],
)
def test_bad_gains_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        BaselineGains(**kwargs)


# --------------------------------------------------------------------------- twist mode
def test_twist_command_by_hand():
    policy = CascadePolicy("twist", scales=SCALES)
    obs = make_obs(error=(0.01, -0.02, 0.05), feedforward=(0.3, 0.1, 0.5))
    e, ff = as_float32(obs[0:3]) * [0.25, 0.25, np.pi], as_float32(obs[3:6]) * TWIST_SCALE
    expected = np.array([ff[0] + 8 * e[0], ff[1] + 8 * e[1], ff[2] + 8 * e[2]])
    np.testing.assert_allclose(expected, [0.38, -0.06, 0.9], atol=1e-6)
    action, state = policy.predict(obs)
    assert action.dtype == np.float32 and action.shape == (3,)
    assert state is None
    np.testing.assert_allclose(action, expected / TWIST_SCALE, rtol=1e-6)


def test_twist_limits_keep_direction():
    policy = CascadePolicy("twist", scales=SCALES)
    obs = make_obs(error=(0.2, 0.15, 1.5), feedforward=(0.4, 0.0, 0.5))
    action, _ = policy.predict(obs)
    u, v = 0.4 + 8 * 0.2, 8 * 0.15  # 2.0 and 1.2 m/s: beyond the robot's speed
    norm = math.hypot(u, v)
    expected = np.array([u / norm, v / norm, 1.0])  # speed scaled to the limit, yaw clipped
    np.testing.assert_allclose(action, expected, atol=2e-6)
    assert math.hypot(action[0], action[1]) == pytest.approx(1.0, abs=1e-6)


def test_batch_equals_single():
    policy = CascadePolicy("twist", scales=SCALES)
    rng = np.random.default_rng(3)
    batch = rng.uniform(-1, 1, (5, OBS_DIM)).astype(np.float32)
    actions, _ = policy.predict(batch)
    assert actions.shape == (5, 3)
    for row, a in zip(batch, actions, strict=True):
        np.testing.assert_array_equal(policy.predict(row)[0], a)


def test_own_gains_are_used():
    policy = CascadePolicy("twist", scales=SCALES, gains=BaselineGains(k_p=4.0, k_p_heading=2.0))
    action, _ = policy.predict(make_obs(error=(0.01, 0.0, 0.1)))
    np.testing.assert_allclose(
        action * TWIST_SCALE, [0.04, 0.0, 0.2], atol=1e-6 * TWIST_SCALE.max()
    )


# --------------------------------------------------------------------------- wheel speeds
def test_wheel_speed_action_by_rec_lines():
    policy = CascadePolicy("wheel_speed", scales=SCALES)
    obs = make_obs(error=(0.01, 0.005, -0.02), feedforward=(0.2, -0.1, 0.3))
    twist = policy.twist_command(obs)
    np.testing.assert_allclose(
        twist,
        as_float32(obs[3:6]) * TWIST_SCALE + 8 * as_float32(obs[0:3]) * [0.25, 0.25, np.pi],
        atol=1e-9,
    )
    action, _ = policy.predict(obs)
    np.testing.assert_allclose(action, rec_wheel_speeds(*twist) / P.max_wheel_speed, atol=1e-6)


def test_wheel_speed_saturation_scales_all_wheels():
    policy = CascadePolicy("wheel_speed", scales=SCALES)
    obs = make_obs(feedforward=(0.9, 0.0, 6.0))  # wheel 3: 0.78 + 0.79 m/s > the 0.94 m/s limit
    twist = policy.twist_command(obs)
    q = rec_wheel_speeds(*twist) / P.max_wheel_speed
    assert np.max(np.abs(q)) > 1.0
    action, _ = policy.predict(obs)
    np.testing.assert_allclose(action, q / np.max(np.abs(q)), atol=1e-6)
    assert np.max(np.abs(action)) == pytest.approx(1.0)


# --------------------------------------------------------------------------- residual
def test_residual_is_zero():
    for dim in (3, 4):
        policy = CascadePolicy("residual", scales=SCALES, action_dim=dim)
        action, _ = policy.predict(make_obs(error=(0.1, 0.1, 0.1)))
        np.testing.assert_array_equal(action, np.zeros(dim, dtype=np.float32))
        actions, _ = policy.predict(np.stack([make_obs()] * 2))
        assert actions.shape == (2, dim)


def test_action_dim_checked():
    with pytest.raises(ValueError, match="action_dim"):
        CascadePolicy("twist", action_dim=4)
    with pytest.raises(ValueError, match="action must be one of"):
        CascadePolicy("force")


# --------------------------------------------------------------------------- voltage
def mode_to_wheel(modes):
    return rec_wheel_speeds(*modes)  # U = T (mode voltages), the same matrix


def test_voltage_firmware_by_hand():
    gains = BaselineGains(inner="firmware")
    policy = CascadePolicy("voltage", scales=SCALES, gains=gains, dt=0.02)
    obs = make_obs(
        error=(0.005, 0.0, 0.01), feedforward=(0.3, 0.0, 0.2), measured=(0.25, 0.01, 0.1)
    )
    twist = policy.twist_command(obs)
    measured = as_float32(obs[6:9]) * TWIST_SCALE
    # sampled loop x+ = E x + (1 - E) g v per mode, pole placed at exp(-h / T)
    h, g = 0.02, P.gamma / P.beta
    e_open = np.exp(-h / np.array([P.tau_translation, P.tau_translation, P.tau_rotation]))
    pole = math.exp(-h / 0.05)
    kp = (e_open - pole) / ((1 - e_open) * g)
    total = 0.9 * (1 - pole) / ((1 - e_open) * g)
    modes = kp * (twist - measured) + (total - kp) * twist
    action, state = policy.predict(obs)
    assert state is None and policy.state_size == 0
    np.testing.assert_allclose(action, mode_to_wheel(modes) / 24.0, rtol=1e-5, atol=1e-7)


def test_voltage_pid_integrates_in_state_and_resets():
    policy = CascadePolicy("voltage", scales=SCALES, dt=0.02)
    assert policy.state_size == 9
    obs = make_obs(error=(0.002, 0.0, 0.0), feedforward=(0.1, 0.0, 0.0), measured=(0.05, 0, 0))
    twist = policy.twist_command(obs)
    error = rec_wheel_speeds(*twist) - rec_wheel_speeds(*(as_float32(obs[6:9]) * TWIST_SCALE))
    # PI from DiscretePID.for_wheel_loop: kp = (beta/gamma) tau / T, ki = kp / tau
    kp = P.volts_per_speed * P.tau_translation / 0.05
    c_i = kp / P.tau_translation * 0.02 / 2  # bilinear (5.4): I += c_i (e + e_prev)
    a1, s1 = policy.predict(obs, state=None, episode_start=np.array([True]))
    np.testing.assert_allclose(a1 * 24.0, (kp + c_i) * error, rtol=1e-5, atol=1e-6)
    assert s1.shape == (9,)
    np.testing.assert_allclose(s1[0:3], c_i * error, rtol=1e-9)
    a2, s2 = policy.predict(obs, state=s1, episode_start=np.array([False]))
    np.testing.assert_allclose(a2 * 24.0, (kp + 3 * c_i) * error, rtol=1e-5, atol=1e-6)
    a3, _ = policy.predict(obs, state=s2, episode_start=np.array([True]))
    np.testing.assert_allclose(a3, a1)


def test_voltage_pid_saturates_without_windup():
    policy = CascadePolicy("voltage", scales=SCALES, dt=0.02)
    obs = make_obs(feedforward=(0.9, 0.0, 0.0))  # standing robot, fast set-point: saturates
    action, state = policy.predict(obs)
    assert np.max(np.abs(action)) == pytest.approx(1.0)
    for _ in range(20):
        action, frozen = policy.predict(obs, state=state)
        saturated = np.abs(action) >= 1.0
        np.testing.assert_array_equal(frozen[0:3][saturated], state[0:3][saturated])
        state = frozen


def test_voltage_pid_batch_state():
    policy = CascadePolicy("voltage", scales=SCALES, dt=0.02)
    rng = np.random.default_rng(0)
    batch = rng.uniform(-0.2, 0.2, (3, OBS_DIM)).astype(np.float32)
    a, s = policy.predict(batch)
    assert a.shape == (3, 3) and s.shape == (3, 9)
    _, s2 = policy.predict(batch, state=s, episode_start=np.array([False, True, False]))
    _, fresh = policy.predict(batch[1])
    np.testing.assert_allclose(s2[1], fresh)
    with pytest.raises(ValueError, match="state must have shape"):
        policy.predict(batch, state=np.zeros((2, 9)))


# --------------------------------------------------------------------------- with the env
def test_for_env_reads_config():
    env = gym.make("robotino_gym/PathFollowing-v0", action="residual", k_p=5.0, dt=0.01)
    policy = CascadePolicy.for_env(env)
    assert policy.action == "residual" and policy.action_dim == 4
    assert policy.gains.k_p == 5.0 and policy.dt == 0.01
    assert policy.scales == env.unwrapped.scales
    assert policy.observation_dim == env.observation_space.shape[0]
    with pytest.raises(ValueError, match="components"):
        policy.predict(np.zeros(policy.observation_dim + 1, dtype=np.float32))


def test_matches_cascade_on_env_observations():
    """The env's own residual cascade (zero residual) and the twist policy drive the same."""
    a = gym.make("robotino_gym/SplineTracking-v0", tasks="examples", action="residual")
    b = gym.make("robotino_gym/SplineTracking-v0", tasks="examples", action="twist")
    pa, pb = CascadePolicy.for_env(a), CascadePolicy.for_env(b)
    oa, _ = a.reset(seed=2, options={"track": 2})
    ob, _ = b.reset(seed=2, options={"track": 2})
    for _ in range(300):
        oa, _, ta, ua, ia = a.step(pa.predict(oa)[0])
        ob, _, tb, ub, ib = b.step(pb.predict(ob)[0])
        np.testing.assert_allclose(ia["pose"], ib["pose"], atol=1e-5)
        if ta or ua or tb or ub:
            break


def run_episode(env, policy, track):
    obs, _ = env.reset(seed=0, options={"track": track})
    state, start = None, True
    while True:
        action, state = policy.predict(obs, state, np.array([start]))
        start = False
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return info


@pytest.mark.parametrize("inner", ["pid", "firmware"])
def test_voltage_policy_drives_motor_plant_to_success(inner):
    env = gym.make(
        "robotino_gym/SplineTracking-v0", tasks="examples", plant="motor", action="voltage"
    )
    policy = CascadePolicy.for_env(env, BaselineGains(inner=inner))
    info = run_episode(env, policy, "around_m9")
    m = info["episode_metrics"]
    assert info["is_success"], m
    assert m["max_path_error_mm"] < 20.0 and m["goal_error_mm"] < 1.04, m


@pytest.mark.parametrize("env_id", robotino_gym.ENV_IDS)
@pytest.mark.parametrize(
    ("plant", "action"),
    [("first_order", "twist"), ("first_order", "wheel_speed"), ("first_order", "residual")],
)
def test_every_mode_succeeds(env_id, plant, action):
    env = gym.make(env_id, tasks="examples", plant=plant, action=action)
    info = run_episode(env, CascadePolicy.for_env(env), "lane_change")
    assert info["is_success"], info["episode_metrics"]


def test_sb3_evaluate_policy_accepts_it():
    evaluation = pytest.importorskip("stable_baselines3.common.evaluation")
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env(
        "robotino_gym/SplineTracking-v0",
        n_envs=2,
        env_kwargs={"tasks": "examples", "plant": "motor", "action": "voltage"},
    )
    policy = CascadePolicy.for_env(venv)
    assert policy.action == "voltage"
    mean, _ = evaluation.evaluate_policy(policy, venv, n_eval_episodes=2, warn=False)
    assert np.isfinite(mean)
    venv.close()
