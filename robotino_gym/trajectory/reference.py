"""Reference trajectory: a path driven with a velocity profile (thesis 3.49-3.53, 4.8-4.10)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robotino_gym.trajectory.profiles import VelocityProfile, _positive
from robotino_gym.trajectory.spline import PathFrame, SplinePath

__all__ = ["ReferenceTrajectory", "TrajectorySample"]

_MAX_SAMPLES = 10_000_000  # refuse sample grids that would not fit in memory


class TrajectorySample(NamedTuple):
    """A reference trajectory sampled on the grid t_k = k dt, k = 0..K-1."""

    t: NDArray
    """Times, shape (K,) [s]."""
    s: NDArray
    """Arc length, shape (K,) [m]."""
    s_dot: NDArray
    """Path speed, shape (K,) [m/s]."""
    s_ddot: NDArray
    """Path acceleration, shape (K,) [m/s^2]."""
    pose: NDArray
    """Reference pose (x, y, phi), shape (K, 3) [m, m, rad]."""
    velocity: NDArray
    """World-frame feed-forward (x_dot, y_dot, phi_dot), shape (K, 3) [m/s, m/s, rad/s]."""


class ReferenceTrajectory:
    """Pose and feed-forward velocity of a path driven with a profile.

    Parameters
    ----------
    path
        The path.
    profile
        A velocity profile along the same path (its length must equal path.length).

    Notes
    -----
    The heading follows the path tangent (3.53), phi = heading(s(t)), continuous. The
    feed-forward is the time derivative of the reference (4.8-4.10 with SPEC erratum 4.10):
    (x_dot, y_dot) = s_dot r'(s) and phi_dot = s_dot heading_rate(s). Before t = 0 the reference
    rests at the start, after the duration at the goal.
    """

    def __init__(self, path: SplinePath, profile: VelocityProfile) -> None:
        if not math.isclose(profile.length, path.length, rel_tol=1e-9, abs_tol=1e-12):
            raise ValueError(
                f"profile.length must equal path.length = {path.length!r} m, "
                f"got {profile.length!r} m"
            )
        self._path = path
        self._profile = profile

    @property
    def path(self) -> SplinePath:
        return self._path

    @property
    def profile(self) -> VelocityProfile:
        return self._profile

    @property
    def duration(self) -> float:
        """Transport time [s]."""
        return self._profile.duration

    def __repr__(self) -> str:
        return f"ReferenceTrajectory({self._path!r}, duration={self.duration:.3f} s)"

    def arc_length(self, t: ArrayLike) -> NDArray:
        """Arc length s(t) [m], shape of t."""
        return self._profile.s(t)

    def pose(self, t: ArrayLike) -> NDArray:
        """Reference pose (x, y, phi) at t, shape t.shape + (3,) [m, m, rad] (3.49-3.53)."""
        return self._pose_of(self._path.frame(self._profile.s(t)))

    def velocity(self, t: ArrayLike) -> NDArray:
        """World-frame feed-forward (x_dot, y_dot, phi_dot), shape t.shape + (3,) (4.8-4.10)."""
        return self._feed_forward(self._path.frame(self._profile.s(t)), self._profile.v(t))

    @staticmethod
    def _pose_of(frame: PathFrame) -> NDArray:
        return np.concatenate([frame.position, frame.heading[..., None]], axis=-1)

    @staticmethod
    def _feed_forward(frame: PathFrame, s_dot: NDArray) -> NDArray:
        s_dot = s_dot[..., None]
        xy_dot = s_dot * frame.tangent  # (4.8), (4.9)
        phi_dot = s_dot * frame.heading_rate[..., None]  # (4.10), SPEC erratum
        return np.concatenate([xy_dot, phi_dot], axis=-1)

    def sample(self, dt: float) -> TrajectorySample:
        """Sample on t_k = k dt from 0 up to the first grid time at or after the end.

        The last sample thus rests at the goal (it equals the end if dt divides the duration).
        """
        step = _positive("dt", dt)
        count = math.ceil(self.duration / step * (1.0 - 1e-12)) + 1
        if count > _MAX_SAMPLES:
            raise ValueError(
                f"dt = {dt!r} s gives {count} samples for {self.duration:.3f} s; "
                f"dt must be at least {self.duration / _MAX_SAMPLES:.3g} s"
            )
        t = np.arange(count) * step
        s = self._profile.s(t)
        s_dot = self._profile.v(t)
        frame = self._path.frame(s)
        return TrajectorySample(
            t=t,
            s=s,
            s_dot=s_dot,
            s_ddot=self._profile.a(t),
            pose=self._pose_of(frame),
            velocity=self._feed_forward(frame, s_dot),
        )
