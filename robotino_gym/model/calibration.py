"""Step responses and first-order fits, to compare a plant with the identified ``k / (1 + T s)``."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robotino_gym.model.plants import TWIST, Plant

AXES = {"u": 0, "v": 1, "w": 2, "forward": 0, "sideways": 1, "rotation": 2}


def _first_order(t, k, tc, step):
    return k * step * -np.expm1(-t / tc)


def fit_first_order(t: ArrayLike, y: ArrayLike, step: float) -> tuple[float, float]:
    """Least-squares fit of ``y(t) = k step (1 - exp(-t / T))`` to a step response.

    Parameters
    ----------
    t, y : array_like, shape (n,)
        Sample times [s] (step applied at ``t = 0``) and the response.
    step : float
        Step size of the set-point (non-zero).

    Returns
    -------
    (k, T) : gain [-] and time constant [s].
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.ndim != 1 or t.shape != y.shape or t.size < 3:
        raise ValueError(f"t and y must be 1-D of equal length >= 3, got {t.shape}, {y.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise ValueError("t and y must be finite")
    if not (math.isfinite(step) and step != 0):
        raise ValueError(f"step must be finite and non-zero, got {step!r}")
    k0 = y[-1] / step
    reached = np.nonzero(y / (step * k0) >= 1.0 - math.exp(-1.0))[0] if k0 > 0 else np.empty(0, int)
    t0 = t[reached[0]] if len(reached) and t[reached[0]] > 0 else (t[-1] - t[0]) / 5.0
    from scipy.optimize import curve_fit  # imported on first use: no env step needs it

    (k, tc), _ = curve_fit(
        lambda tt, k, tc: _first_order(tt, k, tc, step),
        t,
        y,
        p0=(max(k0, 1e-3), max(t0, 1e-4)),
        bounds=([0.0, 1e-6], [np.inf, np.inf]),
    )
    return float(k), float(tc)


def step_response(
    plant: Plant,
    axis: int | str,
    amplitude: float,
    duration: float = 0.5,
    dt: float = 0.005,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Response of body-twist component ``axis`` to a set-point step from rest.

    Parameters
    ----------
    plant : Plant
    axis : int or str
        0, 1, 2 or ``"u" | "v" | "w"`` (``"forward" | "sideways" | "rotation"``).
    amplitude : float
        Step size [m/s or rad/s].
    duration, dt : float
        Length of the record and sample time [s].

    Returns
    -------
    t : (n,) sample times, ``t[0] = 0``.
    y : (..., n) the twist component (leading axes: the plant's parameter batch).
    """
    index = AXES.get(axis, axis) if isinstance(axis, str) else axis
    if index not in (0, 1, 2):
        raise ValueError(f"axis must be 0, 1, 2 or one of {sorted(AXES)}, got {axis!r}")
    if not (math.isfinite(duration) and duration > 0 and math.isfinite(dt) and 0 < dt <= duration):
        raise ValueError(f"need 0 < dt <= duration, got dt={dt!r}, duration={duration!r}")
    steps = round(duration / dt)
    command = np.zeros(3)
    command[index] = amplitude
    state = plant.initial_state(np.zeros(3))
    ys = [state[..., TWIST][..., index]]
    for _ in range(steps):
        state = plant.step(state, command, dt)
        ys.append(state[..., TWIST][..., index])
    return np.arange(steps + 1, dtype=float) * dt, np.stack(ys, axis=-1)


#: Calibration steps inside the linear range (SPEC section 4): axis, amplitude, unit.
CALIBRATION_STEPS = (("forward", 0.3, "m/s"), ("sideways", 0.3, "m/s"), ("rotation", 2.0, "rad/s"))


def calibration_report(
    plant: Plant | None = None, duration: float = 0.5, dt: float = 0.02
) -> list[dict[str, float | str]]:
    """First-order fits ``(k, T)`` of a plant's step responses on the three body axes.

    Default: the motor plant with its default (calibrated) inner loop. One row per entry of
    :data:`CALIBRATION_STEPS`, with the identified values of the thesis (4.7) beside the fit.
    """
    from robotino_gym.model.plants import make_plant

    plant = make_plant("motor") if plant is None else plant
    rows: list[dict[str, float | str]] = []
    for axis, amplitude, unit in CALIBRATION_STEPS:
        t, y = step_response(plant, axis, amplitude, duration, dt)
        k, tc = fit_first_order(t, y, amplitude)
        rows.append({"axis": axis, "step": amplitude, "unit": unit, "k": k, "T_s": tc})
    return rows
