"""Track files: named waypoint lists with a speed and acceleration limit.

Format (JSON, metres, m/s, m/s^2, field frame)::

    {"tracks": [{"name": "lane_change", "waypoints": [[0.6, 1.12], [1.8, 1.0], ...],
                 "v_max": 0.5, "a_max": 0.35}]}

:func:`load_tracks` validates everything and names the track (index and name), the field and the
offending value in its errors; :func:`check_track` tests the track's spline against the walls and
machines of a field.
"""

from __future__ import annotations

import json
import math
import numbers
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robotino_gym.field.llsf import ROBOT_RADIUS, Field, LLSFField
from robotino_gym.field.planner import spline_samples
from robotino_gym.io import atomic_write_json

__all__ = [
    "A_MAX_RANGE",
    "V_MAX_RANGE",
    "Track",
    "check_track",
    "example_tracks",
    "load_tracks",
    "save_tracks",
    "validation_tracks",
]

FieldLike = Field | LLSFField
TRACK_KEYS = ("name", "waypoints", "v_max", "a_max")
MIN_STEP = 1e-6  # [m], consecutive waypoints closer than this count as duplicates
#: Allowed peak path speed [m/s] of a track, and of ``EnvConfig.v_max``, which overrides it: up
#: to a little above the Robotino's top wheel speed (0.94 m/s at the nominal 3600 rpm).
V_MAX_RANGE = (1e-3, 1.0)
#: Allowed peak path acceleration [m/s^2] of a track, and of ``EnvConfig.a_max``.
A_MAX_RANGE = (1e-3, 5.0)


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _finite(value: numbers.Real) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an int too large for a float
        return False


def _limit(where: str, key: str, value: Any, bounds: tuple[float, float], unit: str) -> float:
    low, high = bounds
    if not (_is_real(value) and _finite(value) and low <= value <= high):
        raise ValueError(
            f"{where}: {key} must be a finite number in [{low}, {high}] {unit}, got {value!r}"
        )
    return float(value)


def _waypoints(where: str, value: Any, side: float | None) -> tuple[tuple[float, float], ...]:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        raise ValueError(
            f"{where}: waypoints must be a list of [x, y] pairs, got {type(value).__name__}"
        )
    if len(value) < 2:
        raise ValueError(f"{where}: waypoints must hold at least 2 points, got {len(value)}")
    points: list[tuple[float, float]] = []
    for j, p in enumerate(value):
        if isinstance(p, np.ndarray):
            p = p.tolist()
        if not (isinstance(p, (list, tuple)) and len(p) == 2 and all(_is_real(c) for c in p)):
            raise ValueError(f"{where}: waypoints[{j}] must be a pair [x, y] of numbers, got {p!r}")
        if not all(_finite(c) for c in p):
            raise ValueError(f"{where}: waypoints[{j}] must be finite, got {list(p)!r}")
        if side is not None and not all(0.0 <= c <= side for c in p):
            raise ValueError(
                f"{where}: waypoints[{j}] = {list(p)!r} is outside the field: x and y must be "
                f"in [0, {side}] m"
            )
        if points and math.dist(points[-1], p) < MIN_STEP:
            raise ValueError(
                f"{where}: waypoints[{j}] = {list(p)!r} repeats waypoints[{j - 1}]; consecutive "
                f"waypoints must be at least {MIN_STEP} m apart"
            )
        points.append((float(p[0]), float(p[1])))
    return tuple(points)


@dataclass(frozen=True)
class Track:
    """A named test track.

    Parameters
    ----------
    name:
        Non-empty label.
    waypoints:
        At least two ``(x, y)`` [m], field frame, no consecutive duplicates.
    v_max:
        Peak speed of the velocity profile [m/s], in :data:`V_MAX_RANGE` (0.001 to 1).
    a_max:
        Peak acceleration [m/s^2], in :data:`A_MAX_RANGE` (0.001 to 5).
    """

    name: str
    waypoints: tuple[tuple[float, float], ...]
    v_max: float
    a_max: float

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and self.name):
            raise ValueError(f"track name must be a non-empty string, got {self.name!r}")
        where = f"track {self.name!r}"
        object.__setattr__(self, "waypoints", _waypoints(where, self.waypoints, None))
        object.__setattr__(self, "v_max", _limit(where, "v_max", self.v_max, V_MAX_RANGE, "m/s"))
        object.__setattr__(self, "a_max", _limit(where, "a_max", self.a_max, A_MAX_RANGE, "m/s^2"))

    @property
    def points(self) -> NDArray[np.float64]:
        """Waypoints as an ``(n, 2)`` array [m]."""
        return np.array(self.waypoints, dtype=float)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "waypoints": [list(p) for p in self.waypoints],
            "v_max": self.v_max,
            "a_max": self.a_max,
        }


