"""Stable-Baselines3 adapter for the native batch environments (``train`` extra).

:func:`make_sb3_vec_env` returns an SB3 ``VecEnv`` that steps all robots as one batch, with
SB3's conventions: automatic reset on ``done``, ``infos[i]["terminal_observation"]`` and
``infos[i]["TimeLimit.truncated"]``, plus ``is_success`` and ``episode_metrics`` on the final step
of an episode. Wrap it in ``VecMonitor`` for episode returns and ``VecNormalize`` as usual.

``seed`` is SB3's own ``VecEnv.seed``: ``seed(s)`` returns ``[s, s + 1, ...]`` and the next
``reset()`` (that one only) seeds sub-env ``i`` with ``s + i``; ``seed(None)`` does the same with
an ``s`` that SB3 draws from NumPy's global generator. ``set_options`` too acts at the next
``reset()`` only, as in SB3's ``DummyVecEnv``; the options (``track``) must be the same for every
sub-env, since the batch resets its robots in one call, and ``track`` needs ``task_pool=0`` (the
default up to 16 envs). ``reset_infos`` holds each sub-env's ``info`` (the single env's keys) of
the last ``reset()``; unlike ``DummyVecEnv`` it is not refreshed at the automatic resets, which
would cost more than the step.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from robotino_gym import ENV_IDS, VERSION_KWARGS
from robotino_gym._optional import require
from robotino_gym.envs.vector import PathFollowingVectorEnv, SplineTrackingVectorEnv

_VECTOR_ENVS = {"SplineTracking": SplineTrackingVectorEnv, "PathFollowing": PathFollowingVectorEnv}


def _differ(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two sub-envs' reset options differ (values compared as arrays, so that array
    options compare by value)."""
    return a.keys() != b.keys() or any(
        not np.array_equal(np.asarray(a[k], dtype=object), np.asarray(b[k], dtype=object))
        for k in a
    )


def make_sb3_vec_env(env_id: str, num_envs: int, seed: int | None = None, **kwargs: Any):
    """An SB3 ``VecEnv`` over the native batch env of ``env_id`` (with or without the
    ``robotino_gym/`` prefix); ``kwargs`` are env config fields and ``task_pool``. A ``seed``
    seeds the first ``reset()`` as ``seed(seed)`` would."""
    short = [i.split("/")[-1] for i in ENV_IDS]
    name = env_id.split("/")[-1]
    if name not in short:
        raise ValueError(f"env_id must be one of {short}, got {env_id!r}")
    task, version = name.split("-")
    kwargs = {**VERSION_KWARGS[version], **kwargs}
    vec_env_cls: Any = require("stable_baselines3.common.vec_env").VecEnv

    class RobotinoSB3VecEnv(vec_env_cls):
        """SB3 view of a :class:`~robotino_gym.envs.vector.RobotinoVectorEnv`."""

        def __init__(self, env):
            self.env = env
            super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
            self._actions = None
            if seed is not None:
                self.seed(seed)

        def reset(self):
            options = self._options
            if any(_differ(o, options[0]) for o in options[1:]):
                raise ValueError(
                    "set_options: the batch env resets every sub-env with the same options, "
                    f"got {options}"
                )
            seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
            obs, _ = self.env.reset(seed=seeds, options=options[0] or None)
            self._reset_seeds()
            self._reset_options()
            self.reset_infos = [self.env.sub_env(i).info() for i in range(self.num_envs)]
            return obs

        def step_async(self, actions):
            self._actions = np.asarray(actions)

        def step_wait(self):
            obs, reward, terminated, truncated = self.env.advance(self._actions)
            obs, ended = self.env.autoreset(obs, terminated, truncated)
            infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
            if ended is not None:
                for j, i in enumerate(ended.indices.tolist()):
                    infos[i] = {
                        "terminal_observation": ended.obs[j],
                        "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                        "is_success": bool(ended.success[i]),
                        "episode_metrics": {k: float(v[i]) for k, v in ended.metrics.items()},
                    }
            return obs, reward.astype(np.float32), terminated | truncated, infos

        def close(self):
            self.env.close()

        def get_attr(self, attr_name, indices=None):
            """The attribute of each sub-env (:class:`~robotino_gym.envs.vector.SubEnv`)."""
            return [getattr(self.env.sub_env(i), attr_name) for i in self._get_indices(indices)]

        def set_attr(self, attr_name, value, indices=None):
            """Set an attribute of the batch env, which its sub-envs share (all of them)."""
            setattr(self.env, attr_name, value)

        def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
            """Call the method on each sub-env (:class:`~robotino_gym.envs.vector.SubEnv`)."""
            return [
                getattr(self.env.sub_env(i), method_name)(*method_args, **method_kwargs)
                for i in self._get_indices(indices)
            ]

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(self._get_indices(indices))

    return RobotinoSB3VecEnv(_VECTOR_ENVS[task](num_envs=num_envs, **kwargs))
