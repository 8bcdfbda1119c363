"""Spline path through waypoints, parametrised by arc length (thesis 3.3.1, SPEC section 6).

The path is built in three steps:

1. Natural cubic splines x(k), y(k) over the waypoint index k = 0..n (3.23-3.26), one per
   coordinate, so vertical and looping paths need no special case.
2. Arc length of each piece by quadrature of |r'(k)| (3.34): composite Gauss-Legendre on
   `_TABLE_STEPS` sub-intervals per piece (more near tight turns), which also gives a dense
   table s(k).
3. Re-parametrisation by arc length s, in one of two ways:

   * ``"exact"``: k(s) is the quintic Hermite interpolant of the table (s_i, k_i) with the exact
     derivatives dk/ds = 1/|r'(k_i)| and d2k/ds2 (accurate to 0.1 um, checked); the path is
     r(k(s)), its derivatives follow by the chain rule, so |dr/ds| = 1 and the curve is
     the index spline itself.
   * ``"thesis"``: natural splines x(s), y(s) re-fitted through the waypoints at their arc lengths
     and `intermediate_points` points per piece (3.35-3.37, figure 3.5). This only approximates the
     index curve, and |dr/ds| varies around 1.

Arc lengths outside [0, length] are clamped to the end points everywhere: a preview beyond the goal
is the goal, one before the start is the start. NaN or inf arc lengths raise ValueError.
"""

from __future__ import annotations

import functools
import math
from typing import Literal, NamedTuple

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline, PPoly
from scipy.linalg.lapack import dgtsv

__all__ = ["PathFrame", "SplinePath"]

Reparam = Literal["exact", "thesis"]

_TABLE_STEPS = 16  # sub-intervals per spline piece for the arc-length table
_TABLE_TOL = 1e-7  # [m] position error of k(s) at which a table step is split in four ...
_REFINE_LEVELS = 6  # ... up to this many times
_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(5)  # on [-1, 1]
_DUPLICATE_TOL = 1e-9  # [m] consecutive waypoints closer than this count as equal
_PROJECT_SPACING = 0.02  # [m] coarse sample spacing of project()
_PROJECT_ITERATIONS = 12  # safeguarded Newton steps of project()
_PROJECT_CANDIDATES = 3  # coarse local minima refined by project()
_TWO_PI = 2.0 * math.pi


# ------------------------------------------------------------------------ compiled evaluation
# The path's piecewise polynomials are built as scipy PPoly objects and evaluated by these
# kernels, in one pass over the queries. The arithmetic is PPoly's: the piece holding x (x_i <=
# x < x_(i+1), the last piece from its end on, the first before the start) and the sum of
# c_p (x - x_i)^p over p with the powers built up by multiplication, so the values equal
# PPoly's bit for bit (tests/test_trajectory_spline.py checks it). PPoly's call costs about
# 11 us before its first point and a path frame some 20 NumPy calls more; at a reset they
# were most of the table building. No fast-math flag, so the sums are rounded as in scipy, and
# NumPy's error model (a zero divisor gives inf or nan, as in the NumPy code they replace).


@njit(cache=True, error_model="numpy", inline="always")
def ppoly_piece(breaks: NDArray, x: float, hint: int) -> int:
    """The piece ``i`` of ``x``: ``breaks[i] <= x < breaks[i + 1]``, the last from its end on,
    the first before the start (PPoly's, extrapolating). ``hint`` (a piece) is tried first,
    then the one after it: the piece of the previous query, for queries in ascending order."""
    last = breaks.shape[0] - 2
    for i in (hint, hint + 1):
        if 0 <= i <= last and (i == 0 or breaks[i] <= x) and (i == last or x < breaks[i + 1]):
            return i
    lo, hi = 0, last
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if breaks[mid] <= x:
            lo = mid
        else:
            hi = mid - 1
    return lo


@njit(cache=True, error_model="numpy", inline="always")
def ppoly_value(c: NDArray, i: int, j: int, u: float) -> float:
    """Column ``j`` of piece ``i`` of the cubic or quintic PPoly coefficients ``c`` ``(order,
    pieces, dims)`` at ``u = x - x_i``: PPoly's sum over the powers of ``u``, lowest first."""
    u2 = u * u
    u3 = u2 * u
    if c.shape[0] == 4:
        return 0.0 + c[3, i, j] + c[2, i, j] * u + c[1, i, j] * u2 + c[0, i, j] * u3
    u4 = u3 * u
    u5 = u4 * u
    return (
        0.0 + c[5, i, j] + c[4, i, j] * u + c[3, i, j] * u2 + c[2, i, j] * u3
        + c[1, i, j] * u4 + c[0, i, j] * u5
    )  # fmt: skip


