r"""Held-out LLSF tasks: random planned transport tasks that none of the given runs trained on.

    python -m train.heldout --runs runs/SplineTracking-v1__ppo__* --tasks 200 \
        --out runs/heldout.json
    python -m train.compare --runs runs/SplineTracking-v1__ppo__* --tracks runs/heldout.json \
        --episodes 1
    python -m baselines.evaluate --tracks runs/heldout.json

Training on the native batch env with a task pool (``task_pool=P``) draws ``P`` tasks once, at
the first reset, and trains on those only. The LLSF task space is small enough that random
tasks drawn for an evaluation often coincide with a pooled one, so this module rebuilds each
run's pool exactly as ``train.train`` drew it (same env id, number of envs, seed, pool size and
env settings) and draws candidates the way a single env draws a task (``tasks="llsf"``, reset
with seeds ``S, S+1, ...``). A candidate is kept if its path is in no run's pool, not kept
already, none of the example, thesis and validation tracks, and keeps the planner's spline
clearance on the default layout, on which track files are driven. Two paths are the same if
they have as many waypoints and, rounded to 0.1 mm as :mod:`robotino_gym.field.validation`
rounds them, each lies within 1 mm of the other's (:class:`PathSet`): the planner computes one
path on different layouts with different rounding errors, which can fall on either side of a
rounding step. The kept tasks are written as a track file (the format of
``robotino_gym/field/data/validation.json``) at the limits the env drew them with, named
``{start}_to_{goal}_seed{seed}`` after the reset seed that drew them. The file is written
atomically; an existing ``--out`` (an earlier held-out set, which comparisons and cards may
name) is refused before anything is drawn, unless ``--force``.

Runs whose training tasks cannot be enumerated are refused: a task pool of 0 (also the default
up to 16 envs) draws a fresh task at every reset, and so do single-env sessions
(``--vec-env dummy`` or ``subproc``). A resumed run counts once: every session of a run resets
its training env with the run's seed (stable-baselines3 re-seeds the env with the model's seed
when it loads a checkpoint), so all its native sessions drew the same pool.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.policy import robotino_base
from robotino_gym.envs.vector import DEFAULT_TASK_POOL, POOL_THRESHOLD
from robotino_gym.field import (
    LLSFField,
    Track,
    save_tracks,
)
from robotino_gym.field.validation import (
    CLEARANCE,
    PathSet,
    keeps_clearance,
    packaged_paths,
    round_waypoints,
)
from robotino_gym.scripting import (
    build_parser,
    parse_dataclass,
    script_description,
    usage_errors,
)
from train.run_folder import RunConfig
from train.vec_env import make_vec

#: Env settings that shape a drawn task (its layout, path and limits); the runs must agree.
TASK_KEYS = ("randomize_facings", "clearance", "v_max", "a_max")
#: Candidates drawn at most, per held-out task asked for, unless --max-draws says otherwise.
DRAWS_PER_TASK = 50
#: Reasons a candidate is not kept, in the order they are tested.
SKIPS = ("pooled", "duplicate", "comparison", "clearance")


@dataclass
class Args:
    """Command-line arguments of ``python -m train.heldout`` (the docstrings are the help).

    Writes a track file of random planned LLSF tasks that are in none of the runs' training
    task pools, none of the example, thesis and validation tracks, and keep the planner's
    clearance on the default layout, for train.compare --tracks and baselines.evaluate --tracks.
    """

    runs: list[str] = field(default_factory=list, metadata={"required": True})
    """Run folders of train.train trained on the native batch env with a task pool (task_pool
    > 0; also the default above 16 envs). Refused: task_pool 0 (the default up to 16 envs) and
    sessions on single envs (--vec-env dummy or subproc), which draw a fresh task at every reset
    so that their training tasks cannot be enumerated. A resumed run counts once: all its
    sessions reset the training env with the run's seed (SB3 re-seeds the env when it loads a
    checkpoint) and drew the same pool."""
    tasks: int = 200
    """Held-out tasks to write."""
    seed: int = 90_000
    """Candidate i is the task of a single env (tasks="llsf", the runs' task settings) reset
    with seed + i."""
    max_draws: int | None = None
    """Candidates drawn at most before giving up (None: 50 per held-out task)."""
    out: str = "runs/heldout.json"
    """Track file to write (the format of robotino_gym/field/data/validation.json); an
    existing one needs --force."""
    force: bool = False
    """Replace an existing --out file (an earlier held-out set, which comparisons and cards
    may name)."""


def parse_args(argv: Sequence[str] | None = None) -> Args:
    parser = build_parser(Args, "python -m train.heldout", script_description(__doc__))
    return parse_dataclass(Args, argv, parser)


# ---------------------------------------------------------------------------- pools
@dataclass(frozen=True, eq=False)
class RunPool:
    """The training task pool of one run.

    Parameters
    ----------
    run:
        The run folder.
    env_id, seed, n_envs, task_pool:
        As the run trained: ``task_pool`` resolved (the vector env's default when the run gave
        none).
    sessions:
        Training sessions on the native batch env (more than one: the run was resumed).
    paths:
        The pooled paths' waypoints, one per draw, in the order drawn.
    """

    run: Path
    env_id: str
    seed: int
    n_envs: int
    task_pool: int
    sessions: int
    paths: tuple[NDArray[np.float64], ...]

    @property
    def distinct(self) -> int:
        """Distinct paths in the pool (:class:`PathSet`)."""
        return len(PathSet(self.paths))


def _sessions(run: Path) -> tuple[int, list[str]]:
    """``(native sessions, monitor files of single-env sessions)`` of a run folder: a native
    session writes ``monitor/native_{k}.monitor.csv``, single envs ``monitor/{i}.monitor.csv``."""
    folder = run / "monitor"
    files = sorted(p.name for p in folder.glob("*.monitor.csv")) if folder.is_dir() else []
    native = [f for f in files if f.startswith("native_")]
    return max(len(native), 1), [f for f in files if not f.startswith("native_")]


def resolved_task_pool(cfg: RunConfig) -> int:
    """The task pool the run trained with (``RobotinoVectorEnv``'s default when it gave none)."""
    pool = cfg.args.get("task_pool")
    if pool is None:
        return 0 if cfg.n_envs <= POOL_THRESHOLD else DEFAULT_TASK_POOL
    return int(pool)


def run_pool(run: str | Path) -> RunPool:
    """Rebuild a run's training task pool: its training env, made and reset as train.train makes
    and resets it (env id, n_envs, seed, task_pool and env settings of its ``config.yml``).

    Raises
    ------
    ValueError
        If the folder holds no run, or the run's training tasks cannot be enumerated (task pool
        0, or a session on single envs); the message names the run.
    """
    path = Path(run)
    cfg, pool, sessions = pool_settings(path)
    env = make_vec(cfg.env_id, cfg.env_kwargs, cfg.n_envs, cfg.seed, "native", task_pool=pool)
    try:
        env.reset()
        native: Any = env.unwrapped  # the SB3 adapter of robotino_gym's batch env
        episodes = native.env.core.tables.episodes[:pool]
        paths = tuple(np.array(ep.path.waypoints, dtype=float) for ep in episodes)
    finally:
        env.close()
    return RunPool(path, cfg.env_id, cfg.seed, cfg.n_envs, pool, sessions, paths)


def _load(run: str | Path) -> RunConfig:
    try:
        return RunConfig.load(run)
    except ValueError as exc:
        raise ValueError(f"runs: {exc}") from None


def pool_settings(run: str | Path) -> tuple[RunConfig, int, int]:
    """``(config, task pool, native sessions)`` of a run whose pool :func:`run_pool` can
    rebuild; raises ``ValueError`` as :func:`run_pool` does, without building anything."""
    path = Path(run)
    cfg = _load(path)
    pool = resolved_task_pool(cfg)
    vec_env = cfg.args.get("vec_env", "native")
    sessions, single = _sessions(path)
    if vec_env != "native" or single:
        raise ValueError(
            f"runs: {str(path)!r} trained on single envs (vec_env={vec_env!r}, monitor files "
            f"{single or 'per worker'}), which draw a fresh task at every reset; its training "
            "tasks cannot be enumerated"
        )
    if pool == 0:
        given = cfg.args.get("task_pool")
        why = "task_pool 0" if given is not None else f"no task_pool and {cfg.n_envs} <= 16 envs"
        raise ValueError(
            f"runs: {str(path)!r} trained with {why}: a fresh task at every reset, so its "
            "training tasks cannot be enumerated and no task can be held out from them"
        )
    return cfg, pool, sessions


def task_settings(runs: Sequence[str | Path]) -> tuple[str, dict[str, Any]]:
    """``(env id, task settings)`` of the candidates' env: the first run's env id and the env
    settings of :data:`TASK_KEYS` the runs set, which must be the same for every run."""
    settings: dict[str, dict[str, Any]] = {}
    env_id = None
    for run in runs:
        cfg = _load(run)
        env_id = env_id or cfg.env_id
        settings[str(run)] = {k: cfg.env_kwargs[k] for k in TASK_KEYS if k in cfg.env_kwargs}
    distinct = {repr(sorted(s.items())) for s in settings.values()}
    if len(distinct) > 1:
        raise ValueError(
            f"runs: the runs draw their tasks differently (settings {list(TASK_KEYS)}): "
            f"{settings}; make one held-out file per setting"
        )
    if env_id is None:
        raise ValueError("runs: give at least one run folder")
    return env_id, next(iter(settings.values()))


# ---------------------------------------------------------------------------- candidates
@dataclass
class Draw:
    """The outcome of :func:`draw_heldout`: the kept tracks and the candidates' fates."""

    tracks: list[Track]
    drawn: int
    skipped: dict[str, int]
    """Candidates not kept per reason of :data:`SKIPS`: in a pool, a path kept already, an
    example, thesis or validation track, too close to the default layout's walls or machines."""


def check_counts(tasks: Any, seed: Any, max_draws: Any = None) -> int:
    """Check ``tasks`` (>= 1), ``seed`` (>= 0) and ``max_draws`` (>= tasks, or None); returns
    ``max_draws`` resolved (default: :data:`DRAWS_PER_TASK` per task).

    Raises
    ------
    ValueError
        Naming the argument that is not an int in its range.
    """

    def whole(value: Any) -> bool:
        return isinstance(value, (int, np.integer)) and not isinstance(value, bool)

    for name, value, low in (("tasks", tasks, 1), ("seed", seed, 0)):
        if not whole(value) or value < low:
            raise ValueError(f"{name} must be an int >= {low}, got {value!r}")
    if max_draws is None:
        return DRAWS_PER_TASK * int(tasks)
    if not whole(max_draws) or max_draws < tasks:
        raise ValueError(f"max_draws must be an int >= tasks ({tasks}), got {max_draws!r}")
    return int(max_draws)


def draw_heldout(
    pooled: PathSet | Iterable[ArrayLike],
    tasks: int,
    seed: int,
    env_id: str,
    settings: Mapping[str, Any] | None = None,
    max_draws: int | None = None,
) -> Draw:
    """Draw candidates until ``tasks`` are kept (see the module docstring).

    Parameters
    ----------
    pooled:
        The paths trained on (waypoints, or a :class:`PathSet` of them).
    tasks:
        Tracks to keep, >= 1.
    seed:
        Candidate ``i`` is the task of a single env reset with ``seed + i``, >= 0.
    env_id:
        Registered env id of the single env.
    settings:
        Env settings of :data:`TASK_KEYS` for the single env (``tasks`` is ``"llsf"``).
    max_draws:
        Candidates drawn at most, >= ``tasks`` (default: :data:`DRAWS_PER_TASK` per task).

    Raises
    ------
    ValueError
        Bad arguments (named), or fewer than ``tasks`` kept after ``max_draws`` candidates.
    """
    max_draws = check_counts(tasks, seed, max_draws)
    settings = dict(settings or {})
    unknown = sorted(set(settings) - set(TASK_KEYS))
    if unknown:
        raise ValueError(f"settings may only hold {list(TASK_KEYS)}, got {unknown}")
    pooled = pooled if isinstance(pooled, PathSet) else PathSet(pooled)
    comparison = PathSet(packaged_paths())
    clearance = float(settings.get("clearance", CLEARANCE))
    default = LLSFField()
    env = gym.make(env_id, tasks="llsf", **settings)
    kept = PathSet()
    tracks: list[Track] = []
    skipped = dict.fromkeys(SKIPS, 0)
    drawn = 0
    try:
        while len(tracks) < tasks and drawn < max_draws:
            s = int(seed) + drawn
            drawn += 1
            env.reset(seed=s)
            episode = robotino_base(env).episode
            waypoints = episode.path.waypoints
            if waypoints in pooled:
                skipped["pooled"] += 1
                continue
            if waypoints in kept:
                skipped["duplicate"] += 1
                continue
            if waypoints in comparison:
                skipped["comparison"] += 1
                continue
            start, goal = episode.name.split("->")
            name = f"{start}_to_{goal}_seed{s}"
            rounded = tuple((float(x), float(y)) for x, y in round_waypoints(waypoints))
            track = Track(name, rounded, episode.v_max, episode.a_max)
            if not keeps_clearance(track, default, clearance):
                skipped["clearance"] += 1
                continue
            kept.add(waypoints)
            tracks.append(track)
    finally:
        env.close()
    if len(tracks) < tasks:
        raise ValueError(
            f"tasks: only {len(tracks)} of {tasks} held-out tasks in {drawn} candidates (seeds "
            f"{seed}..{int(seed) + drawn - 1}; skipped {skipped}); ask for fewer tasks or raise "
            "max_draws"
        )
    return Draw(tracks, drawn, skipped)


# ---------------------------------------------------------------------------- command line
def check(args: Args) -> None:
    """Check ``args``, the output file (an existing one needs ``force``) and the runs they name
    before any pool is rebuilt or task drawn.

    Raises
    ------
    ValueError
        Naming the argument at fault.
    """
    if not args.runs:
        raise ValueError("runs: give at least one run folder")
    if not args.out:
        raise ValueError("out must be a file path, got an empty string")
    out = Path(args.out)
    if out.is_dir():
        raise ValueError(f"out: {str(out)!r} is a folder; give the track file to write")
    if out.exists() and not args.force:
        raise ValueError(
            f"out: {str(out)!r} already exists; pass --force to replace it, or another --out"
        )
    check_counts(args.tasks, args.seed, args.max_draws)
    task_settings(args.runs)
    for run in args.runs:
        pool_settings(run)


def heldout(args: Args) -> tuple[Path, list[RunPool], Draw]:
    """Rebuild the runs' pools, draw the held-out tasks and write them to ``args.out``
    (atomically); bad arguments raise ``ValueError`` (:func:`check`) first."""
    check(args)
    return _draw(args)


def _draw(args: Args) -> tuple[Path, list[RunPool], Draw]:
    """:func:`heldout` of arguments :func:`check` has passed."""
    env_id, settings = task_settings(args.runs)
    pools = [run_pool(run) for run in args.runs]
    pooled = PathSet()
    for pool in pools:
        pooled.update(pool.paths)
    draw = draw_heldout(pooled, args.tasks, args.seed, env_id, settings, args.max_draws)
    out = Path(args.out)
    save_tracks(draw.tracks, out)
    for pool in pools:
        resumed = f", {pool.sessions} sessions (resumed, one pool)" if pool.sessions > 1 else ""
        print(
            f"{pool.run}: pool of {pool.task_pool} draws, {pool.distinct} distinct paths "
            f"(seed {pool.seed}, {pool.n_envs} envs{resumed})"
        )
    s = draw.skipped
    print(
        f"pooled paths of all runs: {len(pooled)} distinct\n"
        f"candidates drawn: {draw.drawn} (seeds {args.seed}..{args.seed + draw.drawn - 1}); "
        f"kept {len(draw.tracks)}; skipped {s['pooled']} in a training pool, {s['duplicate']} "
        f"duplicates, {s['comparison']} example, thesis or validation tracks, "
        f"{s['clearance']} short of the planner's clearance on the default layout\n"
        f"wrote {out}"
    )
    return out, pools, draw


def main(argv: Sequence[str] | None = None) -> Path:
    """Draw as the command line ``argv`` says; a bad argument ends it with one ``error:`` line
    (exit status 2) before any work."""
    args = parse_args(argv)
    with usage_errors():
        check(args)
    return _draw(args)[0]


if __name__ == "__main__":
    main()
