"""Train a stable-baselines3 agent (PPO, SAC or TD3) on a robotino_gym environment.

    python -m train.train --algo ppo --env SplineTracking-v1 \
        --env-kwargs '{"disturbances": "realistic"}' --timesteps 300000 --seed 0
    python -m train.train --resume runs/SplineTracking-v1__ppo__0__1734100000

Hyperparameters come from ``train/configs/{algo}.yml`` (rl-baselines3-zoo layout, one key per
env id); ``--env-kwargs`` is merged over the file's ``env_kwargs`` (the residual set-up by
default; ``'{"action": "twist"}'`` for plain twist control). Training runs on random planned LLSF
tasks (``tasks="llsf"``); evaluation, for the best model and the log line, on held-out tracks
(``--eval-tasks``, default ``"validation"``: planned tasks from a fixed seed, none of them a
comparison track) with fixed seeds, the classical baseline scored once on the very same episodes.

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
``best/vecnormalize.pkl``         statistics (``python -m baselines.evaluate --policy`` reads both)
``best/score.json``               and its evaluation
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
"""

from __future__ import annotations

import argparse
import ast
import copy
import dataclasses
import functools
import json
import os
import platform
import re
import subprocess
import sys
import time
import types
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, get_args, get_origin, get_type_hints

import gymnasium as gym
import numpy as np
import torch
import yaml
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    EvalCallback,
)
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import (
    DummyVecEnv,
    SubprocVecEnv,
    VecEnv,
    VecMonitor,
    VecNormalize,
)

import robotino_gym
from baselines.evaluate import (
    TRAINING_SETTINGS_FILE,
    VECNORMALIZE_FILE,
    NormalizedPolicy,
    field_docs,
    run_episodes,
)
from baselines.policy import CascadePolicy
from robotino_gym.envs import EnvConfig
from robotino_gym.envs.config import TASK_SOURCES
from robotino_gym.envs.sb3 import make_sb3_vec_env
from robotino_gym.io import atomic_write_text

ALGOS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC, "td3": TD3}
ENV_PREFIX = "robotino_gym/"
CONFIG_DIR = Path(__file__).resolve().parent / "configs"
REPO_ROOT = Path(__file__).resolve().parents[1]

# Files of a run folder (see the module docstring).
CONFIG_FILE = "config.yml"
META_FILE = "meta.json"
BASELINE_FILE = "baseline_eval.json"
EVAL_LOG = "evaluations.jsonl"
BEST_MODEL = "best/model.zip"
BEST_SCORE = "best/score.json"
FINAL_MODEL = "final/model.zip"
CHECKPOINT_DIR = "checkpoints"
CHECKPOINT_PREFIX = "rl_model"
STATS_FILE = "train_stats.json"
#: Track sources of train.compare; as --eval-tasks they would pick the model on the comparison.
COMPARISON_TASKS = ("examples", "thesis")
#: Metrics of the evaluation log line and of TensorBoard's ``eval/`` section.
EVAL_METRICS = ("rms_path_error_mm", "max_path_error_mm", "transport_time_s", "success")


