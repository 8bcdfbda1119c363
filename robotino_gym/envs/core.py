"""Observation, action scaling and reward of the Robotino environments, as pure functions.

The environments compute all of this per robot in their compiled step
(:mod:`robotino_gym.envs.kernels`, where the observation's layout, :data:`OBSERVATION_FIELDS`,
is named once); the reward functions here are those kernels over arrays with any leading batch
shape, for analysis and tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robotino_gym.envs import kernels
from robotino_gym.envs.kernels import (
    HEADING_KERNELS,
    HEADING_SCALE,
    OBS_BOUND,
    OBSERVATION_FIELDS,
    POSITION_SCALE,
    PREVIEW_SCALE,
    REST_KERNEL,
    TRACKING_KERNELS,
    observation_layout,
)

#: The observation's bound, the preview points' scale and the reward's scales, defined with the
#: kernels that use them (:mod:`robotino_gym.envs.kernels`): ``OBS_BOUND`` bounds every
#: observation component (normalised to roughly [-1, 1], with room for large errors before the
#: clip); ``PREVIEW_SCALE`` [m] scales the preview points' body-frame offsets;
#: ``POSITION_SCALE`` [m] and ``HEADING_SCALE`` [rad] are the errors that cost one unit of the
#: cost reward's tracking and heading terms per step; ``TRACKING_KERNELS`` [m] and
#: ``HEADING_KERNELS`` [rad] the widths of the bounded reward's exponential kernels (the wide one
#: gives a gradient while the robot is still centimetres away, the narrow ones reward
#: millimetres); ``REST_KERNEL`` the width of its rest kernel in units of the robot's limits
#: (0.01: 9.4 mm/s).
#: The bounded reward's per-step terms, each in [0, 1] (see :func:`bounded_reward_terms`).
BOUNDED_STEP_TERMS = kernels.BOUNDED_TERMS[: kernels.N_BOUNDED_STEP]


@dataclass(frozen=True)
class Scales:
    """Physical scales that map observations and actions to [-1, 1]."""

    position: float  # [m], the config's max_deviation
    speed: float  # [m/s], robot translation limit
    yaw_rate: float  # [rad/s], robot rotation limit

    @property
    def twist(self) -> NDArray[np.float64]:
        return np.array([self.speed, self.speed, self.yaw_rate])


def observation_size(preview_points: int, action_dim: int) -> int:
    """Length of the observation frame (:func:`observation_layout`)."""
    return observation_layout(preview_points, action_dim)["previous_action"].stop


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
    change = _mean_square_change(action, prev_action)
    forfeit = np.asarray(steps_left, dtype=float) * np.asarray(step_cost, dtype=float)
    values = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (tracking_error, heading_error, change)),
        *(np.asarray(x, dtype=float) for x in (progress_delta, time_fraction)),
        *(np.asarray(x, dtype=bool) for x in (success, failure)),
        forfeit,
    )
    out = np.empty((*values[0].shape, len(kernels.COST_TERMS)))
    rows = out.reshape(-1, len(kernels.COST_TERMS))
    for n, i in enumerate(np.ndindex(values[0].shape)):
        e, e_phi, change_i, progress, fraction, success_i, failed_i, forfeit_i = (
            x[i] for x in values
        )
        kernels.cost_terms(float(e), float(e_phi), float(change_i), float(progress),
                           float(fraction), bool(success_i), bool(failed_i), float(forfeit_i),
                           rows, n)  # fmt: skip
    return {name: out[..., k] for k, name in enumerate(kernels.COST_TERMS)}


def _mean_square_change(action: NDArray, prev_action: NDArray) -> NDArray[np.float64]:
    """``mean((a - a_prev)^2)`` over the last axis (the kernels' own)."""
    a, prev = np.broadcast_arrays(np.asarray(action, float), np.asarray(prev_action, float))
    out = np.empty(a.shape[:-1])
    rows = np.ascontiguousarray(a).reshape(-1, a.shape[-1])
    prev_rows = np.ascontiguousarray(prev).reshape(-1, a.shape[-1])
    flat = out.reshape(-1)
    for i in range(flat.shape[0]):
        flat[i] = kernels.mean_square_change(rows, prev_rows, i, a.shape[-1])
    return out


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
    vector = np.array([float(weights.get(k, 0.0)) for k in kernels.COST_TERMS])
    fraction = np.asarray(time_fraction, dtype=float)
    out = np.empty(fraction.shape)
    for i in np.ndindex(fraction.shape):
        out[i] = kernels.step_cost_bound(vector, float(max_deviation), float(fraction[i]))
    return out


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
    * ``rest``: 1 until the end; from the end on (``ended``: the reference has ended in
      SplineTracking, the robot has reached the end of the path in PathFollowing),
      ``exp(-speed / REST_KERNEL)``, ``speed`` the norm of the body twist in units of the
      robot's limits: the robot is asked to stop at the goal, not to hover there;
    * ``smoothness``: ``1 - mean((a - a_prev)^2) / 4``;
    * ``progress``: the fraction of the path length gained this step;
    * ``completion``: on the step that succeeds, ``steps_left * step_max``, the most the steps
      left until the time limit could have earned (``step_max``: the sum of the per-step terms'
      weights), so arriving and stopping never pays less than hovering to the time limit.
    """
    change = _mean_square_change(action, prev_action)
    bonus = np.asarray(steps_left, dtype=float) * np.asarray(step_max, dtype=float)
    values = np.broadcast_arrays(
        np.asarray(tracking_error, float), np.asarray(heading_error, float),
        np.asarray(speed, float), np.asarray(ended, bool), change,
        np.asarray(progress_delta, float), np.asarray(success, bool), bonus,
    )  # fmt: skip
    out = np.empty((*values[0].shape, len(kernels.BOUNDED_TERMS)))
    rows = out.reshape(-1, len(kernels.BOUNDED_TERMS))
    for n, i in enumerate(np.ndindex(values[0].shape)):
        e, e_phi, v, ended_i, change_i, progress, success_i, bonus_i = (x[i] for x in values)
        kernels.bounded_terms(float(e), float(e_phi), float(v), bool(ended_i), float(change_i),
                              float(progress), float(max_deviation), bool(success_i),
                              float(bonus_i), rows, n)  # fmt: skip
    return {name: out[..., k] for k, name in enumerate(kernels.BOUNDED_TERMS)}


def bounded_step_max(weights: dict[str, float]) -> float:
    """Largest per-step reward of the bounded scheme: the positive weights of its step terms."""
    return float(sum(max(weights[k], 0.0) for k in BOUNDED_STEP_TERMS))


_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))


def check_action(action: object, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """Validate an action: right shape, finite; finite values outside [-1, 1] are clipped.

    Returns a new float64 array of ``shape``."""
    if type(action) is np.ndarray and action.shape == shape and action.dtype in _FLOATS:
        out = np.empty(shape)
        if kernels.clip_action(action, out):  # the common case, in one compiled pass
            return out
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


__all__ = [
    "BOUNDED_STEP_TERMS",
    "HEADING_KERNELS",
    "HEADING_SCALE",
    "OBSERVATION_FIELDS",
    "OBS_BOUND",
    "POSITION_SCALE",
    "PREVIEW_SCALE",
    "REST_KERNEL",
    "TRACKING_KERNELS",
    "Scales",
    "bounded_reward_terms",
    "bounded_step_max",
    "check_action",
    "observation_layout",
    "observation_size",
    "reward_terms",
    "step_cost_bound",
]
