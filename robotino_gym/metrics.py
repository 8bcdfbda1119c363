"""Tracking metrics, defined once for the environments' ``info`` and the evaluation script.

The thesis (chapter 6, appendix C) reports three numbers per run: the mean squared path error
("mittlerer quadratischer Fehler", mm^2), the maximum path deviation (mm) and the deviation at the
goal (mm). Path deviation is the distance to the nearest point of the reference *path* (searched
near the current arc length, so that self-crossing paths are measured right); tracking error is
the distance to the *time-indexed* reference point. Both are accumulated in SI units and reported
in millimetres.

The accumulator is vectorised: its arrays have the batch shape of the environments it serves
(``()`` for a single env, ``(N,)`` for a batch), so one implementation serves both.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Keys of :func:`MetricsAccumulator.summary`, in report order, with their units.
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


#: The running sums of :class:`MetricsAccumulator`.
SUMS = ("steps", "sum_sq_path", "max_path", "sum_sq_tracking", "max_tracking", "sum_sq_heading")


@dataclass
class MetricsAccumulator:
    """Running sums of one episode's per-step errors (or of a batch of episodes).

    Call :meth:`update` once per control step with the step's errors in SI units, :meth:`summary`
    at the end, :meth:`reset` (with a mask for a batch) when an episode restarts.
    """

    shape: tuple[int, ...] = ()
    steps: NDArray[np.int64] = field(init=False)
    sum_sq_path: NDArray[np.float64] = field(init=False)
    max_path: NDArray[np.float64] = field(init=False)
    sum_sq_tracking: NDArray[np.float64] = field(init=False)
    max_tracking: NDArray[np.float64] = field(init=False)
    sum_sq_heading: NDArray[np.float64] = field(init=False)

    def __post_init__(self) -> None:
        self.steps = np.zeros(self.shape, dtype=np.int64)
        self.sum_sq_path = np.zeros(self.shape)
        self.max_path = np.zeros(self.shape)
        self.sum_sq_tracking = np.zeros(self.shape)
        self.max_tracking = np.zeros(self.shape)
        self.sum_sq_heading = np.zeros(self.shape)

    def reset(self, mask: ArrayLike | None = None) -> None:
        """Zero all sums, or only where ``mask`` is true."""
        where = np.ones(self.shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        for name in SUMS:
            getattr(self, name)[where] = 0

    def update(
        self, path_deviation: ArrayLike, tracking_error: ArrayLike, heading_error: ArrayLike
    ) -> None:
        """Add one step: path deviation [m], tracking error [m], heading error [rad]."""
        d = np.asarray(path_deviation, dtype=float)
        e = np.asarray(tracking_error, dtype=float)
        h = np.asarray(heading_error, dtype=float)
        self.steps += 1
        self.sum_sq_path += d * d
        self.max_path = np.maximum(self.max_path, d)
        self.sum_sq_tracking += e * e
        self.max_tracking = np.maximum(self.max_tracking, e)
        self.sum_sq_heading += h * h

    def summary(
        self,
        goal_error: ArrayLike,
        transport_time: ArrayLike,
        planned_time: ArrayLike,
        success: ArrayLike,
        collision: ArrayLike,
    ) -> dict[str, NDArray[np.float64]]:
        """The episode's metrics (keys of :data:`METRIC_UNITS`), in mm, mm^2, deg and s."""
        n = np.maximum(self.steps, 1)
        mse_path = self.sum_sq_path / n
        return {
            "mse_path_mm2": mse_path * 1e6,
            "rms_path_error_mm": np.sqrt(mse_path) * 1e3,
            "max_path_error_mm": self.max_path * 1e3,
            "goal_error_mm": np.asarray(goal_error, dtype=float) * 1e3,
            "rms_tracking_error_mm": np.sqrt(self.sum_sq_tracking / n) * 1e3,
            "max_tracking_error_mm": self.max_tracking * 1e3,
            "rms_heading_error_deg": np.degrees(np.sqrt(self.sum_sq_heading / n)),
            "transport_time_s": np.asarray(transport_time, dtype=float),
            "planned_time_s": np.asarray(planned_time, dtype=float),
            "success": np.asarray(success, dtype=float),
            "collision": np.asarray(collision, dtype=float),
        }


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
