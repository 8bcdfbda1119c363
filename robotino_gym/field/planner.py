"""Shortest collision-free paths on the field, reduced to waypoints for the spline.

Method: a visibility graph. The configuration space of the robot disk is the field shrunk by
``R = robot_radius + clearance`` at the walls, minus every rectangle grown by ``R`` (a rounded
rectangle). A shortest path in it is a polyline that bends only around obstacles, so the graph's
nodes are the corners of a polygon circumscribing each grown rectangle (``ARC_SIDES`` sides per
full turn), and an edge joins two nodes whose segment keeps a distance of at least ``R`` from
every rectangle (an exact segment-to-rectangle distance, not a test against the polygons). All
pairs of shortest node-to-node paths are computed once per layout with
``scipy.sparse.csgraph.shortest_path`` and cached; a query only tests which nodes the start and
goal see and minimises ``|start - i| + D[i, j] + |j - goal|``.

Why not A* on a grid: a grid path is up to 8 % (8-connected) longer than the true one, needs
smoothing and pruning to become a few waypoints, and a fine grid over 5.6 m costs tens of
milliseconds per query. The visibility graph is exact for polygons, yields the few bend points
the spline needs natively, and its length exceeds the true shortest path around the rounded
corners only by the circumscription, ``2 R (n/4) tan(pi/n) - R pi/2`` per quarter turn
(0.02 m per 90 deg turn at R = 0.235 m, n = 8).

The natural cubic spline through the bend points (over the waypoint index, SPEC section 6) can
cut a corner, overshoot, or turn back where a short piece sits between long ones. So the polyline
is first graded (segments longer than ``CHORD_RATIO`` times a neighbour are halved), then the
spline is sampled and checked against the obstacles with ``robot_radius + spline_margin *
clearance`` and for reversing tangents (the test :class:`robotino_gym.trajectory.SplinePath`
applies); faulty pieces and their neighbours are split at their midpoints, a bounded number of
times. Every added waypoint lies on the collision-free polyline. The check evaluates the spline
over the index directly (:func:`robotino_gym.trajectory.spline.natural_index_spline`, the very
spline ``SplinePath`` then builds on, without its arc-length table).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import csr_array
from scipy.sparse.csgraph import shortest_path

from robotino_gym._jit import CONTRACT
from robotino_gym.field.geometry import Boxes, Obstacle, segment_box_gap
from robotino_gym.field.llsf import ROBOT_RADIUS, Field, LLSFField, Location, nearest_surface
from robotino_gym.trajectory.spline import (
    natural_index_spline,
    ppoly_piece,
    ppoly_slope,
    ppoly_value,
)

__all__ = ["ARC_SIDES", "PlannedPath", "Task", "plan", "random_task", "spline_points"]

FieldLike = Field | LLSFField

ARC_SIDES = 8  # sides of the polygon circumscribing the disk of radius R, multiple of 4
SAMPLE_SPACING = 0.01  # [m], spline samples for the obstacle check (chord length / piece)
MAX_REFINEMENTS = 8  # rounds of midpoint insertion before giving up
REVERSAL_DEG = 150.0  # [deg], a turn of the shortest path that a spline cannot follow
GEOMETRY_TOLERANCE = 1e-9  # [m], below this a distance short of its bound is rounding
CHORD_RATIO = 2.0  # longest allowed ratio of neighbouring waypoint spacings, see _grade
_TOL = 1e-9  # [m], geometric tolerance of the edge and node tests


@dataclass(frozen=True, eq=False)
class PlannedPath:
    """Result of :func:`plan`.

    Attributes
    ----------
    polyline:
        ``(m, 2)`` shortest path [m]: start, the bend points, goal.
    waypoints:
        ``(k, 2)`` spline waypoints [m]: the polyline with points added on it, to even out the
        spacing and where the spline through the bend points alone came too close to an
        obstacle.
    min_clearance:
        Least distance [m] of the sampled spline to any obstacle surface.
    nearest:
        Name of the obstacle at ``min_clearance``.
    """

    polyline: NDArray[np.float64] = dataclasses.field(repr=False)
    waypoints: NDArray[np.float64] = dataclasses.field(repr=False)
    min_clearance: float
    nearest: str

    @property
    def length(self) -> float:
        """Polyline length [m] (the shortest path length; the spline is a little longer)."""
        return float(np.sum(np.linalg.norm(np.diff(self.polyline, axis=0), axis=1)))

    @property
    def start(self) -> NDArray[np.float64]:
        return self.polyline[0]

    @property
    def goal(self) -> NDArray[np.float64]:
        return self.polyline[-1]


@dataclass(frozen=True, eq=False)
class Task:
    """A transport task: two named locations and the planned path between them."""

    start: str
    goal: str
    start_pose: Location
    goal_pose: Location
    path: PlannedPath

    @property
    def waypoints(self) -> NDArray[np.float64]:
        return self.path.waypoints


@dataclass(frozen=True, eq=False)
class _Graph:
    """The layout-dependent part of the planner, cached per (layout, R)."""

    nodes: NDArray[np.float64]  # (V, 2) [m]
    dist: NDArray[np.float64]  # (V, V) shortest node-to-node path lengths [m], inf if none
    pred: NDArray[np.int32]  # (V, V) predecessors, -9999 if none


def _polygon_nodes(boxes: Boxes, inflate: float) -> NDArray[np.float64]:
    """Corners of polygons circumscribing each rectangle grown by ``inflate``, ``(M*n, 2)``."""
    n = ARC_SIDES
    theta = (np.arange(n) + 0.5) * (2.0 * np.pi / n)
    direction = np.stack((np.cos(theta), np.sin(theta)), axis=-1)  # (n, 2), none on an axis
    local = np.sign(direction) * boxes.half[:, None, :] + inflate / math.cos(math.pi / n) * (
        direction
    )  # (M, n, 2)
    c, s = boxes.cos[:, None], boxes.sin[:, None]
    x = boxes.centers[:, None, 0] + c * local[..., 0] - s * local[..., 1]
    y = boxes.centers[:, None, 1] + s * local[..., 0] + c * local[..., 1]
    return np.stack((x, y), axis=-1).reshape(-1, 2)


def _clear_of_boxes(a: ArrayLike, b: ArrayLike, boxes: Boxes, inflate: float) -> NDArray[np.bool_]:
    """Whether segments ``a -> b`` ``(..., 2)`` keep at least ``inflate`` from every rectangle.

    Only the (segment, rectangle) pairs whose segment passes within ``inflate`` plus the
    rectangle's circumradius of its centre get the exact distance test.
    """
    a, b = np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    shape = a.shape[:-1]
    a, b = a.reshape(-1, 2), b.reshape(-1, 2)
    if len(boxes) == 0 or a.shape[0] == 0:
        return np.ones(shape, dtype=bool)
    clear = np.empty(a.shape[0], dtype=np.bool_)
    reach = inflate + np.hypot(boxes.half[:, 0], boxes.half[:, 1])
    _clear_rows(a, b, boxes.centers, boxes.half, boxes.cos, boxes.sin, reach, inflate, clear)
    return clear.reshape(shape)


@njit(cache=True, **CONTRACT)
def _clear_rows(a, b, centers, half, cos, sin, reach, inflate, out):
    for n in range(a.shape[0]):
        ax, ay = a[n, 0], a[n, 1]
        dx, dy = b[n, 0] - ax, b[n, 1] - ay
        dd = dx * dx + dy * dy
        inv = 1.0 / dd if dd > 0.0 else 0.0
        clear = True
        for m in range(centers.shape[0]):
            cax, cay = centers[m, 0] - ax, centers[m, 1] - ay
            t = min(max((cax * dx + cay * dy) * inv, 0.0), 1.0)
            gx, gy = cax - t * dx, cay - t * dy
            if gx * gx + gy * gy >= reach[m] ** 2:
                continue  # farther than the rectangle's circumcircle plus inflate
            c, s = cos[m], sin[m]
            rax, ray = ax - centers[m, 0], ay - centers[m, 1]
            rbx, rby = b[n, 0] - centers[m, 0], b[n, 1] - centers[m, 1]
            dist = segment_box_gap(
                rax * c + ray * s, ray * c - rax * s, rbx * c + rby * s, rby * c - rbx * s,
                half[m, 0], half[m, 1],
            )  # fmt: skip
            if dist < inflate - _TOL:
                clear = False
                break
        out[n] = clear


@lru_cache(maxsize=32)
def _graph(side: float, obstacles: tuple[Obstacle, ...], inflate: float) -> _Graph:
    boxes = Boxes.from_obstacles(obstacles)
    if len(boxes) == 0:
        empty = np.zeros((0, 0))
        return _Graph(np.zeros((0, 2)), empty, empty.astype(np.int32))
    nodes = _polygon_nodes(boxes, inflate)
    inside = np.all((nodes >= inflate - _TOL) & (nodes <= side - inflate + _TOL), axis=-1)
    free = inside & np.all(boxes.signed_distance(nodes) >= inflate - _TOL, axis=-1)
    nodes = nodes[free]
    i, j = np.triu_indices(len(nodes), k=1)
    visible = _clear_of_boxes(nodes[i], nodes[j], boxes, inflate)
    i, j = i[visible], j[visible]
    # the edges as a sparse matrix: csgraph checks a dense one through masked arrays, which
    # costs more than the search
    lengths = np.linalg.norm(nodes[i] - nodes[j], axis=-1)
    weights = csr_array((lengths, (i, j)), shape=(len(nodes), len(nodes)))
    dist, pred = shortest_path(weights, method="D", directed=False, return_predecessors=True)
    for a in (nodes, dist, pred):
        a.setflags(write=False)
    return _Graph(nodes, dist, pred)


def _layout_graph(field_: FieldLike, inflate: float) -> _Graph:
    return _graph(float(field_.side), tuple(field_.obstacles), float(inflate))


def _check_endpoint(
    which: str, point: ArrayLike, field_: FieldLike, inflate: float, robot_radius: float
) -> NDArray[np.float64]:
    p = np.asarray(point, dtype=float)
    if p.shape not in ((2,), (3,)) or not np.all(np.isfinite(p)):
        raise ValueError(
            f"{which} must be a finite (x, y) or (x, y, heading) in metres, got {point!r}"
        )
    p = p[:2].copy()
    side = field_.side
    if not np.all((p >= 0.0) & (p <= side)):
        raise ValueError(
            f"{which} ({p[0]:.3f}, {p[1]:.3f}) is outside the field: x and y must be in "
            f"[0, {side}] m"
        )
    d, k = field_.clearance(p)
    if d < inflate - _TOL:
        raise ValueError(
            f"{which} ({p[0]:.3f}, {p[1]:.3f}) is inside obstacle {field_.obstacle_names[int(k)]} "
            f"grown by the robot: {float(d):.3f} m from its surface, allowed >= {inflate:.3f} m "
            f"(robot radius {robot_radius} + clearance {inflate - robot_radius:.3f})"
        )
    return p


def _shortest_polyline(
    field_: FieldLike, start: NDArray[np.float64], goal: NDArray[np.float64], inflate: float
) -> NDArray[np.float64]:
    boxes = field_.boxes
    if _clear_of_boxes(start, goal, boxes, inflate):
        return np.stack((start, goal))
    graph = _layout_graph(field_, inflate)
    nodes = graph.nodes
    ends = np.stack((start, goal))[:, None, :]  # (2, 1, 2)
    seen = _clear_of_boxes(ends, nodes[None, :, :], boxes, inflate)  # (2, V)
    to_ends = np.linalg.norm(nodes[None, :, :] - ends, axis=-1)  # (2, V)
    cost_s = np.where(seen[0], to_ends[0], np.inf)
    cost_g = np.where(seen[1], to_ends[1], np.inf)
    total = cost_s[:, None] + graph.dist + cost_g[None, :]
    best = int(np.argmin(total)) if total.size else 0
    if not total.size or not np.isfinite(total.flat[best]):
        raise ValueError(
            f"goal ({goal[0]:.3f}, {goal[1]:.3f}) is unreachable from start "
            f"({start[0]:.3f}, {start[1]:.3f}) with robot radius plus clearance {inflate:.3f} m"
        )
    i, j = divmod(best, len(nodes))
    chain = [j]
    while chain[-1] != i:
        chain.append(int(graph.pred[i, chain[-1]]))
    return np.vstack((start, nodes[chain[::-1]], goal))


def spline_points(waypoints: ArrayLike, spacing: float = SAMPLE_SPACING) -> NDArray[np.float64]:
    """Dense samples of the natural cubic spline through ``waypoints`` over the index.

    The same curve as :class:`robotino_gym.trajectory.SplinePath` (SPEC section 6): one natural
    spline for x(k), one for y(k), ``k = 0..n-1``. Each piece gets ``ceil(1.5 chord / spacing)``
    samples (at least 8); both ends included. Returns ``(N, 2)`` [m].
    """
    return spline_samples(waypoints, spacing)[1]


def spline_samples(
    waypoints: ArrayLike, spacing: float = SAMPLE_SPACING
) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """:func:`spline_points` with the piece of each sample.

    Returns ``(piece, points)``: sample ``i`` lies on the piece between waypoints ``piece[i]``
    and ``piece[i] + 1`` (the last sample, the end point, on the last piece), and ``points``
    ``(N, 2)`` [m].
    """
    wp = np.asarray(waypoints, dtype=float)
    if wp.ndim != 2 or wp.shape[0] < 2 or wp.shape[1] != 2 or not np.isfinite(wp).all():
        raise ValueError(
            f"waypoints must be finite with shape (n, 2), n >= 2, got shape {wp.shape}"
        )
    if isinstance(spacing, bool) or not (
        isinstance(spacing, (int, float, np.integer, np.floating))
        and math.isfinite(spacing)
        and spacing > 0.0
    ):
        raise ValueError(f"spacing must be a finite length > 0 m, got {spacing!r}")
    wp = np.ascontiguousarray(wp)
    return _sample_spline(wp, *_index_spline(wp), float(spacing))


def _index_spline(wp: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The natural index spline through ``wp`` as the kernels take it: its breakpoints and
    PPoly coefficients ``(4, n, 2)`` (unused for two waypoints, a straight segment)."""
    if len(wp) == 2:
        return np.array([0.0, 1.0]), np.zeros((4, 1, 2))
    spline = natural_index_spline(wp)
    return spline.x, spline.c


