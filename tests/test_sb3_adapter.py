"""The SB3 adapter of the native batch env (:mod:`robotino_gym.envs.sb3`) against SB3's own
``VecEnv`` contract, with ``DummyVecEnv`` over single envs as the oracle."""

from __future__ import annotations

from collections.abc import Iterator

import gymnasium as gym
import numpy as np
import pytest

import robotino_gym

pytest.importorskip("stable_baselines3")
from stable_baselines3.common.vec_env import DummyVecEnv

from robotino_gym.envs.sb3 import make_sb3_vec_env

ENV_ID = robotino_gym.ENV_IDS[0]
#: Random LLSF tasks: every reset depends on its seed.
KWARGS = {"tasks": "llsf", "disturbances": "realistic"}
N = 3


@pytest.fixture
def global_numpy_seed() -> Iterator[None]:
    """NumPy's global generator (which SB3's ``seed(None)`` draws from) seeded, and restored
    afterwards."""
    state = np.random.get_state()  # noqa: NPY002 (SB3 draws from the legacy global generator)
    np.random.seed(1234)  # noqa: NPY002
    yield
    np.random.set_state(state)  # noqa: NPY002


def dummy() -> DummyVecEnv:
    return DummyVecEnv([lambda: gym.make(ENV_ID, **KWARGS) for _ in range(N)])


def test_seed_none_draws_a_seed_and_returns_seed_plus_i(global_numpy_seed: None) -> None:
    venv = make_sb3_vec_env(ENV_ID, num_envs=N, **KWARGS)
    seeds = venv.seed(None)
    assert all(type(s) is int for s in seeds)
    assert seeds == [seeds[0] + i for i in range(N)] and 0 <= seeds[0] < 2**32 - 1
    np.random.seed(1234)  # noqa: NPY002
    assert seeds == dummy().seed(None)  # the same draw as SB3's


def test_seed_none_seeds_the_next_reset_once(global_numpy_seed: None) -> None:
    venv = make_sb3_vec_env(ENV_ID, num_envs=N, **KWARGS)
    (s, *_) = venv.seed(None)
    first = venv.reset()
    again = make_sb3_vec_env(ENV_ID, num_envs=N, **KWARGS)
    assert again.seed(s) == [s + i for i in range(N)]
    np.testing.assert_array_equal(again.reset(), first)
    oracle = dummy()
    oracle.seed(s)
    np.testing.assert_array_equal(oracle.reset(), first)
    other = make_sb3_vec_env(ENV_ID, num_envs=N, **KWARGS)
    other.seed(s + N)
    assert not np.array_equal(other.reset(), first)  # the seed decides the reset

    second = venv.reset()  # not seeded again: the tasks go on from the seeded generators
    assert not np.array_equal(second, first)
    np.testing.assert_array_equal(again.reset(), second)
    np.testing.assert_array_equal(oracle.reset(), second)