@njit(cache=True, error_model="numpy", inline="always")
def ppoly_slope(c: NDArray, i: int, j: int, u: float) -> float:
    """The first derivative of column ``j`` of the cubic piece ``i`` at ``u``, as PPoly's
    ``nu=1`` sums it: each power's coefficient times the power, then times its exponent."""
    return 0.0 + c[2, i, j] * 1.0 * 1.0 + c[1, i, j] * u * 2.0 + c[0, i, j] * (u * u) * 3.0


@njit(cache=True, error_model="numpy", inline="always")
def _turns(angle: float) -> float:
    """The multiple of 2 pi nearest to ``angle``."""
    return _TWO_PI * np.rint(angle / _TWO_PI)


@njit(cache=True, error_model="numpy")
def _ppoly_rows(breaks: NDArray, c: NDArray, x: NDArray, out: NDArray) -> None:
    """``out[n] = PPoly(c, breaks)(x[n])``, ``c`` ``(order, pieces, dims)``, ``out`` ``(N,
    dims)``."""
    i = 0
    for n in range(x.shape[0]):
        i = ppoly_piece(breaks, x[n], i)
        u = x[n] - breaks[i]
        for j in range(c.shape[2]):
            out[n, j] = ppoly_value(c, i, j, u)


@njit(cache=True, error_model="numpy")
def _native_rows(s, k_breaks, k_c, k_max, jet_breaks, jet_c, exact, out):
    """``out[n]``: r, r', r'' w.r.t. the spline's own parameter at arc length ``s[n]`` (in [0,
    length]): at k = k(s) clamped to [0, k_max] for ``exact``, else at s; ``out`` ``(N, 6)``."""
    i, p = 0, 0
    for n in range(s.shape[0]):
        q = s[n]
        if exact:
            i = ppoly_piece(k_breaks, q, i)
            q = min(max(ppoly_value(k_c, i, 0, q - k_breaks[i]), 0.0), k_max)
        p = ppoly_piece(jet_breaks, q, p)
        u = q - jet_breaks[p]
        for j in range(6):
            out[n, j] = ppoly_value(jet_c, p, j, u)


@njit(cache=True, error_model="numpy")
def _frame_rows(s, k_breaks, k_c, k_max, jet_breaks, jet_c, exact, s_tab, heading_tab, out):
    """The path frame at every ``s``: ``out`` ``(N, 6)`` holds x, y, the tangent dr/ds, the
    heading and its rate d(heading)/ds (:meth:`SplinePath.frame`). The heading is the
    tangent's direction, taken to the turn nearest the unwrapped heading table's at ``s``."""
    _native_rows(s, k_breaks, k_c, k_max, jet_breaks, jet_c, exact, out)
    j = 0
    for n in range(s.shape[0]):
        x1, y1, x2, y2 = out[n, 2], out[n, 3], out[n, 4], out[n, 5]
        speed = math.sqrt(x1 * x1 + y1 * y1)
        cross = x1 * y2 - y1 * x2
        raw = math.atan2(y1, x1)
        j = ppoly_piece(s_tab, s[n], j)
        slope = (heading_tab[j + 1] - heading_tab[j]) / (s_tab[j + 1] - s_tab[j])
        ref = slope * (s[n] - s_tab[j]) + heading_tab[j]
        out[n, 4] = raw + _turns(ref - raw)
        if exact:  # a unit tangent; the rate is the curvature
            out[n, 2], out[n, 3] = x1 / speed, y1 / speed
            out[n, 5] = cross / math.pow(speed, 3.0)
        else:
            out[n, 5] = cross / (x1 * x1 + y1 * y1)


@njit(cache=True, error_model="numpy", inline="always")
def _speed_at(jet_breaks, jet_c, k, p):
    """|r'(k)| of the jet ``(jet_breaks, jet_c)``, and the piece of ``k`` (looked up from
    ``p``)."""
    p = ppoly_piece(jet_breaks, k, p)
    x1 = ppoly_value(jet_c, p, 2, k - jet_breaks[p])
    y1 = ppoly_value(jet_c, p, 3, k - jet_breaks[p])
    return math.sqrt(x1 * x1 + y1 * y1), p


