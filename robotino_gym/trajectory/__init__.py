"""Spline paths, velocity profiles and reference trajectories (thesis chapter 3, SPEC 6)."""

from robotino_gym.trajectory.profiles import (
    CurvatureLimitedProfile,
    RampProfile,
    SinoidProfile,
    VelocityProfile,
)
from robotino_gym.trajectory.reference import ReferenceTrajectory, TrajectorySample
from robotino_gym.trajectory.spline import SplinePath

__all__ = [
    "CurvatureLimitedProfile",
    "RampProfile",
    "ReferenceTrajectory",
    "SinoidProfile",
    "SplinePath",
    "TrajectorySample",
    "VelocityProfile",
]