@njit(cache=True, error_model="numpy")
def _sample_spline(wp, breaks, c, spacing):
    """:func:`spline_samples` of the spline through ``wp`` with index-spline breakpoints and
    coefficients ``c``: the points are PPoly's values bit for bit (no fast-math flag here)."""
    n = wp.shape[0] - 1
    counts = np.empty(n, dtype=np.intp)
    for i in range(n):
        dx, dy = wp[i + 1, 0] - wp[i, 0], wp[i + 1, 1] - wp[i, 1]
        counts[i] = max(math.ceil(1.5 * math.sqrt(dx * dx + dy * dy) / spacing), 8)
    total = counts.sum() + 1
    piece, points = np.empty(total, dtype=np.intp), np.empty((total, 2))
    m, p = 0, 0
    for i in range(n + 1):
        for j in range(counts[i] if i < n else 1):  # then the end point, on the last piece
            k = i + j / counts[i] if i < n else float(n)
            piece[m] = min(i, n - 1)
            if n == 1:
                points[m, 0] = wp[0, 0] + k * (wp[1, 0] - wp[0, 0])
                points[m, 1] = wp[0, 1] + k * (wp[1, 1] - wp[0, 1])
            else:
                p = ppoly_piece(breaks, k, p)
                points[m, 0] = ppoly_value(c, p, 0, k - breaks[p])
                points[m, 1] = ppoly_value(c, p, 1, k - breaks[p])
            m += 1
    return piece, points


