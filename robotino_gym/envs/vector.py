"""Native batch environments: ``N`` robots stepped together with NumPy.

``gym.make_vec("robotino_gym/SplineTracking-v1", num_envs=N)`` returns
:class:`SplineTrackingVectorEnv` (the ids' ``vector_entry_point``; ``vectorization_mode="sync"``
or ``"async"`` still give Gymnasium's generic wrappers around the single env). Both run
:class:`~robotino_gym.envs.batch.BatchCore`, the same code as the single environment.

Autoreset: ``metadata["autoreset_mode"]`` is ``AutoresetMode.SAME_STEP``: a sub-environment whose
episode ends in a step is reset in that same step; the returned observation is the new
episode's first, and ``infos["final_obs"]`` / ``infos["final_info"]`` (masks
``infos["_final_obs"]``, ``infos["_final_info"]``) hold the last observation and the finished
episode's ``is_success`` and ``episode_metrics``.

Seeding: ``reset(seed=s)`` gives sub-env ``i`` the generator ``default_rng(s + i)``, like
``SyncVectorEnv``; sub-env ``i`` then produces exactly the rollout of a single env reset with
``seed=s + i`` (``task_pool=0``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from robotino_gym.envs import core
from robotino_gym.envs.batch import BatchCore
from robotino_gym.envs.config import EnvConfig

#: Task pool used by default for batches larger than this (see ``task_pool``).
POOL_THRESHOLD = 16
DEFAULT_TASK_POOL = 256


class RobotinoVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` Robotino environments in one NumPy batch.

    Parameters
    ----------
    num_envs:
        Number of robots.
    task_pool:
        ``0``: every reset draws a fresh task from the sub-env's generator (exactly the single
        env's behaviour, but a planned LLSF task costs about 2 ms of Python per reset).
        ``P > 0``: ``P`` tasks are drawn once at the first reset and resets pick among them.
        ``None`` (default): 0 up to 16 envs, else 256.
    config, **kwargs:
        The environment configuration, as for the single env (``render_mode`` is not
        supported).
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 - typed as gymnasium declares it, per instance
        "autoreset_mode": AutoresetMode.SAME_STEP,
        "render_modes": [],
    }
    kind: ClassVar[str] = "tracking"

    def __init__(
        self,
        num_envs: int = 1,
        task_pool: int | None = None,
        config: EnvConfig | None = None,
        **kwargs: Any,
    ) -> None:
        if config is not None and kwargs:
            config = config.replace(**kwargs)
        elif config is None:
            config = EnvConfig.from_kwargs(**kwargs)
        if config.render_mode is not None:
            raise ValueError(
                "render_mode is not supported by the batch env; render a single env instead"
            )
        if task_pool is None:
            task_pool = 0 if num_envs <= POOL_THRESHOLD else DEFAULT_TASK_POOL
        self.config = config
        self.core = BatchCore(config, self.kind, num_envs, task_pool=task_pool)
        self.num_envs = num_envs
        self.single_action_space = spaces.Box(-1.0, 1.0, (self.core.action_dim,), np.float32)
        self.single_observation_space = spaces.Box(
            -core.OBS_BOUND, core.OBS_BOUND, (self.core.obs_dim,), np.float32
        )
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.render_mode = None
        self._started = False

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset all sub-envs (or those of ``options["reset_mask"]``).

        Options: ``reset_mask`` (bool array), ``track`` (name or index of a track source).
        """
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"options must be a mapping (dict) or None, got {options!r}")
        options = dict(options or {})
        unknown = sorted(set(options) - {"reset_mask", "track"})
        if unknown:
            raise ValueError(f"unknown reset options {unknown}; allowed: ['reset_mask', 'track']")
        n = self.num_envs
        if seed is not None:
            seeds = _seeds(seed, n)
            self.core.seed(seeds)
            self._np_random_seed = seeds[0]
        elif not self._started:
            self.core.seed([None] * n)
        mask = np.asarray(options.get("reset_mask", np.ones(n, dtype=bool)), dtype=bool)
        if mask.shape != (n,):
            raise ValueError(f"reset_mask must have shape ({n},), got {mask.shape}")
        if not self._started and not mask.all():
            raise ValueError(
                "reset_mask: the first reset must reset every sub-env (all True), got "
                f"{mask.tolist()}"
            )
        self.core.reset(mask, track=options.get("track"))
        self._started = True
        return self.core.observe(), self._infos()

    def step(
        self, actions: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], NDArray[np.float64], NDArray, NDArray, dict[str, Any]]:
        if not self._started:
            raise gym.error.ResetNeeded("call reset() before step()")
        obs, reward, terminated, truncated = self.core.step(np.asarray(actions))
        infos = self._infos()
        done = terminated | truncated
        if np.any(done):
            final_obs = np.empty(self.num_envs, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = obs[i]
            metrics = self.core.episode_metrics()
            final_info: dict[str, Any] = {
                "is_success": ~np.isnan(self.core.arrival_time),
                "_is_success": done.copy(),
                "episode_metrics": {**metrics, **{f"_{k}": done.copy() for k in metrics}},
                "_episode_metrics": done.copy(),
            }
            infos["final_obs"], infos["_final_obs"] = final_obs, done.copy()
            infos["final_info"], infos["_final_info"] = final_info, done.copy()
            self.core.reset(done)
            obs = obs.copy()
            obs[done] = self.core.observe(done)
        return obs, reward, terminated, truncated, infos

    def _infos(self) -> dict[str, Any]:
        c = self.core
        every = np.ones(self.num_envs, dtype=bool)
        pose = c.pose
        diff = c.ref_pose[:, :2] - pose[:, :2]
        values = {
            "tracking_error": np.hypot(diff[:, 0], diff[:, 1]),
            "path_deviation": c.path_deviation.copy(),
            "collision": c.collision.copy(),
            "is_success": ~np.isnan(c.arrival_time),
        }
        infos: dict[str, Any] = {}
        for k, v in values.items():
            infos[k] = v
            infos[f"_{k}"] = every
        return infos


def _seeds(seed: Any, n: int) -> list[int | None]:
    """Per-sub-env seeds from an int (``seed + i``) or a list of ``n`` ints or ``None``."""

    def valid(s: Any) -> bool:
        return isinstance(s, int) and not isinstance(s, bool) and s >= 0  # as Gymnasium

    if valid(seed):
        return [int(seed) + i for i in range(n)]
    if (
        isinstance(seed, (list, tuple))
        and len(seed) == n
        and all(s is None or valid(s) for s in seed)
    ):
        return [None if s is None else int(s) for s in seed]
    raise ValueError(
        f"seed must be a non-negative Python int or a list of {n} of them (or None), got {seed!r}"
    )


class SplineTrackingVectorEnv(RobotinoVectorEnv):
    """Batch version of :class:`~robotino_gym.envs.SplineTrackingEnv`."""

    kind: ClassVar[str] = "tracking"


class PathFollowingVectorEnv(RobotinoVectorEnv):
    """Batch version of :class:`~robotino_gym.envs.PathFollowingEnv`."""

    kind: ClassVar[str] = "path"
