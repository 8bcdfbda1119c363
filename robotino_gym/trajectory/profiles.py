"""Velocity profiles along the arc length s (thesis 3.3.2, SPEC section 6.4).

Every profile gives closed forms of s(t), s_dot(t) = v(t) and s_ddot(t) = a(t), vectorised over
t of any shape. Before t = 0 it rests at the start (s = 0); from t = duration on it rests at the end
with s = length exactly. NaN or inf times raise ValueError.

* :class:`SinoidProfile` - the thesis' profile, a = a_m sin^2(pi t / t_b) while accelerating.
* :class:`RampProfile` - the thesis' comparison case, a trapezoid with constant acceleration.
* :class:`CurvatureLimitedProfile` - beyond the thesis (its limitation 6.3): the speed is also
  bounded along the path by lateral acceleration, wheel speeds and yaw rate.

:func:`time_optimal_profile` is not a reference but a bound: the fastest transport any controller
could reach along a path under the wheel-speed and path-acceleration limits.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple, Protocol, runtime_checkable

import numpy as np
from numba import njit
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike, NDArray

from robotino_gym.model.kinematics import DRIVE_DIRECTIONS
from robotino_gym.model.params import RobotinoParams

if TYPE_CHECKING:
    from robotino_gym.trajectory.spline import SplinePath

__all__ = [
    "CurvatureLimitedProfile",
    "RampProfile",
    "SinoidProfile",
    "TimeOptimalProfile",
    "VelocityProfile",
    "time_optimal_profile",
]

# Defaults of the curvature-limited profile: the robot's own limits, from the model.
_ROBOT = RobotinoParams()
WHEEL_DIRECTIONS = DRIVE_DIRECTIONS  # [deg] drive directions Theta_j (2.12-2.14)
WHEEL_DISTANCE = float(_ROBOT.wheel_distance)  # [m] centre to wheel l
WHEEL_SPEED_MAX = float(_ROBOT.max_wheel_speed)  # [m/s] wheels at nominal motor speed, 0.942
YAW_RATE_MAX = float(_ROBOT.max_yaw_rate)  # [rad/s] rotation at nominal motor speed, 7.14
A_LAT_MAX = 0.5  # [m/s^2] lateral acceleration; design choice, well inside traction (mu g)


@runtime_checkable
class VelocityProfile(Protocol):
    """What a reference trajectory needs from a profile."""

    @property
    def length(self) -> float: ...

    @property
    def duration(self) -> float: ...

    @property
    def v_peak(self) -> float: ...

    def s(self, t: ArrayLike) -> NDArray: ...

    def v(self, t: ArrayLike) -> NDArray: ...

    def a(self, t: ArrayLike) -> NDArray: ...


def _positive(name: str, value: float) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}") from exc
    if not (math.isfinite(x) and x > 0.0):
        raise ValueError(f"{name} must be a positive finite number (> 0), got {value!r}")
    return x


def _wheel_directions(value: object) -> NDArray:
    """Wheel directions [deg] as a non-empty array of finite angles (else ``ValueError``)."""
    try:
        directions = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        directions = np.full(0, np.nan)
    if directions.ndim != 1 or directions.size == 0 or not np.isfinite(directions).all():
        raise ValueError(
            f"wheel_directions must be a non-empty sequence of finite angles [deg], got {value!r}"
        )
    return directions


def _heading_geometry(path: SplinePath, s: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
    """``(g, cross, phi_rate)`` at arc lengths ``s`` of a spline path with the heading along its
    tangent: the speed of the parametrisation ``|r'|``, ``r' x r''`` and the heading's rate per
    unit of the parameter (``heading_rate``)."""
    _, r1, r2 = path.derivatives(s)
    g2 = r1[..., 0] ** 2 + r1[..., 1] ** 2
    cross = r1[..., 0] * r2[..., 1] - r1[..., 1] * r2[..., 0]
    return np.sqrt(g2), cross, cross / g2


def _wheel_speed_limit(
    limit: NDArray,
    g: NDArray,
    phi_rate: NDArray,
    wheel_cos: NDArray,
    wheel_distance: float,
    wheel_speed_max: float,
) -> NDArray:
    """``limit`` lowered to the path speed at which a wheel reaches ``wheel_speed_max``: (2.11)
    with ``u = s_dot g``, ``v = 0``, ``w = s_dot phi'`` (call under ``np.errstate(divide=...)``:
    a wheel that does not turn bounds nothing)."""
    for c in wheel_cos:
        limit = np.minimum(limit, wheel_speed_max / np.abs(c * g + wheel_distance * phi_rate))
    return limit


def _times(t: ArrayLike) -> NDArray:
    t = np.asarray(t, dtype=float)
    if not np.isfinite(t).all():
        bad = t.ravel()[np.flatnonzero(~np.isfinite(t.ravel()))[0]]
        raise ValueError(
            f"t must be finite [s] (any real value; clamped to the profile), got {bad}"
        )
    return t


@dataclass(frozen=True)
class SinoidProfile:
    """Sinusoidal ("sinoid") profile (3.38-3.48) with the short-path speed reduction (3.52).

    Parameters
    ----------
    length
        Path length s_e [m], > 0.
    v_max
        Desired speed v_m [m/s], > 0; lowered to sqrt(s_e a_m / 2) on short paths (3.52).
    a_max
        Peak acceleration a_m [m/s^2], > 0; the mean acceleration is a_m / 2.
    """

    length: float
    v_max: float
    a_max: float

    def __post_init__(self) -> None:
        for name in ("length", "v_max", "a_max"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))

    @property
    def v_peak(self) -> float:
        """Cruise speed actually reached [m/s] (3.52)."""
        return min(self.v_max, math.sqrt(0.5 * self.length * self.a_max))

    @property
    def accel_time(self) -> float:
        """t_b = 2 v / a_m [s] (3.38), the duration of acceleration and of braking."""
        return 2.0 * self.v_peak / self.a_max

    @property
    def duration(self) -> float:
        """t_e = s_e / v + t_b [s] (3.39)."""
        return self.length / self.v_peak + self.accel_time

    def _evaluate(self, t: ArrayLike, which: int) -> NDArray:
        """s (``which`` :data:`_S`), v (:data:`_V`) or a (:data:`_A`) at ``t``
        (:func:`_sinoid_rows`)."""
        t = _times(t)
        out = np.empty(t.shape)
        _sinoid_rows(np.ascontiguousarray(t.reshape(-1)), which, self._constants, out.reshape(-1))
        return out

    @functools.cached_property
    def _constants(self) -> _SinoidConstants:
        """The closed forms' factors, grouped as the formulas in :func:`_sinoid_rows` use
        them (once per profile)."""
        t_b, t_e, a, v = self.accel_time, self.duration, self.a_max, self.v_peak
        return _SinoidConstants(
            length=self.length, a=a, v=v, t_b=t_b, t_e=t_e, t_v=t_e - t_b,
            w=2.0 * np.pi / t_b, w_half=np.pi / t_b, acc_c=t_b**2 / (8.0 * np.pi**2),
            cruise_c=0.25 * a * t_b**2, t_e2=t_e**2, t_b2x2=2.0 * t_b**2,
            brake_c=t_b**2 / (4.0 * np.pi**2), ramp_c=t_b / (4.0 * np.pi),
        )  # fmt: skip

    def s(self, t: ArrayLike) -> NDArray:
        """Arc length s(t) [m]."""
        return self._evaluate(t, _S)

    def v(self, t: ArrayLike) -> NDArray:
        """Speed s_dot(t) [m/s]."""
        return self._evaluate(t, _V)

    def a(self, t: ArrayLike) -> NDArray:
        """Acceleration s_ddot(t) [m/s^2]."""
        return self._evaluate(t, _A)


_S, _V, _A = 0, 1, 2  # what _sinoid_rows evaluates


class _SinoidConstants(NamedTuple):
    """The factors of :class:`SinoidProfile`'s closed forms that depend on the profile only
    (computed in Python, as the NumPy formulas did: ``t_b**2`` is ``pow``, not ``t_b * t_b``)."""

    length: float
    a: float
    v: float
    t_b: float
    t_e: float
    t_v: float  # t_e - t_b, the start of the braking
    w: float  # 2 pi / t_b
    w_half: float  # pi / t_b
    acc_c: float  # t_b^2 / (8 pi^2)
    cruise_c: float  # a t_b^2 / 4 = s(t_b)
    t_e2: float  # t_e^2
    t_b2x2: float  # 2 t_b^2
    brake_c: float  # t_b^2 / (4 pi^2)
    ramp_c: float  # t_b / (4 pi)


@njit(cache=True, error_model="numpy")
def _sinoid_rows(t, which, k, out):
    """s (``which`` :data:`_S`), v (:data:`_V`) or a (:data:`_A`) of :class:`SinoidProfile`
    at the times ``t``, clamped to [0, t_e]: acceleration until t_b, cruise until t_v, braking
    until t_e, then rest at the goal (3.40-3.48); ``k`` the :class:`_SinoidConstants`."""
    a, v, t_b, t_e, t_v, w = k.a, k.v, k.t_b, k.t_e, k.t_v, k.w
    for n in range(t.shape[0]):
        tau = min(max(t[n], 0.0), t_e)
        phase = 0 if tau <= t_b else (1 if tau <= t_v else 2)
        x = tau - t_v  # time into the braking
        if which == _S:
            if phase == 0:
                value = a * (0.25 * (tau * tau) + k.acc_c * (math.cos(w * tau) - 1.0))  # (3.43)
            elif phase == 1:
                value = v * (tau - t_b) + k.cruise_c  # (3.45), s(t_b) = a t_b^2 / 4
            else:
                value = (0.5 * a) * (
                    t_e * (tau + t_b) - 0.5 * (tau * tau + k.t_e2 + k.t_b2x2)
                    + k.brake_c * (1.0 - math.cos(w * x))
                )  # (3.48)  # fmt: skip
            out[n] = k.length if tau >= t_e else value
        elif which == _V:
            if phase == 0:
                value = a * (0.5 * tau - k.ramp_c * math.sin(w * tau))  # (3.42)
            elif phase == 1:
                value = v  # (3.44)
            else:
                value = v - a * (0.5 * x - k.ramp_c * math.sin(w * x))  # (3.47)
            out[n] = 0.0 if tau >= t_e else value
        else:
            if phase == 0:
                sine = math.sin(k.w_half * tau)
                value = a * (sine * sine)  # (3.41)
            elif phase == 1:
                value = 0.0
            else:
                sine = math.sin(k.w_half * x)
                value = -a * (sine * sine)  # (3.46)
            out[n] = 0.0 if tau >= t_e else value


@dataclass(frozen=True)
class RampProfile:
    """Trapezoidal profile, the thesis' comparison case (figure 3.6).

    Constant acceleration a_m for t_b = v / a_m, cruise, constant braking; t_e = s_e / v + t_b.
    On short paths the speed is lowered to sqrt(s_e a_m). The acceleration jumps (unbounded jerk).
    """

    length: float
    v_max: float
    a_max: float

    def __post_init__(self) -> None:
        for name in ("length", "v_max", "a_max"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))

    @property
    def v_peak(self) -> float:
        """Cruise speed actually reached [m/s]."""
        return min(self.v_max, math.sqrt(self.length * self.a_max))

    @property
    def accel_time(self) -> float:
        """t_b = v / a_m [s]."""
        return self.v_peak / self.a_max

    @property
    def duration(self) -> float:
        """t_e = s_e / v + t_b [s]."""
        return self.length / self.v_peak + self.accel_time

    def _phases(self, t: ArrayLike) -> tuple[NDArray, float, float, float]:
        t_b, t_e = self.accel_time, self.duration
        return np.minimum(np.maximum(_times(t), 0.0), t_e), t_b, t_e - t_b, t_e

    def s(self, t: ArrayLike) -> NDArray:
        """Arc length s(t) [m]."""
        t, t_b, t_v, t_e = self._phases(t)
        a, v = self.a_max, self.v_peak
        s = np.where(
            t <= t_b,
            0.5 * a * t**2,
            np.where(t <= t_v, v * (t - 0.5 * t_b), self.length - 0.5 * a * (t_e - t) ** 2),
        )
        return np.where(t >= t_e, self.length, s)

    def v(self, t: ArrayLike) -> NDArray:
        """Speed s_dot(t) [m/s]."""
        t, t_b, t_v, t_e = self._phases(t)
        a = self.a_max
        v = np.where(t <= t_b, a * t, np.where(t <= t_v, self.v_peak, a * (t_e - t)))
        return np.where(t >= t_e, 0.0, v)

    def a(self, t: ArrayLike) -> NDArray:
        """Acceleration s_ddot(t) [m/s^2]; at the jumps (0, t_b, t_v) the later phase's value."""
        t = _times(t)
        t_b, t_e = self.accel_time, self.duration
        a = np.where(t < t_b, self.a_max, np.where(t < t_e - t_b, 0.0, -self.a_max))
        return np.where((t < 0.0) | (t >= t_e), 0.0, a)