def _grade(wp: NDArray[np.float64]) -> NDArray[np.float64]:
    """Halve every polyline segment longer than ``CHORD_RATIO`` times a neighbouring one.

    Over the waypoint index the spline moves one piece per unit of k whatever its length, so a
    short piece between long ones makes it brake, overshoot or even turn back (a cusp). The
    inserted points lie on the polyline. (On Python floats: a polyline has a few dozen points
    at most, and the rounds are sequential.)
    """
    points: list[list[float]] = wp.tolist()
    for _ in range(64):
        chord = [
            math.sqrt((b[0] - a[0]) * (b[0] - a[0]) + (b[1] - a[1]) * (b[1] - a[1]))
            for a, b in itertools.pairwise(points)
        ]
        around = [math.inf, *chord, math.inf]
        long = {i for i, c in enumerate(chord) if c > CHORD_RATIO * min(around[i], around[i + 2])}
        if not long:
            break
        graded = []
        for i, a in enumerate(points):
            graded.append(a)
            if i in long:
                b = points[i + 1]
                graded.append([0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])])
        points = graded
    return np.array(points)


def _spline_faults(
    field_: FieldLike, wp: NDArray[np.float64], bound: float
) -> tuple[NDArray[np.intp], float, str]:
    """Pieces of the spline closer than ``bound`` to an obstacle or turning back; least distance.

    The spline is sampled as :func:`spline_samples` does. The turn-back test samples the
    tangents where :class:`robotino_gym.trajectory.SplinePath`'s does, at 16 steps per piece:
    none may reverse against the one before (a dot product <= 0) or vanish (SplinePath also
    rejects a speed below 1e-9 of the largest).
    """
    wp = np.ascontiguousarray(wp, dtype=float)
    b = field_.boxes
    faulty = np.zeros(len(wp) - 1, dtype=np.bool_)
    least, nearest = _scan_spline(
        wp, *_index_spline(wp), SAMPLE_SPACING, b.centers, b.half, b.cos, b.sin,
        float(field_.side), bound - GEOMETRY_TOLERANCE, faulty,
    )  # fmt: skip
    return np.flatnonzero(faulty), least, field_.obstacle_names[nearest]