@dataclass
class Args:
    """Command-line arguments of ``python -m train.train`` (the docstrings are the help)."""

    algo: str = field(default="ppo", metadata={"choices": tuple(ALGOS)})
    """Algorithm."""
    env: str = "SplineTracking-v1"
    """Environment id, with or without the ``robotino_gym/`` prefix."""
    env_kwargs: dict = field(default_factory=dict)
    """JSON object of EnvConfig fields merged over the config's env_kwargs, e.g.
    '{"action": "twist", "disturbances": "realistic"}'."""
    timesteps: int | None = None
    """Total environment steps (default: the config's n_timesteps)."""
    n_envs: int | None = None
    """Number of parallel training environments (default: the config's n_envs)."""
    task_pool: int | None = None
    """Native batch env: tasks drawn once, at the first reset, for all training resets (0: a
    fresh task at every reset; default: the env's, 0 up to 16 robots, else 256)."""
    seed: int = 0
    """Seed of the model, the training environments and the run folder name."""
    config: str | None = None
    """Hyperparameter file in rl-baselines3-zoo's layout (default: train/configs/{algo}.yml)."""
    hyperparams: dict = field(default_factory=dict)
    """JSON object overriding entries of the config, e.g. '{"learning_rate": 1e-4}'."""
    run_dir: str = "runs"
    """Folder under which the run folder {env}__{algo}__{seed}__{time} is created."""
    resume: str | None = None
    """Run folder to continue from its last complete checkpoint, with its own config (only
    --progress-bar, --verbose, --device, --torch-threads and --vec-env are taken from here)."""
    eval_freq: int = 20_000
    """Evaluate on the held-out tracks every this many environment steps (0: never)."""
    eval_episodes: int = 1
    """Episodes per evaluation track at each evaluation."""
    eval_tasks: str = "validation"
    """Held-out tracks that select the best model: validation (planned tasks from a fixed seed,
    apart from the comparison tracks), examples or thesis (comparison tracks: warns), or a track
    file (env's tasks field)."""
    eval_seed: int = 1000
    """Seed of the evaluation episodes: the same at every evaluation and for the baseline."""
    checkpoint_freq: int = 50_000
    """Save model, VecNormalize statistics and replay buffer every this many steps (0: never)."""
    vec_env: str = field(default="native", metadata={"choices": ("native", "dummy", "subproc")})
    """Training envs: native (robotino_gym's batch env, all robots in one NumPy step: several
    times faster), DummyVecEnv (single envs in process) or SubprocVecEnv (one process each)."""
    device: str = "cpu"
    """Torch device; small MLPs train fastest on the CPU."""
    torch_threads: int = 1
    """Torch intra-op threads (1 leaves the second core to the environments)."""
    progress_bar: str = field(default="auto", metadata={"choices": ("auto", "on", "off")})
    """SB3 progress bar: on, off, or auto (on when stdout is a terminal)."""
    verbose: int = 0
    """SB3 verbosity (1: the statistics table after each rollout / log interval)."""


#: Arguments that may differ between the sessions of one run (all others come from its config).
SESSION_ARGS = ("progress_bar", "verbose", "device", "torch_threads", "vec_env")