# ------------------------------------------------------------------ curvature-limited profile
# A "pulse" changes the speed from v0 by dv in time T = 2 |dv| / a_max with
# a = a_max sin^2(pi tau), tau = t / T in [0, 1] - one half of the sinoid profile. In normalised
# time its speed fraction is g(tau) and its distance fraction h(tau) (h(1) = 1/2), so it covers
# (v0 + v1) T / 2 = |v1^2 - v0^2| / a_max: the distance of a constant-acceleration ramp with
# a_max / 2. A cruise is a pulse with dv = 0 and any T > 0.


def _g(tau: NDArray) -> NDArray:
    return tau - np.sin(2.0 * np.pi * tau) / (2.0 * np.pi)


def _h(tau: NDArray) -> NDArray:
    return 0.5 * tau**2 + (np.cos(2.0 * np.pi * tau) - 1.0) / (4.0 * np.pi**2)


class CurvatureLimitedProfile:
    """Sinoid-shaped profile that also respects speed limits along a curved path.

    Beyond the thesis (6.3). With the heading along the tangent the body twist is
    (u, v, w) = s_dot (|r'|, 0, phi'), phi' = heading_rate(s); for the exact parametrisation
    |r'| = 1 and phi' = kappa. The path speed s_dot is bounded at every s by

    * translation: s_dot |r'| <= v_max,
    * lateral acceleration: (s_dot |r'|)^2 |kappa| <= a_lat_max,
    * yaw rate: s_dot |phi'| <= yaw_rate_max,
    * wheels (2.11): s_dot |cos(Theta_j) |r'| + l phi'| <= wheel_speed_max for each wheel j,

    and s_ddot by |a| <= a_max. The profile starts and ends at rest, its acceleration is
    continuous and made of sinoid pulses a = +-a_max sin^2(pi tau) (as in :class:`SinoidProfile`),
    and s, v, a are closed forms per segment, so s(duration) = length and the transport time is
    exact.

    Algorithm
    ---------
    1. The limit curve above is evaluated on cells of about `grid_step` along s: at the ends and
       middle of each cell and 8 times per step of the path's arc-length table (which is dense
       at tight turns). Each cell takes the smallest value less a margin of half the local
       second difference, so it stays below the curve between the samples too.
    2. The cell limits are graded on a geometric ladder v_max (1 - speed_resolution)^i; runs of
       cells on one rung form zones, capped by their smallest cell limit.
    3. Junction speeds between zones (0 at both ends) start at the smaller neighbouring cap and are
       lowered by a forward and a backward pass with the pulse's distance law
       |w_{j+1}^2 - w_j^2| <= a_max * zone_length (exact, as for a ramp with a_max / 2).
    4. In every zone the speed rises by one pulse from the entry speed to the highest speed the
       zone allows (its cap, or what its length permits), cruises, and falls by one pulse to the
       exit speed - the sinoid profile itself on one zone. Rises above the larger of entry and
       exit speed by less than a quarter rung are skipped (no tiny pulses).
       Every speed in a zone is below its cap, hence below the limit curve.
    5. Pulses of one sign that follow each other are merged into one pulse where the result
       stays below the cell limits: back to back (same start, end, duration and distance, lower
       jerk), or with a cruise between, which then moves to the higher speed (accelerate early,
       brake late: same distance, less time) - or, if only that does not fit and one of the two
       steps is smaller than a rung, to the lower speed (a little slower, one tiny pulse less).

    On a straight path (no binding limit but v_max) this is exactly :class:`SinoidProfile`. Where
    limits bind, the cruise speeds stay up to one rung below the limit curve; on the example
    tracks and a slalom of 0.2 m radii the duration is within 2 % of the fastest
    constant-acceleration (a_max / 2) profile under the same curve, which pulses of mean
    acceleration a_max / 2 can at best approach.

    Parameters
    ----------
    path
        The path (its `derivatives`, `arc_table` and `length` are used).
    v_max, a_max
        Translational speed [m/s] and peak path acceleration [m/s^2], as for SinoidProfile.
    a_lat_max
        Lateral (centripetal) acceleration limit [m/s^2].
    wheel_speed_max
        Wheel surface speed limit [m/s] (default: the robot's
        ``RobotinoParams().max_wheel_speed``).
    yaw_rate_max
        Yaw rate limit [rad/s] (default: the robot's, ``RobotinoParams().max_yaw_rate``).
    wheel_directions
        Drive directions Theta_j of the wheels [deg] (default: the model's, 150, 270, 30).
    wheel_distance
        Centre-to-wheel distance l [m] (default: the model's, 0.132).
    speed_resolution
        Relative step between plateau speeds, in (0, 0.5].
    grid_step
        Cell size along s for the limit curve [m], > 0.
    """

    def __init__(
        self,
        path: SplinePath,
        v_max: float,
        a_max: float,
        a_lat_max: float = A_LAT_MAX,
        wheel_speed_max: float = WHEEL_SPEED_MAX,
        yaw_rate_max: float = YAW_RATE_MAX,
        *,
        wheel_directions: tuple[float, ...] = WHEEL_DIRECTIONS,
        wheel_distance: float = WHEEL_DISTANCE,
        speed_resolution: float = 0.05,
        grid_step: float = 0.01,
    ) -> None:
        self._path = path
        self._v_max = _positive("v_max", v_max)
        self._a_max = _positive("a_max", a_max)
        self._a_lat_max = _positive("a_lat_max", a_lat_max)
        self._wheel_speed_max = _positive("wheel_speed_max", wheel_speed_max)
        self._yaw_rate_max = _positive("yaw_rate_max", yaw_rate_max)
        self._wheel_distance = _positive("wheel_distance", wheel_distance)
        directions = _wheel_directions(wheel_directions)
        self._wheel_cos = np.cos(np.deg2rad(directions))
        self._wheel_directions = tuple(float(d) for d in directions)
        resolution = _positive("speed_resolution", speed_resolution)
        if resolution > 0.5:
            raise ValueError(f"speed_resolution must be in (0, 0.5], got {speed_resolution!r}")
        self._resolution = resolution
        self._grid_step = _positive("grid_step", grid_step)
        self._length = _positive("path.length", path.length)
        self._plan()

    # ------------------------------------------------------------------------ parameters
    @property
    def path(self) -> SplinePath:
        return self._path

    @property
    def length(self) -> float:
        """Path length [m]."""
        return self._length

    @property
    def v_max(self) -> float:
        return self._v_max

    @property
    def a_max(self) -> float:
        return self._a_max

    @property
    def a_lat_max(self) -> float:
        return self._a_lat_max

    @property
    def wheel_speed_max(self) -> float:
        return self._wheel_speed_max

    @property
    def yaw_rate_max(self) -> float:
        return self._yaw_rate_max

    @property
    def wheel_directions(self) -> tuple[float, ...]:
        return self._wheel_directions

    @property
    def wheel_distance(self) -> float:
        return self._wheel_distance

    @property
    def duration(self) -> float:
        """Transport time [s]."""
        return self._duration

    @property
    def v_peak(self) -> float:
        """Highest speed reached [m/s]."""
        return float(np.max(np.maximum(self._v0, self._v0 + self._dv)))

    @property
    def segment_times(self) -> NDArray:
        """Start times of the pulses and cruises, plus the end time [s]."""
        return np.append(self._t0, self._duration)

    # ------------------------------------------------------------------------ limit curve
    def speed_limit(self, s: ArrayLike) -> NDArray:
        """Upper bound of the path speed s_dot at arc length s [m/s] (all bounds above)."""
        g, cross, phi_rate = _heading_geometry(self._path, s)
        with np.errstate(divide="ignore", over="ignore"):  # straight: no bound (inf)
            limit = np.minimum(self._v_max / g, self._yaw_rate_max / np.abs(phi_rate))
            # (s_dot g)^2 |kappa| with kappa = cross / g^3
            limit = np.minimum(limit, np.sqrt(self._a_lat_max * g / np.abs(cross)))
            return _wheel_speed_limit(
                limit, g, phi_rate, self._wheel_cos, self._wheel_distance, self._wheel_speed_max
            )

    # ------------------------------------------------------------------------ planning
    def _plan(self) -> None:
        a_max, length = self._a_max, self._length
        cells = int(np.clip(np.ceil(length / self._grid_step), 16, 200_000))
        nodes = np.linspace(0.0, length, 2 * cells + 1)
        limit = self.speed_limit(nodes)
        cell_limit = np.minimum(np.minimum(limit[:-1:2], limit[1::2]), limit[2::2])
        # between its samples a smooth limit dips at most |f''| delta^2 / 8 below them, a kink
        # (where the binding wheel changes) about half its second difference: take that margin,
        # from the second differences at the cell's nodes and its neighbours' inner nodes
        d2 = np.abs(np.diff(limit, 2))  # at nodes 1 .. 2 cells - 1
        node_bend = np.concatenate(
            [d2[:1], d2[:1], d2, d2[-1:], d2[-1:]]
        )  # nodes -1 .. 2 cells + 1
        bend = sliding_window_view(node_bend, 5)[::2].max(axis=1)  # nodes 2c - 1 .. 2c + 3
        cell_limit = np.maximum(cell_limit - 0.5 * bend, 0.5 * cell_limit)
        # the path's own table is dense where it turns sharply: sample each of its steps 8
        # times too, less the same margin per step, so narrow dips are not missed
        table = np.asarray(self._path.arc_table, dtype=float)
        extra = table[:-1, None] + np.diff(table)[:, None] * np.linspace(0.0, 1.0, 9)
        value = self.speed_limit(extra)
        margin = 0.5 * np.abs(np.diff(value, 2, axis=1)).max(axis=1, keepdims=True)
        cell = np.minimum((extra * (cells / length)).astype(int), cells - 1)
        np.minimum.at(cell_limit, cell.ravel(), np.maximum(value - margin, 0.5 * value).ravel())
        self._cell_width = length / cells
        self._cell_limit = cell_limit

        # 2. geometric ladder of plateau speeds, zones of equal rung
        log_ratio = math.log1p(-self._resolution)
        rung = np.ceil(np.log(cell_limit / self._v_max) / log_ratio - 1e-9)
        rung = np.maximum(rung, 0.0)
        change = np.flatnonzero(np.diff(rung)) + 1
        first = np.concatenate([[0], change])
        edges = nodes[::2]
        zone_start = edges[first]
        zone_length = np.diff(np.append(zone_start, length))
        cap = np.minimum.reduceat(cell_limit, first)  # at least the zone's rung

        # 3. junction speeds, forward and backward passes with |w1^2 - w0^2| <= a_max * length
        caps = cap.tolist()
        lengths = zone_length.tolist()
        n = len(caps)
        w = [0.0] + [min(caps[j - 1], caps[j]) for j in range(1, n)] + [0.0]
        for j in range(n):
            w[j + 1] = min(w[j + 1], math.sqrt(w[j] ** 2 + a_max * lengths[j]))
        for j in range(n - 1, -1, -1):
            w[j] = min(w[j], math.sqrt(w[j + 1] ** 2 + a_max * lengths[j]))

        # 4. one rise, cruise and fall per zone: segments (v0, dv, T, distance)
        segments: list[list[float]] = []

        def cruise(v: float, distance: float) -> None:
            if distance <= 1e-12 * length or v <= 0.0:  # rounding leftovers of rise + fall
                return
            if segments and segments[-1][1] == 0.0 and segments[-1][0] == v:
                segments[-1][2] += distance / v
                segments[-1][3] += distance
            else:
                segments.append([v, 0.0, distance / v, distance])

        def pulse(v0: float, v1: float) -> None:
            if v1 != v0:
                duration = 2.0 * abs(v1 - v0) / a_max
                segments.append([v0, v1 - v0, duration, 0.5 * (v0 + v1) * duration])

        for j in range(n):
            w_in, w_out, ell = w[j], w[j + 1], lengths[j]
            floor = max(w_in, w_out)
            top = max(floor, min(caps[j], math.sqrt(0.5 * (a_max * ell + w_in**2 + w_out**2))))
            if top - floor < 0.25 * self._resolution * top:  # no pulses of a fraction of a rung
                top = floor
            rise = (top**2 - w_in**2) / a_max
            fall = (top**2 - w_out**2) / a_max
            pulse(w_in, top)
            cruise(top, ell - rise - fall)
            pulse(top, w_out)

        segments = self._smooth(self._merge_runs(segments))
        table = np.array(segments, dtype=float)
        self._v0, self._dv, self._T = table[:, 0], table[:, 1], table[:, 2]
        self._t0 = np.concatenate([[0.0], np.cumsum(self._T)[:-1]])
        self._s0 = np.concatenate([[0.0], np.cumsum(table[:, 3])[:-1]])
        self._duration = float(np.sum(self._T))

    def _pulse_fits(self, s_start: float, v0: float, dv: float) -> bool:
        """Whether the pulse from v0 by dv starting at s_start stays below the cell limits."""
        duration = 2.0 * abs(dv) / self._a_max
        distance = (v0 + 0.5 * dv) * duration
        # samples at most half a cell apart: the pulse covers at most 2 |v| T / n per step
        n = math.ceil(4.0 * distance / self._cell_width) + 2
        tau = np.arange(n) * (1.0 / (n - 1))
        s = s_start + duration * (v0 * tau + dv * _h(tau))
        v = v0 + dv * _g(tau)
        cell = np.minimum((s * (1.0 / self._cell_width)).astype(int), self._cell_limit.size - 1)
        lim = self._cell_limit[cell]
        # the speed between two samples is at most the larger end value (monotone pulse)
        v_hi = np.maximum(v[:-1], v[1:])
        return bool(np.all(v_hi <= np.minimum(lim[:-1], lim[1:]) * (1.0 + 1e-12)))

    def _cruise_fits(self, s0: float, s1: float, v: float) -> bool:
        """Whether a cruise at v over [s0, s1] stays below the cell limits."""
        last = self._cell_limit.size - 1
        i0 = min(int(s0 / self._cell_width), last)
        i1 = min(int(s1 / self._cell_width), last)
        return bool(v <= self._cell_limit[i0 : i1 + 1].min() * (1.0 + 1e-12))

    def _merge_runs(self, segments: list[list[float]]) -> list[list[float]]:
        """Back-to-back pulses of one sign: merge each run whole if that fits (one check)."""
        out: list[list[float]] = []
        s_start = 0.0
        i = 0
        while i < len(segments):
            j = i + 1
            while (
                segments[i][1] != 0.0 and j < len(segments) and segments[j][1] * segments[i][1] > 0
            ):
                j += 1
            run = segments[i:j]
            dv = sum(seg[1] for seg in run)
            if len(run) > 1 and self._pulse_fits(s_start, run[0][0], dv):
                out.append([run[0][0], dv, sum(seg[2] for seg in run), sum(seg[3] for seg in run)])
            else:
                out.extend(run)
            s_start += sum(seg[3] for seg in run)
            i = j
        return out

    def _smooth(self, segments: list[list[float]]) -> list[list[float]]:
        """Step 5: merge pulses of one sign that follow each other (see the class notes)."""
        out: list[list[float]] = []
        starts: list[float] = []  # arc length where each segment of `out` starts
        for seg in segments:
            starts.append(starts[-1] + out[-1][3] if out else 0.0)
            out.append(list(seg))
            while self._merge_tail(out, starts):
                pass
        return out

    def _merge_tail(self, out: list[list[float]], starts: list[float]) -> bool:
        """Merge the last segments of `out` once, if they allow it; whether it did."""
        if len(out) < 2:
            return False
        last, prev = out[-1], out[-2]
        if last[1] == 0.0:  # two cruises at one speed
            if prev[1] == 0.0 and prev[0] == last[0]:
                prev[2] += last[2]
                prev[3] += last[3]
                del out[-1], starts[-1]
                return True
            return False
        if prev[1] * last[1] > 0.0:  # back-to-back pulses: same start, end, time and distance
            if not self._pulse_fits(starts[-2], prev[0], prev[1] + last[1]):
                return False
            prev[1] += last[1]
            prev[2] += last[2]
            prev[3] += last[3]
            del out[-1], starts[-1]
            return True
        if len(out) < 3 or prev[1] != 0.0 or out[-3][1] * last[1] <= 0.0:
            return False
        # pulse, cruise, pulse of one sign -> one pulse with the cruise at the higher speed
        # (accelerate early, brake late): same distance, less time
        first, s_first = out[-3], starts[-3]
        v0, dv = first[0], first[1] + last[1]
        duration = first[2] + last[2]
        pulse = (v0 + 0.5 * dv) * duration
        total = first[3] + prev[3] + last[3]
        cruise = total - pulse
        v1 = v0 + dv
        rising = dv > 0.0
        pulse_first = rising  # accelerate early, brake late
        v_cruise = max(v0, v1)
        ok = self._pulse_fits(s_first if pulse_first else s_first + cruise, v0, dv)
        if ok:
            lo = s_first + pulse if pulse_first else s_first
            ok = self._cruise_fits(lo, lo + cruise, v_cruise)
        if not ok and min(abs(first[1]), abs(last[1])) < self._resolution * min(v0, v1):
            # a step smaller than one rung: rather cruise at the lower speed than keep it (that
            # cruise lies where the speed was higher before, so only the pulse needs a check)
            pulse_first = not rising
            v_cruise = min(v0, v1)
            ok = self._pulse_fits(s_first if pulse_first else s_first + cruise, v0, dv)
        if not ok:
            return False
        pulse_seg = [v0, dv, duration, pulse]
        cruise_seg = [v_cruise, 0.0, cruise / v_cruise, cruise]
        if pulse_first:
            new, new_starts = [pulse_seg, cruise_seg], [s_first, s_first + pulse]
        else:
            new, new_starts = [cruise_seg, pulse_seg], [s_first, s_first + cruise]
        del out[-3:], starts[-3:]
        if new[0][1] == 0.0 and out and out[-1][1] == 0.0 and out[-1][0] == new[0][0]:
            out[-1][2] += new[0][2]  # extend the cruise before
            out[-1][3] += new[0][3]
            new, new_starts = new[1:], new_starts[1:]
        out.extend(new)
        starts.extend(new_starts)
        return True

    # ------------------------------------------------------------------------ evaluation
    def _locate(self, t: ArrayLike) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        t = _times(t)
        tc = np.minimum(np.maximum(t, 0.0), self._duration)
        i = np.clip(np.searchsorted(self._t0, tc, side="right") - 1, 0, self._t0.size - 1)
        tau = np.minimum(np.maximum((tc - self._t0[i]) / self._T[i], 0.0), 1.0)
        return t, i, tau, tc

    def s(self, t: ArrayLike) -> NDArray:
        """Arc length s(t) [m]."""
        t, i, tau, _ = self._locate(t)
        s = self._s0[i] + self._T[i] * (self._v0[i] * tau + self._dv[i] * _h(tau))
        return np.where(t >= self._duration, self._length, s)

    def v(self, t: ArrayLike) -> NDArray:
        """Speed s_dot(t) [m/s]."""
        t, i, tau, _ = self._locate(t)
        v = self._v0[i] + self._dv[i] * _g(tau)
        return np.where(t >= self._duration, 0.0, v)

    def a(self, t: ArrayLike) -> NDArray:
        """Acceleration s_ddot(t) [m/s^2]."""
        t, i, tau, _ = self._locate(t)
        a = self._dv[i] / self._T[i] * (1.0 - np.cos(2.0 * np.pi * tau))
        return np.where(t >= self._duration, 0.0, a)


