"""Kinematics of the three-wheeled omnidirectional drive (thesis 2.2, SPEC 1-2).

Pure, vectorised functions: every array argument may carry leading batch axes, and parameter
fields may be per-robot arrays broadcasting against them. Twists are body frame ``(u, v, w)``
[m/s, m/s, rad/s]; wheel speeds are the surface speeds ``q_j`` of the three wheels [m/s]; motor
speeds are motor-shaft speeds ``omega_j = i q_j / r`` [rad/s].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from robotino_gym._jit import CONTRACT
from robotino_gym.model import kernels
from robotino_gym.model.params import RobotinoParams

#: Wheel drive directions Theta_j from the body x axis [deg], (2.12)-(2.14).
DRIVE_DIRECTIONS = (150.0, 270.0, 30.0)
#: The same in [rad].
DRIVE_ANGLES = np.radians(DRIVE_DIRECTIONS)
#: Wheel positions from the body x axis [rad] (perpendicular to the drive directions).
WHEEL_POSITIONS = np.radians([60.0, 180.0, 300.0])

_S3 = math.sqrt(3.0)
_DEFAULT = RobotinoParams()


def _params(params: RobotinoParams | None) -> RobotinoParams:
    return _DEFAULT if params is None else params


def check_vec3(name: str, a: ArrayLike) -> NDArray[np.float64]:
    """``a`` as a float array of shape ``(..., 3)``, all finite; else ``ValueError`` naming it."""
    a = np.asarray(a, dtype=float)
    if a.ndim == 0 or a.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got NaN or inf in {name}")
    return a


def _col(x: ArrayLike) -> NDArray[np.float64]:
    """A parameter as a column that broadcasts against ``(..., 3)`` arrays."""
    return np.asarray(x, dtype=float)[..., None]


def _stack(parts: list) -> NDArray[np.float64]:
    return np.stack(np.broadcast_arrays(*parts), axis=-1)


def kinematic_matrix(params: RobotinoParams | None = None) -> NDArray[np.float64]:
    """Matrix ``T`` with ``q = T (u, v, w)`` (2.11), shape ``batch_shape + (3, 3)``."""
    ll = np.asarray(_params(params).wheel_distance, dtype=float)
    one = np.ones_like(ll)
    rows = [
        [-_S3 / 2 * one, 0.5 * one, ll],
        [0.0 * one, -1.0 * one, ll],
        [_S3 / 2 * one, 0.5 * one, ll],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def inverse_kinematic_matrix(params: RobotinoParams | None = None) -> NDArray[np.float64]:
    """``T^-1`` with ``(u, v, w) = T^-1 q`` (2.22, corrected row 2), ``batch_shape + (3, 3)``."""
    ll = np.asarray(_params(params).wheel_distance, dtype=float)
    one = np.ones_like(ll)
    zero = 0.0 * one
    rows = [
        [-_S3 / 3 * one, zero, _S3 / 3 * one],
        [one / 3, -2.0 * one / 3, one / 3],
        [1.0 / (3.0 * ll), 1.0 / (3.0 * ll), 1.0 / (3.0 * ll)],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def rotation_matrix(phi: ArrayLike) -> NDArray[np.float64]:
    """World-to-body rotation ``R(phi) = [[c, s, 0], [-s, c, 0], [0, 0, 1]]`` (2.4).

    Shape ``phi.shape + (3, 3)``; body to world is the transpose (2.6).
    """
    phi = np.asarray(phi, dtype=float)
    c, s = np.cos(phi), np.sin(phi)
    zero, one = np.zeros_like(phi), np.ones_like(phi)
    rows = [[c, s, zero], [-s, c, zero], [zero, zero, one]]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def world_to_body(vec_world: ArrayLike, phi: ArrayLike) -> NDArray[np.float64]:
    """Rotate world-frame vectors ``(..., 2)`` or ``(..., 3)`` into the body frame (2.4).

    With three components the third (a yaw rate or angle) is passed through unchanged.
    """
    vec = np.asarray(vec_world, dtype=float)
    if vec.ndim == 0 or vec.shape[-1] not in (2, 3):
        raise ValueError(f"vec_world must have shape (..., 2) or (..., 3), got shape {vec.shape}")
    c, s = np.cos(phi), np.sin(phi)
    x, y = vec[..., 0], vec[..., 1]
    out = [c * x + s * y, -s * x + c * y]
    if vec.shape[-1] == 3:
        out.append(vec[..., 2])
    return _stack(out)


def body_to_world(twist: ArrayLike, phi: ArrayLike) -> NDArray[np.float64]:
    """Rotate body-frame vectors ``(..., 2)`` or ``(..., 3)`` into the world frame (2.6)."""
    vec = np.asarray(twist, dtype=float)
    if vec.ndim == 0 or vec.shape[-1] not in (2, 3):
        raise ValueError(f"twist must have shape (..., 2) or (..., 3), got shape {vec.shape}")
    c, s = np.cos(phi), np.sin(phi)
    u, v = vec[..., 0], vec[..., 1]
    out = [c * u - s * v, s * u + c * v]
    if vec.shape[-1] == 3:
        out.append(vec[..., 2])
    return _stack(out)


def wrap_angle(a: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles to ``(-pi, pi]``."""
    a = np.asarray(a, dtype=float)
    return a - 2.0 * np.pi * np.ceil((a - np.pi) * (0.5 / np.pi))


