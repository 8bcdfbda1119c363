"""The RoboCup Logistics League 2012 competition area (SPEC section 9).

Layout source: RoboCup Logistics League rulebook 2012 (``robocup-logistics/rcll-rulebook``,
``rulebook2012.tex``): machine coordinates table, competition-area drawing.

Modelling choices (the rulebook is silent or inconsistent on these):

- Walls at ``side`` = 5.6 m by default (the rulebook text says 5.625 m; its table, factory area
  and drawings use 5.6 m). The table coordinates are measured from the origin corner and do not
  move with ``side``; zones of the top strip stay 0.4 m below the top wall.
- Every unit (M1-M10, R1, R2, T and the delivery gates D1-D3, "identical in construction to a
  production machine") is a 0.16 m wide x 0.10 m deep rectangle centred at its table coordinate,
  its depth axis along its facing direction. Floor markings (machine spaces, zones) are not
  obstacles.
- The express-good slot is the drawn 0.1 m square centred at (3.60, 5.40); the table gives
  y = 5.35, its lower edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from robotino_gym._jit import CONTRACT
from robotino_gym.field.geometry import WALL_NAMES, Boxes, Obstacle, box_distance, wall_distance
from robotino_gym.model.params import CHASSIS_RADIUS

__all__ = [
    "APPROACH_DISTANCE",
    "MACHINE_SIZE",
    "ROBOT_RADIUS",
    "Field",
    "LLSFField",
    "Location",
    "Zone",
]

ROBOT_RADIUS = CHASSIS_RADIUS  # [m], the model's chassis radius (diameter 370 mm)
MACHINE_SIZE = (0.10, 0.16)  # [m] (depth, width); 280 x 160 x 100 mm (h x w x d), rulebook
DEFAULT_SIDE = 5.6  # [m], see module docstring
STRIP = 0.4  # [m], factory-area lines from the bottom and top borders, rulebook
APPROACH_DISTANCE = 0.35  # [m], robot centre to machine centre along the facing direction
# With the 0.05 m half depth of the body this leaves 0.35 - 0.05 - 0.185 = 0.115 m between the
# robot and the machine front, room for a planning clearance of up to 0.115 m. Where a wall is
# closer (M3, M7, M10 facing the wall: 0.51 m from the front to the wall) the robot sits midway
# between the machine front and the wall instead, 0.07 m from either.

# Machine centres [m], rulebook table; facing [deg] of the rulebook drawing (SPEC section 9).
MACHINE_TABLE: dict[str, tuple[float, float]] = {
    "M1": (1.68, 1.68),
    "M2": (3.92, 1.68),
    "M3": (0.56, 2.80),
    "M4": (1.68, 2.80),
    "M5": (2.80, 2.80),
    "M6": (3.92, 2.80),
    "M7": (5.04, 2.80),
    "M8": (1.68, 3.92),
    "M9": (3.92, 3.92),
    "M10": (5.04, 3.92),
}
EXAMPLE_FACINGS_DEG = (180, 90, -90, 180, 0, 90, 0, -90, 90, 180)  # M1..M10, rulebook drawing
# Corner units, 45 deg facing the centre; delivery gates facing into the field. [m], [deg].
FIXED_UNITS: dict[str, tuple[float, float, float]] = {
    "R1": (0.20, 0.20, 45.0),
    "R2": (5.40, 5.40, -135.0),
    "T": (5.40, 0.20, 135.0),
    "D1": (3.15, 0.26, 90.0),
    "D2": (2.80, 0.26, 90.0),
    "D3": (2.45, 0.26, 90.0),
}


class Location(NamedTuple):
    """A named pose of the robot: position [m] and heading [rad] (its front, the pusher)."""

    x: float
    y: float
    heading: float


@dataclass(frozen=True)
class Zone:
    """An axis-aligned rectangle of floor markings [m]."""

    xmin: float
    ymin: float
    xmax: float
    ymax: float

    def contains(self, points: ArrayLike) -> NDArray[np.bool_]:
        """Whether points ``(..., 2)`` lie in the zone (boundary included), shape ``(...)``."""
        p = np.asarray(points, dtype=float)
        x, y = p[..., 0], p[..., 1]
        return (x >= self.xmin) & (x <= self.xmax) & (y >= self.ymin) & (y <= self.ymax)

    @property
    def center(self) -> tuple[float, float]:
        return (0.5 * (self.xmin + self.xmax), 0.5 * (self.ymin + self.ymax))


class _FieldQueries:
    """Geometry queries shared by every field: needs ``side`` and ``obstacles``."""

    side: float

    @property
    def obstacles(self) -> tuple[Obstacle, ...]:  # a field or a property of each subclass
        raise NotImplementedError

    @cached_property
    def boxes(self) -> Boxes:
        """The obstacles as precomputed arrays (built once per field)."""
        return Boxes.from_obstacles(self.obstacles)

    @property
    def obstacle_names(self) -> tuple[str, ...]:
        """Names indexed like :meth:`clearance`'s second output: the rectangles, then the walls."""
        return self.boxes.names + WALL_NAMES

    def distances(self, points: ArrayLike) -> NDArray[np.float64]:
        """Signed distance from points ``(..., 2)`` to every obstacle, ``(..., M + 4)`` [m].

        Order as :attr:`obstacle_names`; negative inside a rectangle or outside the walls.
        """
        p = np.asarray(points, dtype=float)
        return np.concatenate((self.boxes.signed_distance(p), wall_distance(p, self.side)), -1)

    def clearance(self, points: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
        """Distance from points ``(..., 2)`` to the nearest obstacle surface, and which one.

        Returns
        -------
        distance:
            ``(...)`` signed distance [m] to the nearest rectangle or wall; negative inside a
            rectangle or outside the field.
        index:
            ``(...)`` index into :attr:`obstacle_names`.
        """
        p = np.asarray(points, dtype=float)
        flat = np.ascontiguousarray(p.reshape(-1, 2))
        d, index = np.empty(flat.shape[0]), np.empty(flat.shape[0], dtype=np.intp)
        b = self.boxes
        _nearest_rows(flat, b.centers, b.half, b.cos, b.sin, float(self.side), d, index)
        return d.reshape(p.shape[:-1]), index.reshape(p.shape[:-1])

    def collides(self, points: ArrayLike, radius: float = ROBOT_RADIUS) -> NDArray[np.bool_]:
        """Whether a disk of ``radius`` [m] at points ``(..., 2)`` touches an obstacle."""
        if not (np.isfinite(radius) and radius >= 0.0):
            raise ValueError(f"radius must be finite and >= 0 m, got {radius}")
        return np.min(self.distances(points), axis=-1) < radius

    def nearest_obstacle(self, point: ArrayLike) -> tuple[str, float]:
        """Name of and signed distance [m] to the obstacle nearest to one point ``(2,)``."""
        d, i = self.clearance(np.asarray(point, dtype=float)[:2])
        return self.obstacle_names[int(i)], float(d)


@njit(cache=True, **CONTRACT)
def nearest_surface(px, py, centers, half, cos, sin, side):
    """The least of :meth:`LLSFField.distances` at ``(px, py)`` and its index (the first on a
    tie, as ``argmin``): the rectangles ``centers``, ``half``, ``cos``, ``sin``, then the walls
    of the field ``[0, side]^2``."""
    best, k = np.inf, 0
    for j in range(centers.shape[0]):
        dist = box_distance(px, py, centers[j, 0], centers[j, 1], half[j, 0], half[j, 1],
                            cos[j], sin[j])  # fmt: skip
        if dist < best:
            best, k = dist, j
    walls = (py, side - px, side - py, px)  # WALL_NAMES' order
    for j in range(4):
        if walls[j] < best:
            best, k = walls[j], centers.shape[0] + j
    return best, k


@njit(cache=True, **CONTRACT)
def _nearest_rows(points, centers, half, cos, sin, side, d, index):
    """:func:`nearest_surface` of each point."""
    for n in range(points.shape[0]):
        d[n], index[n] = nearest_surface(points[n, 0], points[n, 1], centers, half, cos, sin, side)


def _check_side(side: float) -> None:
    if not (isinstance(side, (int, float)) and math.isfinite(side) and side > 0.0):
        raise ValueError(f"side must be a finite length > 0 m, got {side!r}")


@dataclass(frozen=True)
class Field(_FieldQueries):
    """A square field ``[0, side]^2`` with rectangular obstacles: custom layouts and tests.

    Parameters
    ----------
    side:
        Side length [m]; walls on the four borders.
    obstacles:
        Rectangles, names unique.
    named_locations:
        ``(name, Location)`` pairs for :func:`~robotino_gym.field.random_task`.
    """

    side: float
    obstacles: tuple[Obstacle, ...] = ()
    named_locations: tuple[tuple[str, Location], ...] = ()

    def __post_init__(self) -> None:
        _check_side(self.side)
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        object.__setattr__(self, "named_locations", tuple(self.named_locations))
        bad = [i for i, o in enumerate(self.obstacles) if not isinstance(o, Obstacle)]
        if bad:
            raise ValueError(f"obstacles must all be Obstacle instances, not at indices {bad}")
        names = [o.name for o in self.obstacles]
        if len(set(names)) != len(names):
            raise ValueError(f"obstacles: names must be unique, got {names}")

    @property
    def locations(self) -> dict[str, Location]:
        return dict(self.named_locations)


@dataclass(frozen=True)
class LLSFField(_FieldQueries):
    """The LLSF 2012 competition area.

    Parameters
    ----------
    side:
        Side length [m], in [5.6, 6.0]; default 5.6 (see the module docstring).
    facings_deg:
        Facing directions of M1..M10 [deg], multiples of 90; default the rulebook drawing's.
        R1, R2 and T face the centre at 45 deg, the delivery gates face +y.

    Attributes derived from these: :attr:`obstacles`, :attr:`locations`, :attr:`zones`.
    """

    side: float = DEFAULT_SIDE
    facings_deg: tuple[int, ...] = EXAMPLE_FACINGS_DEG

    def __post_init__(self) -> None:
        _check_side(self.side)
        if not 5.6 <= self.side <= 6.0:
            raise ValueError(f"side must be in [5.6, 6.0] m for the LLSF layout, got {self.side}")
        facings = tuple(self.facings_deg)
        if len(facings) != len(MACHINE_TABLE):
            raise ValueError(
                f"facings_deg must hold {len(MACHINE_TABLE)} angles (M1..M10), got {len(facings)}"
            )
        for name, f in zip(MACHINE_TABLE, facings, strict=True):
            if not (isinstance(f, (int, float, np.integer)) and math.isfinite(f) and f % 90 == 0):
                raise ValueError(
                    f"facings_deg: {name} facing must be a multiple of 90 deg, got {f!r}"
                )
        object.__setattr__(self, "facings_deg", tuple(int(f) for f in facings))

    @classmethod
    def random(cls, rng: np.random.Generator, side: float = DEFAULT_SIDE) -> LLSFField:
        """A field with M1..M10 facing uniformly random multiples of 90 deg."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        facings = 90 * rng.integers(-1, 3, size=len(MACHINE_TABLE))
        return cls(side=side, facings_deg=tuple(int(f) for f in facings))

    @cached_property
    def obstacles(self) -> tuple[Obstacle, ...]:
        """Machine bodies M1..M10, R1, R2, T, D1..D3 as oriented rectangles."""
        units = [
            (name, xy, math.radians(f))
            for (name, xy), f in zip(MACHINE_TABLE.items(), self.facings_deg, strict=True)
        ]
        units += [(name, (x, y), math.radians(f)) for name, (x, y, f) in FIXED_UNITS.items()]
        return tuple(Obstacle(name, xy, MACHINE_SIZE, facing) for name, xy, facing in units)

    @property
    def zones(self) -> dict[str, Zone]:
        """Floor markings [m], rulebook 2012 drawing (not obstacles)."""
        top = self.side - STRIP
        return {
            "factory_area": Zone(0.0, STRIP, self.side, top),
            "delivery_zone": Zone(2.3, 0.0, 3.3, STRIP),
            "input_storage": Zone(2.3, top, 3.3, self.side),
            "insertion_1": Zone(0.0, top, 2.3, self.side),
            "express_area": Zone(3.3, top, 3.9, self.side),
            "insertion_2": Zone(3.9, top, 5.2, self.side),
            "express_slot": Zone(3.55, 5.35, 3.65, 5.45),
        }

    @property
    def locations(self) -> dict[str, Location]:
        """Robot poses of transport tasks: name -> ``Location(x, y, heading)`` (a new dict at
        each call, of the poses computed once per field).

        - Every unit (M1..M10, R1, R2, T, D1..D3): on its facing axis at
          :data:`APPROACH_DISTANCE` from its centre (midway to the wall where that is closer),
          heading towards the unit.
        - ``input_storage``: 0.25 m below the storage line, centred, heading +y.
        - ``insertion_1``, ``insertion_2``: centred in x, 0.3 m below the top wall (the robot
          overlaps the factory line by 0.1 m), heading -y into the field.
        """
        return dict(self._locations)

    @cached_property
    def _locations(self) -> tuple[tuple[str, Location], ...]:
        out: dict[str, Location] = {}
        half_depth = 0.5 * MACHINE_SIZE[0]
        for ob in self.obstacles:
            c, s = math.cos(ob.facing), math.sin(ob.facing)
            x, y = ob.center
            # Distance along the facing ray to the first wall.
            rays = [
                (self.side - x) / c if c > 1e-12 else math.inf,
                -x / c if c < -1e-12 else math.inf,
                (self.side - y) / s if s > 1e-12 else math.inf,
                -y / s if s < -1e-12 else math.inf,
            ]
            d = min(APPROACH_DISTANCE, 0.5 * (half_depth + min(rays)))
            heading = math.remainder(ob.facing + math.pi, math.tau)
            out[ob.name] = Location(x + d * c, y + d * s, heading)
        top = self.side - STRIP
        out["input_storage"] = Location(2.80, top - 0.25, 0.5 * math.pi)
        for name in ("insertion_1", "insertion_2"):
            zone = self.zones[name]
            out[name] = Location(zone.center[0], self.side - 0.30, -0.5 * math.pi)
        return tuple(out.items())
