r"""Sweeps of ``train.train`` runs on Optuna: seeds and configurations, or a PPO search.

    # grid: every combination of the grid's values and the seeds is one trial, one run
    python -m train.sweep --study st_plain_realistic --env SplineTracking-v1 --seeds 0 1 2 \
        --env-kwargs '{"disturbances": "realistic"}' --task-pool 1024
    python -m train.sweep --env SplineTracking-v0 --algo ppo --seeds 0 1 2 \
        --grid '{"action": ["residual", "twist"]}' --timesteps 2000000 --workers 2
    # search: 50 TPE trials over the PPO space, each the mean of 2 seeds, median pruning
    python -m train.sweep --study pf_search --env PathFollowing-v1 --optimize 50 \
        --seeds-per-trial 2 --env-space '{"clean_fraction": [0.0, 0.5]}' --timesteps 3000000
    # results: sweep.json, sweep.md, pictures; --compare hands the finished runs to train.compare
    python -m train.sweep --report --study pf_search --compare --compare-args '--episodes 1'

**Trials.** A trial is one ``train.train`` run (search mode: ``--seeds-per-trial`` runs, seeds
0, 1, ...) in its own folder ``{run_dir}/trial_{number}/{env}__{algo}__{seed}__{time}``, with
the training options given here (the options of ``python -m train.train``, listed under
"training") and the trial's own values over them. A grid key is an option of ``train.train``
(``env_kwargs`` and ``hyperparams`` values are objects merged over the base) or a field of
``EnvConfig`` (merged into ``env_kwargs``). The grid's trials are enqueued once, by the command
that creates the study; a worker that joins later takes what is left.

**Score.** A trial's value is the selection score of ``train.train``'s evaluations on the
held-out tracks (``--eval-tasks``: the validation tracks by default, never the comparison
tracks in search mode; the best over the run's evaluations, i.e. the best model's; mean over
seeds), higher is better. Each evaluation is also reported to the trial, at step
``seed index x timesteps + steps``, and the median pruner (search mode) stops a trial whose
score is below the median of the earlier trials at that step.

**Workers.** ``--workers K`` starts K worker processes here, each training in process with
``--threads`` torch threads (a worker killed takes its training with it; the workers die with
the command that started them). Another machine joins with the same command and the same
``--storage`` and ``--study`` (printed at the start); the study refuses a command whose
settings differ from those it was created with.

**Storage and faults** (see :mod:`train.sweep_storage`). The default is a journal file in the
sweep's folder, safe with any number of local processes; ``--storage postgresql://...`` is for
many machines. Each running trial sends a heartbeat every ``--heartbeat-interval`` s; a trial
without one for ``--grace-period`` s (its worker was killed) is failed by the next worker that
looks and enqueued again (``--max-retry`` times), and the retry continues the trial's runs from
their last checkpoints (``train.train --resume``); a run that has no checkpoint yet starts
again. A trial whose training raises is failed, with the error in its user attribute ``error``,
and the sweep goes on. Ctrl-C stops a worker and leaves its trial to be retried.

**Report.** ``--report`` writes to ``--out`` (default: the sweep's folder) ``sweep.json`` (per
trial: number, state, params, seeds, run folders, value, duration, host, error; the best trial),
``sweep.md`` (the trials; in search mode the best ones and the parameter importances) and
``history.png``, ``importances.png``, ``parallel_coordinate.png`` (Optuna's matplotlib
visualisation).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import logging
import multiprocessing
import os
import re
import shlex
import shutil
import signal
import socket
import sys
import threading
import time
import warnings
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from baselines.rollout import read_records
from robotino_gym._optional import require
from robotino_gym.envs import EnvConfig
from robotino_gym.envs.config import TASK_SOURCES
from robotino_gym.io import atomic_write_json, atomic_write_text
from robotino_gym.scripting import (
    HelpFormatter,
    add_dataclass_options,
    script_description,
    usage_errors,
)
from train.run_folder import EVAL_LOG, FINAL_MODEL
from train.sweep_storage import open_storage
from train.train import Args as TrainArgs
from train.train import RunConfig, latest_checkpoint, train

log = logging.getLogger("train.sweep")

#: ``train.train`` options the sweep sets itself (each trial's seed and folder; --threads).
OWN_TRAIN_OPTIONS = ("seed", "run_dir", "resume", "torch_threads", "progress_bar")
#: Study user attribute holding the sweep's settings (written once the trials are enqueued).
SETTINGS_ATTR = "sweep"
#: The PPO search space (after rl_zoo3's): a list of choices, or ``{"low", "high", "log"}`` for
#: a float range. learning_rate is the initial value (a ``lin_`` schedule in the config stays
#: linear); batch_size is capped at one rollout (n_steps x n_envs); net_arch names the hidden
#: layers of the policy and value networks (:data:`NET_ARCH`), which with log_std_init replace the
#: config's policy_kwargs (its activation kept); n_envs is the number of training robots.
PPO_SPACE: dict[str, Any] = {
    "learning_rate": {"low": 1e-5, "high": 3e-3, "log": True},
    "n_steps": [16, 32, 64, 128, 256, 512],
    "batch_size": [256, 512, 1024, 2048, 4096, 8192],
    "gamma": [0.95, 0.98, 0.99, 0.995, 0.999],
    "gae_lambda": [0.8, 0.9, 0.92, 0.95, 0.98, 0.99, 1.0],
    "clip_range": [0.1, 0.2, 0.3, 0.4],
    "ent_coef": {"low": 1e-8, "high": 0.01, "log": True},
    "net_arch": ["tiny", "small", "medium"],
    "log_std_init": {"low": -3.0, "high": 0.0, "log": False},
    "n_envs": [16, 32, 64, 128, 256],
}
#: Hidden layers of the policy and value networks per ``net_arch`` choice.
NET_ARCH = {"tiny": [32, 32], "small": [64, 64], "medium": [256, 256]}


# ============================================================================ arguments
@dataclass
class Args:
    """Options of ``python -m train.sweep`` (the training options are train.train's)."""

    study: str | None = None
    """Optuna study name (default: {env}__{algo}__grid or __search)."""
    storage: str | None = None
    """Journal file path or database URL (postgresql://user@host/db for many machines);
    default: {run_dir}/optuna.journal."""
    run_dir: str | None = None
    """Folder of the trials' runs (default: runs/sweeps/{study})."""
    seeds: list[int] = field(default_factory=lambda: [0])
    """Grid mode: training seeds, one trial per seed and grid point."""
    grid: dict = field(default_factory=dict)
    """Grid mode: JSON object of train.train options or EnvConfig fields to lists of values,
    e.g. '{"action": ["residual", "twist"]}'; every combination is a trial."""
    optimize: int = 0
    """Search mode: run this many TPE trials in all (0: grid mode)."""
    seeds_per_trial: int = 1
    """Search mode: seeds 0 .. K-1 trained per trial, the value their mean."""
    space: dict = field(default_factory=dict)
    """Search mode: JSON object replacing entries of the PPO search space: a list of choices,
    {"low": a, "high": b, "log": true} for a float range, or null to keep the config's value
    (space: learning_rate, n_steps, batch_size, gamma, gae_lambda, clip_range, ent_coef,
    net_arch, log_std_init, n_envs; see PPO_SPACE)."""
    env_space: dict = field(default_factory=dict)
    """Search mode: EnvConfig fields to search, in the syntax of --space, e.g.
    '{"clean_fraction": [0.0, 0.5, 1.0]}'."""
    sampler_seed: int = 0
    """Seed of the TPE sampler (mixed with host and process id: workers differ)."""
    prune_startup_trials: int = 5
    """Search mode: no pruning before this many trials have finished."""
    prune_warmup_steps: int = 0
    """Search mode: no pruning of a trial before this many steps (of its first seed)."""
    workers: int = 1
    """Worker processes started here."""
    threads: int = 1
    """Torch threads per worker (and OpenMP / Numba threads of the worker processes)."""
    heartbeat_interval: int = 60
    """Seconds between a running trial's heartbeats."""
    grace_period: int = 180
    """Seconds without a heartbeat after which a running trial is failed and retried."""
    max_retry: int = 3
    """Retries of a trial whose worker died."""
    report: bool = False
    """Write the report of the study (sweep.json, sweep.md, pictures) instead of working."""
    compare: bool = False
    """With --report: run train.compare on the runs of the completed trials (into OUT/compare,
    replacing the comparison an earlier report wrote there)."""
    compare_args: str = ""
    """With --compare: further train.compare options, e.g. '--tracks examples --episodes 1'."""
    out: str | None = None
    """Report folder (default: the sweep's folder)."""
    train: dict = field(default_factory=dict, metadata={"cli": False})
    """The training options (train.train's Args fields, without those the sweep sets)."""


_TRAIN_DEST = "train."


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m train.sweep",
        description=script_description(__doc__),
        formatter_class=HelpFormatter,
        allow_abbrev=False,
    )
    add_dataclass_options(parser, Args)
    group = parser.add_argument_group(
        "training", "options of python -m train.train, the base of every trial"
    )
    add_dataclass_options(group, TrainArgs, skip=OWN_TRAIN_OPTIONS, dest_prefix=_TRAIN_DEST)
    return parser


