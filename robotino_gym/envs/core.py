"""Observation, action scaling and reward of the Robotino environments, as pure functions.

Every function takes arrays with any leading batch shape, so the single environment and the batch
environment share one implementation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robotino_gym.model.kinematics import wrap_angle

#: Absolute bound of every observation component (they are normalised to roughly [-1, 1]; the
#: bound leaves room for large errors before the clip).
OBS_BOUND = 10.0
#: Scale of the preview points' body-frame offsets [m].
PREVIEW_SCALE = 1.0
#: Position error that costs one unit of the tracking reward per step [m].
POSITION_SCALE = 0.02
#: Heading error that costs one unit of the heading reward per step [rad].
HEADING_SCALE = 0.05
#: Widths of the exponential tracking kernels of the bounded reward [m]: the wide one gives a
#: gradient while the robot is still centimetres away, the narrow ones reward millimetres.
TRACKING_KERNELS = (0.01, 0.002)
#: Widths of the bounded reward's heading kernels [rad].
HEADING_KERNELS = (0.2, 0.02)
#: Width of the bounded reward's rest kernel, in units of the robot's limits (0.01: 9.4 mm/s).
REST_KERNEL = 0.01
#: The bounded reward's per-step terms, each in [0, 1] (see :func:`bounded_reward_terms`).
BOUNDED_STEP_TERMS = ("tracking", "precision", "heading", "rest", "smoothness")


@dataclass(frozen=True)
class Scales:
    """Physical scales that map observations and actions to [-1, 1]."""

    position: float  # [m], the config's max_deviation
    speed: float  # [m/s], robot translation limit
    yaw_rate: float  # [rad/s], robot rotation limit

    @property
    def twist(self) -> NDArray[np.float64]:
        return np.array([self.speed, self.speed, self.yaw_rate])


#: The observation frame, field by field in order: name and length (``K``: preview points,
#: ``n``: action length). :func:`build_observation` writes it, :func:`observation_layout` gives
#: its slices to readers of observations, and the env docstring's table describes it (a test
#: checks that the table's indices agree).
OBSERVATION_FIELDS: tuple[tuple[str, str], ...] = (
    ("position_error", "2"),  # reference minus estimated position, body frame / max_deviation
    ("heading_error", "1"),  # reference minus estimated heading, wrapped / pi
    ("feedforward", "3"),  # reference twist in the body frame / robot limits
    ("measured_twist", "3"),  # measured body twist / robot limits
    ("preview", "3K"),  # K preview points: body-frame (x, y) / 1 m, relative heading / pi
    ("lateral_offset", "1"),  # signed lateral offset from the path / max_deviation
    ("path_heading_error", "1"),  # heading error to the path tangent / pi
    ("progress", "1"),  # fraction of the reference done, 0 to 1
    ("previous_action", "n"),  # previous action in [-1, 1]
)


def observation_layout(preview_points: int, action_dim: int) -> dict[str, slice]:
    """Slices of the observation frame's fields (:data:`OBSERVATION_FIELDS`), in order."""
    counts = {"K": preview_points, "n": action_dim}
    layout, start = {}, 0
    for name, length in OBSERVATION_FIELDS:
        if length[-1] in counts:
            size = int(length[:-1] or 1) * counts[length[-1]]
        else:
            size = int(length)
        layout[name] = slice(start, start + size)
        start += size
    return layout


def observation_size(preview_points: int, action_dim: int) -> int:
    """Length of the observation frame (:func:`observation_layout`)."""
    return observation_layout(preview_points, action_dim)["previous_action"].stop


