"""A training run's folder: its configuration, its files, and its checkpoints.

The run folder ``{run_dir}/{env}__{algo}__{seed}__{time}`` holds:

================================  ================================================================
``config.yml``                    resolved configuration (arguments, env and eval settings,
                                  hyperparameters in the zoo's syntax); read by ``--resume`` and
                                  ``train.compare``
``meta.json``                     git commit and dirty flag, package versions, command line, what
                                  the disturbance settings resolved to
``baseline_eval.json``            the baseline's score on the evaluation episodes
``evaluations.jsonl``, ``.npz``   one line per evaluation, agent and baseline side by side, with
                                  the steps and the training wall time (``time_s``, evaluations
                                  included) at which it ran
``best/model.zip``                best model on the held-out tracks, with its observation
``best/vecnormalize.pkl``         statistics, env settings and env id
``best/env_kwargs.json``          (:mod:`baselines.saved_model`; ``python -m baselines.evaluate
``best/env_id.json``              --policy RUN_FOLDER`` reads them) and its evaluation
``best/score.json``
``final/``                        the same for the model at the end of training
``checkpoints/``                  ``rl_model_{steps}_steps.zip`` with ``rl_model_vecnormalize_*``
                                  and (off-policy) ``rl_model_replay_buffer_*`` (SB3's names)
``tb/``, ``monitor/``             TensorBoard logs, per-worker episode CSVs
``train_stats.json``              steps, wall time and throughput of the last session
================================  ================================================================

Every file is written whole (to a temporary name, then renamed), so an interruption leaves only
complete files behind; Ctrl-C writes a checkpoint before exiting. After a crash, ``--resume``
continues from the last checkpoint and drops the evaluations logged after it (their training is
lost); a best model saved in that lost stretch stays, with its ``score.json``, unless beaten.

The folder is written here: :class:`RunConfig` (``config.yml``), :func:`new_run_folder`,
:func:`save_checkpoint` and :func:`latest_checkpoint` (SB3's ``CheckpointCallback`` names, each
file written whole), :func:`resume_history` (the evaluation log of a resumed run). The model
files of ``best/`` and ``final/`` follow :mod:`baselines.saved_model`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, cast

import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from baselines.rollout import read_records
from baselines.saved_model import CHECKPOINT_FOLDER, RUN_CONFIG_FILE, RUN_META_FILE
from robotino_gym.envs import EnvConfig
from robotino_gym.envs.config import TASK_SOURCES, check_task_settings
from robotino_gym.io import atomic_path, atomic_write_text
from robotino_gym.scripting import canonical_env_id, new_folder, short_env_id, task_kind
from train.zoo import ALGOS, CONFIG_DIR, check_hyperparams, load_hyperparams, normalize_kwargs


class RunArgs(Protocol):
    """What :meth:`RunConfig.from_args` reads of a run's arguments (``train.train.Args``, a
    dataclass)."""

    algo: str
    env: str
    env_kwargs: dict[str, Any]
    timesteps: int | None
    n_envs: int | None
    seed: int
    config: str | None
    hyperparams: dict[str, Any]
    eval_tasks: str


# Files of a run folder (see train.train's docstring).
CONFIG_FILE = RUN_CONFIG_FILE
META_FILE = RUN_META_FILE
BASELINE_FILE = "baseline_eval.json"
EVAL_LOG = "evaluations.jsonl"
BEST_MODEL = "best/model.zip"
BEST_SCORE = "best/score.json"
FINAL_MODEL = "final/model.zip"
CHECKPOINT_DIR = CHECKPOINT_FOLDER
CHECKPOINT_PREFIX = "rl_model"
STATS_FILE = "train_stats.json"


@dataclass(frozen=True)
class RunConfig:
    """Everything a run was trained with, as stored in its ``config.yml``."""

    algo: str
    env_id: str
    seed: int
    n_envs: int
    total_timesteps: int
    env_kwargs: dict[str, Any]
    """Training env settings (EnvConfig fields)."""
    eval_env_kwargs: dict[str, Any]
    """Evaluation env settings: the training ones on the held-out tracks."""
    hyperparams: dict[str, Any]
    """The config file's entry in zoo syntax, without n_envs, n_timesteps and env_kwargs."""
    args: dict[str, Any]

    @classmethod
    def from_args(cls, args: RunArgs) -> RunConfig:
        env_id = canonical_env_id(args.env)
        config = args.config or CONFIG_DIR / f"{args.algo}.yml"
        raw = load_hyperparams(config, env_id) | dict(args.hyperparams)
        n_envs = int(raw.pop("n_envs", 1) if args.n_envs is None else args.n_envs)
        raw.pop("n_envs", None)
        if args.timesteps is None and "n_timesteps" not in raw:
            raise ValueError(f"timesteps: config {str(config)!r} gives no n_timesteps")
        total = int(float(raw.pop("n_timesteps")) if args.timesteps is None else args.timesteps)
        raw.pop("n_timesteps", None)
        for name, value in (("n_envs", n_envs), ("timesteps", total)):
            if value < 1:
                raise ValueError(f"{name} must be >= 1, got {value}")
        env_kwargs = dict(raw.pop("env_kwargs", None) or {}) | dict(args.env_kwargs)
        eval_tasks = args.eval_tasks
        if eval_tasks not in TASK_SOURCES and Path(eval_tasks).is_file():
            eval_tasks = str(Path(eval_tasks).resolve())  # usable from any working directory
        eval_env_kwargs = env_kwargs | {"tasks": eval_tasks}
        for name, kwargs in (("env_kwargs", env_kwargs), ("eval_tasks", eval_env_kwargs)):
            try:  # fail now, not in a worker
                check_task_settings(EnvConfig.from_kwargs(**kwargs), task_kind(env_id))
            except ValueError as exc:
                raise ValueError(f"{name}: {exc}") from None
        check_hyperparams(args.algo, raw)  # fail now, not once the envs are built
        return cls(
            algo=args.algo,
            env_id=env_id,
            seed=int(args.seed),
            n_envs=n_envs,
            total_timesteps=total,
            env_kwargs=env_kwargs,
            eval_env_kwargs=eval_env_kwargs,
            hyperparams=raw,
            args=dataclasses.asdict(cast(Any, args)) | {"config": str(config)},
        )

    @property
    def off_policy(self) -> bool:
        return issubclass(ALGOS[self.algo], OffPolicyAlgorithm)

    @property
    def normalize(self) -> bool:
        return normalize_kwargs(self.hyperparams.get("normalize", False), None) is not None

    def save(self, run_dir: Path) -> None:
        atomic_write_text(
            run_dir / CONFIG_FILE, yaml.safe_dump(dataclasses.asdict(self), sort_keys=False)
        )

    @classmethod
    def load(cls, run_dir: str | os.PathLike) -> RunConfig:
        path = Path(run_dir) / CONFIG_FILE
        if not path.is_file():
            raise ValueError(f"run folder {str(run_dir)!r} has no {CONFIG_FILE}")
        with path.open() as f:
            return cls(**yaml.safe_load(f))


