"""Compiled per-robot kernels of the model: one robot's plant step and kinematics, as scalar
Numba functions.

Every function here works on one robot: plain floats and 1-D arrays, no batch axes and no
validation (the public functions of :mod:`robotino_gym.model` check their inputs and loop over
the batch; the environments validate the action once and call these kernels directly). Under
``NUMBA_DISABLE_JIT=1`` they run as plain Python, for debugging and coverage.

Plant codes (:data:`KINEMATIC`, :data:`FIRST_ORDER`, :data:`MOTOR`) and the per-robot plant
vector (:func:`plant_vector`) carry everything a plant step needs, so one kernel signature
serves every plant.
"""

from __future__ import annotations

import math

from numba import njit

#: Plant codes of :func:`plant_step`.
KINEMATIC, FIRST_ORDER, MOTOR = 0, 1, 2

_S3 = math.sqrt(3.0)


@njit(cache=True)
def wrap(a: float) -> float:
    """``a`` wrapped to ``(-pi, pi]`` (:func:`robotino_gym.model.wrap_angle`)."""
    return a - 2.0 * math.pi * math.ceil((a - math.pi) / (2.0 * math.pi))


@njit(cache=True)
def sinc(x: float) -> float:
    """``sin(x) / x``, 1 at 0."""
    return math.sin(x) / x if x != 0.0 else 1.0


@njit(cache=True)
def integrate_pose(pose, u: float, v: float, w: float, dt: float, out) -> None:
    """``out`` ``(3,)``: the pose after the constant body twist ``(u, v, w)`` for ``dt``
    (exact arc, :func:`robotino_gym.model.kinematics.integrate_pose`); ``out`` may be
    ``pose``."""
    dphi = w * dt
    half = 0.5 * dphi
    heading = pose[2] + half
    chord = dt * sinc(half)
    c = math.cos(heading) * chord
    s = math.sin(heading) * chord
    x = pose[0] + c * u - s * v
    y = pose[1] + s * u + c * v
    out[0] = x
    out[1] = y
    out[2] = pose[2] + dphi


@njit(cache=True)
def body_twist(q1: float, q2: float, q3: float, wheel_distance: float):
    """``(u, v, w) = T^-1 q`` from wheel surface speeds (2.22)."""
    return (
        _S3 / 3 * (q3 - q1),
        (q1 + q3 - 2.0 * q2) / 3.0,
        (q1 + q2 + q3) / (3.0 * wheel_distance),
    )


@njit(cache=True)
def wheel_speeds(u: float, v: float, w: float, wheel_distance: float):
    """``q = T (u, v, w)`` (2.11)."""
    lw = wheel_distance * w
    return -_S3 / 2 * u + 0.5 * v + lw, -v + lw, _S3 / 2 * u + 0.5 * v + lw
