"""Tracking metrics, defined once for the environments' ``info`` and the evaluation script.

The thesis (chapter 6, appendix C) reports three numbers per run: the mean squared path error
("mittlerer quadratischer Fehler", mm^2), the maximum path deviation (mm) and the deviation at the
goal (mm). Path deviation is the distance to the nearest point of the reference *path* (searched
near the current arc length, so that self-crossing paths are measured right); tracking error is
the distance to the *time-indexed* reference point. Both are accumulated in SI units and reported
in millimetres.

The pose-estimate metrics (:data:`ESTIMATE_METRICS`, :func:`estimate_metrics`) measure the same
deviations on the robot's own pose estimate, from an episode's recorded trace.

The running sums are updated by a compiled kernel of one robot (:func:`accumulate`), called from
the environments' step for each robot; :func:`summarise` turns them into the reported metrics.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from robotino_gym._jit import CONTRACT, UNCOUNTED

#: Keys of :func:`summarise`, in report order, with their units.
METRIC_UNITS: dict[str, str] = {
    "mse_path_mm2": "mm^2",
    "rms_path_error_mm": "mm",
    "max_path_error_mm": "mm",
    "goal_error_mm": "mm",
    "rms_tracking_error_mm": "mm",
    "max_tracking_error_mm": "mm",
    "rms_heading_error_deg": "deg",
    "transport_time_s": "s",
    "planned_time_s": "s",
    "success": "",
    "collision": "",
}

#: What each metric of :data:`METRIC_UNITS` and :data:`ESTIMATE_METRICS` measures (axis and
#: table labels; the unit follows from :func:`metric_unit`).
METRIC_LABELS: dict[str, str] = {
    "mse_path_mm2": "mean squared path deviation",
    "rms_path_error_mm": "RMS path deviation",
    "max_path_error_mm": "max path deviation",
    "goal_error_mm": "goal deviation",
    "rms_tracking_error_mm": "RMS tracking error",
    "max_tracking_error_mm": "max tracking error",
    "rms_heading_error_deg": "RMS heading error",
    "transport_time_s": "transport time",
    "planned_time_s": "planned time",
    "success": "success rate",
    "collision": "collision rate",
    "mse_path_est_mm2": "mean squared path deviation, estimate",
    "max_path_error_est_mm": "max path deviation, estimate",
    "goal_error_est_mm": "goal deviation, estimate",
    "mse_tracking_est_mm2": "mean squared tracking error, estimate",
    "max_tracking_error_est_mm": "max tracking error, estimate",
}
#: Units by the suffix of a metric's name (for the metrics METRIC_UNITS does not list).
SUFFIX_UNITS = {"_mm2": "mm^2", "_mm": "mm", "_deg": "deg", "_s": "s"}


def metric_unit(key: str) -> str:
    """The unit of a metric: :data:`METRIC_UNITS`, else by its name's suffix (``""``: none)."""
    if key in METRIC_UNITS:
        return METRIC_UNITS[key]
    return next((u for suffix, u in SUFFIX_UNITS.items() if key.endswith(suffix)), "")


def metric_axis_label(key: str) -> str:
    """``"max path deviation [mm]"``: a metric's meaning and unit, for an axis or a header."""
    label = METRIC_LABELS.get(key, key.replace("_", " "))
    unit = metric_unit(key)
    return f"{label} [{unit}]" if unit else label


#: Metrics measured on the robot's own pose estimate (odometry and localisation), the only
#: measurement the thesis had on the robot (6.3: the deviation "cannot be recorded during the run
#: with the available measuring equipment"); equal to the true ones without disturbances.
ESTIMATE_METRICS = (
    "mse_path_est_mm2",
    "max_path_error_est_mm",
    "goal_error_est_mm",
    "mse_tracking_est_mm2",
    "max_tracking_error_est_mm",
)
#: Half-width of the arc-length window of :func:`estimate_metrics`' nearest-point search [m].
ESTIMATE_SEARCH_WINDOW = 0.3

#: The running sums of one episode's per-step errors, in the order :func:`accumulate` keeps
#: them (SI units; the step count is the episode's).
SUMS = ("sum_sq_path", "max_path", "sum_sq_tracking", "max_tracking", "sum_sq_heading")
N_SUMS = len(SUMS)


@njit(cache=True, **UNCOUNTED, **CONTRACT)
def accumulate(sums, i: int, start: int, path_deviation, tracking_error, heading_error) -> None:
    """Add one step to the running sums ``sums[i, start : start + N_SUMS]``: path deviation
    [m], tracking error [m], heading error [rad]."""
    d, e, h = path_deviation, tracking_error, heading_error
    sums[i, start] += d * d
    sums[i, start + 1] = max(sums[i, start + 1], d)
    sums[i, start + 2] += e * e
    sums[i, start + 3] = max(sums[i, start + 3], e)
    sums[i, start + 4] += h * h


