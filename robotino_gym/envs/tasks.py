"""Where an episode's task comes from: planned LLSF transport tasks or track files.

A :class:`TaskSource` turns the config's ``tasks`` setting into a reference for each episode,
drawing everything random from the Generator it is given (the env's ``np_random``).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from robotino_gym.field import (
    LLSFField,
    Track,
    check_track,
    example_tracks,
    load_tracks,
    random_task,
    thesis_tracks,
    validation_tracks,
)
from robotino_gym.trajectory import (
    CurvatureLimitedProfile,
    RampProfile,
    ReferenceTrajectory,
    SinoidProfile,
    SplinePath,
    VelocityProfile,
)
from robotino_gym.trajectory.spline import Reparam

#: Path speed and acceleration of planned LLSF tasks when the config gives none (thesis 6.2).
DEFAULT_V_MAX = 0.5  # [m/s]
DEFAULT_A_MAX = 0.35  # [m/s^2]


@dataclass(frozen=True)
class Episode:
    """One episode's task: the field it is driven on and its reference."""

    name: str
    field: LLSFField
    reference: ReferenceTrajectory
    v_max: float
    a_max: float

    @property
    def path(self) -> SplinePath:
        return self.reference.path

    @property
    def duration(self) -> float:
        return float(self.reference.duration)


def make_reference(
    waypoints: Any,
    v_max: float,
    a_max: float,
    profile: str,
    reparam: str = "exact",
    a_lat_max: float | None = None,
) -> ReferenceTrajectory:
    """Spline through ``waypoints``, the named velocity profile along it, and their reference.

    ``a_lat_max`` is the curvature profile's lateral-acceleration limit [m/s^2] (``None``: its
    default); other profiles take none.
    """
    if a_lat_max is not None and profile != "curvature":
        raise ValueError(
            f"a_lat_max is a setting of profile='curvature' only, got profile={profile!r}"
        )
    path = SplinePath(waypoints, reparam=cast(Reparam, reparam))  # SplinePath checks the value
    prof: VelocityProfile
    if profile == "sinoid":
        prof = SinoidProfile(path.length, v_max, a_max)
    elif profile == "ramp":
        prof = RampProfile(path.length, v_max, a_max)
    elif profile == "curvature":
        lateral: dict[str, Any] = {} if a_lat_max is None else {"a_lat_max": a_lat_max}
        prof = CurvatureLimitedProfile(path, v_max, a_max, **lateral)
    else:
        raise ValueError(f"profile must be one of ['sinoid', 'ramp', 'curvature'], got {profile!r}")
    return ReferenceTrajectory(path, prof)


def _draw(value: Any, rng: np.random.Generator) -> float:
    """A number as it is, or a uniform draw from a ``(low, high)`` range."""
    if isinstance(value, (int, float)):
        return float(value)
    lo, hi = value
    return float(lo) if lo == hi else float(rng.uniform(lo, hi))


class TaskSource:
    """Episode tasks for a config: ``"llsf"``, ``"examples"``, ``"thesis"``, ``"validation"``,
    a file or a list.

    Track sources are loaded and checked against the default field once, at construction; a
    track that passes too close to a wall or machine raises ``ValueError`` naming the track,
    the obstacle, the depth, the waypoints and the file (:func:`~robotino_gym.field.check_track`).
    """

    def __init__(
        self,
        tasks: Any,
        *,
        v_max: Any,
        a_max: Any,
        profile: str,
        reparam: str,
        randomize_facings: bool,
        clearance: float,
        a_lat_max: float | None = None,
    ) -> None:
        self.v_max = v_max
        self.a_max = a_max
        self.profile = profile
        self.a_lat_max = a_lat_max
        self.reparam = reparam
        self.randomize_facings = randomize_facings
        self.clearance = clearance
        self.field = LLSFField()
        self.tracks: list[Track] | None
        if isinstance(tasks, str) and tasks == "llsf":
            self.tracks = None
            return
        source = None  # a list
        if isinstance(tasks, str) and tasks == "examples":
            tracks, source = example_tracks(), "examples.json"
        elif isinstance(tasks, str) and tasks == "thesis":
            tracks, source = thesis_tracks(), "thesis.json"
        elif isinstance(tasks, str) and tasks == "validation":
            tracks, source = validation_tracks(), "validation.json"
        elif isinstance(tasks, (str, os.PathLike)):
            tracks, source = load_tracks(tasks), os.fspath(tasks)
        else:
            items = list(tasks)
            if all(isinstance(t, Track) for t in items):
                tracks = items
            elif all(isinstance(t, Mapping) for t in items):
                tracks = load_tracks({"tracks": items})
            else:
                raise ValueError(
                    "tasks list items must be Track objects or mappings with name, waypoints, "
                    f"v_max, a_max; got {sorted({type(t).__name__ for t in items})}"
                )
        for i, track in enumerate(tracks):
            where = f"tasks[{i}]" if source is None else f"tracks[{i}] in {source}"
            check_track(track, self.field, where=where)
        self.tracks = list(tracks)

    @property
    def track_names(self) -> list[str]:
        return [] if self.tracks is None else [t.name for t in self.tracks]

    def new_layout(self, rng: np.random.Generator) -> LLSFField:
        """A field for the next episodes: random facings if configured, else the default."""
        return LLSFField.random(rng) if self.randomize_facings else self.field

    def sample(
        self,
        rng: np.random.Generator,
        track: int | str | None = None,
        field: LLSFField | None = None,
    ) -> Episode:
        """Draw the next episode's task.

        ``track`` (an index or a name) picks a track of a track source instead of a random one;
        ``field`` is the layout planned tasks are drawn on (default: :meth:`new_layout`).
        """
        if self.tracks is None:
            if track is not None:
                raise ValueError("option 'track' is only valid for track sources, not tasks='llsf'")
            if field is None:
                field = self.new_layout(rng)
            task = random_task(field, rng, clearance=self.clearance)
            v = _draw(DEFAULT_V_MAX if self.v_max is None else self.v_max, rng)
            a = _draw(DEFAULT_A_MAX if self.a_max is None else self.a_max, rng)
            reference = make_reference(
                task.waypoints, v, a, self.profile, self.reparam, self.a_lat_max
            )
            return Episode(f"{task.start}->{task.goal}", field, reference, v, a)
        chosen = self._pick(rng, track)
        v = _draw(chosen.v_max if self.v_max is None else self.v_max, rng)
        a = _draw(chosen.a_max if self.a_max is None else self.a_max, rng)
        reference = make_reference(
            chosen.waypoints, v, a, self.profile, self.reparam, self.a_lat_max
        )
        return Episode(chosen.name, self.field, reference, v, a)

    def _pick(self, rng: np.random.Generator, track: int | str | None) -> Track:
        assert self.tracks is not None
        if track is None:
            return self.tracks[int(rng.integers(len(self.tracks)))]
        if isinstance(track, (int, np.integer)) and not isinstance(track, bool):
            if not 0 <= track < len(self.tracks):
                raise ValueError(
                    f"option 'track' index must be in [0, {len(self.tracks) - 1}], got {track}"
                )
            return self.tracks[int(track)]
        for t in self.tracks:
            if t.name == track:
                return t
        raise ValueError(
            f"option 'track' must be an index or one of {self.track_names}, got {track!r}"
        )