# ------------------------------------------------------------------ time-optimal bound
@dataclass(frozen=True, eq=False)
class TimeOptimalProfile:
    """Result of :func:`time_optimal_profile`: the fastest speed along the arc-length grid.

    Attributes
    ----------
    s
        Grid nodes along the path, ``0`` to ``length`` [m], uniformly spaced.
    v
        Path speed at the nodes [m/s], 0 at both ends.
    limit
        Velocity limit curve at the nodes [m/s] (``inf`` where nothing bounds the speed).
    t
        Time at which the profile passes each node [s]; ``t[-1]`` is the duration.
    a_max
        Path acceleration limit used [m/s^2].
    """

    s: NDArray = field(repr=False)
    v: NDArray = field(repr=False)
    limit: NDArray = field(repr=False)
    t: NDArray = field(repr=False)
    a_max: float

    @property
    def length(self) -> float:
        """Path length [m]."""
        return float(self.s[-1])

    @property
    def duration(self) -> float:
        """Shortest transport time from rest to rest [s]."""
        return float(self.t[-1])

    @property
    def v_peak(self) -> float:
        """Highest speed at a node [m/s]."""
        return float(np.max(self.v))


def time_optimal_profile(
    path: SplinePath,
    a_max: float,
    wheel_speed_max: float = WHEEL_SPEED_MAX,
    *,
    v_max: float | None = None,
    wheel_directions: tuple[float, ...] = WHEEL_DIRECTIONS,
    wheel_distance: float = WHEEL_DISTANCE,
    grid_step: float = 0.005,
) -> TimeOptimalProfile:
    """Time-optimal path speed from rest to rest under wheel-speed and acceleration limits.

    With the heading along the tangent the body twist is (u, v, w) = s_dot (|r'|, 0, phi'), with
    phi' = heading_rate(s) (the curvature for the exact parametrisation), so the yaw rate is
    curvature x speed and wheel j turns at q_j = s_dot (cos(Theta_j) |r'| + l phi') (2.11). The
    bounds are

    * wheels: |q_j| <= wheel_speed_max for each wheel j, which gives the velocity limit curve
      s_dot <= wheel_speed_max / max_j |cos(Theta_j) |r'| + l phi'|,
    * translation (only if ``v_max`` is given): s_dot |r'| <= v_max,
    * path acceleration: |s_ddot| <= a_max.

    Nothing else is bounded (no jerk, lateral-acceleration or motor-torque limit), so the result is
    a lower bound of the transport time of any controller that respects these limits.

    Method: the phase-plane ("velocity limit curve") forward-backward pass on a uniform
    arc-length grid. The limit curve is sampled at the nodes and the cell midpoints; each cell
    is capped by its smallest sample, each node by its two cells' caps. The forward pass
    v_{i+1}^2 = min(cap_{i+1}^2, v_i^2 + 2 a_max ds) from v_0 = 0, then the backward pass
    v_i^2 = min(v_i^2, v_{i+1}^2 + 2 a_max ds) to v_n = 0 (both as exact min-plus scans). Within a
    cell the fastest motion between its end speeds under its cap is bang-cruise-bang: accelerate
    at a_max, cruise at the cap if it is reached, brake at a_max; its time is taken in closed form,
    so the result is exact (for any grid) wherever the limit curve is constant, e.g. a straight
    line: t = 2 sqrt(L / a_max) when the top speed is not reached, the trapezoid
    t = L / v + v / a_max when it is.

    Parameters
    ----------
    path
        The path (its ``derivatives`` and ``length`` are used), e.g. a
        :class:`~robotino_gym.trajectory.SplinePath`.
    a_max
        Path acceleration limit |s_ddot| [m/s^2], > 0.
    wheel_speed_max
        Wheel surface speed limit [m/s], > 0 (default :data:`WHEEL_SPEED_MAX`, the robot's
        ``RobotinoParams().max_wheel_speed``, 0.942 m/s).
    v_max
        Optional translational speed limit [m/s], > 0; ``None``: only the wheels bound the speed.
    wheel_directions
        Drive directions Theta_j of the wheels [deg] (SPEC 2: 150, 270, 30).
    wheel_distance
        Centre-to-wheel distance l [m], > 0 (SPEC 5: 0.132).
    grid_step
        Largest spacing of the arc-length grid [m], > 0 (at least 16 and at most 2 * 10^6 cells).

    Returns
    -------
    TimeOptimalProfile
        Grid, speeds, limit curve and node times; ``.duration`` is the bound [s].

    Raises
    ------
    ValueError
        If a limit, ``grid_step`` or the path length is not a positive finite number, or
        ``wheel_directions`` is not a non-empty sequence of finite angles.
    """
    a = _positive("a_max", a_max)
    w_max = _positive("wheel_speed_max", wheel_speed_max)
    v_cap = None if v_max is None else _positive("v_max", v_max)
    l_wheel = _positive("wheel_distance", wheel_distance)
    step = _positive("grid_step", grid_step)
    wheel_cos = np.cos(np.deg2rad(_wheel_directions(wheel_directions)))
    length = _positive("path.length", path.length)
    cells = int(np.clip(math.ceil(length / step), 16, 2_000_000))
    ds = length / cells
    samples = np.linspace(0.0, length, 2 * cells + 1)  # nodes and cell midpoints

    g, _, phi_rate = _heading_geometry(path, samples)
    with np.errstate(divide="ignore"):
        limit = np.full(samples.shape, np.inf)
        limit = _wheel_speed_limit(limit, g, phi_rate, wheel_cos, l_wheel, w_max)
        if v_cap is not None:
            limit = np.minimum(limit, v_cap / g)

    cap = np.minimum(np.minimum(limit[:-1:2], limit[1::2]), limit[2::2])  # per cell
    node_cap = np.minimum(np.append(cap, np.inf), np.insert(cap, 0, np.inf))  # per node
    # squared speeds: w_{i+1} = min(B_{i+1}, w_i + c) with w_0 = B_0 = 0 is the min-plus scan
    # w_i = i c + min_{k <= i} (B_k - k c); the same backwards from w_n = 0
    bound = np.square(node_cap)
    bound[0] = bound[-1] = 0.0
    c = 2.0 * a * ds
    k = np.arange(cells + 1, dtype=float)
    w = np.minimum.accumulate(bound - k * c) + k * c
    back = (np.minimum.accumulate((w - k[::-1] * c)[::-1]) + k * c)[::-1]  # index j from the end
    w = np.minimum(w, back)
    v = np.sqrt(np.maximum(w, 0.0))

    # per cell: accelerate from v0, cruise at vp (the cap, if the cell is long enough to reach
    # it), brake to v1; vp^2 <= (v0^2 + v1^2) / 2 + a ds, the meeting point without a cruise
    v0, v1 = v[:-1], v[1:]
    w0, w1 = w[:-1], w[1:]
    peak = np.sqrt(np.maximum(0.5 * (w0 + w1) + a * ds, 0.0))
    vp = np.maximum(np.minimum(cap, peak), np.maximum(v0, v1))
    cruise = np.maximum(ds - (2.0 * vp**2 - w0 - w1) / (2.0 * a), 0.0)
    dt = (2.0 * vp - v0 - v1) / a + np.divide(cruise, vp, out=np.zeros_like(cruise), where=vp > 0.0)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    return TimeOptimalProfile(
        s=np.linspace(0.0, length, cells + 1), v=v, limit=limit[::2], t=t, a_max=a
    )