@njit(cache=True, error_model="numpy")
def _scan_spline(wp, breaks, c, spacing, centers, half, cos, sin, side, bound, faulty):
    """:func:`_spline_faults` of the spline through ``wp`` with index-spline breakpoints and
    coefficients ``c``: sets ``faulty`` per piece, returns the least distance of a sample to an
    obstacle and the obstacle's index (as ``clearance``'s). The tangents are PPoly's derivative
    bit for bit (no fast-math flag here)."""
    piece, points = _sample_spline(wp, breaks, c, spacing)
    least, nearest = np.inf, 0
    for m in range(piece.shape[0]):
        d, o = nearest_surface(points[m, 0], points[m, 1], centers, half, cos, sin, side)
        if d < least:
            least, nearest = d, o
        if d < bound:
            faulty[piece[m]] = True
    n = wp.shape[0] - 1
    if n > 1:  # tangents at k = m / 16: none may reverse against the one before, or vanish
        px, py, p = 0.0, 0.0, 0
        for m in range(16 * n + 1):
            k = m * 0.0625 if m < 16 * n else float(n)  # numpy.linspace(0, n, 16 n + 1)
            p = ppoly_piece(breaks, k, p)
            tx, ty = ppoly_slope(c, p, 0, k - breaks[p]), ppoly_slope(c, p, 1, k - breaks[p])
            if m > 0 and (tx * px + ty * py <= 0.0 or (tx == 0.0 and ty == 0.0)):
                faulty[p] = True
            px, py = tx, ty
    return least, nearest