def build_observation(
    est_pose: NDArray,
    measured_twist: NDArray,
    ref_pose: NDArray,
    ref_velocity: NDArray,
    preview_poses: NDArray,
    path_error: NDArray,
    progress: NDArray,
    prev_action: NDArray,
    scales: Scales,
) -> NDArray[np.float32]:
    """The normalised observation vector.

    Parameters
    ----------
    est_pose, ref_pose:
        ``(..., 3)`` estimated and reference world pose.
    measured_twist:
        ``(..., 3)`` measured body twist.
    ref_velocity:
        ``(..., 3)`` reference world velocity and yaw rate (feed-forward).
    preview_poses:
        ``(..., K, 3)`` upcoming reference poses.
    path_error:
        ``(..., 2)`` signed lateral offset from the path (left positive) [m] and heading error
        to the path tangent [rad], at the estimated pose.
    progress:
        ``(...,)`` fraction of the reference done, 0 to 1.
    prev_action:
        ``(..., n)`` previous action in [-1, 1].
    """
    k = preview_poses.shape[-2]
    n_act = prev_action.shape[-1]
    at = observation_layout(k, n_act)
    out = np.empty((*est_pose.shape[:-1], at["previous_action"].stop))
    phi = est_pose[..., 2]
    c, sn = np.cos(phi), np.sin(phi)
    inv_pos = 1.0 / scales.position
    inv_v = 1.0 / scales.speed
    inv_w = 1.0 / scales.yaw_rate
    # pose error in the body frame (2.4)
    dx = ref_pose[..., 0] - est_pose[..., 0]
    dy = ref_pose[..., 1] - est_pose[..., 1]
    i = at["position_error"].start
    out[..., i] = (c * dx + sn * dy) * inv_pos
    out[..., i + 1] = (c * dy - sn * dx) * inv_pos
    out[..., at["heading_error"].start] = wrap_angle(ref_pose[..., 2] - phi) / np.pi
    # feed-forward and measured twist
    vx, vy = ref_velocity[..., 0], ref_velocity[..., 1]
    i = at["feedforward"].start
    out[..., i] = (c * vx + sn * vy) * inv_v
    out[..., i + 1] = (c * vy - sn * vx) * inv_v
    out[..., i + 2] = ref_velocity[..., 2] * inv_w
    i = at["measured_twist"].start
    out[..., i : i + 2] = measured_twist[..., :2] * inv_v
    out[..., i + 2] = measured_twist[..., 2] * inv_w
    # preview points relative to the robot, body frame
    px = preview_poses[..., 0] - est_pose[..., 0, None]
    py = preview_poses[..., 1] - est_pose[..., 1, None]
    cc, ss = c[..., None], sn[..., None]
    i, end = at["preview"].start, at["preview"].stop
    out[..., i:end:3] = (cc * px + ss * py) / PREVIEW_SCALE
    out[..., i + 1 : end : 3] = (cc * py - ss * px) / PREVIEW_SCALE
    out[..., i + 2 : end : 3] = wrap_angle(preview_poses[..., 2] - phi[..., None]) / np.pi
    out[..., at["lateral_offset"].start] = path_error[..., 0] * inv_pos
    out[..., at["path_heading_error"].start] = path_error[..., 1] / np.pi
    out[..., at["progress"].start] = progress
    out[..., at["previous_action"]] = prev_action
    np.clip(out, -OBS_BOUND, OBS_BOUND, out=out)
    return out.astype(np.float32)


def reward_terms(
    tracking_error: NDArray,
    heading_error: NDArray,
    action: NDArray,
    prev_action: NDArray,
    progress_delta: NDArray,
    time_fraction: float | NDArray,
    success: NDArray,
    failure: NDArray,
    steps_left: NDArray | float = 0.0,
    step_cost: NDArray | float = 0.0,
) -> dict[str, NDArray[np.float64]]:
    """Unweighted reward terms of one step (each ``(...,)``).

    ``tracking``: ``-e / POSITION_SCALE`` with ``e`` the tracking error [m] (to the time-indexed
    reference for SplineTracking, the path deviation for PathFollowing); ``heading``:
    ``-|e_phi| / HEADING_SCALE``; ``action_rate``: ``-mean((a - a_prev)^2)``; ``progress``: the
    fraction of the path length gained this step; ``time``: ``-dt / planned_time``; ``success``
    and ``failure``: 1 on the step that ends the episode that way, else 0 (failure enters with a
    minus sign); ``forfeit``: on a failing step, minus ``steps_left * step_cost``, the cost of
    the control steps left until the time limit at ``step_cost`` each (see
    :func:`step_cost_bound`), else 0.
    """
    e = np.asarray(tracking_error, dtype=float)
    failed = np.asarray(failure, dtype=bool)
    return {
        "tracking": -e / POSITION_SCALE,
        "heading": -np.abs(heading_error) / HEADING_SCALE,
        "action_rate": -np.mean((action - prev_action) ** 2, axis=-1),
        "progress": np.asarray(progress_delta, dtype=float),
        "time": -np.broadcast_to(np.asarray(time_fraction, dtype=float), e.shape).copy(),
        "success": np.asarray(success, dtype=float),
        "failure": -failed.astype(float),
        "forfeit": np.where(failed, -np.asarray(steps_left, dtype=float) * step_cost, 0.0),
    }