def parse_args(argv: Sequence[str] | None = None) -> Args:
    values = vars(build_parser().parse_args(argv))
    base = {k.removeprefix(_TRAIN_DEST): v for k, v in values.items() if k.startswith(_TRAIN_DEST)}
    own = {k: v for k, v in values.items() if not k.startswith(_TRAIN_DEST)}
    return Args(**own, train=base)


def check_args(args: Args) -> None:
    """Raise ``ValueError`` naming the first bad option."""

    def at_least(name: str, low: int) -> None:
        value = getattr(args, name)
        if not isinstance(value, int) or value < low:
            raise ValueError(f"{name} must be an int >= {low}, got {value!r}")

    for name, low in (
        ("optimize", 0),
        ("seeds_per_trial", 1),
        ("workers", 1),
        ("threads", 1),
        ("prune_startup_trials", 0),
        ("prune_warmup_steps", 0),
    ):
        at_least(name, low)
    if len(set(args.seeds)) != len(args.seeds):
        raise ValueError(f"seeds must be distinct, got {args.seeds}")
    if args.train.get("eval_freq", 1) <= 0:
        raise ValueError("eval_freq must be > 0 in a sweep: a trial's value is its evaluations")
    if args.optimize:
        if args.grid:
            raise ValueError("grid is for grid mode; with optimize, use space and env_space")
        if args.seeds != [0]:
            raise ValueError("seeds is for grid mode; with optimize, use seeds_per_trial")
        eval_tasks = args.train.get("eval_tasks", "validation")
        if eval_tasks in TASK_SOURCES and eval_tasks != "validation":
            raise ValueError(
                "eval_tasks must be 'validation' or a track file in search mode (a trial is "
                f"scored on held-out tracks, never on the comparison tracks), got {eval_tasks!r}"
            )
    elif args.seeds_per_trial != 1 or args.space or args.env_space:
        raise ValueError("seeds_per_trial, space and env_space need optimize > 0 (search mode)")
    if args.compare and not args.report:
        raise ValueError("compare needs report")
    if args.compare_args and not args.compare:
        raise ValueError("compare_args needs compare")
    own = [a for a in shlex.split(args.compare_args) if a.split("=")[0] in _OWN_COMPARE_OPTIONS]
    if own:
        raise ValueError(
            f"compare_args: {own} are set by the report itself (the completed trials' runs, "
            "into OUT/compare, replacing the comparison an earlier report wrote there); "
            "run python -m train.compare for another comparison"
        )