@njit(cache=True, error_model="numpy")
def _gauss_speeds(jet_breaks, jet_c, k_tab, nodes, out):
    """|r'(k)| at the Gauss-Legendre ``nodes`` (on [-1, 1]) of both halves of every table
    step ``k_tab[i] .. k_tab[i + 1]``: ``out`` ``(steps, 2, nodes)``."""
    p = 0
    for i in range(k_tab.shape[0] - 1):
        quarter = 0.25 * (k_tab[i + 1] - k_tab[i])
        for h in range(2):
            centre = k_tab[i] + quarter * (1.0 + 2.0 * h)
            for g in range(nodes.shape[0]):
                out[i, h, g], p = _speed_at(jet_breaks, jet_c, centre + quarter * nodes[g], p)


@njit(cache=True, error_model="numpy")
def _inverse_table(jet_breaks, jet_c, k_tab, jet_tab, weighted, s_tab, k_c, error):
    """The arc-length table and its inverse (:meth:`SplinePath._table`): ``s_tab`` from the
    steps' quadrature sums ``weighted`` ``(steps, 2)`` (the Gauss weights applied to
    :func:`_gauss_speeds`), the quintic Hermite k(s) through ``(s_tab, k_tab)`` with dk/ds =
    1/|r'| and d2k/ds2 = -r'.r''/|r'|^4 into ``k_c`` ``(6, steps, 1)`` (PPoly's layout), and
    each step's position error of k(s) at its middle into ``error``."""
    steps = k_tab.shape[0] - 1
    s_tab[0] = 0.0
    for i in range(steps):
        quarter = 0.25 * (k_tab[i + 1] - k_tab[i])
        s_tab[i + 1] = s_tab[i] + (quarter * weighted[i, 0] + quarter * weighted[i, 1])
    for i in range(steps):
        h = s_tab[i + 1] - s_tab[i]
        y0, y1 = k_tab[i], k_tab[i + 1]
        m0, c0 = _inverse_slopes(jet_tab, i)
        m1, c1 = _inverse_slopes(jet_tab, i + 1)
        d0 = y1 - y0 - m0 * h - 0.5 * c0 * (h * h)  # what the cubic terms must add at s_i+1
        d1 = (m1 - m0 - c0 * h) * h
        d2 = (c1 - c0) * (h * h)
        k_c[0, i, 0] = (6.0 * d0 - 3.0 * d1 + 0.5 * d2) / math.pow(h, 5.0)
        k_c[1, i, 0] = (-15.0 * d0 + 7.0 * d1 - d2) / math.pow(h, 4.0)
        k_c[2, i, 0] = (10.0 * d0 - 4.0 * d1 + 0.5 * d2) / math.pow(h, 3.0)
        k_c[3, i, 0] = 0.5 * c0
        k_c[4, i, 0] = m0
        k_c[5, i, 0] = y0
    p, q = 0, 0
    for i in range(steps):  # k(s) at the step's middle in s against the middle in k
        quarter = 0.25 * (k_tab[i + 1] - k_tab[i])
        s_mid = s_tab[i] + quarter * weighted[i, 0]
        p = ppoly_piece(s_tab, s_mid, p)
        middle = k_tab[i] + 0.5 * (k_tab[i + 1] - k_tab[i])
        miss = abs(ppoly_value(k_c, p, 0, s_mid - s_tab[p]) - middle)
        speed, q = _speed_at(jet_breaks, jet_c, middle, q)
        error[i] = miss * speed


@njit(cache=True, error_model="numpy", inline="always")
def _inverse_slopes(jet_tab, i):
    """dk/ds and d2k/ds2 at table row ``i`` of the index spline's jet."""
    x1, y1, x2, y2 = jet_tab[i, 2], jet_tab[i, 3], jet_tab[i, 4], jet_tab[i, 5]
    speed = math.sqrt(x1 * x1 + y1 * y1)
    return 1.0 / speed, -(x1 * x2 + y1 * y2) / math.pow(speed, 4.0)


@njit(cache=True, error_model="numpy")
def _first_cusp(tangents):
    """Index of the first tangent that reverses against the one before or vanishes against
    the path's typical speed, -1 if none (:meth:`SplinePath._check_cusps`)."""
    top = 0.0
    for i in range(tangents.shape[0]):
        x, y = tangents[i, 0], tangents[i, 1]
        top = max(top, math.sqrt(x * x + y * y))
    for i in range(1, tangents.shape[0]):
        x, y = tangents[i, 0], tangents[i, 1]
        turn = x * tangents[i - 1, 0] + y * tangents[i - 1, 1]
        if math.sqrt(x * x + y * y) <= 1e-9 * top or turn <= 0.0:
            return i
    return -1