def _json_object(text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not valid JSON ({exc}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return value


def build_parser(cls: type = Args, prog: str = "python -m train.train") -> argparse.ArgumentParser:
    """An argparse parser with one ``--option`` per dataclass field, its docstring as help."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description=cls.__doc__,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    docs = field_docs(cls)
    hints = get_type_hints(cls)
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if isinstance(hint, types.UnionType):  # X | None
            hint = next(t for t in hint.__args__ if t is not type(None))
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        options: dict[str, Any] = {"default": default, "help": docs.get(f.name, "")}
        if hint is dict:
            options["type"] = _json_object
        elif hint is bool:
            options["action"] = argparse.BooleanOptionalAction
        elif get_origin(hint) is list:
            options.update(type=get_args(hint)[0], nargs="+")
        else:
            options["type"] = hint
        if "choices" in f.metadata:
            options["choices"] = f.metadata["choices"]
        if f.metadata.get("required"):
            options["required"] = True
            del options["default"]
        parser.add_argument("--" + f.name.replace("_", "-"), dest=f.name, **options)
    return parser


def parse_args(argv: Sequence[str] | None = None) -> Args:
    return Args(**vars(build_parser().parse_args(argv)))


# ---------------------------------------------------------------------------- configuration
def canonical_env_id(name: str) -> str:
    """``"SplineTracking-v1"`` or ``"robotino_gym/SplineTracking-v1"`` -> the registered id."""
    full = name if name.startswith(ENV_PREFIX) else ENV_PREFIX + name
    if full not in robotino_gym.ENV_IDS:
        raise ValueError(
            f"env must be one of {list(robotino_gym.ENV_IDS)} (prefix optional), got {name!r}"
        )
    return full


def short_env_id(env_id: str) -> str:
    return env_id.removeprefix(ENV_PREFIX)


def load_hyperparams(config: str | os.PathLike, env_id: str) -> dict[str, Any]:
    """The entry for ``env_id`` of a zoo-layout YAML file, unprocessed."""
    path = Path(config)
    with path.open() as f:
        table = yaml.safe_load(f) or {}
    if env_id not in table:
        raise ValueError(f"config {str(path)!r} has no entry for {env_id!r}; has {list(table)}")
    return dict(table[env_id])


#: Names allowed in zoo-style Python strings (``policy_kwargs: "dict(activation_fn=nn.ReLU)"``).
_NAMES: dict[str, Any] = {
    f"{prefix}{name}": getattr(torch.nn, name)
    for prefix in ("nn.", "th.nn.", "torch.nn.")
    for name in ("ReLU", "Tanh", "ELU", "LeakyReLU", "SiLU", "GELU", "Identity")
} | {
    f"{prefix}{name}": getattr(torch.optim, name)
    for prefix in ("th.optim.", "torch.optim.", "optim.")
    for name in ("Adam", "AdamW", "RMSprop", "SGD")
}


def parse_python_literal(text: str, name: str) -> Any:
    """Evaluate a zoo-style string like ``"dict(net_arch=[64, 64], activation_fn=nn.Tanh)"``.

    Only literals, ``dict(...)`` calls with keyword arguments and the names of :data:`_NAMES`
    are accepted (nothing is executed); anything else raises ``ValueError`` naming ``name``.
    """

    def value(node: ast.AST) -> Any:
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return -value(node.operand)
        if isinstance(node, (ast.List, ast.Tuple)):
            items = [value(e) for e in node.elts]
            return items if isinstance(node, ast.List) else tuple(items)
        if isinstance(node, ast.Dict):
            return {value(k): value(v) for k, v in zip(node.keys, node.values, strict=True)}
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name)
            and node.func.id == "dict"
            and not node.args
        ):
            return {kw.arg: value(kw.value) for kw in node.keywords}
        dotted = ast.unparse(node)
        if dotted in _NAMES:
            return _NAMES[dotted]
        raise ValueError(
            f"{name}: unsupported expression {dotted!r} in {text!r}; allowed: literals, "
            f"dict(key=value, ...) and the names {sorted(_NAMES)}"
        )

    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"{name} must be a Python literal expression, got {text!r}") from exc
    return value(tree.body)


def _schedule(value: Any, name: str) -> Any:
    """Zoo schedule syntax: ``"lin_3e-4"`` decays linearly to 0; numbers stay constant."""
    if not isinstance(value, str):
        return value
    match = re.fullmatch(r"lin_([0-9.eE+-]+)", value)
    if match is None:
        raise ValueError(f"{name} must be a number or 'lin_<initial value>', got {value!r}")
    return LinearSchedule(float(match.group(1)), 0.0, 1.0)


def _normalize_kwargs(normalize: Any, gamma: float | None) -> dict[str, Any] | None:
    """VecNormalize keyword arguments from the zoo's ``normalize`` entry (None: no wrapper)."""
    if isinstance(normalize, str):
        normalize = parse_python_literal(normalize, "normalize")
    if normalize is False or normalize is None:
        return None
    kwargs = {} if normalize is True else dict(normalize)
    if gamma is not None:
        kwargs["gamma"] = gamma  # as rl_zoo3: the return normalisation uses the algorithm's gamma
    return kwargs


#: Zoo keys this script does not implement (it would silently ignore them otherwise).
_UNSUPPORTED = ("frame_stack", "env_wrapper", "vec_env_wrapper", "callback", "monitor_kwargs")


def algo_kwargs(
    hyperparams: Mapping[str, Any], n_actions: int
) -> tuple[str, dict[str, Any], dict[str, Any] | None]:
    """Turn zoo-syntax hyperparameters into ``(policy, algorithm kwargs, VecNormalize kwargs)``.

    ``hyperparams`` must no longer hold ``n_envs``, ``n_timesteps`` or ``env_kwargs``.
    """
    hp = dict(hyperparams)
    bad = sorted(set(hp) & set(_UNSUPPORTED))
    if bad:
        raise ValueError(f"hyperparameters {bad} are not supported by train.train")
    policy = hp.pop("policy", "MlpPolicy")
    normalize = _normalize_kwargs(hp.pop("normalize", False), hp.get("gamma"))
    for key in ("learning_rate", "clip_range", "clip_range_vf"):
        if key in hp:
            hp[key] = _schedule(hp[key], key)
    if isinstance(hp.get("train_freq"), list):
        hp["train_freq"] = tuple(hp["train_freq"])
    for key in ("policy_kwargs", "replay_buffer_kwargs"):
        if isinstance(hp.get(key), str):
            hp[key] = parse_python_literal(hp[key], key)
    noise_type, noise_std = hp.pop("noise_type", None), hp.pop("noise_std", None)
    if noise_type is not None:
        sigma = float(noise_std) * np.ones(n_actions)
        noise_classes = {
            "normal": NormalActionNoise,
            "ornstein-uhlenbeck": OrnsteinUhlenbeckActionNoise,
        }
        if noise_type not in noise_classes:
            raise ValueError(f"noise_type must be one of {list(noise_classes)}, got {noise_type!r}")
        hp["action_noise"] = noise_classes[noise_type](mean=np.zeros(n_actions), sigma=sigma)
    return policy, hp, normalize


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
    def from_args(cls, args: Args) -> RunConfig:
        env_id = canonical_env_id(args.env)
        config = args.config or CONFIG_DIR / f"{args.algo}.yml"
        raw = load_hyperparams(config, env_id) | dict(args.hyperparams)
        n_envs = int(args.n_envs or raw.pop("n_envs", 1))
        raw.pop("n_envs", None)
        total = int(args.timesteps or float(raw.pop("n_timesteps")))
        raw.pop("n_timesteps", None)
        env_kwargs = dict(raw.pop("env_kwargs", None) or {}) | dict(args.env_kwargs)
        eval_tasks = args.eval_tasks
        if eval_tasks not in TASK_SOURCES and Path(eval_tasks).is_file():
            eval_tasks = str(Path(eval_tasks).resolve())  # usable from any working directory
        eval_env_kwargs = env_kwargs | {"tasks": eval_tasks}
        EnvConfig.from_kwargs(**env_kwargs)  # fail now, not in a worker
        EnvConfig.from_kwargs(**eval_env_kwargs)
        if n_envs < 1 or total < 1:
            raise ValueError(f"n_envs and timesteps must be >= 1, got {n_envs} and {total}")
        return cls(
            algo=args.algo,
            env_id=env_id,
            seed=int(args.seed),
            n_envs=n_envs,
            total_timesteps=total,
            env_kwargs=env_kwargs,
            eval_env_kwargs=eval_env_kwargs,
            hyperparams=raw,
            args=dataclasses.asdict(args) | {"config": str(config)},
        )

    @property
    def off_policy(self) -> bool:
        return issubclass(ALGOS[self.algo], OffPolicyAlgorithm)

    @property
    def normalize(self) -> bool:
        return _normalize_kwargs(self.hyperparams.get("normalize", False), None) is not None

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


# ---------------------------------------------------------------------------- environments
def make_env(env_id: str, **kwargs: Any) -> gym.Env:
    """``gym.make``; a module-level function, so SubprocVecEnv workers import this module (and
    with it ``robotino_gym``, which registers the ids)."""
    return gym.make(env_id, **kwargs)


def make_vec(
    env_id: str,
    env_kwargs: Mapping[str, Any],
    n_envs: int,
    seed: int,
    vec_env: str = "dummy",
    monitor_dir: Path | None = None,
    append_monitor: bool = False,
    task_pool: int | None = None,
) -> VecEnv:
    """The training VecEnv, Monitor-wrapped; worker ``i`` is seeded ``seed + i``.

    ``vec_env``: ``"dummy"`` and ``"subproc"`` use ``make_vec_env`` over single envs;
    ``"native"`` steps all robots in one NumPy batch (:mod:`robotino_gym.envs.sb3`, the same
    episodes as single envs with the same seeds, several times faster per step).
    """
    if vec_env == "native":
        env = make_sb3_vec_env(env_id, n_envs, seed=seed, task_pool=task_pool, **env_kwargs)
        filename = None
        if monitor_dir is not None:
            monitor_dir.mkdir(parents=True, exist_ok=True)
            # one file per session: VecMonitor cannot append
            filename = str(monitor_dir / f"native_{len(list(monitor_dir.glob('native_*')))}")
        return VecMonitor(env, filename=filename)
    return make_vec_env(
        functools.partial(make_env, env_id),
        n_envs=n_envs,
        seed=seed,
        env_kwargs=dict(env_kwargs),
        monitor_dir=None if monitor_dir is None else str(monitor_dir),
        monitor_kwargs={"override_existing": not append_monitor},
        vec_env_cls=SubprocVecEnv if vec_env == "subproc" else DummyVecEnv,
    )


# ---------------------------------------------------------------------------- run folder
def _write_json(path: Path, data: Any) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, default=_jsonable) + "\n")


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


