"""Gymnasium environments of robotino_gym."""

from robotino_gym.envs.config import Disturbances, EnvConfig
from robotino_gym.envs.robotino_env import PathFollowingEnv, RobotinoEnv, SplineTrackingEnv

__all__ = ["Disturbances", "EnvConfig", "PathFollowingEnv", "RobotinoEnv", "SplineTrackingEnv"]