#: train.compare options that the report's comparison sets itself (see :func:`write_report`).
_OWN_COMPARE_OPTIONS = ("--runs", "--out", "--force", "--no-force")


# ============================================================================ trial settings
def _encode(value: Any) -> Any:
    """A grid value as an Optuna categorical choice (objects as JSON text)."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return json.dumps(value, sort_keys=True)


def _decode(value: Any) -> Any:
    if isinstance(value, str) and value[:1] in "[{":
        return json.loads(value)
    return value


def train_fields() -> list[str]:
    return [f.name for f in dataclasses.fields(TrainArgs) if f.name not in OWN_TRAIN_OPTIONS]


def env_fields() -> list[str]:
    return [f.name for f in dataclasses.fields(EnvConfig)]


def check_grid(grid: Mapping[str, Any]) -> None:
    allowed = train_fields() + env_fields()
    for key, values in grid.items():
        if key not in allowed:
            raise ValueError(
                f"grid key {key!r} is neither a train.train option nor an EnvConfig field; "
                f"allowed: {allowed} (seeds: --seeds)"
            )
        if not isinstance(values, list) or not values:
            raise ValueError(f"grid[{key!r}] must be a non-empty list of values, got {values!r}")
        encoded = [_encode(v) for v in values]
        if len(set(map(json.dumps, encoded))) != len(encoded):
            raise ValueError(f"grid[{key!r}] repeats a value: {values!r}")


def grid_points(grid: Mapping[str, list], seeds: Sequence[int]) -> list[dict[str, Any]]:
    """Every combination of the grid's values (in key order), the seed varying fastest."""
    keys = list(grid)
    points = []
    for values in itertools.product(*(grid[k] for k in keys)):
        for seed in seeds:
            points.append({**dict(zip(keys, values, strict=True)), "seed": seed})
    return points


