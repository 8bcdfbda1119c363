"""Native batch environments: ``N`` robots stepped together by one compiled call.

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
``seed=s + i`` (``task_pool=0``). With ``options={"reset_mask": m}`` only the sub-envs being
reset take their seed; the others keep their generators, as in ``SyncVectorEnv``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from robotino_gym.envs import core
from robotino_gym.envs.batch import BatchCore
from robotino_gym.envs.config import EnvConfig
from robotino_gym.envs.tasks import Episode
from robotino_gym.metrics import METRIC_UNITS

#: The masks' keys of ``final_info["episode_metrics"]``.
_METRIC_MASKS = tuple(f"_{k}" for k in METRIC_UNITS)

#: Task pool used by default for batches larger than this (see ``task_pool``).
POOL_THRESHOLD = 16
DEFAULT_TASK_POOL = 256


class RobotinoVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` Robotino environments stepped as one batch (one compiled call per step).

    Spaces, reward, episode end and configuration are the single env's (its class docstring);
    the spaces are batched: ``observation_space`` ``(num_envs, obs_dim)`` float32,
    ``action_space`` ``(num_envs, n)`` float32.

    ``step`` resets the sub-envs whose episode ended in that same step
    (``metadata["autoreset_mode"]`` ``SAME_STEP``): the returned observation is then the new
    episode's first, and ``infos["final_obs"]`` and ``infos["final_info"]`` (with the ``is_success``
    and ``episode_metrics`` of the ended episodes) hold what ended, masked by ``_final_obs`` and
    ``_final_info``. Every step's ``infos`` carries ``tracking_error``, ``path_deviation``,
    ``collision`` and ``is_success`` for every sub-env (each with its all-true ``_`` mask), the
    single env's scalar keys that are cheap to batch; :meth:`sub_env` gives one robot's full
    single-env ``info``, episode and metrics.

    Parameters
    ----------
    num_envs:
        Number of robots.
    task_pool:
        ``0``: every reset draws a fresh task from the sub-env's generator (exactly the single
        env's behaviour, but a planned LLSF task costs about 1 ms per reset).
        ``P > 0``: ``P`` tasks are drawn once at the first reset and resets pick among them, so
        sub-env ``i`` no longer equals a single env seeded ``seed + i``.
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
        # the masks of the infos every sub-env has: one read-only array, shared by every step
        self._every = np.ones(num_envs, dtype=bool)
        self._every.flags.writeable = False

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
        mask = np.asarray(options.get("reset_mask", np.ones(n, dtype=bool)), dtype=bool)
        if mask.shape != (n,):
            raise ValueError(f"reset_mask must have shape ({n},), got {mask.shape}")
        if not self._started and not mask.all():
            raise ValueError(
                "reset_mask: the first reset must reset every sub-env (all True), got "
                f"{mask.tolist()}"
            )
        if seed is not None:
            # as SyncVectorEnv: only the sub-envs being reset take their seed
            seeds = _seeds(seed, n)
            self.core.seed(seeds, np.flatnonzero(mask))
            self._np_random_seed = seeds[0]
        elif not self._started:
            self.core.seed([None] * n)
        self.core.reset(mask, track=options.get("track"))
        self._started = True
        return self.core.observe(), self._infos()

    def step(
        self, actions: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], NDArray[np.float64], NDArray, NDArray, dict[str, Any]]:
        """Step every sub-env with its row of ``actions`` ``(num_envs, n)`` in [-1, 1] and reset
        those whose episode ended (same step; see the class docstring):
        ``(obs, reward, terminated, truncated, infos)``, each batched over the sub-envs."""
        obs, reward, terminated, truncated = self.advance(actions)
        infos = self._infos()  # of the step's last state, before any reset
        obs, ended = self.autoreset(obs, terminated, truncated)
        if ended is not None:
            # the ended mask, read-only, for every key's mask (a key's mask says which sub-envs
            # its array holds a value for)
            done = ended.mask
            done.flags.writeable = False
            final_obs = np.empty(self.num_envs, dtype=object)
            final_obs[ended.indices] = list(ended.obs)  # a view of each row, one per slot
            final_info: dict[str, Any] = {
                "is_success": ended.success,
                "_is_success": done,
                "episode_metrics": {**ended.metrics, **dict.fromkeys(_METRIC_MASKS, done)},
                "_episode_metrics": done,
            }
            infos["final_obs"], infos["_final_obs"] = final_obs, done
            infos["final_info"], infos["_final_info"] = final_info, done
        return obs, reward, terminated, truncated, infos

    def advance(self, actions: NDArray) -> tuple[NDArray[np.float32], NDArray, NDArray, NDArray]:
        """Step every sub-env (validating ``actions`` once), without resetting any:
        ``(obs, reward, terminated, truncated)``. Follow it with :meth:`autoreset`."""
        if not self._started:
            raise gym.error.ResetNeeded("call reset() before step()")
        a = core.check_action(actions, (self.num_envs, self.core.action_dim))
        return self.core.step(a)

    def autoreset(
        self, obs: NDArray[np.float32], terminated: NDArray, truncated: NDArray
    ) -> tuple[NDArray[np.float32], EndedEpisodes | None]:
        """Reset the sub-envs whose episode ended in the step that returned ``obs``.

        The autoreset (same step) of both :meth:`step` and the SB3 adapter
        (:func:`robotino_gym.envs.sb3.make_sb3_vec_env`). Returns the observations with the new
        episodes' first where one ended, and the ended episodes' last observations and
        reports (``None`` if none ended). The rows of ``obs`` where an episode ended are
        overwritten and ``obs`` returned: pass an array nobody else holds, as :meth:`advance`
        returns it.
        """
        done = terminated | truncated
        indices = np.flatnonzero(done)
        if not indices.size:
            return obs, None
        last, success = obs[indices], self.core.status()["success"]
        metrics = self.core.restart(indices, obs)
        return obs, EndedEpisodes(done, indices, last, success, metrics)

    def sub_env(self, index: int) -> SubEnv:
        """Sub-env ``index`` seen on its own (what SB3's ``get_attr`` and ``env_method`` reach)."""
        if not (isinstance(index, (int, np.integer)) and 0 <= index < self.num_envs):
            raise ValueError(f"index must be an int in [0, {self.num_envs}), got {index!r}")
        return SubEnv(self, int(index))

    def _infos(self) -> dict[str, Any]:
        status = self.core.status()
        every = self._every
        return {
            "tracking_error": status["tracking_error"],
            "_tracking_error": every,
            "path_deviation": status["path_deviation"],
            "_path_deviation": every,
            "collision": status["collision"],
            "_collision": every,
            "is_success": status["success"],
            "_is_success": every,
        }


class EndedEpisodes(NamedTuple):
    """The episodes that ended in a step, before their sub-envs were reset."""

    mask: NDArray[np.bool_]
    """``(N,)``: the sub-envs whose episode ended."""
    indices: NDArray[np.intp]
    """``(M,)``: the same sub-envs' indices, ascending."""
    obs: NDArray[np.float32]
    """``(M, obs_dim)``: their episodes' last observations, in the order of ``indices``."""
    success: NDArray[np.bool_]
    """``(N,)``: whether the episode succeeded (meaningful where ``mask``)."""
    metrics: dict[str, NDArray[np.float64]]
    """Episode metrics, each ``(N,)`` (meaningful where ``mask``)."""


class SubEnv:
    """One robot of a :class:`RobotinoVectorEnv`, seen on its own.

    Attributes of the batch env that every robot shares (``config``, ``params``, ``scales``,
    the single spaces...) are read through; the per-robot ones are :attr:`episode`,
    :meth:`episode_metrics` and :meth:`info`. The batch env's methods are not reachable
    through a sub-env, since they act on every robot.
    """

    def __init__(self, env: RobotinoVectorEnv, index: int) -> None:
        self._env = env
        self.index = index

    @property
    def episode(self) -> Episode:
        """The robot's current episode."""
        core = self._env.core
        return core.tables.episodes[core.rows[self.index]]

    def episode_metrics(self) -> dict[str, float]:
        """The robot's episode metrics so far (see :mod:`robotino_gym.metrics`)."""
        return {k: float(v[self.index]) for k, v in self._env.core.episode_metrics().items()}

    def info(self) -> dict[str, Any]:
        """The robot's ``info`` dict, as the single env reports it."""
        return self._env.core.info(self.index)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        value = getattr(self._env.core, name, None) if name in _CORE_SHARED else None
        if value is None:
            value = getattr(self._env, name)
        if callable(value):
            raise AttributeError(
                f"{name!r} is a method of the batch env (it acts on every robot), not of one "
                "sub-env; per sub-env: episode, episode_metrics, info"
            )
        return value


#: Shared attributes read from the batch core: the robots' common settings.
_CORE_SHARED = frozenset({"params", "scales", "tasks", "weights", "kind"})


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
    """Batch version of :class:`~robotino_gym.envs.SplineTrackingEnv` (the batch's conventions:
    :class:`RobotinoVectorEnv`)."""

    kind: ClassVar[str] = "tracking"


class PathFollowingVectorEnv(RobotinoVectorEnv):
    """Batch version of :class:`~robotino_gym.envs.PathFollowingEnv` (the batch's conventions:
    :class:`RobotinoVectorEnv`)."""

    kind: ClassVar[str] = "path"
