"""Vectorised distance queries between points, segments and oriented rectangles.

Every obstacle of the field is an oriented rectangle (a machine body) or one of the four walls.
The functions here take arrays with leading batch axes and never loop in Python, because the
environment asks for the clearance of every robot at every control step.

Conventions: a rectangle is given by its centre, its half extents ``(hx, hy)`` in its own frame and
its facing angle (its local x axis, counter-clockwise from the world x axis, radians). Signed
distances are negative inside.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from robotino_gym._jit import CONTRACT

__all__ = [
    "Boxes",
    "Obstacle",
    "box_signed_distance",
    "local_segment_box_distance",
    "segment_box_distance",
    "wall_distance",
]

WALL_NAMES = ("wall_bottom", "wall_right", "wall_top", "wall_left")


@dataclass(frozen=True)
class Obstacle:
    """An oriented rectangle.

    Parameters
    ----------
    name:
        Unique label, used in error messages (``"M3"``).
    center:
        ``(x, y)`` of the centre [m], world frame.
    size:
        ``(depth, width)`` [m]: extent along the facing direction and across it.
    facing:
        Direction of the local x axis (the front), counter-clockwise from world x [rad].
    """

    name: str
    center: tuple[float, float]
    size: tuple[float, float]
    facing: float = 0.0

    def __post_init__(self) -> None:
        values = (*self.center, *self.size, self.facing)
        if len(self.center) != 2 or len(self.size) != 2 or not np.all(np.isfinite(values)):
            raise ValueError(
                f"obstacle {self.name!r}: center, size and facing must be finite, "
                f"center and size of length 2; got center={self.center}, size={self.size}, "
                f"facing={self.facing}"
            )
        if min(self.size) <= 0.0:
            raise ValueError(
                f"obstacle {self.name!r}: size must be positive (depth, width) in metres, "
                f"got {self.size}"
            )

    @property
    def corners(self) -> NDArray[np.float64]:
        """The four corners, counter-clockwise, shape ``(4, 2)`` [m]."""
        hx, hy = 0.5 * self.size[0], 0.5 * self.size[1]
        local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
        c, s = np.cos(self.facing), np.sin(self.facing)
        return np.asarray(self.center) + local @ np.array([[c, s], [-s, c]])


def _frozen(array: ArrayLike) -> NDArray[np.float64]:
    out = np.array(array, dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Boxes:
    """Oriented rectangles as arrays, precomputed for fast batched queries.

    Build it with :meth:`from_obstacles`; every array has the obstacle index as its first axis.
    """

    names: tuple[str, ...]
    centers: NDArray[np.float64] = dataclasses.field(repr=False)  # (M, 2) [m]
    half: NDArray[np.float64] = dataclasses.field(repr=False)  # (M, 2) half depth, half width [m]
    cos: NDArray[np.float64] = dataclasses.field(repr=False)  # (M,)
    sin: NDArray[np.float64] = dataclasses.field(repr=False)  # (M,)

    @classmethod
    def from_obstacles(cls, obstacles: tuple[Obstacle, ...]) -> Boxes:
        """Stack the obstacles' frames into arrays."""
        facing = np.array([o.facing for o in obstacles], dtype=float).reshape(-1)
        return cls(
            names=tuple(o.name for o in obstacles),
            centers=_frozen(np.array([o.center for o in obstacles], dtype=float).reshape(-1, 2)),
            half=_frozen(0.5 * np.array([o.size for o in obstacles], dtype=float).reshape(-1, 2)),
            cos=_frozen(np.cos(facing)),
            sin=_frozen(np.sin(facing)),
        )

    def __len__(self) -> int:
        return len(self.names)

    def to_local(self, points: ArrayLike) -> NDArray[np.float64]:
        """Points ``(..., 2)`` in every rectangle's frame, shape ``(..., M, 2)``."""
        p = np.asarray(points, dtype=float)
        dx = p[..., None, 0] - self.centers[..., 0]
        dy = p[..., None, 1] - self.centers[..., 1]
        return np.stack((dx * self.cos + dy * self.sin, dy * self.cos - dx * self.sin), axis=-1)

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Signed distance from points ``(..., 2)`` to every rectangle, shape ``(..., M)`` [m]."""
        p = np.asarray(points, dtype=float)
        flat = np.ascontiguousarray(p.reshape(-1, 2))
        out = np.empty((flat.shape[0], len(self.names)))
        _box_distance_rows(flat, self.centers, self.half, self.cos, self.sin, out)
        return out.reshape(*p.shape[:-1], len(self.names))


@njit(cache=True, **CONTRACT)
def box_distance(px, py, cx, cy, hx, hy, cos, sin):
    """Signed distance [m] from ``(px, py)`` to one oriented rectangle: centre ``(cx, cy)``, half
    extents ``(hx, hy)`` along its own axes, facing ``(cos, sin)``; negative inside (compiled,
    behind :meth:`Boxes.signed_distance`)."""
    dx, dy = px - cx, py - cy
    qx = abs(dx * cos + dy * sin) - hx
    qy = abs(dy * cos - dx * sin) - hy
    inside = min(max(qx, qy), 0.0)
    ox, oy = max(qx, 0.0), max(qy, 0.0)
    return math.sqrt(ox * ox + oy * oy) + inside


@njit(cache=True, **CONTRACT)
def _box_distance_rows(points, centers, half, cos, sin, out):
    for n in range(points.shape[0]):
        for m in range(centers.shape[0]):
            out[n, m] = box_distance(
                points[n, 0], points[n, 1], centers[m, 0], centers[m, 1], half[m, 0], half[m, 1],
                cos[m], sin[m],
            )  # fmt: skip


def box_signed_distance(
    points: ArrayLike, centers: ArrayLike, half_sizes: ArrayLike, angles: ArrayLike
) -> NDArray[np.float64]:
    """Signed distance from points to oriented rectangles.

    Parameters
    ----------
    points:
        ``(..., 2)`` [m].
    centers, half_sizes:
        ``(M, 2)`` [m]; half extents along the rectangle's own x (facing) and y axes.
    angles:
        ``(M,)`` facing angles [rad].

    Returns
    -------
    ``(..., M)`` signed distances [m], negative inside.
    """
    angles = np.atleast_1d(np.asarray(angles, dtype=float))
    boxes = Boxes(
        names=tuple(str(i) for i in range(angles.shape[0])),
        centers=np.asarray(centers, dtype=float).reshape(-1, 2),
        half=np.asarray(half_sizes, dtype=float).reshape(-1, 2),
        cos=np.cos(angles),
        sin=np.sin(angles),
    )
    return boxes.signed_distance(points)


def wall_distance(points: ArrayLike, side: float) -> NDArray[np.float64]:
    """Signed distance from points ``(..., 2)`` to the four walls of a square field.

    The field is ``[0, side] x [0, side]``. Returns ``(..., 4)`` in the order of ``WALL_NAMES``
    (bottom, right, top, left) [m]; negative outside the field.
    """
    p = np.asarray(points, dtype=float)
    x, y = p[..., 0], p[..., 1]
    return np.stack((y, side - x, side - y, x), axis=-1)


def segment_box_distance(a: ArrayLike, b: ArrayLike, boxes: Boxes) -> NDArray[np.float64]:
    """Euclidean distance between segments ``a -> b`` and rectangles (0 where they intersect).

    Parameters
    ----------
    a, b:
        Segment end points ``(..., 2)`` [m] (broadcast against each other). A zero-length segment
        is a point.
    boxes:
        The rectangles.

    Returns
    -------
    ``(..., M)`` distances [m], never negative.
    """
    return local_segment_box_distance(boxes.to_local(a), boxes.to_local(b), boxes.half)


def local_segment_box_distance(
    la: NDArray[np.float64], lb: NDArray[np.float64], half: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Distance between segments and axis-aligned rectangles centred at the origin.

    ``la``, ``lb``: segment end points ``(..., 2)`` in the rectangle's frame; ``half``: half
    extents ``(..., 2)``; all broadcast. Returns ``(...)`` [m], 0 where they intersect.

    For a segment and a convex polygon that do not intersect, the closest pair of points includes
    a vertex of one of them, so the distance is the least of the two end point to rectangle
    distances and the four corner to segment distances. Intersection is decided by separating
    axes: the rectangle's two axes and the segment's normal.
    """
    a, b, h = np.broadcast_arrays(
        np.asarray(la, dtype=float), np.asarray(lb, dtype=float), np.asarray(half, dtype=float)
    )
    out = np.empty(a.shape[:-1])
    _segment_box_rows(a.reshape(-1, 2), b.reshape(-1, 2), h.reshape(-1, 2), out.reshape(-1))
    return out