def apply_overrides(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Training options: ``overrides`` over ``base``; EnvConfig fields go into ``env_kwargs``,
    and ``env_kwargs`` / ``hyperparams`` objects are merged."""
    out = dict(base)
    out["env_kwargs"] = dict(base.get("env_kwargs") or {})
    out["hyperparams"] = dict(base.get("hyperparams") or {})
    for key, value in overrides.items():
        if key in ("env_kwargs", "hyperparams"):
            out[key] |= dict(value)
        elif key in {f.name for f in dataclasses.fields(TrainArgs)}:
            out[key] = value
        else:
            out["env_kwargs"][key] = value
    return out


def _space(defaults: Mapping[str, Any], changes: Mapping[str, Any], what: str) -> dict:
    space = dict(defaults)
    for key, value in changes.items():
        if value is None:
            space.pop(key, None)
            continue
        if isinstance(value, list) and value:
            space[key] = value
        elif isinstance(value, dict) and set(value) <= {"low", "high", "log"}:
            low, high = value.get("low"), value.get("high")
            if not (
                isinstance(low, (int, float)) and isinstance(high, (int, float)) and low < high
            ):
                raise ValueError(f"{what}[{key!r}] needs numbers low < high, got {value!r}")
            if value.get("log") and low <= 0:
                raise ValueError(f"{what}[{key!r}] on a log scale needs low > 0, got {value!r}")
            space[key] = {"low": float(low), "high": float(high), "log": bool(value.get("log"))}
        else:
            raise ValueError(
                f"{what}[{key!r}] must be a non-empty list of choices, "
                f'{{"low": a, "high": b, "log": false}} or null, got {value!r}'
            )
    return space


def search_space(args: Args) -> tuple[dict[str, Any], dict[str, Any]]:
    """The PPO space (with --space applied) and the env settings' space (--env-space)."""
    if args.train.get("algo", "ppo") != "ppo":
        raise ValueError(
            f"search mode searches PPO; algo must be 'ppo', got {args.train['algo']!r}"
        )
    unknown = sorted(set(args.space) - set(PPO_SPACE))
    if unknown:
        raise ValueError(f"space keys {unknown} are not in the PPO space {list(PPO_SPACE)}")
    bad = sorted(set(args.env_space) - set(env_fields()))
    if bad:
        raise ValueError(f"env_space keys {bad} are not EnvConfig fields {env_fields()}")
    return _space(PPO_SPACE, args.space, "space"), _space({}, args.env_space, "env_space")


def _suggest(trial: Any, name: str, choice: Any) -> Any:
    if isinstance(choice, dict):
        return trial.suggest_float(name, choice["low"], choice["high"], log=choice["log"])
    return _decode(trial.suggest_categorical(name, [_encode(c) for c in choice]))


def hyperparams_of(
    params: Mapping[str, Any], base: Mapping[str, Any], cfg: RunConfig
) -> dict[str, Any]:
    """Zoo-syntax hyperparameters of a search trial's PPO parameters over the config's."""
    hp: dict[str, Any] = dict(base.get("hyperparams") or {})
    for key in ("gamma", "gae_lambda", "clip_range", "ent_coef", "n_steps"):
        if key in params:
            hp[key] = params[key]
    if "learning_rate" in params:
        shape = cfg.hyperparams.get("learning_rate")
        lr = float(params["learning_rate"])
        hp["learning_rate"] = f"lin_{lr:.6g}" if str(shape).startswith("lin_") else lr
    n_steps = int(params.get("n_steps", cfg.hyperparams.get("n_steps", 2048)))
    n_envs = int(params.get("n_envs", cfg.n_envs))
    if "batch_size" in params:  # powers of two: a factor of the rollout unless larger than it
        hp["batch_size"] = min(int(params["batch_size"]), n_steps * n_envs)
    if "net_arch" in params or "log_std_init" in params:
        # the config's log_std_init and activation unless searched (SB3's defaults without)
        text = str(hp.get("policy_kwargs", cfg.hyperparams.get("policy_kwargs", "")))
        found = re.search(r"log_std_init=(-?[0-9.eE+-]+)", text)
        log_std = float(params.get("log_std_init", found.group(1) if found else 0.0))
        found = re.search(r"activation_fn=([\w.]+)", text)
        activation = found.group(1) if found else "nn.Tanh"
        layers = NET_ARCH[params.get("net_arch", "small")]
        hp["policy_kwargs"] = (
            f"dict(log_std_init={log_std:.4g}, net_arch=dict(pi={layers}, vf={layers}), "
            f"activation_fn={activation})"
        )
    return hp


# ============================================================================ the sweep
@dataclass(frozen=True)
class Sweep:
    """A sweep's resolved settings: what the study stores and every worker needs."""

    study: str
    storage: str
    run_dir: Path
    mode: str  # "grid" or "search"
    train: dict[str, Any]
    grid: dict[str, list]
    seeds: tuple[int, ...]
    optimize: int
    seeds_per_trial: int
    space: dict[str, Any]
    env_space: dict[str, Any]

    @classmethod
    def from_args(cls, args: Args) -> Sweep:
        check_args(args)
        base = {k: v for k, v in args.train.items() if k not in OWN_TRAIN_OPTIONS}
        mode = "search" if args.optimize else "grid"
        env = base.get("env", TrainArgs.env).removeprefix("robotino_gym/")
        study = args.study or f"{env}__{base.get('algo', 'ppo')}__{mode}"
        run_dir = Path(args.run_dir or Path("runs", "sweeps", study))
        storage = args.storage or str(run_dir / "optuna.journal")
        space, env_space = search_space(args) if args.optimize else ({}, {})
        check_grid(args.grid)
        sweep = cls(
            study=study,
            storage=storage,
            run_dir=run_dir,
            mode=mode,
            train=base,
            grid=dict(args.grid),
            seeds=tuple(args.seeds),
            optimize=args.optimize,
            seeds_per_trial=args.seeds_per_trial,
            space=space,
            env_space=env_space,
        )
        sweep.base_config()  # fail now on a bad env, config or option, not in a worker
        for point in grid_points(sweep.grid, sweep.seeds[:1]):
            RunConfig.from_args(sweep.train_args(point, Path(".")))
        for key, choice in env_space.items():
            for value in choice if isinstance(choice, list) else (choice["low"], choice["high"]):
                RunConfig.from_args(sweep.train_args({key: value}, Path(".")))
        return sweep

    def settings(self) -> dict[str, Any]:
        """What the study is created with; a joining command must match it."""
        out = dataclasses.asdict(self)
        for key in ("study", "storage", "run_dir"):
            del out[key]
        out["seeds"] = list(self.seeds)
        return json.loads(json.dumps(out))

    def base_config(self) -> RunConfig:
        return RunConfig.from_args(TrainArgs(**self.train))

    def train_args(self, overrides: Mapping[str, Any], run_dir: Path, **session: Any) -> TrainArgs:
        return TrainArgs(**apply_overrides(self.train, overrides), run_dir=str(run_dir), **session)

    def trial_runs(self, trial: Any) -> tuple[dict[str, Any], list[int]]:
        """The trial's option overrides and seeds, from its (enqueued or sampled) parameters."""
        if self.mode == "grid":
            point = {k: _suggest(trial, k, v) for k, v in self.grid.items()}
            seed = int(trial.suggest_categorical("seed", list(self.seeds)))
            return point, [seed]
        ppo = {k: _suggest(trial, k, v) for k, v in self.space.items()}
        env = {k: _suggest(trial, k, v) for k, v in self.env_space.items()}
        overrides: dict[str, Any] = {
            "hyperparams": hyperparams_of(ppo, self.train, self.base_config()),
            **env,
        }
        if "n_envs" in ppo:
            overrides["n_envs"] = int(ppo["n_envs"])
        return overrides, list(range(self.seeds_per_trial))


def printed_command(sweep: Sweep, argv: Sequence[str]) -> str:
    """The command line another machine runs to join (explicit --storage and --study)."""
    words, skip = [], False
    for word in argv:
        if skip:
            skip = False
            continue
        if word in ("--storage", "--study", "--workers"):
            skip = True
            continue
        if word.split("=", 1)[0] in ("--storage", "--study", "--workers"):
            continue
        words.append(word)
    storage = sweep.storage if "://" in sweep.storage else str(Path(sweep.storage).resolve())
    return shlex.join(
        ["python", "-m", "train.sweep", *words, "--storage", storage, "--study", sweep.study]
    )


def _optuna() -> Any:
    optuna = require("optuna")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def _sampler(sweep: Sweep, seed: int) -> Any:
    optuna = _optuna()
    if sweep.mode == "grid":  # every trial is enqueued: the sampler only fills fixed params
        return optuna.samplers.RandomSampler(seed=seed)
    with warnings.catch_warnings():  # multivariate and constant_liar are experimental
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True)


