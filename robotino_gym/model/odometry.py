"""Wheel odometry from quantised encoders, and optional absolute (laser-like) corrections.

The Robotino counts 2000 increments per motor revolution (REC ``controld2.conf``). Odometry
turns count increments into wheel travel, into a body displacement through ``T^-1``
(:func:`~robotino_gym.model.kinematics.body_twist`) and into a pose update. It is exact
(up to quantisation) while the wheels roll without slip, and drifts when they slip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from robotino_gym._jit import CONTRACT
from robotino_gym.model import kernels, kinematics
from robotino_gym.model.params import RobotinoParams


def encoder_counts(
    wheel_angles: ArrayLike, resolution: int = 2000, exact: bool = False
) -> NDArray[np.int64] | NDArray[np.float64]:
    """Encoder counts ``floor(theta resolution / 2 pi)`` of cumulative motor angles [rad].

    With ``exact=True`` the counts are not quantised (float), for an ideal-encoder comparison.
    """
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)):
        raise ValueError(f"resolution must be a positive int, got {resolution!r}")
    if resolution <= 0:
        raise ValueError(f"resolution must be a positive int, got {resolution!r}")
    theta = np.asarray(wheel_angles, dtype=float)
    if not np.all(np.isfinite(theta)):
        raise ValueError("wheel_angles must be finite")
    counts = theta * (resolution / (2.0 * math.pi))
    return counts if exact else np.floor(counts).astype(np.int64)


def odometry_displacement(
    counts_prev: ArrayLike,
    counts_now: ArrayLike,
    params: RobotinoParams | None = None,
    scale: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Body-frame displacement ``(dx, dy, dphi)`` ``(..., 3)`` between two encoder readings.

    Count increments -> motor angles -> wheel travel ``r / i`` (2.7) -> ``T^-1`` (2.21).
    Divided by the interval it is the measured mean body twist. ``scale`` ``(..., 3)``: a
    per-wheel calibration error, the true effective wheel radius over the one the odometry
    assumes, which scales the increments it sees (``None``: calibrated).
    """
    return dead_reckoning(np.zeros(3), counts_prev, counts_now, params, scale)[1]