def _parse(data: Any, source: str, side: float) -> list[Track]:
    if not isinstance(data, Mapping):
        raise ValueError(f"{source}: the top level must be an object with key 'tracks'")
    extra = sorted(set(data) - {"tracks"})
    if "tracks" not in data or extra:
        raise ValueError(
            f"{source}: the top level must have exactly the key 'tracks', got keys {sorted(data)}"
        )
    raw = data["tracks"]
    if not isinstance(raw, list) or not raw:
        raise ValueError(f"{source}: 'tracks' must be a non-empty list, got {raw!r:.80}")
    tracks: list[Track] = []
    for i, entry in enumerate(raw):
        name = entry.get("name") if isinstance(entry, Mapping) else None
        where = f"{source}: tracks[{i}]" + (f" ({name!r})" if isinstance(name, str) else "")
        if not isinstance(entry, Mapping):
            raise ValueError(f"{where} must be an object, got {type(entry).__name__}")
        missing = [k for k in TRACK_KEYS if k not in entry]
        unknown = sorted(set(entry) - set(TRACK_KEYS))
        if missing or unknown:
            raise ValueError(
                f"{where}: keys must be {list(TRACK_KEYS)}; missing {missing}, unknown {unknown}"
            )
        if not (isinstance(name, str) and name):
            raise ValueError(f"{where}: name must be a non-empty string, got {name!r}")
        if name in (t.name for t in tracks):
            raise ValueError(f"{where}: name {name!r} is used by an earlier track")
        tracks.append(
            Track(
                name=name,
                waypoints=_waypoints(where, entry["waypoints"], side),
                v_max=_limit(where, "v_max", entry["v_max"], V_MAX_RANGE, "m/s"),
                a_max=_limit(where, "a_max", entry["a_max"], A_MAX_RANGE, "m/s^2"),
            )
        )
    return tracks


def load_tracks(
    source: str | os.PathLike[str] | Mapping[str, Any], field: FieldLike | None = None
) -> list[Track]:
    """Read and validate a track file (a path) or an already parsed mapping.

    Parameters
    ----------
    source:
        Path of a JSON file, or the parsed mapping ``{"tracks": [...]}``.
    field:
        Waypoints must lie in ``[0, field.side]^2``; default :class:`LLSFField`.

    Raises
    ------
    ValueError
        Malformed JSON, missing or unknown keys, wrong types, fewer than 2 waypoints,
        consecutive duplicates, NaN or inf, waypoints outside the field, v_max or a_max outside
        :data:`V_MAX_RANGE` or :data:`A_MAX_RANGE` (the limits of ``EnvConfig`` too),
        duplicate names. The message names the file, the track (index and name) and the value.
    """
    side = float((field or LLSFField()).side)
    if isinstance(source, Mapping):
        return _parse(source, "tracks", side)
    if not isinstance(source, (str, os.PathLike)):
        raise ValueError(
            f"source must be a path or a mapping {{'tracks': [...]}}, got {type(source).__name__}"
        )
    path = Path(source)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"track file {str(path)!r} cannot be read: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise ValueError(f"track file {str(path)!r} is not UTF-8 text: {exc.reason}") from exc
    try:
        # NaN and Infinity are not JSON; they are read as floats so that the validation below
        # names the track and the key that holds them
        data = json.loads(text, parse_constant=float)
    except json.JSONDecodeError as exc:
        raise ValueError(
            f"track file {str(path)!r} is not valid JSON: {exc.msg} at line {exc.lineno} "
            f"column {exc.colno}"
        ) from exc
    except ValueError as exc:
        raise ValueError(f"track file {str(path)!r}: {exc}") from exc
    return _parse(data, str(path), side)


def example_tracks() -> list[Track]:
    """The packaged example tracks (``robotino_gym/field/data/examples.json``)."""
    text = resources.files("robotino_gym.field").joinpath("data/examples.json").read_text("utf-8")
    return _parse(json.loads(text), "examples.json", LLSFField().side)