def _pruner(sweep: Sweep, args: Args) -> Any:
    optuna = _optuna()
    if sweep.mode == "grid":
        return optuna.pruners.NopPruner()
    return optuna.pruners.MedianPruner(
        n_startup_trials=args.prune_startup_trials, n_warmup_steps=args.prune_warmup_steps
    )


def _storage(args: Args, sweep: Sweep) -> Any:
    return open_storage(sweep.storage, args.heartbeat_interval, args.grace_period, args.max_retry)


def create_or_join(args: Args, sweep: Sweep) -> None:
    """Create the study and enqueue the grid, or check that the existing study is this sweep."""
    optuna = _optuna()
    storage = _storage(args, sweep)
    settings = sweep.settings()
    try:
        study = optuna.create_study(study_name=sweep.study, storage=storage, direction="maximize")
    except optuna.exceptions.DuplicatedStudyError:
        study = optuna.load_study(study_name=sweep.study, storage=storage)
        deadline = time.monotonic() + 60.0
        while SETTINGS_ATTR not in study.user_attrs:  # its creator may still be enqueuing
            if time.monotonic() > deadline:
                raise ValueError(
                    f"study {sweep.study!r} in {sweep.storage} holds no sweep settings (was it "
                    "made by another program, or did its creator stop while enqueuing?): choose "
                    "another --study"
                ) from None
            time.sleep(1.0)
        stored = study.user_attrs[SETTINGS_ATTR]
        if stored != settings:
            diff = sorted(
                k for k in stored.keys() | settings.keys() if stored.get(k) != settings.get(k)
            )
            raise ValueError(
                f"study {sweep.study!r} was created with other settings ({', '.join(diff)} "
                f"differ): stored {json.dumps({k: stored.get(k) for k in diff})}, this command "
                f"{json.dumps({k: settings.get(k) for k in diff})}"
            ) from None
        print(f"joined study {sweep.study}: {_counts(study)}", flush=True)
        return
    if sweep.mode == "grid":
        for point in grid_points(sweep.grid, sweep.seeds):
            study.enqueue_trial({k: _encode(v) for k, v in point.items()})
    study.set_user_attr(SETTINGS_ATTR, settings)
    total = len(study.trials) if sweep.mode == "grid" else sweep.optimize
    print(f"created study {sweep.study}: {total} trials ({sweep.mode})", flush=True)


def _counts(study: Any) -> str:
    states: dict[str, int] = {}
    for t in study.get_trials(deepcopy=False):
        states[t.state.name.lower()] = states.get(t.state.name.lower(), 0) + 1
    return ", ".join(f"{n} {s}" for s, n in sorted(states.items())) or "no trials"


# ---------------------------------------------------------------------------- a trial
class ReportEvaluations(BaseCallback):
    """Report each evaluation ``train.train`` logs to the Optuna trial; stop a pruned run.

    The evaluations are read from the run folder's ``evaluations.jsonl`` as they are appended
    (a resumed run's surviving ones are reported again, at the same steps).
    """

    def __init__(self, trial: Any, trial_dir: Path, seed: int, step_offset: int) -> None:
        super().__init__()
        self.trial, self.trial_dir, self.seed = trial, trial_dir, seed
        self.step_offset = step_offset
        self.pruned = False
        self._log: Path | None = None
        self._size = -1
        self._reported = 0

    def _on_training_start(self) -> None:
        run = find_run(self.trial_dir, self.seed)
        self._log = None if run is None else run / EVAL_LOG
        self._size, self._reported = -1, 0
        self._check()

    def _on_step(self) -> bool:
        return self._check()

    def _check(self) -> bool:
        if self._log is None or not self._log.is_file():
            return True
        size = self._log.stat().st_size
        if size == self._size:
            return True
        self._size = size
        lines = read_records(self._log)
        for line in lines[self._reported :]:
            self.trial.report(_score(line), self.step_offset + int(line["timesteps"]))
            if self.trial.should_prune():
                self.pruned = True
                return False
        self._reported = len(lines)
        return True