def _refine(
    field_: FieldLike, polyline: NDArray[np.float64], bound: float
) -> tuple[NDArray[np.float64], float, str]:
    wp = _grade(polyline)
    for _ in range(MAX_REFINEMENTS + 1):
        faults, least, nearest = _spline_faults(field_, wp, bound)
        if not faults.size:
            return wp, least, nearest
        # Split the faulty pieces and their neighbours, then grade again.
        split = np.unique(np.clip(np.concatenate((faults - 1, faults, faults + 1)), 0, len(wp) - 2))
        wp = _grade(np.insert(wp, split + 1, 0.5 * (wp[split] + wp[split + 1]), axis=0))
    if least < bound - GEOMETRY_TOLERANCE:
        fault = f"passes {least:.9f} m from {nearest} (allowed >= {bound:.9f} m)"
    else:
        fault = "turns back on itself (a cusp)"
        turn, where = _sharpest_turn(polyline)
        if turn > REVERSAL_DEG:
            # e.g. a goal in the lee of a machine's corner: the shortest path passes the goal
            # and comes back, which no smooth path through these waypoints can follow
            raise ValueError(
                f"the shortest path from ({polyline[0, 0]:.3f}, {polyline[0, 1]:.3f}) to "
                f"({polyline[-1, 0]:.3f}, {polyline[-1, 1]:.3f}) reverses by {turn:.0f} deg at "
                f"({where[0]:.3f}, {where[1]:.3f}), so its spline turns back on itself; move "
                "the start or goal away from the obstacle's corner or lower the clearance"
            )
    raise ValueError(
        f"the spline through the path from ({polyline[0, 0]:.3f}, {polyline[0, 1]:.3f}) to "
        f"({polyline[-1, 0]:.3f}, {polyline[-1, 1]:.3f}) still {fault} after "
        f"{MAX_REFINEMENTS} refinements; raise the clearance"
    )


