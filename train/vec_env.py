"""The environments of a training run: single envs for SB3's VecEnvs, or the native batch env."""

from __future__ import annotations

import functools
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecMonitor

import robotino_gym  # noqa: F401  (registers the env ids, also in SubprocVecEnv workers)
from robotino_gym.envs.sb3 import make_sb3_vec_env


def make_env(env_id: str, **kwargs: Any) -> gym.Env:
    """``gym.make``; a module-level function, so SubprocVecEnv workers import this module (and
    with it ``robotino_gym``, which registers the ids)."""
    return gym.make(env_id, **kwargs)


def make_vec(
    env_id: str,
    env_kwargs: Mapping[str, Any],
    n_envs: int,
    seed: int,
    vec_env: str = "dummy",
    monitor_dir: Path | None = None,
    append_monitor: bool = False,
    task_pool: int | None = None,
) -> VecEnv:
    """The training VecEnv, Monitor-wrapped; worker ``i`` is seeded ``seed + i``.

    ``vec_env``: ``"dummy"`` and ``"subproc"`` use ``make_vec_env`` over single envs;
    ``"native"`` steps all robots as one batch (:mod:`robotino_gym.envs.sb3`, the same
    episodes as single envs with the same seeds, several times faster per step).
    """
    if vec_env == "native":
        env = make_sb3_vec_env(env_id, n_envs, seed=seed, task_pool=task_pool, **env_kwargs)
        filename = None
        if monitor_dir is not None:
            monitor_dir.mkdir(parents=True, exist_ok=True)
            # one file per session: VecMonitor cannot append
            filename = str(monitor_dir / f"native_{len(list(monitor_dir.glob('native_*')))}")
        return VecMonitor(env, filename=filename)
    return make_vec_env(
        functools.partial(make_env, env_id),
        n_envs=n_envs,
        seed=seed,
        env_kwargs=dict(env_kwargs),
        monitor_dir=None if monitor_dir is None else str(monitor_dir),
        monitor_kwargs={"override_existing": not append_monitor},
        vec_env_cls=SubprocVecEnv if vec_env == "subproc" else DummyVecEnv,
    )