@contextmanager
def _atomic(path: Path) -> Iterator[Path]:
    """A temporary sibling of ``path`` (same suffix) that replaces ``path`` on success."""
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    yield tmp
    os.replace(tmp, path)


def vecnormalize_path(model_path: str | os.PathLike) -> Path:
    """Where the VecNormalize statistics of a saved model live (``load_policy``'s convention)."""
    return Path(model_path).with_name(VECNORMALIZE_FILE)


def save_model(model: BaseAlgorithm, path: Path, env_kwargs: Mapping[str, Any]) -> None:
    """Save ``model`` (zip), the env settings it was trained with (``env_kwargs.json``, which the
    evaluation checks) and, if its env is normalised, its VecNormalize statistics."""
    path.parent.mkdir(parents=True, exist_ok=True)
    _write_json(path.with_name(TRAINING_SETTINGS_FILE), dict(env_kwargs))
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None:
        with _atomic(vecnormalize_path(path)) as tmp:
            vec_normalize.save(str(tmp))
    with _atomic(path) as tmp:
        model.save(str(tmp))


def git_info(root: Path = REPO_ROOT) -> dict[str, Any]:
    """Commit and dirty flag of the checkout (``None`` outside a git repository)."""

    def git(*cmd: str) -> str:
        return subprocess.run(
            ["git", *cmd], cwd=root, capture_output=True, text=True, check=True, timeout=30
        ).stdout.strip()

    try:
        return {"commit": git("rev-parse", "HEAD"), "dirty": bool(git("status", "--porcelain"))}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def package_versions() -> dict[str, str | None]:
    names = ("numpy", "scipy", "gymnasium", "stable_baselines3", "torch", "robotino_gym")
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def new_run_folder(cfg: RunConfig, parent: str | os.PathLike) -> Path:
    stamp = int(time.time())
    while True:
        run = Path(parent) / f"{short_env_id(cfg.env_id)}__{cfg.algo}__{cfg.seed}__{stamp}"
        try:
            run.mkdir(parents=True)
            return run
        except FileExistsError:
            stamp += 1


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
    """Model, VecNormalize statistics and replay buffer, under SB3's CheckpointCallback names."""
    folder.mkdir(parents=True, exist_ok=True)
    model_path, vn_path, rb_path = _checkpoint_files(folder, model.num_timesteps)
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None:
        with _atomic(vn_path) as tmp:
            vec_normalize.save(str(tmp))
    if isinstance(model, OffPolicyAlgorithm) and model.replay_buffer is not None:
        with _atomic(rb_path) as tmp:
            model.save_replay_buffer(str(tmp))
    with _atomic(model_path) as tmp:  # last: a model file means the set is complete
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