def _sharpest_turn(polyline: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
    """The largest change of direction at an inner vertex [deg], and that vertex."""
    if len(polyline) < 3:
        return 0.0, polyline[0]
    d = np.diff(polyline, axis=0)
    a, b = d[:-1], d[1:]
    cos = np.einsum("ni,ni->n", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    turns = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    k = int(np.argmax(turns))
    return float(turns[k]), polyline[k + 1]


def plan(
    field: FieldLike,
    start: ArrayLike,
    goal: ArrayLike,
    clearance: float = 0.05,
    *,
    robot_radius: float = ROBOT_RADIUS,
    spline_margin: float = 0.5,
) -> PlannedPath:
    """Shortest collision-free path for the robot disk, and spline waypoints along it.

    Parameters
    ----------
    field:
        :class:`LLSFField` or a custom :class:`Field`.
    start, goal:
        ``(x, y)`` or ``(x, y, heading)`` [m]; the heading is ignored.
    clearance:
        Extra distance [m] kept between the robot and any obstacle by the shortest path,
        in [0, 0.5].
    robot_radius:
        Radius of the robot disk [m], > 0.
    spline_margin:
        Fraction of ``clearance`` that the spline must keep as well, in [0, 1]: the spline may
        come as close as ``robot_radius + spline_margin * clearance``.

    Returns
    -------
    PlannedPath

    Raises
    ------
    ValueError
        Start or goal outside the field or within ``robot_radius + clearance`` of an obstacle
        (named), goal unreachable, or a spline that cannot be made clear.
    """
    for name, value in (
        ("clearance", clearance),
        ("robot_radius", robot_radius),
        ("spline_margin", spline_margin),
    ):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ValueError(f"{name} must be a number, got {value!r}")
    if not (np.isfinite(clearance) and 0.0 <= clearance <= 0.5):
        raise ValueError(f"clearance must be in [0, 0.5] m, got {clearance}")
    if not (np.isfinite(robot_radius) and robot_radius > 0.0):
        raise ValueError(f"robot_radius must be a finite length > 0 m, got {robot_radius}")
    if not (np.isfinite(spline_margin) and 0.0 <= spline_margin <= 1.0):
        raise ValueError(f"spline_margin must be in [0, 1], got {spline_margin}")
    inflate = float(robot_radius + clearance)
    p0 = _check_endpoint("start", start, field, inflate, robot_radius)
    p1 = _check_endpoint("goal", goal, field, inflate, robot_radius)
    if np.array_equal(p0, p1):
        raise ValueError(f"goal must differ from start, both are ({p0[0]:.3f}, {p0[1]:.3f})")
    polyline = _shortest_polyline(field, p0, p1, inflate)
    polyline.setflags(write=False)
    waypoints, least, nearest = _refine(field, polyline, robot_radius + spline_margin * clearance)
    waypoints.setflags(write=False)
    return PlannedPath(polyline, waypoints, least, nearest)


def random_task(
    field: FieldLike,
    rng: np.random.Generator,
    clearance: float = 0.05,
    *,
    names: tuple[str, ...] | None = None,
    robot_radius: float = ROBOT_RADIUS,
) -> Task:
    """Pick two distinct named locations uniformly, plan between them.

    Parameters
    ----------
    field:
        Field with ``locations``.
    rng:
        Source of randomness.
    clearance, robot_radius:
        As in :func:`plan`.
    names:
        Locations to choose from, default all of ``field.locations``.
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    locations = field.locations
    pool = tuple(locations) if names is None else tuple(names)
    unknown = [n for n in pool if n not in locations]
    if unknown or len(pool) < 2:
        raise ValueError(
            f"names must hold at least 2 of the field's locations {sorted(locations)}, "
            f"got {list(pool)}"
        )
    a, b = rng.choice(len(pool), size=2, replace=False)
    start, goal = pool[int(a)], pool[int(b)]
    path = plan(
        field, locations[start][:2], locations[goal][:2], clearance, robot_radius=robot_radius
    )
    return Task(start, goal, locations[start], locations[goal], path)
