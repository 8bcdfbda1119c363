"""Spline paths, velocity profiles and reference trajectories (thesis chapter 3, SPEC 6)."""

from robotino_gym.trajectory.profiles import (
    CurvatureLimitedProfile,
    RampProfile,
    SinoidProfile,
    TimeOptimalProfile,
    VelocityProfile,
    time_optimal_profile,
)
from robotino_gym.trajectory.reference import ReferenceTrajectory, TrajectorySample
from robotino_gym.trajectory.spline import SplinePath

__all__ = [
    "CurvatureLimitedProfile",
    "RampProfile",
    "ReferenceTrajectory",
    "SinoidProfile",
    "SplinePath",
    "TimeOptimalProfile",
    "TrajectorySample",
    "VelocityProfile",
    "time_optimal_profile",
]