def _score(line: Mapping[str, Any]) -> float:
    return float(line["agent"]["selection_score"])


def find_run(trial_dir: Path, seed: int) -> Path | None:
    """The run folder of ``seed`` in a trial's folder (``None`` before it is made)."""
    runs = sorted(p for p in trial_dir.glob(f"*__{seed}__*") if p.is_dir())
    if len(runs) > 1:
        raise ValueError(f"{trial_dir} holds several runs of seed {seed}: {runs}")
    return runs[0] if runs else None


def run_value(run: Path) -> float:
    lines = read_records(run / EVAL_LOG)
    if not lines:
        raise ValueError(f"run {run} logged no evaluation (is timesteps < eval_freq?)")
    return max(_score(line) for line in lines)


class TrialPrunedError(Exception):
    """Raised inside a trial whose evaluations the pruner stopped."""


def run_trial(trial: Any, sweep: Sweep, threads: int) -> float:
    """Train (or continue) the trial's runs; their mean validation score."""
    overrides, seeds = sweep.trial_runs(trial)
    name = trial.user_attrs.get("trial_dir") or f"trial_{trial.number:04d}"
    trial.set_user_attr("trial_dir", name)
    trial.set_user_attr("seeds", seeds)
    trial_dir = sweep.run_dir / name
    session = {"torch_threads": threads, "progress_bar": "off"}
    steps = RunConfig.from_args(sweep.train_args(overrides, trial_dir)).total_timesteps
    values, runs = [], []
    for i, seed in enumerate(seeds):
        run = find_run(trial_dir, seed)
        callback = ReportEvaluations(trial, trial_dir, seed, step_offset=i * steps)
        if run is not None and (run / FINAL_MODEL).is_file():
            pass  # finished before its worker died
        elif run is not None and latest_checkpoint(run, RunConfig.load(run)) is not None:
            print(f"trial {trial.number}: resuming {run}", flush=True)
            resume = sweep.train_args(overrides, trial_dir, resume=str(run), **session)
            train(resume, callbacks=[callback])  # with the run's own config
        else:
            if run is not None:  # killed before its first checkpoint: nothing to continue
                shutil.rmtree(run)
            args = sweep.train_args({**overrides, "seed": seed}, trial_dir, **session)
            run = train(args, callbacks=[callback])
        runs.append(str(run.relative_to(sweep.run_dir)))
        trial.set_user_attr("runs", runs)
        if callback.pruned:
            raise TrialPrunedError
        values.append(run_value(run))
    return float(sum(values) / len(values))


class _Heartbeat:
    """Record the trial's heartbeat every ``interval`` s in a thread, from the start."""

    def __init__(self, storage: Any, trial_id: int, interval: int) -> None:
        self._storage, self._trial_id, self._interval = storage, trial_id, interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while True:
            self._storage.record_heartbeat(self._trial_id)
            if self._stop.wait(self._interval):
                return

    def __enter__(self) -> _Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def _claim(study: Any, sweep: Sweep) -> Any | None:
    """A trial for this worker: a waiting one (enqueued or retried) or, in search mode while
    the budget lasts, a new one; ``None`` if there is none."""
    optuna = _optuna()
    state = optuna.trial.TrialState
    storage = study._storage  # the storage object this worker opened
    for frozen in study.get_trials(deepcopy=False, states=(state.WAITING,)):
        try:
            if storage.set_trial_state_values(frozen._trial_id, state=state.RUNNING):
                return optuna.Trial(study, frozen._trial_id)
        except optuna.exceptions.UpdateFinishedTrialError:
            continue
    if sweep.mode == "search":
        trials = study.get_trials(deepcopy=False)
        retried = {n for t in trials for n in t.system_attrs.get("retry_history", [])}
        if len(trials) - len(retried) < sweep.optimize:
            with warnings.catch_warnings():  # this loop runs the heartbeat Study.optimize would
                warnings.filterwarnings("ignore", "Heartbeat of storage", UserWarning)
                return study.ask()
    return None


