"""Outer position loop of the cascade controller (thesis chapter 4, SPEC section 7).

The robot's own speed controller closes the inner loop; seen from the outside every body axis
responds like ``k / (1 + T s)`` (4.7). The outer loop is a proportional position controller in the
world frame with the reference velocity as feed-forward:

    twist_world = xi_dot_ref(t) + k_p (xi_ref(t) - xi)            (4.8)-(4.10), corrected

with the heading error wrapped to (-pi, pi]. The result is rotated into the body frame (2.4) and
limited before it is sent as the speed controller's set-point. Because the rotation is linear,
``R(phi) (ff + k_p e) = R(phi) ff + k_p R(phi) e``: the command can be computed from body-frame
quantities alone, which is what a policy that only sees the observation does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from robotino_gym._jit import CONTRACT
from robotino_gym.model.kernels import wrap
from robotino_gym.model.kinematics import world_to_body, wrap_angle
from robotino_gym.model.params import IDENTIFIED_K, IDENTIFIED_T, RobotinoParams

#: Gain of the position loop the thesis tuned on the robot at dt = 0.02 s [1/s] (section 6.2).
THESIS_K_P = 8.0
_ROBOT = RobotinoParams()


@dataclass(frozen=True)
class CascadeGains:
    """Gains and output limits of the outer loop.

    Attributes
    ----------
    k_p:
        Proportional gain of the position loop [1/s] for x and y; the thesis tuned 8 on the robot
        at dt = 0.02 s (section 6.2).
    k_p_heading:
        Proportional gain of the heading loop [1/s]; ``None`` uses ``k_p`` (the thesis uses one
        gain for all three axes).
    max_speed:
        Limit on the translational speed of the command [m/s] (norm of ``(u, v)``); default the
        robot's, ``RobotinoParams().max_speed``.
    max_yaw_rate:
        Limit on the commanded yaw rate [rad/s]; default ``RobotinoParams().max_yaw_rate``.
    """

    k_p: float = THESIS_K_P
    k_p_heading: float | None = None
    max_speed: float = float(_ROBOT.max_speed)
    max_yaw_rate: float = float(_ROBOT.max_yaw_rate)

    def __post_init__(self) -> None:
        for name in ("k_p", "max_speed", "max_yaw_rate"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if self.k_p_heading is not None and (
            not np.isfinite(self.k_p_heading) or self.k_p_heading <= 0
        ):
            raise ValueError(
                f"k_p_heading must be None or a positive finite number, got {self.k_p_heading!r}"
            )

    @property
    def heading_gain(self) -> float:
        return self.k_p if self.k_p_heading is None else self.k_p_heading


def design_gain(damping: float, time_constant: float = IDENTIFIED_T, gain: float = IDENTIFIED_K):
    """Proportional gain for a given damping of the closed position loop.

    The plant seen by the outer loop is ``k / (s (1 + T s))``; closed with ``k_p`` it is a PT2 with
    ``D = 1 / (2 sqrt(k_p k T))`` (4.14)-(4.16), so ``k_p = 1 / (4 D^2 T k)`` ((4.17) corrected).
    ``D = 1`` (the aperiodic limit case) gives 5.56 for T = 0.05 s, k = 0.9.
    """
    for name, value in (("damping", damping), ("time_constant", time_constant), ("gain", gain)):
        if not np.isfinite(value) or value <= 0:
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return 1.0 / (4.0 * damping**2 * time_constant * gain)


def closed_loop_damping(
    k_p: float, time_constant: float = IDENTIFIED_T, gain: float = IDENTIFIED_K
):
    """Damping ``D = 1 / (2 sqrt(k_p k T))`` of the closed position loop (4.16)."""
    if not np.isfinite(k_p) or k_p <= 0:
        raise ValueError(f"k_p must be a positive finite number, got {k_p!r}")
    return 1.0 / (2.0 * np.sqrt(k_p * gain * time_constant))


def closed_loop_poles(
    k_p: float, time_constant: float = IDENTIFIED_T, gain: float = IDENTIFIED_K
) -> NDArray[np.complex128]:
    """Poles of the closed position loop, roots of ``T s^2 + s + k_p k`` ((4.18) corrected).

    For k_p = 1/(k T) / 4 (D = 1) this is a double pole at ``-1 / (2 T)`` = -10 for T = 0.05 s.
    """
    if not np.isfinite(k_p) or k_p <= 0:
        raise ValueError(f"k_p must be a positive finite number, got {k_p!r}")
    return np.roots([time_constant, 1.0, k_p * gain]).astype(np.complex128)


def cascade_twist_body(
    pose_error_body: ArrayLike,
    feedforward_body: ArrayLike,
    gains: CascadeGains,
) -> NDArray[np.float64]:
    """Outer-loop command from body-frame quantities.

    Parameters
    ----------
    pose_error_body:
        ``(..., 3)``: reference minus measured position rotated into the body frame, and the
        heading error wrapped to (-pi, pi].
    feedforward_body:
        ``(..., 3)``: the reference's world velocity rotated into the body frame, and the
        reference yaw rate.
    gains:
        Outer-loop gains and limits.

    Returns
    -------
    ``(..., 3)`` body twist set-point ``(u, v, w)``, translational speed limited to
    ``gains.max_speed`` (direction kept) and yaw rate to ``gains.max_yaw_rate``.
    """
    e = np.asarray(pose_error_body, dtype=float)
    ff = np.asarray(feedforward_body, dtype=float)
    e, ff = np.broadcast_arrays(e, ff)
    out = np.empty(e.shape)
    _cascade_rows(
        e.reshape(-1, 3), ff.reshape(-1, 3), gains.k_p, gains.heading_gain, gains.max_speed,
        gains.max_yaw_rate, out.reshape(-1, 3),
    )  # fmt: skip
    return out


def body_frame_errors(
    pose: ArrayLike, pose_ref: ArrayLike, velocity_ref_world: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pose error and feed-forward velocity in the body frame of ``pose``.

    Returns ``(error, feedforward)``, each ``(..., 3)``; the heading error is wrapped.
    """
    pose = np.asarray(pose, dtype=float)
    pose_ref = np.asarray(pose_ref, dtype=float)
    vel = np.asarray(velocity_ref_world, dtype=float)
    phi = pose[..., 2]
    diff = pose_ref - pose
    diff = np.concatenate([diff[..., :2], wrap_angle(diff[..., 2:3])], axis=-1)
    return world_to_body(diff, phi), world_to_body(vel, phi)