@njit(cache=True, **CONTRACT)
def summarise(
    out, j: int, steps: int, sums, i: int, start: int, goal_error: float, transport_time: float,
    planned_time: float, success: bool, collision: bool,
) -> None:  # fmt: skip
    """Column ``j`` of ``out`` ``(len(METRIC_UNITS), M)``: the metrics of an episode (keys of
    :data:`METRIC_UNITS`, in that order; mm, mm^2, deg and s) of ``steps`` steps whose running
    sums are ``sums[i, start : start + N_SUMS]`` (:func:`accumulate`); goal error [m], times
    [s]."""
    n = max(steps, 1)
    mse_path = sums[i, start] / n
    out[0, j] = mse_path * 1e6
    out[1, j] = math.sqrt(mse_path) * 1e3
    out[2, j] = sums[i, start + 1] * 1e3
    out[3, j] = goal_error * 1e3
    out[4, j] = math.sqrt(sums[i, start + 2] / n) * 1e3
    out[5, j] = sums[i, start + 3] * 1e3
    out[6, j] = math.degrees(math.sqrt(sums[i, start + 4] / n))
    out[7, j] = transport_time
    out[8, j] = planned_time
    out[9, j] = 1.0 if success else 0.0
    out[10, j] = 1.0 if collision else 0.0


def cvar(values: ArrayLike, alpha: float = 0.1) -> float:
    """Conditional value at risk: the mean of the worst ``alpha`` fraction of ``values``.

    "Worst" means largest (the statistic is used on deviations). At least one value is used.
    """
    v = np.sort(np.asarray(values, dtype=float).ravel())
    if v.size == 0:
        raise ValueError("values must not be empty")
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f"alpha must be in (0, 1], got {alpha!r}")
    k = max(1, int(np.ceil(alpha * v.size)))
    return float(v[-k:].mean())


def estimate_metrics(
    path: Any,
    estimate_xy: ArrayLike,
    reference_xy: ArrayLike,
    arc_length: ArrayLike,
    window: float = ESTIMATE_SEARCH_WINDOW,
) -> dict[str, float]:
    """Path, tracking and goal deviation of the pose *estimate* (:data:`ESTIMATE_METRICS`).

    Parameters
    ----------
    path:
        The episode's reference path (``deviation(points, s_guess, window)``, ``position(s)``
        and ``length`` of :class:`robotino_gym.trajectory.SplinePath`).
    estimate_xy, reference_xy:
        ``(T, 2)`` estimated positions and time-indexed reference points [m] of the steps after
        the reset.
    arc_length:
        ``(T,)`` arc length of the true pose's nearest path point [m]: the centre of the search.
    window:
        Half-width of the search window [m].

    Measured like the env's true metrics: distance to the nearest point of the reference path
    over the steps, the goal deviation at the last step. The tracking error of the estimate is
    its distance to the time-indexed reference point: the thesis' "Bahnfehler", found "by
    comparing the current with the desired pose" (section 4.2.2) with the robot's own odometry,
    the only pose it had during a run (section 6.3).
    """
    est = np.asarray(estimate_xy, dtype=float)
    ref = np.asarray(reference_xy, dtype=float)
    s = np.asarray(arc_length, dtype=float)
    if est.ndim != 2 or est.shape[1] != 2 or est.shape[0] == 0 or ref.shape != est.shape:
        raise ValueError(
            f"estimate_xy and reference_xy must both have shape (T, 2) with T >= 1, got "
            f"{est.shape} and {ref.shape}"
        )
    if s.shape != est.shape[:1]:
        raise ValueError(f"arc_length must have shape {est.shape[:1]}, got {s.shape}")
    d, _ = path.deviation(est, s, window)
    d = np.asarray(d, dtype=float)
    goal = np.asarray(path.position(path.length), dtype=float)
    e = np.hypot(est[:, 0] - ref[:, 0], est[:, 1] - ref[:, 1])
    return {
        "mse_path_est_mm2": float(np.mean(np.square(d)) * 1e6),
        "max_path_error_est_mm": float(np.max(d) * 1e3),
        "goal_error_est_mm": float(np.hypot(*(est[-1] - goal)) * 1e3),
        "mse_tracking_est_mm2": float(np.mean(np.square(e)) * 1e6),
        "max_tracking_error_est_mm": float(np.max(e) * 1e3),
    }