def work(args: Args, sweep: Sweep, worker: int) -> None:
    """Run trials until none is left, then wait for the others' running trials: a stale one
    (its worker died) is failed and retried, perhaps here."""
    optuna = _optuna()
    state = optuna.trial.TrialState
    storage = _storage(args, sweep)
    host = socket.gethostname()
    entropy = [args.sampler_seed, zlib.crc32(host.encode()), os.getpid(), worker]
    seed = int(np.random.SeedSequence(entropy).generate_state(1)[0])
    study = optuna.load_study(
        study_name=sweep.study,
        storage=storage,
        sampler=_sampler(sweep, seed),
        pruner=_pruner(sweep, args),
    )
    while True:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            optuna.storages.fail_stale_trials(study)
        trial = _claim(study, sweep)
        if trial is None:
            if study.get_trials(deepcopy=False, states=(state.RUNNING,)):
                time.sleep(args.heartbeat_interval)
                continue
            return
        trial.set_user_attr("host", host)
        trial.set_user_attr("pid", os.getpid())
        name = f"{host} worker {worker}, pid {os.getpid()}"
        retry_of = storage.get_trial(trial._trial_id).system_attrs.get("failed_trial")
        again = "" if retry_of is None else f" (retry of trial {retry_of})"
        print(f"[{name}] trial {trial.number}{again} started", flush=True)
        value, error = None, None
        with _Heartbeat(storage, trial._trial_id, args.heartbeat_interval):
            try:
                value = run_trial(trial, sweep, args.threads)
            except TrialPrunedError:
                pass
            except Exception as exc:  # the sweep goes on; the error stays with the trial
                log.exception("trial %d failed", trial.number)
                error = f"{type(exc).__name__}: {exc}"
                trial.set_user_attr("error", error)
        if error is not None:
            study.tell(trial, state=state.FAIL)
            print(f"[{name}] trial {trial.number} failed: {error}", flush=True)
        elif value is None:
            study.tell(trial, state=state.PRUNED)
            print(f"[{name}] trial {trial.number} pruned", flush=True)
        else:
            study.tell(trial, value)
            print(f"[{name}] trial {trial.number} complete: {value:.4g}", flush=True)


def _die_with_parent() -> None:
    """Linux: this process gets SIGKILL when the process that started it dies."""
    if sys.platform.startswith("linux"):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, signal.SIGKILL)


def _worker_main(args: Args, sweep: Sweep, worker: int) -> None:
    _die_with_parent()
    try:
        work(args, sweep, worker)
    except KeyboardInterrupt:
        sys.exit(130)


def run_workers(args: Args, sweep: Sweep) -> int:
    """``args.workers`` worker processes (one: in this process); the number that failed."""
    if args.workers == 1:
        work(args, sweep, 0)
        return 0
    for name in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS"):  # read by the workers at import
        os.environ[name] = str(args.threads)
    context = multiprocessing.get_context("spawn")
    procs = [
        context.Process(target=_worker_main, args=(args, sweep, i), name=f"worker {i}")
        for i in range(args.workers)
    ]
    for p in procs:
        p.start()
    failed = 0
    for i, p in enumerate(procs):
        try:
            p.join()
        except KeyboardInterrupt:  # Ctrl-C reached the workers too: let them write checkpoints
            for q in procs:
                q.join()
            raise
        if p.exitcode != 0:
            failed += 1
            print(f"worker {i} (pid {p.pid}) exited with {p.exitcode}", flush=True)
    return failed


# ============================================================================ report
def trial_record(trial: Any) -> dict[str, Any]:
    duration = None
    if trial.datetime_start is not None and trial.datetime_complete is not None:
        duration = (trial.datetime_complete - trial.datetime_start).total_seconds()
    params = {k: _decode(v) for k, v in trial.params.items()}
    return {
        "number": trial.number,
        "state": trial.state.name.lower(),
        "params": params,
        "seeds": trial.user_attrs.get("seeds", [params["seed"]] if "seed" in params else []),
        "run_dirs": trial.user_attrs.get("runs", []),
        "value": trial.value,
        "duration_s": duration,
        "host": trial.user_attrs.get("host"),
        "retry_of": trial.system_attrs.get("failed_trial"),
        "error": trial.user_attrs.get("error"),
        "intermediate": {str(k): v for k, v in sorted(trial.intermediate_values.items())},
    }


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def markdown(summary: Mapping[str, Any]) -> str:
    trials = summary["trials"]
    keys = sorted({k for t in trials for k in t["params"]})
    lines = [
        f"# Sweep {summary['study']} ({summary['mode']})",
        "",
        f"Storage `{summary['storage']}`, runs under `{summary['run_dir']}`: "
        + ", ".join(f"{n} {s}" for s, n in summary["states"].items())
        + ". Value: validation selection score (higher is better; mean over seeds).",
        "",
    ]

    def table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
        header = ["trial", "state", *keys, "value", "duration (s)", "host", "runs"]
        out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for t in rows:
            cells = [
                str(t["number"]),
                t["state"] + (f" (retry of {t['retry_of']})" if t["retry_of"] is not None else ""),
                *(_fmt(t["params"].get(k)) for k in keys),
                _fmt(t["value"]),
                _fmt(t["duration_s"]),
                _fmt(t["host"]),
                "<br>".join(t["run_dirs"]) or "-",
            ]
            out.append("| " + " | ".join(cells) + " |")
        return out

    if summary["mode"] == "search":
        best = [t for t in trials if t["state"] == "complete"]
        best.sort(key=lambda t: t["value"], reverse=True)
        lines += ["## Best trials", "", *table(best[:5]), ""]
        if summary["importances"]:
            lines += ["## Parameter importances (PED-ANOVA)", "", "| parameter | importance |"]
            lines += ["|---|---|"]
            lines += [f"| {k} | {v:.3f} |" for k, v in summary["importances"].items()]
            lines.append("")
            if summary["importances_note"]:
                lines += [summary["importances_note"], ""]
        elif summary["importances_note"]:
            lines += ["## Parameter importances", "", summary["importances_note"], ""]
    lines += ["## Trials", "", *table(trials), ""]
    errors = [t for t in trials if t["error"]]
    if errors:
        lines += ["## Errors", ""] + [f"- trial {t['number']}: {t['error']}" for t in errors]
        lines.append("")
    return "\n".join(lines)