class _StepAligned:
    """Mixin for callbacks acting every ``k`` calls: count calls from the model's timestep, so a
    resumed session checkpoints and evaluates at the same steps as an uninterrupted one."""

    def _on_training_start(self) -> None:
        self.n_calls = self.model.num_timesteps // self.model.n_envs


class AtomicCheckpointCallback(_StepAligned, CheckpointCallback):
    """SB3's CheckpointCallback (same file names) writing each file whole."""

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            save_checkpoint(self.model, Path(self.save_path))
        return True


# ---------------------------------------------------------------------------- evaluation
def track_names(env_id: str, env_kwargs: Mapping[str, Any]) -> list[str | None]:
    """The tracks of ``env_kwargs["tasks"]`` (``[None]``: random planned LLSF tasks)."""
    env = make_env(env_id, **env_kwargs)
    names = list(env.unwrapped.tasks.track_names)
    env.close()
    return names or [None]


def score_records(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Means of the evaluation records, the per-episode returns and the selection score.

    The selection score (higher is better) is the mean episode return when the records carry
    it (``reward``); otherwise ``1000 * success_rate - mean RMS path error [mm]``.
    """
    rewards = [r.get("reward") for r in records]
    has_reward = all(x is not None for x in rewards)
    score: dict[str, Any] = {
        "episodes": len(records),
        "mean_reward": float(np.mean(rewards)) if has_reward else None,
        **{k: float(np.mean([float(r[k]) for r in records])) for k in EVAL_METRICS},
        "rewards": [float(x) for x in rewards] if has_reward else [],
        "lengths": [int(r["steps"]) for r in records],
    }
    score["selection_score"] = (
        score["mean_reward"]
        if has_reward
        else 1000.0 * score["success"] - score["rms_path_error_mm"]
    )
    return score


def evaluate(
    policy: Any, env_id: str, env_kwargs: Mapping[str, Any], episodes: int, seed: int
) -> dict[str, Any]:
    """Score ``policy`` on every track of ``env_kwargs["tasks"]`` with the evaluation script
    (episode ``i`` of each track seeded ``seed + i``)."""
    records = run_episodes(
        policy,
        env_id,
        dict(env_kwargs),
        track_names(env_id, env_kwargs),
        episodes,
        seed,
        progress=False,
    )
    return score_records(records)


def describe(score: Mapping[str, Any]) -> str:
    reward = "n/a" if score["mean_reward"] is None else format(score["mean_reward"], ".1f")
    return (
        f"reward {reward}, rms {score['rms_path_error_mm']:.2f} mm, "
        f"max {score['max_path_error_mm']:.2f} mm, time {score['transport_time_s']:.2f} s, "
        f"success {score['success']:.2f}"
    )


class BaselineEvalCallback(_StepAligned, EvalCallback):
    """EvalCallback on the held-out tracks, scored like the baseline and logged beside it.

    Each evaluation runs the agent (deterministic, through a frozen copy of the training env's
    observation statistics) on the same seeded episodes as ``baseline``, appends a line to
    ``evaluations.jsonl`` and ``evaluations.npz``, prints one line, records ``eval/*`` in
    TensorBoard and keeps the best model by selection score (see :func:`score_records`), with
    its VecNormalize statistics.
    """

    def __init__(
        self,
        eval_env: VecEnv,
        score: Callable[[Any], dict[str, Any]],
        baseline: Mapping[str, Any],
        run_dir: Path,
        eval_freq: int,
        env_kwargs: Mapping[str, Any],
        history: Sequence[Mapping[str, Any]] = (),
    ) -> None:
        super().__init__(
            eval_env,
            eval_freq=eval_freq,
            best_model_save_path=str(run_dir),
            log_path=str(run_dir),
            deterministic=True,
        )
        self.score = score
        self.baseline = dict(baseline)
        self.run_dir = run_dir
        self.env_kwargs = dict(env_kwargs)
        #: training wall time [s] logged before this session (a resumed run continues it)
        self._time_before = float(history[-1].get("time_s", 0.0)) if history else 0.0
        for line in history:
            self.evaluations_timesteps.append(int(line["timesteps"]))
            self.evaluations_results.append(list(line["agent"]["rewards"]))
            self.evaluations_length.append(list(line["agent"]["lengths"]))
        best_file = run_dir / BEST_SCORE
        if best_file.is_file():  # a resumed run keeps the best model on disk unless beaten
            self.best_mean_reward = json.loads(best_file.read_text())["selection_score"]

    def _init_callback(self) -> None:
        # the eval env only carries observation statistics (episodes run in the evaluation
        # script), so the parent's check that it is wrapped like the training env is moot
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._start = time.perf_counter()

    def _on_step(self) -> bool:
        if self.eval_freq <= 0 or self.n_calls % self.eval_freq != 0:
            return True
        train_norm = self.model.get_vec_normalize_env()
        policy: Any = self.model
        if train_norm is not None:  # freeze the current statistics into the eval wrapper
            if train_norm.norm_obs:  # without it, VecNormalize keeps no observation statistics
                self.eval_env.obs_rms = copy.deepcopy(train_norm.obs_rms)
            self.eval_env.ret_rms = copy.deepcopy(train_norm.ret_rms)
            policy = NormalizedPolicy(self.model, self.eval_env)
        agent = self.score(policy)
        self.last_mean_reward = agent["selection_score"]
        line = {
            "timesteps": int(self.num_timesteps),
            "time_s": self._time_before + time.perf_counter() - self._start,
            "agent": agent,
            "baseline": self.baseline,
        }
        with (self.run_dir / EVAL_LOG).open("a") as f:
            f.write(json.dumps(line) + "\n")
        self.evaluations_timesteps.append(self.num_timesteps)
        self.evaluations_results.append(agent["rewards"])
        self.evaluations_length.append(agent["lengths"])
        with _atomic(Path(self.log_path + ".npz")) as tmp:
            np.savez(
                tmp,
                timesteps=self.evaluations_timesteps,
                results=self.evaluations_results,
                ep_lengths=self.evaluations_length,
            )
        for key in ("mean_reward", "selection_score", *EVAL_METRICS):
            name = "success_rate" if key == "success" else key
            if agent[key] is not None:
                self.logger.record(f"eval/{name}", agent[key])
                self.logger.record(f"eval/baseline_{name}", self.baseline[key])
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(self.num_timesteps)
        best = agent["selection_score"] > self.best_mean_reward
        if best:
            self.best_mean_reward = agent["selection_score"]
            save_model(self.model, self.run_dir / BEST_MODEL, self.env_kwargs)
            _write_json(self.run_dir / BEST_SCORE, {"timesteps": self.num_timesteps, **agent})
        _print(
            f"eval @ {self.num_timesteps} steps: agent {describe(agent)} | "
            f"baseline {describe(self.baseline)}{'  (new best)' if best else ''}"
        )
        return True


class EpisodeMetricsCallback(BaseCallback):
    """Average ``info["episode_metrics"]`` of finished training episodes into TensorBoard."""

    def __init__(self) -> None:
        super().__init__()
        self._sums: dict[str, float] = {}
        self._count = 0

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            metrics = info.get("episode_metrics")
            if metrics is not None:
                self._count += 1
                for key in EVAL_METRICS:
                    self._sums[key] = self._sums.get(key, 0.0) + float(metrics[key])
        return True

    def _on_rollout_end(self) -> None:
        if self._count:
            for key, total in self._sums.items():
                self.logger.record(f"train_episode/{key}", total / self._count)
            self._sums, self._count = {}, 0


def _print(text: str) -> None:
    """A log line that does not tear the progress bar (tqdm's write when it is loaded)."""
    tqdm = sys.modules.get("tqdm")
    if tqdm is not None and hasattr(tqdm, "tqdm"):
        tqdm.tqdm.write(text)
    else:
        print(text, flush=True)


# ---------------------------------------------------------------------------- training
def _progress_bar(setting: str) -> bool:
    if setting == "on":
        return True
    if setting == "off":
        return False
    return sys.stdout.isatty()


def _resume_history(run_dir: Path, steps: int) -> list[dict[str, Any]]:
    """The evaluations up to the checkpoint at ``steps``; later ones (of a session killed after
    its last checkpoint, whose training is lost) are dropped from ``evaluations.jsonl``."""
    path = run_dir / EVAL_LOG
    if not path.is_file():
        return []
    lines = []
    for text in path.read_text().splitlines():
        try:
            line = json.loads(text)
        except json.JSONDecodeError:  # a line cut by a crash
            continue
        if line["timesteps"] <= steps:
            lines.append(line)
    atomic_write_text(path, "".join(json.dumps(line) + "\n" for line in lines))
    return lines


def baseline_score(cfg: RunConfig, run_dir: Path, episodes: int, seed: int) -> dict[str, Any]:
    """The baseline's score on the evaluation episodes (computed once, kept in the run)."""
    path = run_dir / BASELINE_FILE
    if path.is_file():
        return json.loads(path.read_text())
    env = make_env(cfg.env_id, **cfg.eval_env_kwargs)
    policy = CascadePolicy.for_env(env)
    env.close()
    score = evaluate(policy, cfg.env_id, cfg.eval_env_kwargs, episodes, seed)
    _write_json(path, score)
    return score


def _build_model(
    cfg: RunConfig, env: VecEnv, run_dir: Path, args: Args, checkpoint: Checkpoint | None
) -> BaseAlgorithm:
    algo = ALGOS[cfg.algo]
    n_actions = int(np.prod(env.action_space.shape))
    policy, kwargs, _ = algo_kwargs(cfg.hyperparams, n_actions)
    common = {
        "tensorboard_log": str(run_dir / "tb"),
        "verbose": args.verbose,
        "device": args.device,
    }
    if checkpoint is None:
        return algo(policy, env, seed=cfg.seed, **common, **kwargs)
    model = algo.load(checkpoint.model, env=env, **common)
    if checkpoint.replay_buffer is not None:
        model.load_replay_buffer(checkpoint.replay_buffer)
    return model


def train(args: Args, callbacks: Sequence[BaseCallback] = ()) -> Path:
    """Train (or, with ``args.resume``, continue) a run; returns the run folder.

    ``callbacks`` are appended to the script's own (e.g. to stop early or to observe training).
    """
    torch.set_num_threads(args.torch_threads)
    if args.task_pool is not None and (args.vec_env != "native" or args.task_pool < 0):
        raise ValueError(
            f"task_pool must be an int >= 0 and needs vec_env='native', got "
            f"task_pool={args.task_pool!r} with vec_env={args.vec_env!r}"
        )
    checkpoint = None
    if args.resume:
        run_dir = Path(args.resume)
        cfg = RunConfig.load(run_dir)
        session = {k: getattr(args, k) for k in SESSION_ARGS}
        args = Args(**{**cfg.args, **session})
        checkpoint = latest_checkpoint(run_dir, cfg)
        if checkpoint is None:
            raise ValueError(f"run folder {str(run_dir)!r} has no complete checkpoint to resume")
        if checkpoint.steps >= cfg.total_timesteps:
            _print(f"{run_dir}: already trained {checkpoint.steps} of {cfg.total_timesteps} steps")
            return run_dir
        _print(f"resuming {run_dir} at {checkpoint.steps} of {cfg.total_timesteps} steps")
    else:
        cfg = RunConfig.from_args(args)
        if args.eval_tasks in COMPARISON_TASKS:
            _print(
                f"warning: --eval-tasks {args.eval_tasks} are comparison tracks (train.compare); "
                "the best model is then selected on tracks it is compared on"
            )
        run_dir = new_run_folder(cfg, args.run_dir)
        cfg.save(run_dir)
        _write_json(
            run_dir / META_FILE,
            {
                "git": git_info(),
                "versions": package_versions(),
                "command": sys.argv,
                "disturbances": resolved_disturbances(cfg.env_kwargs),
            },
        )
        _print(f"run folder: {run_dir}")

    env = make_vec(
        cfg.env_id,
        cfg.env_kwargs,
        cfg.n_envs,
        # a resumed session trains on the same episodes' generators: loading the checkpoint
        # re-seeds the env with the model's seed (stable-baselines3's set_random_seed)
        cfg.seed,
        args.vec_env,
        run_dir / "monitor",
        append_monitor=checkpoint is not None,
        task_pool=args.task_pool,
    )
    _, _, normalize = algo_kwargs(cfg.hyperparams, int(np.prod(env.action_space.shape)))
    if normalize is not None:
        if checkpoint is not None:
            env = VecNormalize.load(str(checkpoint.vecnormalize), env)
        else:
            env = VecNormalize(env, **normalize)
    model = _build_model(cfg, env, run_dir, args, checkpoint)

    own: list[BaseCallback] = [EpisodeMetricsCallback()]
    if args.checkpoint_freq > 0:
        own.append(
            AtomicCheckpointCallback(
                max(args.checkpoint_freq // cfg.n_envs, 1),
                str(run_dir / CHECKPOINT_DIR),
                CHECKPOINT_PREFIX,
                save_replay_buffer=cfg.off_policy,
                save_vecnormalize=normalize is not None,
            )
        )
    eval_env = None
    if args.eval_freq > 0:
        episodes, seed = args.eval_episodes, args.eval_seed

        def score(policy: Any) -> dict[str, Any]:
            return evaluate(policy, cfg.env_id, cfg.eval_env_kwargs, episodes, seed)

        baseline = baseline_score(cfg, run_dir, episodes, seed)
        _print(f"baseline on the evaluation tracks: {describe(baseline)}")
        eval_env = make_vec(cfg.env_id, cfg.eval_env_kwargs, 1, seed)
        if normalize is not None:
            eval_env = VecNormalize(
                eval_env,
                training=False,
                norm_obs=normalize.get("norm_obs", True),
                norm_reward=False,
            )
        own.append(
            BaselineEvalCallback(
                eval_env,
                score,
                baseline,
                run_dir,
                max(args.eval_freq // cfg.n_envs, 1),
                cfg.env_kwargs,
                history=_resume_history(run_dir, checkpoint.steps) if checkpoint else (),
            )
        )

    start_steps, start_time = model.num_timesteps, time.perf_counter()
    progress_bar = _progress_bar(args.progress_bar)
    try:
        with warnings.catch_warnings():
            if progress_bar:  # SB3's bar is tqdm.rich, which warns that it is experimental
                warnings.filterwarnings("ignore", message="rich is experimental")
            model.learn(
                total_timesteps=cfg.total_timesteps - model.num_timesteps,
                callback=CallbackList([*own, *callbacks]),
                progress_bar=progress_bar,
                tb_log_name=cfg.algo,
                reset_num_timesteps=checkpoint is None,
            )
    except KeyboardInterrupt:
        saved = save_checkpoint(model, run_dir / CHECKPOINT_DIR)
        _print(f"interrupted: checkpoint at {saved.steps} steps; continue with --resume {run_dir}")
        raise
    finally:
        wall = time.perf_counter() - start_time
        steps = model.num_timesteps - start_steps
        _write_json(
            run_dir / STATS_FILE,
            {
                "timesteps": model.num_timesteps,
                "total_timesteps": cfg.total_timesteps,
                "session_timesteps": steps,
                "wall_time_s": wall,
                "steps_per_s": steps / wall if wall > 0 else None,
            },
        )
        env.close()
        if eval_env is not None:
            eval_env.close()
    save_model(model, run_dir / FINAL_MODEL, cfg.env_kwargs)
    _print(
        f"done: {model.num_timesteps} steps in {wall:.0f} s ({steps / max(wall, 1e-9):.0f} steps/s)"
    )
    return run_dir


def main(argv: Sequence[str] | None = None) -> Path:
    return train(parse_args(argv))


if __name__ == "__main__":
    main()
