"""The validation tracks: planned LLSF transport tasks drawn from a fixed seed.

They select the best model during training, so that none of the comparison tracks (the example
and thesis tracks) is seen before the comparison. Regenerate the packaged file with::

    python -m robotino_gym.field.validation

Each track is drawn as ``tasks="llsf"`` draws a task: a layout with random machine facings
(:meth:`LLSFField.random`), two distinct locations on it and the planner's path between them
(:func:`random_task`), at the planner's default limits (0.5 m/s, 0.35 m/s^2). Track sources are
driven on the default layout, so a task is kept only if its spline also keeps the planner's spline
clearance (``robot_radius + spline_margin * clearance``) from the default layout's machines, and
only the first task of each start and goal pair is kept. Waypoints are rounded to 0.1 mm, which
keeps the file the same under floating-point differences of the libraries.
"""

from __future__ import annotations

import argparse
import logging
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robotino_gym.envs.tasks import DEFAULT_A_MAX, DEFAULT_V_MAX
from robotino_gym.field.llsf import ROBOT_RADIUS, LLSFField
from robotino_gym.field.planner import random_task
from robotino_gym.field.tracks import (
    Track,
    check_track,
    example_tracks,
    save_tracks,
    thesis_tracks,
    validation_tracks,
)

__all__ = [
    "SAME_PATH_TOL",
    "VALIDATION_COUNT",
    "VALIDATION_SEED",
    "PathSet",
    "draw_validation_tracks",
    "keeps_clearance",
    "main",
    "packaged_paths",
    "round_waypoints",
]

VALIDATION_SEED = 0
VALIDATION_COUNT = 10
CLEARANCE = 0.05  # [m], the planner's and EnvConfig's default
SPLINE_MARGIN = 0.5  # the planner's default
DECIMALS = 4  # waypoints rounded to 0.1 mm
PACKAGED_FILE = Path(__file__).parent / "data" / "validation.json"

log = logging.getLogger(__name__)
#: Paths whose rounded waypoints all lie this close [m] are the same path: the planner computes
#: one path on different layouts with different rounding errors, which can fall on either side
#: of a rounding step.
SAME_PATH_TOL = 1e-3


def round_waypoints(waypoints: ArrayLike) -> NDArray[np.float64]:
    """Waypoints ``(n, 2)`` [m] rounded to 0.1 mm as the track files hold them (no -0.0)."""
    return np.round(np.asarray(waypoints, dtype=float), DECIMALS) + 0.0


class PathSet:
    """A set of paths, each given by its waypoints ``(n, 2)`` [m].

    Waypoints are rounded to 0.1 mm (:func:`round_waypoints`);
    a path is in the set if a member has as many waypoints and each within
    :data:`SAME_PATH_TOL` of this path's, per coordinate.
    """

    def __init__(self, paths: Iterable[ArrayLike] = ()) -> None:
        self._members: dict[int, list[NDArray[np.float64]]] = {}
        self._stacks: dict[int, NDArray[np.float64]] = {}
        for path in paths:
            self.add(path)

    def __len__(self) -> int:
        return sum(len(m) for m in self._members.values())

    def __contains__(self, waypoints: ArrayLike) -> bool:
        w = round_waypoints(waypoints)
        members = self._members.get(len(w))
        if not members:
            return False
        stack = self._stacks.get(len(w))
        if stack is None:
            stack = self._stacks[len(w)] = np.stack(members)
        return bool(np.any(np.max(np.abs(stack - w), axis=(1, 2)) <= SAME_PATH_TOL))

    def add(self, waypoints: ArrayLike) -> bool:
        """Add a path unless it is in the set already; returns whether it was added."""
        if waypoints in self:
            return False
        w = round_waypoints(waypoints)
        self._members.setdefault(len(w), []).append(w)
        self._stacks.pop(len(w), None)
        return True

    def update(self, paths: Iterable[ArrayLike]) -> None:
        for path in paths:
            self.add(path)


def packaged_paths() -> list[NDArray[np.float64]]:
    """Waypoints of the packaged tracks no training or held-out task may be: the comparison
    tracks (examples, thesis) and the validation tracks."""
    return [t.points for t in (*example_tracks(), *thesis_tracks(), *validation_tracks())]


def keeps_clearance(
    track: Track, field: LLSFField | None = None, clearance: float = CLEARANCE
) -> bool:
    """Whether the track's spline keeps the planner's spline clearance from a layout.

    Parameters
    ----------
    track:
        The track to test.
    field:
        The layout; default the default :class:`LLSFField`, on which track sources are driven.
    clearance:
        The planner's clearance [m]; the spline must stay
        ``ROBOT_RADIUS + SPLINE_MARGIN * clearance`` from every wall and machine.
    """
    try:
        check_track(track, field, robot_radius=ROBOT_RADIUS + SPLINE_MARGIN * clearance)
    except ValueError:
        return False
    return True


def draw_validation_tracks(seed: int = VALIDATION_SEED, n: int = VALIDATION_COUNT) -> list[Track]:
    """Draw ``n`` planned transport tasks from ``seed`` as tracks (see the module docstring).

    Parameters
    ----------
    seed:
        Seed of ``numpy.random.default_rng``, a non-negative int.
    n:
        Number of tracks, >= 1.

    Returns
    -------
    list[Track]
        Named ``{start}_to_{goal}``, in the order drawn.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be an int >= 1, got {n!r}")
    rng = np.random.default_rng(int(seed))
    default = LLSFField()
    tracks: list[Track] = []
    while len(tracks) < n:
        task = random_task(LLSFField.random(rng), rng, clearance=CLEARANCE)
        name = f"{task.start}_to_{task.goal}"
        if any(t.name == name for t in tracks):
            continue
        waypoints = tuple(map(tuple, round_waypoints(task.path.waypoints).tolist()))
        track = Track(name, waypoints, DEFAULT_V_MAX, DEFAULT_A_MAX)
        if keeps_clearance(track, default):
            tracks.append(track)
    return tracks


def main(argv: Sequence[str] | None = None) -> Path:
    """Write the validation tracks to ``--out`` (default: the packaged file); returns the path."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--out", default=os.fspath(PACKAGED_FILE), help="track file (default: the packaged one)"
    )
    args = parser.parse_args(argv)
    save_tracks(draw_validation_tracks(), args.out)
    log.info("wrote %s", args.out)
    return Path(args.out)


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    main()