def wheel_speeds(twist: ArrayLike, params: RobotinoParams | None = None) -> NDArray[np.float64]:
    """Wheel surface speeds ``q = T (u, v, w)`` [m/s], shape ``(..., 3)`` (2.11)."""
    xi = check_vec3("twist", twist)
    u, v, w = xi[..., 0], xi[..., 1], xi[..., 2]
    lw = _params(params).wheel_distance * w
    return _stack([-_S3 / 2 * u + 0.5 * v + lw, -v + lw, _S3 / 2 * u + 0.5 * v + lw])


def body_twist(
    wheel_speeds: ArrayLike, params: RobotinoParams | None = None
) -> NDArray[np.float64]:
    """Body twist ``(u, v, w) = T^-1 q`` from wheel surface speeds [m/s], shape ``(..., 3)``."""
    q = check_vec3("wheel_speeds", wheel_speeds)
    q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2]
    total = q1 + q2 + q3
    w = total / (3.0 * _params(params).wheel_distance)
    return _stack([_S3 / 3 * (q3 - q1), (q1 + q3 - 2.0 * q2) / 3.0, w])


def motor_speeds(twist: ArrayLike, params: RobotinoParams | None = None) -> NDArray[np.float64]:
    """Motor-shaft speeds ``omega = (i / r) T (u, v, w)`` [rad/s], shape ``(..., 3)`` (2.7)."""
    p = _params(params)
    return wheel_speeds(twist, p) * _col(p.gear_ratio / p.wheel_radius)


def motor_rpm(twist: ArrayLike, params: RobotinoParams | None = None) -> NDArray[np.float64]:
    """Motor speeds in rpm, shape ``(..., 3)`` (REC's ``OmniDriveModel`` convention)."""
    return motor_speeds(twist, params) * (60.0 / (2.0 * math.pi))


def twist_from_motor_speeds(
    omega: ArrayLike, params: RobotinoParams | None = None
) -> NDArray[np.float64]:
    """Body twist from motor-shaft speeds [rad/s], the inverse of :func:`motor_speeds`."""
    p = _params(params)
    q = check_vec3("omega", omega) * _col(p.wheel_radius / p.gear_ratio)
    return body_twist(q, p)


def integrate_pose(pose: ArrayLike, twist: ArrayLike, dt: ArrayLike) -> NDArray[np.float64]:
    """World pose after driving the constant body twist ``twist`` for ``dt`` seconds.

    Exact (circular arc): with ``z = x + i y``, ``z' = e^{i phi(t)} (u + i v)`` and
    ``phi(t) = phi + w t``, so the displacement is
    ``(u + i v) dt e^{i (phi + w dt / 2)} sinc(w dt / 2)``; safe as ``w -> 0``.
    The heading is not wrapped (it stays continuous).
    """
    pose = check_vec3("pose", pose)
    xi = check_vec3("twist", twist)
    dt = np.asarray(dt, dtype=float)
    shape = np.broadcast_shapes(pose.shape[:-1], xi.shape[:-1], dt.shape)
    rows = [
        np.ascontiguousarray(np.broadcast_to(a, (*shape, 3)).reshape(-1, 3)) for a in (pose, xi)
    ]
    steps = np.ascontiguousarray(np.broadcast_to(dt, shape).reshape(-1))
    out = np.empty((steps.shape[0], 3))
    _integrate_rows(rows[0], rows[1], steps, out)  # one robot at a time: the kernels' arc
    return out.reshape(*shape, 3)


@njit(cache=True, **CONTRACT)
def _integrate_rows(pose, twist, dt, out):
    for n in range(pose.shape[0]):
        out[n, 0], out[n, 1], out[n, 2] = kernels.arc(
            pose[n, 0], pose[n, 1], pose[n, 2], twist[n, 0], twist[n, 1], twist[n, 2], dt[n]
        )