def dead_reckoning(
    pose_est: ArrayLike,
    counts_prev: ArrayLike,
    counts_now: ArrayLike,
    params: RobotinoParams | None = None,
    scale: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Dead-reckoning update of ``pose_est`` ``(..., 3)`` from two encoder readings ``(..., 3)``.

    The body displacement of :func:`odometry_displacement` (with its calibration ``scale``) is
    driven along the arc of constant twist over the interval (the midpoint-heading rule with
    its chord-length correction ``sinc(dphi / 2)``). Returns ``(pose, displacement)``.
    """
    p = RobotinoParams() if params is None else params
    increments = np.asarray(counts_now, dtype=float) - np.asarray(counts_prev, dtype=float)
    if scale is not None:
        increments = increments * np.asarray(scale, dtype=float)
    per_count = np.asarray(2.0 * math.pi / p.encoder_resolution * p.wheel_radius / p.gear_ratio)
    pose = np.asarray(pose_est, dtype=float)
    ll = np.asarray(p.wheel_distance, dtype=float)
    shape = np.broadcast_shapes(pose.shape[:-1], increments.shape[:-1], per_count.shape, ll.shape)

    def rows(a: NDArray, width: int | None = None) -> NDArray[np.float64]:
        full = np.broadcast_to(a, shape if width is None else (*shape, width))
        return np.ascontiguousarray(full.reshape(-1) if width is None else full.reshape(-1, width))

    out = np.empty((2, int(np.prod(shape, dtype=np.int64)), 3))
    _dead_reckoning_rows(
        rows(pose, 3), rows(increments, 3), rows(per_count.astype(float)), rows(ll), out
    )
    return out[0].reshape(*shape, 3), out[1].reshape(*shape, 3)


@njit(cache=True, **CONTRACT)
def _dead_reckoning_rows(pose, increments, per_count, wheel_distance, out):
    for n in range(pose.shape[0]):
        x, y, phi, u, v, w = odometry_update(
            pose[n, 0], pose[n, 1], pose[n, 2], increments[n, 0], increments[n, 1],
            increments[n, 2], per_count[n], wheel_distance[n],
        )  # fmt: skip
        out[0, n, 0], out[0, n, 1], out[0, n, 2] = x, y, phi
        out[1, n, 0], out[1, n, 1], out[1, n, 2] = u, v, w


@njit(cache=True, **CONTRACT)
def odometry_update(x, y, phi, inc_1, inc_2, inc_3, per_count, wheel_distance):
    """One robot's dead reckoning from its (calibration-scaled) count increments: the wheel
    travel ``increments * per_count`` [m] through ``T^-1`` into the body displacement, driven
    along its arc from ``(x, y, phi)``. Returns the new pose and the displacement."""
    u, v, w = kernels.body_twist(
        inc_1 * per_count, inc_2 * per_count, inc_3 * per_count, wheel_distance
    )
    x, y, phi = kernels.arc(x, y, phi, u, v, w, 1.0)
    return x, y, phi, u, v, w


@njit(cache=True, **CONTRACT)
def dead_reckoning_step(
    x, y, phi, prev_1, prev_2, prev_3, now_1, now_2, now_3, scale_1, scale_2, scale_3,
    exact, resolution, per_count, wheel_distance,
):  # fmt: skip
    """One robot's odometry update from two readings of its motor angles [rad]
    (:func:`dead_reckoning`): :func:`encoder_counts` of both (quantised unless ``exact``), the
    increments times the calibration ``scale``, times ``per_count`` (wheel travel per count
    [m]), through ``T^-1`` into the body displacement, driven along its arc from the estimate
    ``(x, y, phi)``. Returns the new estimate and the displacement ``(dx, dy, dphi)``."""
    per_rad = resolution / (2.0 * math.pi)
    return odometry_update(
        x, y, phi, _travel(prev_1, now_1, per_rad, exact) * scale_1,
        _travel(prev_2, now_2, per_rad, exact) * scale_2,
        _travel(prev_3, now_3, per_rad, exact) * scale_3, per_count, wheel_distance,
    )  # fmt: skip


@njit(cache=True, **CONTRACT)
def _travel(angle_prev, angle_now, per_rad, exact):
    """Count increment between two motor angles (quantised unless ``exact``)."""
    c_prev, c_now = angle_prev * per_rad, angle_now * per_rad
    if exact:
        return c_now - c_prev
    return float(math.floor(c_now)) - float(math.floor(c_prev))


def odometry_step(
    pose_est: ArrayLike,
    counts_prev: ArrayLike,
    counts_now: ArrayLike,
    params: RobotinoParams | None = None,
) -> NDArray[np.float64]:
    """The pose of :func:`dead_reckoning` (calibrated odometry)."""
    return dead_reckoning(pose_est, counts_prev, counts_now, params)[0]


@dataclass(frozen=True)
class LaserLocalisation:
    """Absolute pose fixes at a low rate with Gaussian noise, blended into the estimate.

    Parameters
    ----------
    rate : float
        Fixes per second [Hz] (the thesis' laser localisation is not real-time capable).
    noise_std : (3,) floats
        Standard deviations of ``x, y`` [m] and ``phi`` [rad].
    blend : float
        Weight of a fix in (0, 1]; 1 resets the estimate to the fix.
    """

    rate: float = 10.0  # [Hz]
    noise_std: tuple[float, float, float] = (0.02, 0.02, 0.02)  # [m, m, rad]
    blend: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"rate must be > 0 (Hz), got {self.rate!r}")
        std = np.asarray(self.noise_std, dtype=float)
        if std.shape != (3,) or not np.all(np.isfinite(std)) or np.any(std < 0):
            raise ValueError(f"noise_std must be three finite values >= 0, got {self.noise_std!r}")
        if not 0 < self.blend <= 1:
            raise ValueError(f"blend must be in (0, 1], got {self.blend!r}")

    @property
    def period(self) -> float:
        """Time between fixes [s]."""
        return 1.0 / self.rate

    def is_due(self, time: ArrayLike, dt: float) -> NDArray[np.bool_]:
        """Whether a fix arrives in the control period ``(time - dt, time]`` (vectorised)."""
        eps = 1e-9
        t = np.asarray(time, dtype=float)
        return np.floor(t * self.rate + eps) != np.floor((t - dt) * self.rate + eps)

    def measure(self, true_pose: ArrayLike, rng: np.random.Generator) -> NDArray[np.float64]:
        """A noisy fix of ``true_pose`` ``(..., 3)``."""
        pose = np.asarray(true_pose, dtype=float)
        return pose + rng.normal(0.0, 1.0, size=pose.shape) * np.asarray(self.noise_std)

    def correct(self, pose_est: ArrayLike, fix: ArrayLike) -> NDArray[np.float64]:
        """Move the estimate by ``blend`` towards ``fix`` (heading difference wrapped)."""
        est = np.asarray(pose_est, dtype=float)
        diff = np.asarray(fix, dtype=float) - est
        diff[..., 2] = kinematics.wrap_angle(diff[..., 2])
        return est + self.blend * diff

    def update(
        self, pose_est: ArrayLike, true_pose: ArrayLike, rng: np.random.Generator
    ) -> NDArray[np.float64]:
        """Measure ``true_pose`` and correct ``pose_est`` with the fix."""
        return self.correct(pose_est, self.measure(true_pose, rng))
