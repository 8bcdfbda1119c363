"""robotino_gym: the Festo Robotino's trajectory-tracking problem as Gymnasium environments.

Importing the package registers the environments (idempotently):

* ``robotino_gym/SplineTracking-v0``: follow a time-parametrised spline reference.
* ``robotino_gym/PathFollowing-v0``: follow the spline path with free timing.
"""

from __future__ import annotations

import gymnasium as gym

__version__ = "0.1.0"

ENV_IDS = ("robotino_gym/SplineTracking-v0", "robotino_gym/PathFollowing-v0")


def _register() -> None:
    entry = {
        "robotino_gym/SplineTracking-v0": "SplineTracking",
        "robotino_gym/PathFollowing-v0": "PathFollowing",
    }
    for env_id, name in entry.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point=f"robotino_gym.envs.robotino_env:{name}Env",
            vector_entry_point=f"robotino_gym.envs.vector:{name}VectorEnv",
        )


_register()

__all__ = ["ENV_IDS", "__version__"]
