"""Tune the classical path follower on PathFollowing-v1: the fastest settings within 20 mm.

Usage::

    python -m baselines.tune                               # about 10 minutes, no disturbances
    python -m baselines.tune --disturbances realistic
    python -m baselines.tune --trials 40 --train-tasks 16 --out results/tune_small
    python -m baselines.tune --resume                      # continue the trials in OUT

The follower is :class:`~baselines.policy.CascadePolicy` in twist mode driving the planned
reference; its free choices are the env's ``profile`` (sinoid, ramp, curvature), ``v_max``
(0.3 to 1 m/s), ``a_max`` (0.2 to 5 m/s^2, log scale), the curvature profile's ``a_lat_max``
(0.2 to 6 m/s^2, log scale) and the gain ``k_p`` (2 to 80 1/s, log scale). Optuna's TPE sampler
(fixed seed, multivariate, conditional ``a_lat_max``) searches them; the first two trials are
the thesis' default (sinoid, 0.5 m/s, 0.35 m/s^2, k_p 8) and the 1.5x faster sinoid profile
(0.75 m/s, 0.7875 m/s^2).

Objective (minimised): the mean over the training tasks of the transport time divided by the
task's time-optimal bound (so that short and long tasks weigh the same), if every training
episode succeeds with a maximum path deviation of at most ``--max-deviation-mm``. Otherwise the
trial is infeasible and scores 10 plus its violation, the mean over the episodes of 1 for a
failure and min(1, excess / limit) for a deviation beyond the limit: worse than any feasible
trial, graded so that the sampler can still tell near misses from crashes.

Training tasks are random LLSF transport tasks (``tasks="llsf"``) reset with seeds
``--train-seed`` onwards. The planner gives one start and goal the same path on many layouts, so
a seed whose path is one of the example, thesis or validation tracks is skipped. The best
settings are then driven, beside the thesis' default follower, on the comparison tracks
(examples and thesis) and on held-out LLSF tasks from a separate seed range (skipping those
tracks and the training tasks' paths).

The bound: :func:`robotino_gym.trajectory.time_optimal_profile` along each path, with the heading
along the tangent, the robot's wheel-speed limit (``RobotinoParams().max_wheel_speed``, 0.942 m/s)
and a path acceleration limit. The parameters hold no acceleration limit as such; the default is
the traction limit mu g = 5.89 m/s^2 (the three wheels' friction, ``3 traction_limit / mass``),
beyond which the wheels slip (``--bound-a-max`` sets another).

Files in OUT: ``trials.jsonl`` (one line per finished trial, flushed and synced), ``best.json``
(the best feasible settings so far, written atomically after every improvement; its
``env_kwargs`` go straight into ``--env-kwargs`` of ``python -m baselines.evaluate``),
``evaluation.jsonl`` (the final episodes) and ``summary.json``. An OUT holding trials is refused
without ``--resume``, and with it if they were run with other settings; this and every other bad
setting ends the script with one error line before anything is written, while an error during
the search or the evaluation keeps its traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import logging
import math
import sys
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from baselines.policy import THESIS_K_P, CascadePolicy
from baselines.rollout import append_record, read_records
from robotino_gym import scripting
from robotino_gym._optional import require
from robotino_gym.envs.config import DISTURBANCE_PRESETS, PLANTS, PROFILES
from robotino_gym.envs.tasks import DEFAULT_A_MAX, DEFAULT_V_MAX
from robotino_gym.field import example_tracks, thesis_tracks
from robotino_gym.field.validation import PathSet, packaged_paths
from robotino_gym.io import atomic_write_json
from robotino_gym.model import RobotinoParams
from robotino_gym.scripting import usage_errors
from robotino_gym.trajectory import time_optimal_profile

log = logging.getLogger("baselines.tune")

ENV_ID = "robotino_gym/PathFollowing-v1"
#: Settings shared by every follower (the thesis' control period, plain twist set-points).
FIXED_SETTINGS: dict[str, Any] = {"dt": 0.02, "action": "twist"}
#: Search ranges: ``(low, high, log scale)``.
SEARCH_SPACE: dict[str, tuple[float, float, bool]] = {
    "v_max": (0.3, 1.0, False),
    "a_max": (0.2, 5.0, True),
    "a_lat_max": (0.2, 6.0, True),
    "k_p": (2.0, 80.0, True),
}
#: The thesis' follower: sinoid profile, planned tasks' 0.5 m/s and 0.35 m/s^2, k_p 8.
DEFAULT_FOLLOWER: dict[str, Any] = {
    "profile": "sinoid",
    "v_max": DEFAULT_V_MAX,
    "a_max": DEFAULT_A_MAX,
    "k_p": THESIS_K_P,
}
#: Trials run before the sampler's own: the default and the 1.5x faster sinoid profile.
START_TRIALS: tuple[dict[str, Any], ...] = (
    DEFAULT_FOLLOWER,
    {"profile": "sinoid", "v_max": 0.75, "a_max": 0.7875, "k_p": THESIS_K_P},
)
#: Figures of a follower on the training set in the summary.
TRAINING_FIGURES = ("mean_time_s", "mean_ratio", "max_deviation_mm", "success_rate", "violations")
#: Score of an infeasible trial: this plus its violation in [0, 1].
INFEASIBLE = 10.0
COMPARISON_SOURCES = ("examples", "thesis")
TRIALS_FILE = "trials.jsonl"
BEST_FILE = "best.json"
EVALUATION_FILE = "evaluation.jsonl"
SUMMARY_FILE = "summary.json"
#: Episode metrics kept in the records.
RECORD_METRICS = (
    "transport_time_s",
    "planned_time_s",
    "max_path_error_mm",
    "rms_path_error_mm",
    "goal_error_mm",
)


# ============================================================================ arguments
@dataclass
class Args:
    """Options of ``python -m baselines.tune`` (each is a command-line flag)."""

    budget_minutes: float = 10.0
    """Wall-time budget of the search [min]: no trial starts after it (the evaluation of the
    best settings comes on top, usually under a minute); with --resume the earlier trials'
    time counts."""
    trials: int | None = None
    """Largest number of trials (with --resume: in all); default: as many as the budget allows."""
    disturbances: str = field(default="none", metadata={"choices": DISTURBANCE_PRESETS})
    """Disturbance preset of every episode (search and evaluation)."""
    plant: str = field(default="first_order", metadata={"choices": PLANTS})
    """Plant model."""
    profiles: list[str] = field(
        default_factory=lambda: list(PROFILES), metadata={"choices": PROFILES}
    )
    """Velocity profiles the search may choose from."""
    train_tasks: int = 64
    """Random LLSF training tasks (one episode each per trial)."""
    train_seed: int = 1000
    """First seed of the training tasks: they are reset with seeds train_seed, train_seed + 1,
    ... (skipping seeds whose task is a comparison or validation track)."""
    holdout_tasks: int = 200
    """Held-out random LLSF tasks the best settings are evaluated on (0: none)."""
    holdout_seed: int = 100000
    """First seed of the held-out tasks (as --train-seed; a range apart from the training
    seeds, and tasks whose path is a training task's are skipped too)."""
    comparison_episodes: int | None = None
    """Episodes per comparison track (seeds 0, 1, ...); default 1 without disturbances, 10
    with."""
    max_deviation_mm: float = 20.0
    """Constraint: largest path deviation allowed in every training episode [mm]."""
    bound_a_max: float | None = None
    """Path acceleration limit of the time-optimal bound [m/s^2]; default the traction limit
    mu g of RobotinoParams (5.89)."""
    sampler_seed: int = 0
    """Seed of the TPE sampler (a resumed search uses sampler_seed + the trials so far)."""
    batch_size: int = 64
    """Robots driven together in one batch env."""
    out: str = "results/tune"
    """Output folder (trials.jsonl, best.json, evaluation.jsonl, summary.json)."""
    resume: bool = False
    """Continue the trials recorded in OUT/trials.jsonl (same settings) instead of refusing to
    run into an existing record."""
    no_progress: bool = False
    """No progress bar or progress lines."""


def build_parser() -> argparse.ArgumentParser:
    """An argparse parser with one ``--option`` per :class:`Args` field, its docstring as help."""
    description = scripting.script_description(__doc__)
    return scripting.build_parser(Args, "python -m baselines.tune", description)


def parse_args(argv: Sequence[str] | None = None) -> Args:
    """Command line to :class:`Args`; bad values exit with a message naming the option."""
    parser = build_parser()
    args = scripting.parse_dataclass(Args, argv, parser)
    try:
        check_args(args)
    except ValueError as exc:
        parser.error(str(exc))
    return args


def check_args(args: Args) -> None:
    """Raise ``ValueError`` naming the option and its allowed range if a value is out of it."""

    def at_least(name: str, value: float, low: float, kind: str = "an int") -> None:
        if not (math.isfinite(value) and value >= low):
            raise ValueError(f"--{name.replace('_', '-')} must be {kind} >= {low}, got {value!r}")

    if not (math.isfinite(args.budget_minutes) and args.budget_minutes > 0):
        raise ValueError(f"--budget-minutes must be a number > 0, got {args.budget_minutes!r}")
    if args.trials is not None:
        at_least("trials", args.trials, 1)
    at_least("train_tasks", args.train_tasks, 1)
    at_least("train_seed", args.train_seed, 0)
    at_least("holdout_tasks", args.holdout_tasks, 0)
    at_least("holdout_seed", args.holdout_seed, 0)
    if args.comparison_episodes is not None:
        at_least("comparison_episodes", args.comparison_episodes, 1)
    at_least("batch_size", args.batch_size, 1)
    at_least("sampler_seed", args.sampler_seed, 0)
    if not (math.isfinite(args.max_deviation_mm) and 0 < args.max_deviation_mm < 250):
        raise ValueError(
            f"--max-deviation-mm must be in (0, 250) (the env ends an episode at 250 mm), "
            f"got {args.max_deviation_mm!r}"
        )
    if args.bound_a_max is not None and not (
        math.isfinite(args.bound_a_max) and args.bound_a_max > 0
    ):
        raise ValueError(f"--bound-a-max must be a number > 0 [m/s^2], got {args.bound_a_max!r}")
    if not args.profiles or len(set(args.profiles)) != len(args.profiles):
        raise ValueError(f"--profiles must name distinct profiles of {list(PROFILES)}")
    train = range(args.train_seed, args.train_seed + args.train_tasks)
    hold = range(args.holdout_seed, args.holdout_seed + args.holdout_tasks)
    if hold and max(train.start, hold.start) < min(train.stop, hold.stop):
        raise ValueError(
            f"--holdout-seed: the held-out seeds {hold.start}-{hold.stop - 1} overlap the "
            f"training seeds {train.start}-{train.stop - 1}; choose holdout_seed >= "
            f"{train.stop} or holdout_seed + holdout_tasks <= {train.start}"
        )


# ============================================================================ episodes
@dataclass(frozen=True)
class Task:
    """One episode's task: seed, optional track name, path length and time-optimal bound."""

    seed: int
    track: str | None
    name: str
    length_m: float
    bound_s: float


def env_kwargs_of(params: Mapping[str, Any], args: Args) -> dict[str, Any]:
    """EnvConfig fields of a follower's settings (``profile``, ``v_max``, ``a_max``, ``k_p``,
    ``a_lat_max``) for the plant and disturbances of ``args``."""
    kwargs = {**FIXED_SETTINGS, "plant": args.plant, "disturbances": args.disturbances}
    kwargs.update({k: params[k] for k in ("profile", "v_max", "a_max", "k_p") if k in params})
    if params.get("profile") == "curvature" and params.get("a_lat_max") is not None:
        kwargs["a_lat_max"] = params["a_lat_max"]
    return kwargs


def bound_settings(args: Args) -> dict[str, float]:
    """Limits of the time-optimal bound (see the module docstring)."""
    params = RobotinoParams()
    mu_g = float(np.asarray(params.mu)) * float(np.asarray(params.g))
    return {
        "a_max": mu_g if args.bound_a_max is None else float(args.bound_a_max),
        "wheel_speed_max": float(np.asarray(params.max_wheel_speed)),
        "wheel_distance": float(np.asarray(params.wheel_distance)),
    }


def _draw_task(
    env: Any, seed: int, track: str | None, limits: Mapping[str, float]
) -> tuple[Task, NDArray[np.float64]]:
    env.reset(seed=int(seed), options=None if track is None else {"track": track})
    episode = env.unwrapped.episode
    bound = time_optimal_profile(
        episode.path,
        limits["a_max"],
        limits["wheel_speed_max"],
        wheel_distance=limits["wheel_distance"],
    )
    task = Task(int(seed), track, episode.name, episode.path.length, bound.duration)
    return task, np.asarray(episode.path.waypoints, dtype=float)


def track_tasks(args: Args, source: str, track: str, seeds: Sequence[int]) -> list[Task]:
    """Episodes of ``track`` of ``source`` reset with ``seeds``, with the track's bound."""
    env = gym.make(ENV_ID, tasks=source, plant=args.plant, disturbances=args.disturbances)
    try:
        return [_draw_task(env, seed, track, bound_settings(args))[0] for seed in seeds]
    finally:
        env.close()


def llsf_tasks(
    args: Args, first_seed: int, count: int, avoid: Sequence[np.ndarray] = ()
) -> tuple[list[Task], list[int], list[np.ndarray]]:
    """``count`` random LLSF tasks from seed ``first_seed`` on, none of whose paths is in
    ``avoid`` (the same path as :class:`~robotino_gym.field.validation.PathSet` tells); returns
    the tasks, the seeds skipped and the tasks' waypoints.

    A task is drawn by a single env reset with its seed, as the batch env's sub-env with that
    seed draws it; its path does not depend on the follower's settings. The planner gives one
    start and goal the same path on many layouts, so a random task can be a packaged track (or
    another set's task); such seeds are skipped.
    """
    limits = bound_settings(args)
    avoided = PathSet(avoid)
    env = gym.make(ENV_ID, tasks="llsf", plant=args.plant, disturbances=args.disturbances)
    tasks: list[Task] = []
    skipped: list[int] = []
    paths: list[np.ndarray] = []
    seed = first_seed
    try:
        while len(tasks) < count:
            task, waypoints = _draw_task(env, seed, None, limits)
            if waypoints in avoided:
                skipped.append(seed)
                if len(skipped) > 10 * count + 100:
                    raise ValueError(
                        f"seed: {len(skipped)} tasks from seed {first_seed} on were excluded "
                        "tracks; choose another seed range"
                    )
            else:
                tasks.append(task)
                paths.append(waypoints)
            seed += 1
    finally:
        env.close()
    return tasks, skipped, paths


def drive(
    env_kwargs: Mapping[str, Any],
    tasks: Sequence[Task],
    source: str = "llsf",
    batch_size: int = 64,
) -> list[dict[str, Any]]:
    """Drive the cascade follower through one episode of each task; one record per task.

    The tasks run in batches of ``batch_size`` robots in the native batch env (task_pool 0:
    sub-env ``i`` reset with seed ``s`` runs exactly the single env's episode of seed ``s``).
    All tasks of one call must share the track (``None`` for LLSF tasks).
    """
    records: list[dict[str, Any]] = []
    track = tasks[0].track if tasks else None
    if any(t.track != track for t in tasks):
        raise ValueError("tasks: one call drives one track (or only LLSF tasks)")
    kwargs = {**env_kwargs, "tasks": source}
    for begin in range(0, len(tasks), batch_size):
        chunk = tasks[begin : begin + batch_size]
        n = len(chunk)
        env: Any = gym.make_vec(  # robotino_gym's batch env: reset takes a seed per robot
            ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", task_pool=0, **kwargs
        )
        try:
            policy = CascadePolicy.for_env(env)
            obs, _ = env.reset(
                seed=[t.seed for t in chunk], options=None if track is None else {"track": track}
            )
            done = np.zeros(n, dtype=bool)
            found: list[dict[str, Any] | None] = [None] * n
            while not done.all():
                action, _ = policy.predict(obs)
                obs, _, terminated, truncated, infos = env.step(action)
                ended = (terminated | truncated) & ~done
                if ended.any():
                    final = infos["final_info"]
                    metrics = final["episode_metrics"]
                    for i in np.flatnonzero(ended):
                        found[i] = {
                            "success": bool(final["is_success"][i]),
                            "collision": bool(metrics["collision"][i]),
                            **{k: float(metrics[k][i]) for k in RECORD_METRICS},
                        }
                done |= terminated | truncated
        finally:
            env.close()
        for task, result in zip(chunk, found, strict=True):
            assert result is not None
            records.append(
                {
                    "task": task.name,
                    "track": task.track or "llsf",
                    "seed": task.seed,
                    **result,
                    "bound_s": task.bound_s,
                    "ratio": result["transport_time_s"] / task.bound_s,
                }
            )
    return records


def score(records: Sequence[Mapping[str, Any]], limit_mm: float) -> dict[str, Any]:
    """Objective and statistics of one trial's episodes (see the module docstring)."""
    dev = np.array([r["max_path_error_mm"] for r in records])
    ok = np.array([r["success"] for r in records], dtype=bool)
    violation = np.where(~ok, 1.0, np.clip((dev - limit_mm) / limit_mm, 0.0, 1.0))
    feasible = bool(ok.all() and np.all(dev <= limit_mm))
    ratio = float(np.mean([r["ratio"] for r in records]))
    return {
        "value": ratio if feasible else INFEASIBLE + float(np.mean(violation)),
        "feasible": feasible,
        "mean_ratio": ratio,
        "mean_time_s": float(np.mean([r["transport_time_s"] for r in records])),
        "max_deviation_mm": float(dev.max()),
        "success_rate": float(ok.mean()),
        "violations": int(np.count_nonzero(violation > 0)),
        "episodes": len(records),
    }


# ============================================================================ search
def search_key(args: Args, train: Sequence[Task]) -> str:
    """Identifier of what makes trials comparable (tasks, settings, search space, bound)."""
    text = json.dumps(
        {
            "env": ENV_ID,
            "fixed": FIXED_SETTINGS,
            "plant": args.plant,
            "disturbances": args.disturbances,
            "profiles": sorted(args.profiles),
            "space": SEARCH_SPACE,
            "tasks": [(t.seed, t.name, round(t.bound_s, 9)) for t in train],
            "max_deviation_mm": args.max_deviation_mm,
            "sampler_seed": args.sampler_seed,
        },
        sort_keys=True,
    )
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def _distributions(optuna: Any, profiles: Sequence[str], params: Mapping[str, Any]) -> dict:
    dist = {"profile": optuna.distributions.CategoricalDistribution(list(profiles))}
    for name, (low, high, log) in SEARCH_SPACE.items():
        if name in params:
            dist[name] = optuna.distributions.FloatDistribution(low, high, log=log)
    return dist


def suggest(trial: Any, profiles: Sequence[str]) -> dict[str, Any]:
    """The follower's settings of one Optuna trial (``a_lat_max`` for the curvature profile)."""
    params: dict[str, Any] = {"profile": trial.suggest_categorical("profile", list(profiles))}
    for name, (low, high, log) in SEARCH_SPACE.items():
        if name == "a_lat_max" and params["profile"] != "curvature":
            continue
        params[name] = trial.suggest_float(name, low, high, log=log)
    return params


class _TrialProgress:
    """A tqdm bar on a terminal, else one line per trial on stderr."""

    def __init__(self, enabled: bool, total: int | None, budget_s: float) -> None:
        self.enabled = enabled
        self.total, self.budget_s = total, budget_s
        self.bar = None
        if enabled and sys.stderr.isatty():
            try:
                from tqdm import tqdm
            except ImportError:
                tqdm = None
            if tqdm is not None:
                self.bar = tqdm(total=total, desc="tune", unit="trial", file=sys.stderr)

    def update(
        self, record: Mapping[str, Any], best: Mapping[str, Any] | None, used: float
    ) -> None:
        if not self.enabled:
            return
        best_text = "none feasible" if best is None else f"{best['value']:.3f} (#{best['trial']})"
        if self.bar is not None:
            self.bar.set_postfix_str(
                f"best {best_text}, {used / 60:.1f}/{self.budget_s / 60:.0f} min"
            )
            self.bar.update(1)
            return
        total = "?" if self.total is None else str(self.total)
        if record["episodes"]:
            result = (
                f"{'feasible' if record['feasible'] else 'infeasible'}, ratio "
                f"{record['mean_ratio']:.3f}, mean {record['mean_time_s']:.2f} s, max "
                f"{record['max_deviation_mm']:.1f} mm, success {record['success_rate']:.2f}"
            )
        else:
            result = f"refused by the env ({record['error']})"
        print(
            f"trial {record['trial'] + 1}/{total} {format_params(record['params'])}: {result}; "
            f"best {best_text}; {record['wall_s']:.1f} s, {used / 60:.1f} of "
            f"{self.budget_s / 60:.1f} min",
            file=sys.stderr,
            flush=True,
        )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def format_params(params: Mapping[str, Any]) -> str:
    """``curvature v_max 0.812 a_max 1.94 a_lat_max 2.31 k_p 14.2``."""
    parts = [str(params["profile"])]
    for name in ("v_max", "a_max", "a_lat_max", "k_p"):
        if params.get(name) is not None:
            parts.append(f"{name} {params[name]:.3g}")
    return " ".join(parts)


def _best(records: Sequence[Mapping[str, Any]]) -> dict[str, Any] | None:
    feasible = [r for r in records if r["feasible"]]
    return dict(min(feasible, key=lambda r: (r["value"], r["trial"]))) if feasible else None


def recorded_trials(args: Args, out: Path) -> list[dict[str, Any]]:
    """The trials recorded in ``OUT/trials.jsonl``; raises ``ValueError`` if there are any and
    ``--resume`` is not given."""
    trials_path = out / TRIALS_FILE
    previous = read_records(trials_path)
    if previous and not args.resume:
        raise ValueError(
            f"out: {trials_path} already holds {len(previous)} trial(s); pass --resume to "
            "continue them, or choose another --out"
        )
    return previous


def check_resumed(previous: Sequence[Mapping[str, Any]], key: str, out: Path) -> None:
    """Raise ``ValueError`` if a recorded trial was run with other settings (another
    :func:`search_key` than ``key``)."""
    others = [r for r in previous if r.get("key") != key]
    if others:
        raise ValueError(
            f"resume: {len(others)} trial(s) in {out / TRIALS_FILE} were run with other settings "
            "(tasks, plant, disturbances, profiles, constraint or sampler seed); choose another "
            "--out"
        )


def run_search(
    args: Args, train: Sequence[Task], out: Path, previous: Sequence[Mapping[str, Any]] = ()
) -> dict[str, Any]:
    """Run the trials (appending each to ``OUT/trials.jsonl``) after the ``previous`` ones
    (:func:`recorded_trials`, of the same settings: :func:`check_resumed`); returns the
    search's figures."""
    optuna = require("optuna")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    key = search_key(args, train)
    trials_path = out / TRIALS_FILE
    records = sorted((dict(r) for r in previous), key=lambda r: r["trial"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        # a resumed search continues from its trials with a new seed, so that the sampler's
        # random start-up trials are not the ones it already drew
        sampler = optuna.samplers.TPESampler(
            seed=args.sampler_seed + len(records), multivariate=True, group=True
        )
    study = optuna.create_study(direction="minimize", sampler=sampler)
    for r in records:
        study.add_trial(
            optuna.trial.create_trial(
                params=r["params"],
                distributions=_distributions(optuna, args.profiles, r["params"]),
                value=r["value"],
            )
        )
    for start in START_TRIALS[len(records) :]:
        if start["profile"] in args.profiles:
            study.enqueue_trial(dict(start))
    budget_s = 60.0 * args.budget_minutes
    used = float(sum(r["wall_s"] for r in records))
    best = _best(records)
    bar = _TrialProgress(not args.no_progress, args.trials, budget_s)
    begin = time.perf_counter()
    try:
        while used < budget_s and (args.trials is None or len(records) < args.trials):
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                trial = study.ask()
                params = suggest(trial, args.profiles)
            error = None
            try:
                episodes = drive(env_kwargs_of(params, args), train, batch_size=args.batch_size)
                stats = score(episodes, args.max_deviation_mm)
            except ValueError as exc:  # settings the env refuses: infeasible, recorded
                error = str(exc)
                stats = _refused(len(train))
            study.tell(trial, stats["value"])
            record = {
                "key": key,
                "trial": trial.number,
                "params": params,
                **stats,
                "error": error,
                "wall_s": round(time.perf_counter() - t0, 3),
            }
            append_record(trials_path, record)
            records.append(record)
            used += record["wall_s"]
            if record["feasible"] and (best is None or record["value"] < best["value"]):
                best = dict(record)
                write_best(out / BEST_FILE, best, args)
            bar.update(record, best, used)
    finally:
        bar.close()
    this_run = records[len(previous) :]
    return {
        "key": key,
        "records": records,
        "best": best,
        "trials": len(records),
        "feasible_trials": sum(r["feasible"] for r in records),
        "trials_this_run": len(this_run),
        "episodes": sum(r["episodes"] for r in records),
        "wall_s": round(used, 2),
        "wall_s_this_run": round(time.perf_counter() - begin, 2),
    }


def _refused(tasks: int) -> dict[str, Any]:
    """Statistics of a trial whose settings the env refused (none of its episodes ran)."""
    return {
        "value": INFEASIBLE + 1.0,
        "feasible": False,
        "mean_ratio": None,
        "mean_time_s": None,
        "max_deviation_mm": None,
        "success_rate": 0.0,
        "violations": tasks,
        "episodes": 0,
    }


def write_best(path: Path, best: Mapping[str, Any], args: Args) -> None:
    """``best.json``: the settings, their env kwargs and training figures (atomic write)."""
    kwargs = env_kwargs_of(best["params"], args)
    atomic_write_json(
        path,
        {
            "env": ENV_ID.removeprefix("robotino_gym/"),
            "params": best["params"],
            "env_kwargs": kwargs,
            "trial": best["trial"],
            "objective": "mean transport time / time-optimal bound over the training tasks",
            "value": best["value"],
            "mean_time_s": best["mean_time_s"],
            "max_deviation_mm": best["max_deviation_mm"],
            "success_rate": best["success_rate"],
            "train_tasks": args.train_tasks,
            "train_seed": args.train_seed,
            "max_deviation_limit_mm": args.max_deviation_mm,
        },
    )


# ============================================================================ evaluation
def evaluate_settings(
    args: Args,
    followers: Mapping[str, Mapping[str, Any]],
    groups: Sequence[tuple[str, str, list[Task]]],
    out: Path,
    key: str,
) -> tuple[list[dict[str, Any]], float]:
    """Drive each follower on each ``(label, source, tasks)`` group; records and wall time.

    Records are appended to ``OUT/evaluation.jsonl`` group by group; with ``--resume`` a group
    already recorded with the same settings is read back instead of driven again.
    """
    path = out / EVALUATION_FILE
    stored: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    if args.resume:
        for r in read_records(path):
            if r.get("key") == key:
                stored.setdefault((r["follower"], r["group"], r["track"]), []).append(r)
    begin = time.perf_counter()
    records: list[dict[str, Any]] = []
    for follower, params in followers.items():
        kwargs = env_kwargs_of(params, args)
        group_key = json.dumps(kwargs, sort_keys=True)
        for label, source, tasks in groups:
            done = stored.get((follower, label, tasks[0].track or "llsf"), [])
            done = [r for r in done if r.get("settings") == group_key]
            if len(done) == len(tasks):
                records.extend(done)
                continue
            new = drive(kwargs, tasks, source, args.batch_size)
            for r in new:
                r.update(key=key, follower=follower, group=label, settings=group_key)
                append_record(path, r)
            records.extend(new)
            if not args.no_progress:
                where = f"{label} {tasks[0].track}" if tasks[0].track else label
                print(f"evaluated {follower} on {where}: {len(new)} episode(s)", file=sys.stderr)
    return records, time.perf_counter() - begin


def _stats(records: Sequence[Mapping[str, Any]], limit_mm: float) -> dict[str, Any]:
    dev = np.array([r["max_path_error_mm"] for r in records])
    ok = np.array([r["success"] for r in records], dtype=bool)
    return {
        "episodes": len(records),
        "mean_time_s": float(np.mean([r["transport_time_s"] for r in records])),
        "mean_ratio": float(np.mean([r["ratio"] for r in records])),
        "success_rate": float(ok.mean()),
        "max_deviation_mm": float(dev.max()),
        "mean_max_deviation_mm": float(dev.mean()),
        "mean_rms_deviation_mm": float(np.mean([r["rms_path_error_mm"] for r in records])),
        "within_limit": float(np.mean(ok & (dev <= limit_mm))),
    }


def summarise_evaluation(records: Sequence[Mapping[str, Any]], limit_mm: float) -> dict[str, Any]:
    """Per comparison track and for the held-out tasks: bound, tuned and default figures."""
    tracks: list[dict[str, Any]] = []
    names = list(dict.fromkeys((r["group"], r["track"]) for r in records))
    for group, track in names:
        rs = [r for r in records if r["group"] == group and r["track"] == track]
        row: dict[str, Any] = {
            "group": group,
            "track": track,
            "bound_s": float(np.mean([r["bound_s"] for r in rs])),
        }
        for follower in dict.fromkeys(r["follower"] for r in rs):
            row[follower] = _stats([r for r in rs if r["follower"] == follower], limit_mm)
        tracks.append(row)
    comparison = [t for t in tracks if t["group"] in COMPARISON_SOURCES]
    mean = {}
    if comparison:
        mean["bound_s"] = float(np.mean([t["bound_s"] for t in comparison]))
        for follower in ("tuned", "default"):
            if all(follower in t for t in comparison):
                mean[f"{follower}_time_s"] = float(
                    np.mean([t[follower]["mean_time_s"] for t in comparison])
                )
    return {"tracks": tracks, "comparison_mean": mean}


# ============================================================================ report
def format_report(summary: Mapping[str, Any]) -> str:
    """The tables printed at the end of a run."""
    lines = []
    s = summary["search"]
    best = summary.get("best")
    lines.append(
        f"Tuned classical follower on {summary['env']} (CascadePolicy, twist action; plant "
        f"{summary['plant']}, disturbances {summary['disturbances']}); bound: wheel speed "
        f"{summary['bound']['wheel_speed_max']:.3f} m/s, path acceleration "
        f"{summary['bound']['a_max']:.2f} m/s^2"
    )
    if best is None:
        lines.append("no feasible setting found")
    else:
        lines.append(
            f"best: trial {best['trial']} of {s['trials']}: {format_params(best['params'])} "
            f"(objective {best['value']:.3f})"
        )
    tr = summary["training"]
    lines.append(
        f"training set: {tr['tasks']} LLSF tasks, seeds {tr['seeds'][0]}-{tr['seeds'][1]}"
        f"{_skipped_text(tr['skipped_seeds'])}; "
        + "; ".join(
            f"{name} mean {v['mean_time_s']:.2f} s, ratio {v['mean_ratio']:.3f}, max "
            f"{v['max_deviation_mm']:.1f} mm, success {v['success_rate']:.2f}"
            for name, v in tr["followers"].items()
        )
    )
    rows = summary["evaluation"]["tracks"]
    if rows:
        head = (
            f"{'group':<9} {'track':<22} {'eps':>4} {'bound s':>8} {'tuned s':>8} "
            f"{'default s':>9} {'tuned/bd':>8} {'dflt/bd':>8} {'tuned mm':>8} {'dflt mm':>8} "
            f"{'tuned ok':>8} {'dflt ok':>8}"
        )
        lines += ["", head, "-" * len(head)]
        for row in rows:
            t, d = row.get("tuned"), row.get("default")

            def cell(x: Mapping[str, Any] | None, key: str, fmt: str) -> str:
                return format(x[key], fmt) if x is not None else "-"

            eps = (t or d or {}).get("episodes", 0)
            lines.append(
                f"{row['group']:<9} {row['track'][:22]:<22} {eps:>4} {row['bound_s']:>8.2f} "
                f"{cell(t, 'mean_time_s', '>8.2f'):>8} {cell(d, 'mean_time_s', '>9.2f'):>9} "
                f"{cell(t, 'mean_ratio', '>8.3f'):>8} {cell(d, 'mean_ratio', '>8.3f'):>8} "
                f"{cell(t, 'max_deviation_mm', '>8.1f'):>8} "
                f"{cell(d, 'max_deviation_mm', '>8.1f'):>8} "
                f"{cell(t, 'within_limit', '>8.0%'):>8} {cell(d, 'within_limit', '>8.0%'):>8}"
            )
        mean = summary["evaluation"]["comparison_mean"]
        if mean:
            lines.append(
                "comparison tracks, mean of the per-track figures: bound "
                f"{mean['bound_s']:.2f} s"
                + (f", tuned {mean['tuned_time_s']:.2f} s" if "tuned_time_s" in mean else "")
                + (f", default {mean['default_time_s']:.2f} s" if "default_time_s" in mean else "")
            )
        lines.append(
            f"(times: mean transport time; x/bd: mean ratio to the time-optimal bound; mm: worst "
            f"maximum path deviation; ok: episodes that succeed within "
            f"{summary['max_deviation_mm']:g} mm)"
        )
    b = summary["budget"]
    lines.append(
        f"budget: search {s['trials']} trials ({s['feasible_trials']} feasible), "
        f"{s['episodes']} episodes, {s['wall_s']:.1f} s (of {b['budget_s']:.0f} s); "
        f"evaluation {b['evaluation_episodes']} episodes, {b['evaluation_s']:.1f} s; "
        f"total wall time {b['total_s']:.1f} s"
    )
    return "\n".join(lines)


def _skipped_text(seeds: Sequence[int]) -> str:
    return f" (without {len(seeds)} seed(s) whose task is an excluded track)" if seeds else ""


# ============================================================================ main
@dataclass
class Prepared:
    """A tuning run checked and ready to run (:func:`prepare`): its tasks, the trials it
    continues and its output folder."""

    args: Args
    out: Path
    train: list[Task]
    """The training tasks."""
    train_skipped: list[int]
    """Seeds of the training range skipped (their task is an excluded track)."""
    previous: list[dict[str, Any]]
    """Trials recorded in ``OUT/trials.jsonl`` with the same settings (``--resume``)."""
    groups: list[tuple[str, str, list[Task]]]
    """``(label, source, tasks)`` of the evaluation: comparison tracks, then held-out tasks."""
    holdout: list[Task]
    holdout_skipped: list[int]
    begin: float


def prepare(args: Args) -> Prepared:
    """Check ``args`` and what they name (the output folder and the trials it holds, the
    training, comparison and held-out tasks) and draw the tasks, then create the output folder;
    a bad one raises ``ValueError`` naming it, with nothing written."""
    begin = time.perf_counter()
    require("optuna")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"out: {str(out)!r} is not a folder")
    previous = recorded_trials(args, out)
    excluded = packaged_paths()
    train, train_skipped, train_paths = llsf_tasks(
        args, args.train_seed, args.train_tasks, excluded
    )
    check_resumed(previous, search_key(args, train), out)
    episodes = comparison_episodes(args)
    groups: list[tuple[str, str, list[Task]]] = []
    for source in COMPARISON_SOURCES:
        names = [t.name for t in (example_tracks() if source == "examples" else thesis_tracks())]
        for name in names:
            groups.append((source, source, track_tasks(args, source, name, range(episodes))))
    holdout: list[Task] = []
    holdout_skipped: list[int] = []
    if args.holdout_tasks:
        holdout, holdout_skipped, _ = llsf_tasks(
            args, args.holdout_seed, args.holdout_tasks, [*excluded, *train_paths]
        )
        train_seeds = {t.seed for t in train} | set(train_skipped)
        if train_seeds & ({t.seed for t in holdout} | set(holdout_skipped)):
            raise ValueError(
                f"holdout_seed: the held-out seeds from {args.holdout_seed} on overlap the "
                f"training seeds {min(train_seeds)}-{max(train_seeds)}"
            )
        groups.append(("holdout", "llsf", holdout))
    out.mkdir(parents=True, exist_ok=True)
    return Prepared(
        args, out, train, train_skipped, previous, groups, holdout, holdout_skipped, begin
    )


def comparison_episodes(args: Args) -> int:
    """Episodes per comparison track: ``--comparison-episodes``, else 1 without disturbances
    and 10 with."""
    return args.comparison_episodes or (1 if args.disturbances == "none" else 10)


def run_tuning(prepared: Prepared) -> dict[str, Any]:
    """Run a prepared tuning: the search, the evaluation of the best and the default settings
    and ``summary.json``; prints the report and returns the summary."""
    p = prepared
    args, out, train, begin = p.args, p.out, p.train, p.begin
    search = run_search(args, train, out, p.previous)
    best = search["best"]

    followers: dict[str, dict[str, Any]] = {}
    if best is not None:
        followers["tuned"] = dict(best["params"])
    followers["default"] = dict(DEFAULT_FOLLOWER)
    evaluation, evaluation_s = evaluate_settings(args, followers, p.groups, out, search["key"])

    default_train = next(
        (r for r in search["records"] if r["params"] == DEFAULT_FOLLOWER and r["episodes"]), None
    )
    if default_train is None:  # the default was not among the trials
        default_records = drive(
            env_kwargs_of(DEFAULT_FOLLOWER, args), train, "llsf", args.batch_size
        )
        default_train = score(default_records, args.max_deviation_mm)
    training_followers = {}
    if best is not None:
        training_followers["tuned"] = best
    training_followers["default"] = default_train
    summary: dict[str, Any] = {
        "env": ENV_ID.removeprefix("robotino_gym/"),
        "plant": args.plant,
        "disturbances": args.disturbances,
        "max_deviation_mm": args.max_deviation_mm,
        "objective": "mean over the training tasks of transport time / time-optimal bound; "
        f"infeasible: {INFEASIBLE:g} + violation",
        "search_space": {"profiles": args.profiles, **SEARCH_SPACE},
        "bound": bound_settings(args),
        "best": None
        if best is None
        else {
            "trial": best["trial"],
            "params": best["params"],
            "env_kwargs": env_kwargs_of(best["params"], args),
            "value": best["value"],
        },
        "default_follower": {
            "params": DEFAULT_FOLLOWER,
            "env_kwargs": env_kwargs_of(DEFAULT_FOLLOWER, args),
        },
        "training": {
            "tasks": len(train),
            "seeds": [train[0].seed, train[-1].seed],
            "skipped_seeds": p.train_skipped,
            "mean_bound_s": float(np.mean([t.bound_s for t in train])),
            "followers": {
                name: {k: r[k] for k in TRAINING_FIGURES} for name, r in training_followers.items()
            },
        },
        "search": {k: v for k, v in search.items() if k not in ("records", "best")},
        "evaluation": {
            "comparison_episodes_per_track": comparison_episodes(args),
            "holdout_tasks": args.holdout_tasks,
            "holdout_seeds": [p.holdout[0].seed, p.holdout[-1].seed] if p.holdout else None,
            "holdout_skipped_seeds": p.holdout_skipped,
            **summarise_evaluation(evaluation, args.max_deviation_mm),
        },
        "budget": {
            "budget_s": 60.0 * args.budget_minutes,
            "trials": search["trials"],
            "search_episodes": search["episodes"],
            "search_s": search["wall_s"],
            "evaluation_episodes": len(evaluation),
            "evaluation_s": round(evaluation_s, 2),
            "total_s": round(time.perf_counter() - begin, 2),
        },
        "args": dataclasses.asdict(args),
    }
    atomic_write_json(out / SUMMARY_FILE, summary)
    print(format_report(summary))
    files = (TRIALS_FILE, BEST_FILE, EVALUATION_FILE, SUMMARY_FILE)
    log.info("wrote %s in %s", ", ".join(files), out)
    return summary


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Tune as the command line ``argv`` says; returns the summary. A bad argument or setting
    ends it with one ``error:`` line (exit status 2) before anything is written
    (:func:`prepare`), while an error during the search or the evaluation keeps its
    traceback."""
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    args = parse_args(argv)
    with usage_errors():
        prepared = prepare(args)
    return run_tuning(prepared)


if __name__ == "__main__":
    main()