@njit(cache=True, error_model="numpy")
def _heading_table(tangents, out):
    """The tangents' directions, unwrapped along the table (each turn from one to the next
    reduced to [-pi, pi])."""
    raw0 = math.atan2(tangents[0, 1], tangents[0, 0])
    out[0], prev, total = raw0, raw0, 0.0
    for i in range(1, tangents.shape[0]):
        raw = math.atan2(tangents[i, 1], tangents[i, 0])
        turn = raw - prev
        turn -= _turns(turn)
        total = turn if i == 1 else total + turn
        out[i] = raw0 + total
        prev = raw


def _at(poly: PPoly, x: ArrayLike) -> NDArray:
    """``poly(x)`` (:func:`_ppoly_rows`): shape ``x.shape`` plus the values' shape."""
    x = np.asarray(x, dtype=float)
    c = np.ascontiguousarray(poly.c, dtype=float)
    if c.shape[0] not in (4, 6):
        raise ValueError(f"only cubic and quintic pieces are evaluated, got order {c.shape[0]}")
    value_shape = c.shape[2:]
    c = c.reshape(c.shape[0], c.shape[1], -1)
    out = np.empty((x.size, c.shape[2]))
    _ppoly_rows(poly.x, c, np.ascontiguousarray(x.reshape(-1)), out)
    return out.reshape(x.shape + value_shape)


def _cross(a: NDArray, b: NDArray) -> NDArray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _dot(a: NDArray, b: NDArray) -> NDArray:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def _norm(a: NDArray) -> NDArray:
    return np.sqrt(a[..., 0] ** 2 + a[..., 1] ** 2)


def _curvature_of(r1: NDArray, r2: NDArray) -> NDArray:
    """Signed curvature from a curve's first and second derivatives (any parameter)."""
    return _cross(r1, r2) / _norm(r1) ** 3


def _jet(spline: PPoly) -> PPoly:
    """The cubic r(u) (values of shape (2,)) and its two derivatives as one PPoly of (6,)."""
    c = spline.c  # (4, pieces, 2), highest power first
    zero = np.zeros_like(c[0])
    first = np.stack([zero, 3.0 * c[0], 2.0 * c[1], c[2]])
    second = np.stack([zero, zero, 6.0 * c[0], 2.0 * c[1]])
    return PPoly.construct_fast(np.concatenate([c, first, second], axis=-1), spline.x)


def _validate_waypoints(waypoints: ArrayLike) -> NDArray:
    try:
        wp = np.array(waypoints, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"waypoints must be an array of shape (n, 2), got {waypoints!r}") from exc
    if wp.ndim != 2 or wp.shape[1] != 2 or wp.shape[0] < 2:
        raise ValueError(
            f"waypoints must have shape (n, 2) with n >= 2 (at least two points), "
            f"got shape {wp.shape}"
        )
    bad = ~np.isfinite(wp).all(axis=1)
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"waypoints[{j}] = {wp[j].tolist()} is not finite; all coordinates must be finite "
            "numbers (no NaN or inf)"
        )
    step = np.hypot(*np.diff(wp, axis=0).T)
    dup = step <= _DUPLICATE_TOL
    if dup.any():
        j = int(np.flatnonzero(dup)[0])
        raise ValueError(
            f"waypoints[{j}] = {wp[j].tolist()} and waypoints[{j + 1}] = {wp[j + 1].tolist()} "
            f"coincide; consecutive waypoints must be more than {_DUPLICATE_TOL} m apart"
        )
    wp.setflags(write=False)
    return wp


def natural_index_spline(waypoints: NDArray[np.float64]) -> PPoly:
    """The natural cubic spline through ``waypoints`` ``(n + 1, 2)`` over the index ``k = 0 ...
    n`` (3.23)-(3.26), shared by the planner's checks and :class:`SplinePath`: a task's final
    waypoints are checked, then fitted, so the last few splines are kept (the same object for
    the same waypoints)."""
    wp = np.ascontiguousarray(waypoints, dtype=float)
    return _index_spline(wp.tobytes(), wp.shape)