def step_cost_bound(
    weights: dict[str, float], max_deviation: float, time_fraction: float | NDArray
) -> NDArray[np.float64]:
    """Largest weighted cost of one step whose tracking error is below ``max_deviation``.

    The sum of the positive-weight cost terms at their bounds: tracking at ``max_deviation``,
    heading at pi, action rate at 4 (actions lie in [-1, 1]) and the time term. Charging this for
    every step left when an episode fails (the ``forfeit`` term at weight 1) makes failing never
    pay against any policy that keeps its tracking error below ``max_deviation``: the per-step
    costs it avoids are at most this bound, and the success and progress terms it gives up are
    not negative.
    """
    bounds: dict[str, float | NDArray[np.float64]] = {
        "tracking": max_deviation / POSITION_SCALE,
        "heading": np.pi / HEADING_SCALE,
        "action_rate": 4.0,
        "time": np.asarray(time_fraction, dtype=float),
    }
    return np.asarray(sum(max(weights[k], 0.0) * b for k, b in bounds.items()), dtype=float)


def bounded_reward_terms(
    tracking_error: NDArray,
    heading_error: NDArray,
    speed: NDArray,
    ended: NDArray,
    action: NDArray,
    prev_action: NDArray,
    progress_delta: NDArray,
    max_deviation: float,
    success: NDArray,
    steps_left: NDArray | float = 0.0,
    step_max: NDArray | float = 0.0,
) -> dict[str, NDArray[np.float64]]:
    """Unweighted terms of the bounded reward (``reward="bounded"``, the v1 environments).

    Every per-step term lies in [0, 1], so with non-negative weights a step never pays less than
    nothing and failing (which ends the episode and with it the rewards to come) never pays:

    * ``tracking``: ``1 - e / max_deviation``, linear over the whole allowed band;
    * ``precision``: the mean of ``exp(-e / w)`` over :data:`TRACKING_KERNELS`;
    * ``heading``: the mean of ``exp(-|e_phi| / w)`` over :data:`HEADING_KERNELS`;
    * ``rest``: 1 while the reference runs; once it has ended (``ended``),
      ``exp(-speed / REST_KERNEL)``, ``speed`` the norm of the body twist in units of the
      robot's limits: the robot is asked to stop at the goal, not to hover there;
    * ``smoothness``: ``1 - mean((a - a_prev)^2) / 4``;
    * ``progress``: the fraction of the path length gained this step;
    * ``completion``: on the step that succeeds, ``steps_left * step_max``, the most the steps
      left until the time limit could have earned (``step_max``: the sum of the per-step terms'
      weights), so arriving and stopping never pays less than hovering to the time limit.
    """
    e = np.asarray(tracking_error, dtype=float)
    e_phi = np.abs(np.asarray(heading_error, dtype=float))
    rest = np.exp(-np.asarray(speed, dtype=float) / REST_KERNEL)
    return {
        "tracking": np.clip(1.0 - e / max_deviation, 0.0, 1.0),
        "precision": np.mean([np.exp(-e / w) for w in TRACKING_KERNELS], axis=0),
        "heading": np.mean([np.exp(-e_phi / w) for w in HEADING_KERNELS], axis=0),
        "rest": np.where(np.asarray(ended, dtype=bool), rest, 1.0),
        "smoothness": 1.0 - np.mean((action - prev_action) ** 2, axis=-1) / 4.0,
        "progress": np.asarray(progress_delta, dtype=float),
        "completion": np.where(
            np.asarray(success, dtype=bool), np.asarray(steps_left, dtype=float) * step_max, 0.0
        ),
    }


def bounded_step_max(weights: dict[str, float]) -> float:
    """Largest per-step reward of the bounded scheme: the positive weights of its step terms."""
    return float(sum(max(weights[k], 0.0) for k in BOUNDED_STEP_TERMS))


def total_reward(terms: dict[str, NDArray], weights: dict[str, float]) -> NDArray[np.float64]:
    """Weighted sum of reward terms."""
    total: float | NDArray[np.float64] = 0.0
    for name, value in terms.items():
        total = total + weights[name] * value
    return np.asarray(total, dtype=float)


def check_action(action: object, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """Validate an action: right shape, finite; finite values outside [-1, 1] are clipped."""
    try:
        a = np.asarray(action)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"action must be an array of real numbers, got {action!r}") from exc
    if a.dtype.kind not in "biuf":
        raise ValueError(f"action must hold real numbers, got dtype {a.dtype} ({action!r})")
    a = a.astype(float)
    if a.shape != shape:
        raise ValueError(f"action must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action must be finite (no NaN or inf), got {a}")
    return np.clip(a, -1.0, 1.0)