def limit_twist(twist: ArrayLike, max_speed: float, max_yaw_rate: float) -> NDArray[np.float64]:
    """Scale the translational part to at most ``max_speed`` and clip the yaw rate."""
    twist = np.array(twist, dtype=float)
    rows = twist.reshape(-1, 3)
    for i in range(rows.shape[0]):
        rows[i, 0], rows[i, 1], rows[i, 2] = limit(
            rows[i, 0], rows[i, 1], rows[i, 2], max_speed, max_yaw_rate
        )
    return twist


# --- compiled kernels of one robot (the environments' residual action uses them) --------------
@njit(cache=True, **CONTRACT)
def limit(u: float, v: float, w: float, max_speed: float, max_yaw_rate: float):
    """:func:`limit_twist` of one twist: ``(u, v, w)`` limited."""
    scale = min(1.0, max_speed / max(math.hypot(u, v), 1e-300))
    return u * scale, v * scale, min(max(w, -max_yaw_rate), max_yaw_rate)


@njit(cache=True, **CONTRACT)
def cascade_body(e0, e1, e2, f0, f1, f2, k_p, k_heading, max_speed, max_yaw_rate):
    """:func:`cascade_twist_body` of one robot: ``ff + k_p e`` (4.8)-(4.10), limited."""
    return limit(f0 + k_p * e0, f1 + k_p * e1, f2 + k_heading * e2, max_speed, max_yaw_rate)


@njit(cache=True, **CONTRACT)
def _cascade_rows(e, ff, k_p, k_heading, max_speed, max_yaw_rate, out):
    for i in range(e.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = cascade_body(
            e[i, 0], e[i, 1], e[i, 2], ff[i, 0], ff[i, 1], ff[i, 2], k_p, k_heading, max_speed,
            max_yaw_rate,
        )  # fmt: skip


@njit(cache=True, **CONTRACT)
def cascade_command(
    x, y, phi, x_ref, y_ref, phi_ref, vx_ref, vy_ref, w_ref, k_p, k_heading, max_speed,
    max_yaw_rate, du, dv, dw,
):  # fmt: skip
    """The residual action's command ``(u, v, w)`` of one robot: the cascade's command
    from the measured pose ``(x, y, phi)`` and the reference pose and world velocity
    (:func:`body_frame_errors`, :func:`cascade_twist_body`), plus the residual ``(du, dv, dw)``
    (already scaled), limited again."""
    c, s = math.cos(phi), math.sin(phi)
    ex, ey, ephi = x_ref - x, y_ref - y, wrap(phi_ref - phi)
    u, v, w = cascade_body(
        c * ex + s * ey, -s * ex + c * ey, ephi, c * vx_ref + s * vy_ref, -s * vx_ref + c * vy_ref,
        w_ref, k_p, k_heading, max_speed, max_yaw_rate,
    )  # fmt: skip
    return limit(u + du, v + dv, w + dw, max_speed, max_yaw_rate)
