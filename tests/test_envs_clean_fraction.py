"""Clean episodes (``EnvConfig.clean_fraction``): exactly undisturbed, drawn per robot."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import robotino_gym
from robotino_gym.envs import EnvConfig
from robotino_gym.envs.vector import SplineTrackingVectorEnv
from robotino_gym.model.kernels import plant_vector

IDS = robotino_gym.ENV_IDS
V1 = [i for i in IDS if i.endswith("-v1")]


def rollout(env: gym.Env, seed: int, steps: int) -> tuple[list, list, list]:
    """Observations, rewards and infos of one seeded episode under fixed random actions."""
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    observations, rewards, infos = [obs], [], [info]
    for _ in range(steps):
        action = rng.uniform(-0.3, 0.3, env.action_space.shape).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            break
    return observations, rewards, infos


@pytest.mark.parametrize("env_id", V1)
@pytest.mark.parametrize(
    "kwargs",
    [
        {"tasks": "examples"},
        {"tasks": "examples", "plant": "motor", "wheel_slip": False, "action": "residual"},
    ],
)
def test_all_clean_is_undisturbed(env_id, kwargs):
    clean = gym.make(env_id, disturbances="realistic", clean_fraction=1.0, **kwargs)
    plain = gym.make(env_id, disturbances="none", **kwargs)
    for seed in (0, 1):
        obs_c, rew_c, info_c = rollout(clean, seed, 150)
        obs_p, rew_p, _ = rollout(plain, seed, 150)
        assert len(obs_c) == len(obs_p)
        np.testing.assert_array_equal(np.stack(obs_c), np.stack(obs_p))
        np.testing.assert_array_equal(rew_c, rew_p)
        assert all(info["clean"] for info in info_c)


def test_all_clean_batch_is_undisturbed():
    n, steps = 4, 150
    clean = SplineTrackingVectorEnv(
        num_envs=n, tasks="examples", disturbances="realistic", clean_fraction=1.0
    )
    plain = SplineTrackingVectorEnv(num_envs=n, tasks="examples")
    obs_c, _ = clean.reset(seed=5)
    obs_p, _ = plain.reset(seed=5)
    np.testing.assert_array_equal(obs_c, obs_p)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        actions = rng.uniform(-0.3, 0.3, clean.action_space.shape).astype(np.float32)
        obs_c, rew_c, term_c, trunc_c, _ = clean.step(actions)
        obs_p, rew_p, term_p, trunc_p, _ = plain.step(actions)
        np.testing.assert_array_equal(rew_c, rew_p)
        np.testing.assert_array_equal(term_c | trunc_c, term_p | trunc_p)
        if np.any(term_c | trunc_c):  # the next tasks are drawn after the clean draw
            break
        np.testing.assert_array_equal(obs_c, obs_p)


def test_zero_is_the_default():
    kwargs = {"num_envs": 3, "tasks": "examples", "disturbances": "realistic"}
    default = SplineTrackingVectorEnv(**kwargs)
    zero = SplineTrackingVectorEnv(clean_fraction=0.0, **kwargs)
    obs_d, _ = default.reset(seed=2)
    obs_z, _ = zero.reset(seed=2)
    np.testing.assert_array_equal(obs_d, obs_z)
    assert not default.core.clean.any()
    rng = np.random.default_rng(1)
    for _ in range(300):  # past the first episode ends (autoreset)
        actions = rng.uniform(-0.3, 0.3, default.action_space.shape).astype(np.float32)
        out_d = default.step(actions)
        out_z = zero.step(actions)
        for a, b in zip(out_d[:4], out_z[:4], strict=True):
            np.testing.assert_array_equal(a, b)


def test_half_clean_batch_mixes_per_robot():
    n = 64
    envs = SplineTrackingVectorEnv(
        num_envs=n,
        tasks="examples",
        disturbances="realistic",
        clean_fraction=0.5,
        action="residual",
    )
    envs.reset(seed=0)
    core = envs.core
    clean = core.clean.copy()
    assert clean.any() and not clean.all()
    assert 0.3 < clean.mean() < 0.7
    assert [core.info(i)["clean"] for i in range(n)] == clean.tolist()
    # clean robots: nominal plant (its plant vector), exact odometry scale
    nominal = plant_vector(core.nominal_plant)
    np.testing.assert_array_equal(
        core.plant_params[clean], np.broadcast_to(nominal, (clean.sum(), nominal.size))
    )
    assert np.all(np.any(core.plant_params[~clean] != nominal, axis=1))
    assert np.all(core.odo_scale[clean] == 1.0) and np.all(core.odo_scale[~clean] != 1.0)
    zero = np.zeros(envs.action_space.shape, dtype=np.float32)
    for _ in range(40):
        *_, term, trunc, _ = envs.step(zero)
        assert not np.any(term | trunc)
    np.testing.assert_array_equal(core.measured_pose[clean], core.pose[clean])
    np.testing.assert_array_equal(core.measured_twist[clean], core.state[clean][:, 3:6])
    assert np.all(np.any(core.measured_pose[~clean] != core.pose[~clean], axis=1))
    assert np.all(core.fix_count[clean] == 0) and np.all(core.fix_count[~clean] > 0)


def test_single_env_draws_clean_and_disturbed_episodes():
    env = gym.make(V1[0], tasks="examples", disturbances="realistic", clean_fraction=0.5)
    kinds = {env.reset(seed=seed)[1]["clean"] for seed in range(12)}
    assert kinds == {True, False}
    assert gym.make(V1[0], tasks="examples").reset(seed=0)[1]["clean"] is True
    realistic = gym.make(V1[0], tasks="examples", disturbances="realistic")
    assert realistic.reset(seed=0)[1]["clean"] is False


def test_without_disturbances_it_has_no_effect():
    a = gym.make(V1[0], tasks="examples", clean_fraction=0.5)
    b = gym.make(V1[0], tasks="examples")
    for seed in (0, 3):
        obs_a, rew_a, _ = rollout(a, seed, 60)
        obs_b, rew_b, _ = rollout(b, seed, 60)
        np.testing.assert_array_equal(np.stack(obs_a), np.stack(obs_b))
        np.testing.assert_array_equal(rew_a, rew_b)


@pytest.mark.parametrize("value", [-0.1, 1.5, float("nan"), float("inf"), True, "0.5", None])
def test_bad_values_refused(value):
    with pytest.raises(ValueError, match="clean_fraction"):
        EnvConfig(disturbances="realistic", clean_fraction=value)


def test_motor_with_wheel_slip_refused():
    with pytest.raises(ValueError, match="wheel_slip"):
        EnvConfig(plant="motor", disturbances="realistic", clean_fraction=0.5)
    with pytest.raises(ValueError, match="clean_fraction"):
        EnvConfig(plant="motor", wheel_slip=True, clean_fraction=0.1)
    EnvConfig(plant="motor", disturbances="realistic", wheel_slip=False, clean_fraction=0.5)
    EnvConfig(plant="motor", disturbances="realistic", clean_fraction=0.0)
    EnvConfig(plant="first_order", disturbances="realistic", clean_fraction=0.5)