def _save_axes(axes: Any, path: Path) -> None:
    figure = (axes.flat[0] if hasattr(axes, "flat") else axes).figure
    figure.set_size_inches(9, 5)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(figure)


def _importances(study: Any, params: list[str]) -> tuple[dict[str, float], str]:
    """Optuna's parameter importances, and a note when they carry no information: with few
    completed trials its evaluator (PED-ANOVA) can find its target and region quantiles
    selecting the same trials, and then gives every parameter the same importance."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        importances = _optuna().importance.get_param_importances(study, params=params)
    same = [w for w in caught if "select the same set of trials" in str(w.message)]
    for w in caught:
        if w not in same:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if not same:
        return importances, ""
    complete = sum(t.state.name == "COMPLETE" for t in study.get_trials(deepcopy=False))
    return importances, (
        f"Importances are all equal, so uninformative: with {complete} completed trials the "
        "evaluator's target and region quantiles select the same trials."
    )


def write_report(args: Args, sweep: Sweep, out: Path) -> dict[str, Any]:
    optuna = _optuna()
    storage = _storage(args, sweep)
    names = optuna.get_all_study_names(storage)
    if sweep.study not in names:
        raise ValueError(f"study {sweep.study!r} is not in {sweep.storage}; it has {names}")
    study = optuna.load_study(study_name=sweep.study, storage=storage)
    stored = study.user_attrs.get(SETTINGS_ATTR, {})
    trials = [trial_record(t) for t in study.get_trials(deepcopy=False)]
    states: dict[str, int] = {}
    for t in trials:
        states[t["state"]] = states.get(t["state"], 0) + 1
    complete = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
    importances: dict[str, float] = {}
    note = ""
    varying = [
        k
        for k in (complete[0].params if complete else {})
        if len({str(t.params.get(k)) for t in complete}) > 1
    ]
    mode = stored.get("mode", sweep.mode)
    if mode == "grid":
        pass  # a grid's trials are the comparison itself (train.compare weighs them)
    elif len(complete) >= 2 and varying:
        importances, note = _importances(study, varying)
    else:
        note = (
            f"Importances need at least 2 completed trials that differ in a parameter "
            f"({len(complete)} completed)."
        )
    summary = {
        "study": sweep.study,
        "storage": sweep.storage,
        "run_dir": str(sweep.run_dir),
        "mode": mode,
        "states": states,
        "best": trial_record(study.best_trial) if complete else None,
        "importances": importances,
        "importances_note": note,
        "trials": trials,
    }
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "sweep.json", summary)
    atomic_write_text(out / "sweep.md", markdown(summary))
    pictures = []
    if complete:
        require("matplotlib").use("Agg")
        vis = optuna.visualization.matplotlib
        with warnings.catch_warnings():  # Optuna's matplotlib backend is experimental
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            _save_axes(vis.plot_optimization_history(study), out / "history.png")
            pictures.append("history.png")
            if importances and not note:  # a picture of equal bars says nothing
                plot = vis.plot_param_importances(study, params=list(importances))
                _save_axes(plot, out / "importances.png")
                pictures.append("importances.png")
            if varying:
                plot = vis.plot_parallel_coordinate(study, params=varying)
                _save_axes(plot, out / "parallel_coordinate.png")
                pictures.append("parallel_coordinate.png")
    print(f"{sweep.study}: {', '.join(f'{n} {s}' for s, n in states.items())}")
    if summary["best"] is not None:
        b = summary["best"]
        print(
            f"best: trial {b['number']}, value {b['value']:.4g}, params {json.dumps(b['params'])}"
        )
    print(f"wrote {out / 'sweep.json'}, {out / 'sweep.md'}" + "".join(f", {p}" for p in pictures))
    if args.compare:
        from train import compare

        runs = [
            sweep.run_dir / r for t in trials if t["state"] == "complete" for r in t["run_dirs"]
        ]
        here = [str(r) for r in runs if r.is_dir()]
        if len(here) < len(runs):
            print(f"{len(runs) - len(here)} runs are on other machines: compared without them")
        if not here:
            raise ValueError("no completed trial's run is on this machine to compare")
        compare.main(
            [
                *("--runs", *here, "--out", str(out / "compare"), "--force"),
                *shlex.split(args.compare_args),
            ]
        )
    return summary


# ============================================================================ main
def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(argv)
    with usage_errors():  # a bad option: one error line, before any study or run is made
        sweep = Sweep.from_args(args)
    if args.report:
        write_report(args, sweep, Path(args.out) if args.out else sweep.run_dir)
        return 0
    create_or_join(args, sweep)
    print(f"storage: {sweep.storage}\nstudy: {sweep.study}\nruns: {sweep.run_dir}", flush=True)
    print(f"join from another machine with:\n  {printed_command(sweep, argv)}", flush=True)
    failed = run_workers(args, sweep)
    return 1 if failed else 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        print("interrupted: running trials are retried after the grace period", file=sys.stderr)
        sys.exit(130)