def new_run_folder(cfg: RunConfig, parent: str | os.PathLike[str]) -> Path:
    """``{parent}/{env}__{algo}__{seed}__{time}``, created."""
    return new_folder(parent, f"{short_env_id(cfg.env_id)}__{cfg.algo}__{cfg.seed}")


def resolved_disturbances(env_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """What the env settings' disturbance preset and overrides resolve to in this library
    version (JSON types), so that a later change of a preset's meaning can be noticed."""
    config = EnvConfig.from_kwargs(**{k: v for k, v in env_kwargs.items() if k != "tasks"})
    return json.loads(json.dumps(dataclasses.asdict(config.resolved_disturbances)))


# ---------------------------------------------------------------------------- checkpoints
@dataclass(frozen=True)
class Checkpoint:
    steps: int
    model: Path
    vecnormalize: Path | None
    replay_buffer: Path | None


def _checkpoint_files(folder: Path, steps: int) -> tuple[Path, Path, Path]:
    stem = f"{CHECKPOINT_PREFIX}_{{}}{steps}_steps"
    return (
        folder / (stem.format("") + ".zip"),
        folder / (stem.format("vecnormalize_") + ".pkl"),
        folder / (stem.format("replay_buffer_") + ".pkl"),
    )


def save_checkpoint(model: BaseAlgorithm, folder: Path) -> Checkpoint:
    """Model, VecNormalize statistics and replay buffer, under SB3's CheckpointCallback names
    (the env id they were trained on is the run's, in its ``config.yml``)."""
    folder.mkdir(parents=True, exist_ok=True)
    model_path, vn_path, rb_path = _checkpoint_files(folder, model.num_timesteps)
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None:
        with atomic_path(vn_path) as tmp:
            vec_normalize.save(str(tmp))
    if isinstance(model, OffPolicyAlgorithm) and model.replay_buffer is not None:
        with atomic_path(rb_path) as tmp:
            model.save_replay_buffer(str(tmp))
    with atomic_path(model_path) as tmp:  # last: a model file means the set is complete
        model.save(str(tmp))
    return Checkpoint(
        model.num_timesteps,
        model_path,
        vn_path if vec_normalize is not None else None,
        rb_path if isinstance(model, OffPolicyAlgorithm) else None,
    )


def latest_checkpoint(run_dir: Path, cfg: RunConfig) -> Checkpoint | None:
    """The checkpoint with the most steps whose files are all there, or ``None``."""
    folder = run_dir / CHECKPOINT_DIR
    found = []
    for p in folder.glob(f"{CHECKPOINT_PREFIX}_*_steps.zip"):
        match = re.fullmatch(rf"{CHECKPOINT_PREFIX}_(\d+)_steps\.zip", p.name)
        if match:
            found.append(int(match.group(1)))
    for steps in sorted(found, reverse=True):
        model_path, vn_path, rb_path = _checkpoint_files(folder, steps)
        if cfg.normalize and not vn_path.is_file():
            continue
        if cfg.off_policy and not rb_path.is_file():
            continue
        return Checkpoint(
            steps,
            model_path,
            vn_path if cfg.normalize else None,
            rb_path if cfg.off_policy else None,
        )
    return None


def resume_history(run_dir: Path, steps: int) -> list[dict[str, Any]]:
    """The evaluations up to the checkpoint at ``steps``; later ones (of a session killed after
    its last checkpoint, whose training is lost) are dropped from ``evaluations.jsonl``."""
    path = run_dir / EVAL_LOG
    if not path.is_file():
        return []
    lines = [line for line in read_records(path) if line["timesteps"] <= steps]
    atomic_write_text(path, "".join(json.dumps(line) + "\n" for line in lines))
    return lines