@njit(cache=True, **CONTRACT)
def _segment_box_rows(a, b, half, out):
    for n in range(a.shape[0]):
        out[n] = segment_box_gap(a[n, 0], a[n, 1], b[n, 0], b[n, 1], half[n, 0], half[n, 1])


@njit(cache=True, **CONTRACT)
def segment_box_gap(ax, ay, bx, by, hx, hy):
    """:func:`local_segment_box_distance` of one segment ``(ax, ay) -> (bx, by)`` and one
    rectangle of half extents ``(hx, hy)`` centred at the origin (compiled)."""
    dist = min(
        math.hypot(max(abs(ax) - hx, 0.0), max(abs(ay) - hy, 0.0)),
        math.hypot(max(abs(bx) - hx, 0.0), max(abs(by) - hy, 0.0)),
    )
    dx, dy = bx - ax, by - ay
    dd = dx**2 + dy**2
    inv = 1.0 / dd if dd > 0.0 else 0.0
    gap = np.inf
    above = below = True  # every corner on the left of the segment's line, or every on its right
    for k in range(4):
        cx = hx if k == 0 or k == 3 else -hx
        cy = hy if k < 2 else -hy
        cax, cay = cx - ax, cy - ay
        t = min(max((cax * dx + cay * dy) * inv, 0.0), 1.0)
        gx, gy = cax - t * dx, cay - t * dy
        gap = min(gap, gx * gx + gy * gy)
        side = dx * cay - dy * cax
        above = above and side > 0.0
        below = below and side < 0.0
    dist = min(dist, math.sqrt(gap))
    separated = min(ax, bx) > hx or max(ax, bx) < -hx or min(ay, by) > hy or max(ay, by) < -hy
    return dist if separated or above or below else 0.0
