"""The observation history (``EnvConfig.history``): stacking, reset fill, batch equivalence."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import robotino_gym
from robotino_gym.envs import EnvConfig
from robotino_gym.envs.core import OBS_BOUND

IDS = robotino_gym.ENV_IDS
V1 = [i for i in IDS if i.endswith("-v1")]


def frames(obs: np.ndarray, history: int) -> np.ndarray:
    """``(..., history + 1, base)``: the frames of stacked observations, most recent first."""
    return obs.reshape(*obs.shape[:-1], history + 1, -1)


def expected(plain: list[np.ndarray], history: int) -> np.ndarray:
    """The stacked frames after ``plain`` (the episode's observations so far, history 0):
    the newest first, the episode's first repeated where the episode is shorter."""
    return np.stack([plain[max(len(plain) - 1 - j, 0)] for j in range(history + 1)])


@pytest.mark.parametrize("env_id", V1)
@pytest.mark.parametrize("history", [0, 1, 4])
def test_length_and_bounds(env_id, history):
    plain = gym.make(env_id, tasks="examples")
    env = gym.make(env_id, tasks="examples", history=history)
    base = plain.observation_space.shape[0]
    assert env.observation_space.shape == ((history + 1) * base,)
    assert np.all(env.observation_space.low == -OBS_BOUND)
    assert np.all(env.observation_space.high == OBS_BOUND)
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape and obs.dtype == np.float32


@pytest.mark.parametrize("env_id", V1)
def test_stacked_frames_are_the_earlier_observations(env_id):
    """After reset the past slots repeat the reset observation; each step shifts them by one,
    through a second (unseeded) reset as well."""
    history = 3
    kwargs = {"tasks": "examples", "disturbances": "realistic", "action": "residual"}
    plain = gym.make(env_id, **kwargs).unwrapped
    env = gym.make(env_id, history=history, **kwargs).unwrapped
    rng = np.random.default_rng(0)
    for seed in (5, None):
        obs_p, _ = plain.reset(seed=seed)
        obs, _ = env.reset(seed=seed)
        seen = [obs_p]
        np.testing.assert_array_equal(frames(obs, history), np.tile(obs_p, (history + 1, 1)))
        for _ in range(6):
            a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
            obs_p, r_p, *_ = plain.step(a)
            obs, r, *_ = env.step(a)
            seen.append(obs_p)
            assert r == r_p
            np.testing.assert_array_equal(frames(obs, history), expected(seen, history))
        # observing again does not move the history on
        np.testing.assert_array_equal(env.core.observe()[0], obs)
        np.testing.assert_array_equal(env.core.observe()[0], obs)


@pytest.mark.parametrize("env_id", V1)
def test_sub_env_with_history_equals_single_env(env_id):
    """Robot i of a batch equals a single env seeded with seed + i, through autoresets."""
    n, seed, steps, history = 3, 7, 80, 2
    kwargs = {"tasks": "examples", "max_deviation": 0.03, "history": history}
    batch = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    singles = [gym.make(env_id, **kwargs).unwrapped for _ in range(n)]
    obs_b, _ = batch.reset(seed=seed)
    obs_s = [env.reset(seed=seed + i)[0] for i, env in enumerate(singles)]
    np.testing.assert_array_equal(obs_b, np.stack(obs_s))
    rng = np.random.default_rng(1)
    ended = 0
    for _ in range(steps):
        actions = rng.uniform(-1, 1, batch.action_space.shape).astype(np.float32)
        obs_b, rew_b, term_b, trunc_b, info_b = batch.step(actions)
        for i, env in enumerate(singles):
            o, r, te, tr, _ = env.step(actions[i])
            assert te == term_b[i] and tr == trunc_b[i]
            assert r == rew_b[i]  # bit for bit
            if te or tr:
                ended += 1
                np.testing.assert_array_equal(info_b["final_obs"][i], o)
                o, _ = env.reset()
                # the new episode's history is its first observation, repeated
                first = frames(o, history)[0]
                np.testing.assert_array_equal(frames(o, history), np.tile(first, (3, 1)))
            np.testing.assert_array_equal(obs_b[i], o)
    assert ended >= 2


def test_sb3_autoreset_fills_the_history_of_the_reset_robot():
    pytest.importorskip("stable_baselines3")
    from robotino_gym.envs.sb3 import make_sb3_vec_env

    history, n = 3, 4
    venv = make_sb3_vec_env(V1[0], n, seed=0, tasks="examples", max_deviation=0.02, history=history)
    assert venv.observation_space.shape[0] % (history + 1) == 0
    prev = frames(venv.reset(), history)
    reset_seen = 0
    for _ in range(200):
        venv.step_async(np.ones((n, 3), dtype=np.float32))
        obs, _rew, done, infos = venv.step_wait()
        now = frames(obs, history)
        for i in range(n):
            if done[i]:
                reset_seen += 1
                # the finished episode's last observation still carries its past
                final = frames(infos[i]["terminal_observation"], history)
                np.testing.assert_array_equal(final[1:], prev[i, :-1])
                # the new episode's past slots hold its first observation
                np.testing.assert_array_equal(now[i], np.tile(now[i, 0], (history + 1, 1)))
                np.testing.assert_array_equal(obs[i], venv.env.core.observe()[i])
            else:
                np.testing.assert_array_equal(now[i, 1:], prev[i, :-1])
        prev = now
    assert reset_seen >= 2


@pytest.mark.parametrize("env_id", V1)
def test_gymnasium_checker_with_history(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id, tasks="examples", history=4)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("action", ["twist", "wheel_speed"])
def test_baseline_acts_alike_with_and_without_history(action):
    """The cascade baseline reads the current frame only, so a history changes nothing."""
    from baselines.policy import CascadePolicy

    kwargs = {"tasks": "examples", "disturbances": "realistic", "action": action}
    envs = [gym.make(V1[0], history=h, **kwargs) for h in (0, 3)]
    policies = [CascadePolicy.for_env(env) for env in envs]
    assert policies[1].observation_dim == 4 * policies[0].observation_dim
    obs = [env.reset(seed=2)[0] for env in envs]
    for _ in range(150):
        actions = [p.predict(o)[0] for p, o in zip(policies, obs, strict=True)]
        np.testing.assert_array_equal(actions[0], actions[1])
        steps = [env.step(a) for env, a in zip(envs, actions, strict=True)]
        obs = [s[0] for s in steps]
        if steps[0][2] or steps[0][3]:
            break


def test_model_trained_with_history_is_refused_elsewhere():
    from baselines.saved_model import check_training_settings

    env = gym.make(V1[0], tasks="examples")
    with pytest.raises(ValueError, match="history=3"):
        check_training_settings("model.zip", env, {"history": 3})
    same = gym.make(V1[0], tasks="examples", history=3)
    check_training_settings("model.zip", same, {"history": 3})


@pytest.mark.parametrize("bad", [-1, 17, 2.0, True, "3", None])
def test_bad_history_is_refused(bad):
    with pytest.raises(ValueError, match=r"history must be an int in \[0, 16\]"):
        EnvConfig(history=bad)
    with pytest.raises(ValueError, match="history"):
        gym.make(V1[0], history=bad)