@functools.lru_cache(maxsize=8)
def _index_spline(data: bytes, shape: tuple[int, ...]) -> PPoly:
    """``CubicSpline(arange(n + 1), wp, axis=0, bc_type="natural")``, the same coefficients
    bit for bit, without its input checks (which cost more than the solve). The slopes at the
    knots solve CubicSpline's tridiagonal system with LAPACK's ``gtsv``, as its
    ``solve_banded`` does: on unit knot spacing the end rows are (2, 1) and (1, 2), the inner
    rows (1, 4, 1). The cubic on each piece follows from the end values and slopes."""
    wp = np.frombuffer(data, dtype=float).reshape(shape)
    slope = np.diff(wp, axis=0)
    n = shape[0]
    diagonal = np.full(n, 4.0)
    diagonal[0] = diagonal[-1] = 2.0
    rhs = np.empty(shape)
    rhs[1:-1] = 3.0 * (slope[:-1] + slope[1:])
    rhs[0], rhs[-1] = 3.0 * slope[0], 3.0 * slope[-1]
    off = np.ones(n - 1)
    *_, d, info = dgtsv(off, diagonal, off.copy(), rhs, 1, 1, 1, 1)
    if info != 0:  # the matrix is diagonally dominant: never singular
        raise np.linalg.LinAlgError(f"LAPACK gtsv failed with info = {info}")
    t = d[:-1] + d[1:] - 2.0 * slope
    c = np.stack([t, slope - d[:-1] - t, d[:-1], wp[:-1]])
    return PPoly.construct_fast(c, np.arange(shape[0], dtype=float))


class PathFrame(NamedTuple):
    """The path at arc lengths ``s``: :meth:`SplinePath.frame`'s result."""

    position: NDArray
    """Points r(s), shape s.shape + (2,) [m]."""
    tangent: NDArray
    """Tangents dr/ds, shape s.shape + (2,) (unit vectors for ``reparam="exact"``)."""
    heading: NDArray
    """Tangent directions, shape s.shape [rad], continuous along s."""
    heading_rate: NDArray
    """d(heading)/ds, shape s.shape [rad/m]."""