def thesis_tracks() -> list[Track]:
    """Three test tracks of high curvature, designed like the thesis' (appendix C).

    The thesis gives its tracks only as figures; these are this package's own, on the LLSF 2012
    field with the default facings (``robotino_gym/field/data/thesis.json``), all driven at the
    thesis' settings (0.5 m/s, 0.35 m/s^2):

    * ``thesis_1_slalom``: a slalom between M4, M5 and M6 along the middle row, 4.71 m, smallest
      radius of curvature 0.18 m;
    * ``thesis_2_loop``: a closed loop around M5, 4.91 m, smallest radius 0.20 m;
    * ``thesis_3_double_hairpin``: a hairpin below M8, then one above the gap between M8 and
      M9, 5.43 m, smallest radius 0.30 m.
    """
    text = resources.files("robotino_gym.field").joinpath("data/thesis.json").read_text("utf-8")
    return _parse(json.loads(text), "thesis.json", LLSFField().side)


def validation_tracks() -> list[Track]:
    """Ten planned LLSF transport tasks that select the best model during training.

    Drawn from a fixed seed the way ``tasks="llsf"`` draws a task, at the planner's limits
    (0.5 m/s, 0.35 m/s^2), and apart from the example and thesis tracks, which are kept for the
    comparison (``robotino_gym/field/data/validation.json``, regenerated byte for byte by
    ``python -m robotino_gym.field.validation``).
    """
    text = resources.files("robotino_gym.field").joinpath("data/validation.json").read_text("utf-8")
    return _parse(json.loads(text), "validation.json", LLSFField().side)


def save_tracks(tracks: Iterable[Track], path: str | os.PathLike[str]) -> None:
    """Write tracks as JSON, atomically (a temporary file in the same folder, then a rename)."""
    tracks = list(tracks)
    bad = [i for i, t in enumerate(tracks) if not isinstance(t, Track)]
    if bad or not tracks:
        raise ValueError(f"tracks must be a non-empty sequence of Track, bad entries at {bad}")
    names = [t.name for t in tracks]
    if len(set(names)) != len(names):
        raise ValueError(f"tracks: names must be unique, got {names}")
    atomic_write_json(path, {"tracks": [t.to_dict() for t in tracks]})


def check_track(
    track: Track,
    field: FieldLike | None = None,
    robot_radius: float = ROBOT_RADIUS,
    where: str | None = None,
) -> float:
    """Check that the robot disk can follow the track's spline without touching anything.

    The spline is the natural cubic spline over the waypoint index (SPEC section 6), sampled
    every 0.01 m of chord length or finer.

    Parameters
    ----------
    track, field:
        The track and the field it is driven on (default :class:`LLSFField`).
    robot_radius:
        Least distance [m] the spline must keep from every wall and machine surface.
    where:
        Where the track comes from, for the error message, e.g. ``"tracks[0] in tracks.json"``.

    Returns
    -------
    The least distance [m] between the spline and any wall or machine surface.

    Raises
    ------
    ValueError
        If that distance is below ``robot_radius``. The message names the track, the obstacle,
        how deep the robot disk enters it (``robot_radius`` minus the distance, > 0) and the
        waypoints between which it does, e.g. ``track 'a': the robot enters M5 by 5.0 cm
        between waypoints 2 and 3 of tracks[0] in tracks.json``.
    """
    if not isinstance(track, Track):
        raise ValueError(f"track must be a Track, got {type(track).__name__}")
    if not (np.isfinite(robot_radius) and robot_radius >= 0.0):
        raise ValueError(f"robot_radius must be a finite length >= 0 m, got {robot_radius}")
    field = LLSFField() if field is None else field
    piece, samples = spline_samples(track.points)
    d, k = field.clearance(samples)
    worst = int(np.argmin(d))
    least = float(d[worst])
    if least < robot_radius:
        x, y = samples[worst]
        obstacle = field.obstacle_names[int(k[worst])]
        j = int(piece[worst])
        spline = (
            f"its spline passes {-100 * least:.1f} cm inside {obstacle}"
            if least < 0
            else f"its spline passes {100 * least:.1f} cm from {obstacle}"
        )
        raise ValueError(
            f"track {track.name!r}: the robot enters {obstacle} by "
            f"{100 * (robot_radius - least):.1f} cm between waypoints {j} and {j + 1}"
            + (f" of {where}" if where else "")
            + f" ({spline} at ({x:.3f}, {y:.3f}); the robot, a disk of radius "
            f"{robot_radius} m, needs its spline that far from every wall and machine)"
        )
    return least
