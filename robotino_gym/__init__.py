"""robotino_gym: the Festo Robotino's trajectory-tracking problem as Gymnasium environments.

Importing the package registers the environments (idempotently):

* ``robotino_gym/SplineTracking-v1``: follow a time-parametrised spline reference.
* ``robotino_gym/PathFollowing-v1``: follow the spline path with free timing.

The v0 ids are the same tasks with the earlier cost reward (``reward="cost"``), kept so that
agents trained on them run unchanged.
"""

from __future__ import annotations

import gymnasium as gym

__version__ = "0.1.0"

ENV_IDS = (
    "robotino_gym/SplineTracking-v1",
    "robotino_gym/PathFollowing-v1",
    "robotino_gym/SplineTracking-v0",
    "robotino_gym/PathFollowing-v0",
)
#: Config fields that each env version fixes (its defaults; a keyword of ``gym.make`` wins).
VERSION_KWARGS: dict[str, dict[str, str]] = {"v0": {"reward": "cost"}, "v1": {}}


def _register() -> None:
    for env_id in ENV_IDS:
        if env_id in gym.registry:
            continue
        name, version = env_id.split("/")[1].split("-")
        gym.register(
            id=env_id,
            entry_point=f"robotino_gym.envs.robotino_env:{name}Env",
            vector_entry_point=f"robotino_gym.envs.vector:{name}VectorEnv",
            kwargs=dict(VERSION_KWARGS[version]),
        )


_register()

__all__ = ["ENV_IDS", "__version__"]