class SplinePath:
    """Natural cubic spline path through waypoints, evaluated by arc length.

    Parameters
    ----------
    waypoints
        Array of shape (n + 1, 2), n >= 1, in metres; consecutive points must differ.
    reparam
        ``"exact"`` (arc-length table, |dr/ds| = 1) or ``"thesis"`` (splines x(s), y(s)
        re-fitted through the knots, figure 3.5).
    intermediate_points
        Extra fitting points per piece for ``reparam="thesis"`` (the thesis uses 0 or 1);
        ignored by ``"exact"``.

    Notes
    -----
    Every method taking arc lengths `s` accepts any array shape, clamps `s` to [0, length] and
    raises ValueError on NaN or inf. Vector results have a trailing axis of size 2.
    """

    def __init__(
        self,
        waypoints: ArrayLike,
        reparam: Reparam = "exact",
        intermediate_points: int = 1,
    ) -> None:
        if reparam not in ("exact", "thesis"):
            raise ValueError(f"reparam must be 'exact' or 'thesis', got {reparam!r}")
        if (
            isinstance(intermediate_points, bool)
            or not isinstance(intermediate_points, (int, np.integer))
            or intermediate_points < 0
        ):
            raise ValueError(
                f"intermediate_points must be an integer >= 0, got {intermediate_points!r}"
            )
        wp = _validate_waypoints(waypoints)
        n = wp.shape[0] - 1
        self._waypoints = wp
        self._reparam: Reparam = reparam
        self._intermediate = int(intermediate_points)

        # (3.23)-(3.26): x(k) and y(k), natural end conditions S'' = 0 (3.21, SPEC erratum 3.20)
        index_spline = natural_index_spline(wp)
        jet_k = _jet(index_spline)

        # arc-length table: (3.34) by composite Gauss-Legendre quadrature per sub-interval
        steps = _TABLE_STEPS
        if reparam == "thesis":  # intermediate points must lie on the table
            steps = (self._intermediate + 1) * -(-_TABLE_STEPS // (self._intermediate + 1))
        base = np.linspace(0.0, n, n * steps + 1)
        jet_base = _at(jet_k, base)
        if steps == _TABLE_STEPS:
            self._check_cusps(jet_base[:, 2:4], base)
        else:  # the turn-back test always on 16 steps per piece (the planner relies on that)
            k_cusp = np.linspace(0.0, n, n * _TABLE_STEPS + 1)
            self._check_cusps(_at(jet_k, k_cusp)[:, 2:4], k_cusp)
        k_tab, is_base, s_tab, jet_tab, k_c = self._table(jet_k, base, jet_base)
        s_base = s_tab[is_base]
        self._knots = s_base[::steps].copy()
        self._knots.setflags(write=False)
        self._length = float(s_tab[-1])

        # what the kernels evaluate (_native_rows): the spline's jet over its own parameter, for
        # "exact" behind k(s), a quintic over the arc-length table
        if reparam == "exact":
            self._k_c = k_c
            self._jet_breaks, self._jet_c = jet_k.x, jet_k.c
            tangent_tab = jet_tab[:, 2:4]
        else:
            # (3.35)-(3.37): x(s), y(s) through the knots and the intermediate points
            stride = steps // (self._intermediate + 1)
            fit_s = s_base[::stride]
            fit_r = _at(index_spline, base[::stride])
            fit_r[:: self._intermediate + 1] = wp  # the knots exactly
            jet_s = _jet(CubicSpline(fit_s, fit_r, axis=0, bc_type="natural"))
            self._k_c = np.zeros((6, 1, 1))  # unused
            self._jet_breaks, self._jet_c = jet_s.x, np.ascontiguousarray(jet_s.c)
            tangent_tab = _at(jet_s, s_tab)[:, 2:4]
            self._check_cusps(tangent_tab, k_tab)
        # unwrapped heading table: makes heading(s) continuous in s for any query shape
        s_tab.setflags(write=False)
        self._s_tab = s_tab
        self._heading_tab = np.empty(s_tab.size)
        _heading_table(np.ascontiguousarray(tangent_tab), self._heading_tab)

    @staticmethod
    def _table(
        jet_k: PPoly, k_tab: NDArray, jet_tab: NDArray
    ) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:
        """Arc-length table s(k) by quadrature (3.34) and its inverse k(s), refined as needed.

        k(s) is the quintic Hermite interpolant through the table with the exact derivatives
        dk/ds = 1/|r'| and d2k/ds2 = -r'.r''/|r'|^4. Each step is checked at its middle, where
        s is known by quadrature too; steps whose position error exceeds `_TABLE_TOL` (near
        tight turns, where |r'(k)| dips) are split in four, up to `_REFINE_LEVELS` times.
        Returns k, a mask of the original nodes, s, the index-spline jet at k and k(s)'s PPoly
        coefficients ``(6, steps, 1)`` over s.
        """
        is_base = np.ones(k_tab.size, dtype=bool)
        jet_c = np.ascontiguousarray(jet_k.c)
        for level in range(_REFINE_LEVELS + 1):
            speeds = np.empty((k_tab.size - 1, 2, _GAUSS_NODES.size))
            _gauss_speeds(jet_k.x, jet_c, k_tab, _GAUSS_NODES, speeds)
            weighted = speeds @ _GAUSS_WEIGHTS  # NumPy's dot product of the weights
            s_tab, k_c = np.empty(k_tab.size), np.empty((6, k_tab.size - 1, 1))
            error = np.empty(k_tab.size - 1)
            _inverse_table(jet_k.x, jet_c, k_tab, jet_tab, weighted, s_tab, k_c, error)
            if level == _REFINE_LEVELS:
                break
            bad = np.flatnonzero(error > _TABLE_TOL)
            if not bad.size:
                break
            step = np.diff(k_tab)
            new = (k_tab[bad, None] + step[bad, None] * np.array([0.25, 0.5, 0.75])).ravel()
            order = np.argsort(np.concatenate([k_tab, new]), kind="stable")
            k_tab = np.concatenate([k_tab, new])[order]
            is_base = np.concatenate([is_base, np.zeros(new.size, dtype=bool)])[order]
            jet_tab = _at(jet_k, k_tab)
        return k_tab, is_base, s_tab, jet_tab, k_c

    @staticmethod
    def _check_cusps(tangents: NDArray, k_tab: NDArray) -> None:
        """Reject paths that stop and reverse: their heading is undefined there. (A stop: the
        speed vanishes against the path's typical speed; a sample that lands exactly on the
        turning point has a tiny but non-zero speed and a positive dot product.)"""
        bad = _first_cusp(np.ascontiguousarray(tangents))
        if bad >= 0:
            raise ValueError(
                f"waypoints give a spline that stops and reverses (a cusp) near waypoint index "
                f"k = {float(k_tab[bad]):.2f}; its heading is undefined there. Space the "
                "waypoints so that the path does not turn back on itself"
            )

    # ---------------------------------------------------------------------------- properties
    @property
    def waypoints(self) -> NDArray:
        """Waypoints, shape (n + 1, 2) [m] (read-only)."""
        return self._waypoints

    @property
    def reparam(self) -> Reparam:
        """Arc-length parametrisation, ``"exact"`` or ``"thesis"``."""
        return self._reparam

    @property
    def intermediate_points(self) -> int:
        """Fitting points per piece between knots (``"thesis"`` only)."""
        return self._intermediate

    @property
    def length(self) -> float:
        """Arc length of the index spline from first to last waypoint [m] (3.34)."""
        return self._length

    @property
    def knots(self) -> NDArray:
        """Arc length at each waypoint, shape (n + 1,) [m]; knots[0] = 0, knots[-1] = length."""
        return self._knots

    @property
    def arc_table(self) -> NDArray:
        """Arc lengths of the internal table [m] (read-only): 16 steps per piece, finer where
        |r'(k)| changes fast (tight turns). Sample here to catch sharp features of the path."""
        return self._s_tab

    def __repr__(self) -> str:
        return (
            f"SplinePath({self._waypoints.shape[0]} waypoints, length={self._length:.4f} m, "
            f"reparam={self._reparam!r})"
        )

    # ---------------------------------------------------------------------------- evaluation
    def _clamp(self, s: ArrayLike, name: str = "s") -> NDArray:
        s = np.asarray(s, dtype=float)
        if not np.isfinite(s).all():
            bad = np.flatnonzero(~np.isfinite(s.ravel()))[0]
            raise ValueError(
                f"{name} must be finite (clamped to [0, {self._length:.6g}] m), "
                f"got {s.ravel()[bad]} at flat index {bad}"
            )
        return np.minimum(np.maximum(s, 0.0), self._length)

    def _rows(self, s: NDArray) -> tuple[NDArray, NDArray]:
        """``s`` (in [0, length]) flattened as the kernels take it, and their output rows."""
        q = np.ascontiguousarray(s.reshape(-1))
        return q, np.empty((q.size, 6))

    def _spline(self) -> tuple[NDArray, NDArray, float, NDArray, NDArray, bool]:
        """The kernels' arguments describing the spline (:func:`_native_rows`)."""
        k_max = float(self._waypoints.shape[0] - 1)
        return (self._s_tab, self._k_c, k_max, self._jet_breaks, self._jet_c,
                self._reparam == "exact")  # fmt: skip

    def _position(self, s: NDArray) -> NDArray:
        return self._native(s)[0]

    def _native(self, s: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """r, r', r'' w.r.t. the spline's own parameter (k for "exact", s for "thesis")."""
        q, jet = self._rows(s)
        _native_rows(q, *self._spline(), jet)
        jet = jet.reshape(*s.shape, 6)
        return jet[..., 0:2], jet[..., 2:4], jet[..., 4:6]

    def _derivatives(self, s: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        r, r1, r2 = self._native(s)
        if self._reparam == "thesis":
            return r, r1, r2
        dk = 1.0 / _norm(r1)  # dk/ds
        ddk = -_dot(r1, r2) * dk**4  # d2k/ds2
        return r, r1 * dk[..., None], r2 * (dk**2)[..., None] + r1 * ddk[..., None]

    def position(self, s: ArrayLike) -> NDArray:
        """Point r(s) on the path, shape s.shape + (2,) [m]."""
        return self._position(self._clamp(s))

    def derivatives(self, s: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
        """Position r, tangent dr/ds and second derivative d2r/ds2, each shape s.shape + (2,)."""
        return self._derivatives(self._clamp(s))

    def tangent(self, s: ArrayLike) -> NDArray:
        """Tangent dr/ds, shape s.shape + (2,); a unit vector for ``reparam="exact"``."""
        return self.frame(s).tangent

    def heading(self, s: ArrayLike) -> NDArray:
        """Tangent direction atan2(dy/ds, dx/ds) (3.53) [rad], continuous along s.

        heading(0) lies in (-pi, pi]; further on the angle is unwrapped, so a path that loops
        twice ends near heading(0) + 4 pi.
        """
        return self.frame(s).heading

    def curvature(self, s: ArrayLike) -> NDArray:
        """Signed curvature kappa = (x'y'' - y'x'')/|r'|^3 [1/m], positive turning left."""
        _, r1, r2 = self._native(self._clamp(s))
        return _curvature_of(r1, r2)

    def heading_rate(self, s: ArrayLike) -> NDArray:
        """d(heading)/ds = (x'y'' - y'x'')/|r'|^2 with derivatives w.r.t. s [rad/m].

        The feed-forward yaw rate is s_dot times this (SPEC 6.6, erratum 4.10). It equals the
        curvature for ``reparam="exact"``; for ``"thesis"`` it differs by the factor |r'(s)|.
        """
        return self.frame(s).heading_rate

    def frame(self, s: ArrayLike) -> PathFrame:
        """Position, tangent, heading and heading rate at ``s`` from one evaluation of the
        spline: the values of :meth:`position`, :meth:`tangent`, :meth:`heading` and
        :meth:`heading_rate`, for sampling all four on one grid."""
        s = self._clamp(s)
        q, f = self._rows(s)
        _frame_rows(q, *self._spline(), self._s_tab, self._heading_tab, f)  # (3.53), SPEC 6.6
        f = f.reshape(*s.shape, 6)
        return PathFrame(f[..., 0:2], f[..., 2:4], f[..., 4][()], f[..., 5][()])  # scalars at 0-d

    # ---------------------------------------------------------------------------- projection
    def project(self, points: ArrayLike, s_guess: ArrayLike, window: ArrayLike) -> NDArray:
        """Arc length of the path point nearest to each point, searched near a guess.

        Only [s_guess - window, s_guess + window] (clipped to [0, length]) is searched, so a path
        that crosses itself is measured on the branch the guess points to. The window is sampled
        every ~2 cm (at most 513 samples), then the three best local minima are refined by
        safeguarded Newton steps on (r(s) - p) . r'(s) = 0 to machine precision.

        Parameters
        ----------
        points
            Shape (..., 2) [m].
        s_guess
            Arc lengths broadcastable to points.shape[:-1] [m]; clamped to [0, length].
        window
            Positive half width of the search interval [m], broadcastable likewise.

        Returns
        -------
        Arc lengths, shape broadcast(points.shape[:-1], s_guess.shape, window.shape).
        """
        p = np.asarray(points, dtype=float)
        if p.ndim < 1 or p.shape[-1] != 2:
            raise ValueError(f"points must have shape (..., 2), got shape {p.shape}")
        if not np.isfinite(p).all():
            raise ValueError("points must be finite (no NaN or inf)")
        guess = self._clamp(s_guess, "s_guess")
        w = np.asarray(window, dtype=float)
        if not (np.isfinite(w).all() and (w > 0.0).all()):
            raise ValueError(f"window must be positive and finite [m], got {window!r}")
        shape = np.broadcast_shapes(p.shape[:-1], guess.shape, w.shape)
        p = np.broadcast_to(p, (*shape, 2))[..., None, :]
        lo = np.broadcast_to(np.maximum(guess - w, 0.0), shape)
        hi = np.broadcast_to(np.minimum(guess + w, self._length), shape)

        # coarse search on an even grid across each window; the best few local minima
        n = int(np.clip(np.ceil(float(np.max(hi - lo)) / _PROJECT_SPACING), 16, 512)) + 1
        u = np.linspace(0.0, 1.0, n)
        grid = lo[..., None] + (hi - lo)[..., None] * u
        offset = self._position(grid) - p
        d2 = _dot(offset, offset)
        inf = np.full((*shape, 1), np.inf)
        padded = np.concatenate([inf, d2, inf], axis=-1)
        minima = np.where((d2 <= padded[..., :-2]) & (d2 <= padded[..., 2:]), d2, np.inf)
        i = np.argsort(minima, axis=-1)[..., :_PROJECT_CANDIDATES]
        i = np.where(np.isfinite(np.take_along_axis(minima, i, axis=-1)), i, i[..., :1])
        s = np.take_along_axis(grid, i, axis=-1)
        a = np.take_along_axis(grid, np.maximum(i - 1, 0), axis=-1)
        b = np.take_along_axis(grid, np.minimum(i + 1, n - 1), axis=-1)
        coarse_d2 = np.take_along_axis(d2, i, axis=-1)

        # safeguarded Newton on f(s) = (r - p) . r', bracket [a, b] kept by the sign of f
        tol = 1e-13 * max(self._length, 1.0)
        coarse = s
        for _ in range(_PROJECT_ITERATIONS):
            r, r1, r2 = self._derivatives(s)
            d = r - p
            f = _dot(d, r1)
            fp = _dot(r1, r1) + _dot(d, r2)
            b = np.where(f > 0.0, s, b)
            a = np.where(f > 0.0, a, s)
            with np.errstate(divide="ignore", invalid="ignore"):
                newton = s - f / fp
            ok = (fp > 0.0) & (newton >= a) & (newton <= b)
            s_new = np.where(ok, newton, 0.5 * (a + b))
            done = np.max(np.abs(s_new - s), initial=0.0) <= tol
            s = s_new
            if done:
                break
        offset = self._position(s) - p
        refined_d2 = _dot(offset, offset)
        s = np.where(refined_d2 <= coarse_d2, s, coarse)
        best = np.argmin(np.minimum(refined_d2, coarse_d2), axis=-1)[..., None]
        return np.take_along_axis(s, best, axis=-1)[..., 0]

    def deviation(
        self, points: ArrayLike, s_guess: ArrayLike, window: ArrayLike
    ) -> tuple[NDArray, NDArray]:
        """Distance [m] from each point to the path and the arc length of the nearest point.

        Same arguments and search window as :meth:`project`.
        """
        s = self.project(points, s_guess, window)
        p = np.asarray(points, dtype=float)
        distance = _norm(self.position(s) - p)
        return distance, s
