r"""Train a stable-baselines3 agent (PPO, SAC or TD3) on a robotino_gym environment.

    python -m train.train --algo ppo --env SplineTracking-v1 \
        --env-kwargs '{"disturbances": "realistic"}' --timesteps 300000 --seed 0
    python -m train.train --resume runs/SplineTracking-v1__ppo__0__1734100000

Hyperparameters come from ``train/configs/{algo}.yml`` (rl-baselines3-zoo layout, one key per
env id); ``--env-kwargs`` is merged over the file's ``env_kwargs`` (the residual set-up by
default; ``'{"action": "twist"}'`` for plain twist control). Training runs on random planned LLSF
tasks (``tasks="llsf"``); evaluation, for the best model and the log line, on held-out tracks
(``--eval-tasks``, default ``"validation"``: planned tasks from a fixed seed, none of them a
comparison track) with fixed seeds, the classical baseline scored once on the very same episodes.

The run folder ``{run_dir}/{env}__{algo}__{seed}__{time}`` holds the resolved configuration, the
git commit and package versions, the evaluation log beside the baseline, the best and the final
model (``python -m baselines.evaluate --policy RUN_FOLDER`` evaluates the best one), checkpoints
and TensorBoard logs: :mod:`train.run_folder` lists its files. Every file is written whole, so an
interruption leaves only complete files behind; Ctrl-C writes a checkpoint before exiting, and
``--resume`` continues from the last checkpoint.
"""

from __future__ import annotations

import math
import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from baselines.saved_model import save_model
from robotino_gym.scripting import (
    build_parser,
    parse_dataclass,
    run_metadata,
    script_description,
    usage_errors,
    write_json,
)
from train.callbacks import (
    AtomicCheckpointCallback,
    BaselineEvalCallback,
    EpisodeMetricsCallback,
    baseline_score,
    describe,
    echo,
    evaluate,
)
from train.run_folder import (
    CHECKPOINT_DIR,
    CHECKPOINT_PREFIX,
    FINAL_MODEL,
    META_FILE,
    STATS_FILE,
    Checkpoint,
    RunConfig,
    latest_checkpoint,
    new_run_folder,
    resolved_disturbances,
    resume_history,
    save_checkpoint,
)
from train.vec_env import make_vec
from train.zoo import ALGOS, algo_kwargs

__all__ = [
    "Args",
    "Resumed",
    "RunConfig",
    "Session",
    "latest_checkpoint",
    "main",
    "parse_args",
    "prepare",
    "run_session",
    "train",
]

#: Track sources of train.compare; as --eval-tasks they would pick the model on the comparison.
COMPARISON_TASKS = ("examples", "thesis")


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
    """Total environment steps (default: the config's n_timesteps); training stops at the end
    of the rollout that reaches them, and says so when that is more."""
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
    """Training envs: native (robotino_gym's batch env, all robots stepped by one compiled
    call: several times faster), DummyVecEnv (single envs in process) or SubprocVecEnv (one
    process each)."""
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


def parse_args(argv: Sequence[str] | None = None) -> Args:
    parser = build_parser(Args, "python -m train.train", script_description(__doc__))
    return parse_dataclass(Args, argv, parser)


def _progress_bar(setting: str) -> bool:
    if setting == "on":
        return True
    if setting == "off":
        return False
    return sys.stdout.isatty()


def rollout_steps(model: BaseAlgorithm) -> int:
    """Environment steps between two checks of the budget: an on-policy rollout (``n_steps``
    per env), else one step of every env."""
    per_env = model.n_steps if isinstance(model, OnPolicyAlgorithm) else 1
    return int(per_env * model.n_envs)


def _rollout_text(model: BaseAlgorithm) -> str:
    if isinstance(model, OnPolicyAlgorithm):
        return f"n_steps {model.n_steps} x {model.n_envs} envs"
    return f"one step of each of {model.n_envs} envs"


def rounded_budget(model: BaseAlgorithm, total: int) -> int:
    """The steps ``model.learn`` runs to for a budget of ``total``: SB3 stops at the end of the
    rollout that reaches it."""
    done = model.num_timesteps
    if total <= done:
        return done
    step = rollout_steps(model)
    return done + math.ceil((total - done) / step) * step


def _n_actions(env: VecEnv) -> int:
    shape = env.action_space.shape
    if shape is None:
        raise ValueError(f"env must have a Box action space, got {env.action_space}")
    return int(np.prod(shape))


def _build_model(
    cfg: RunConfig, env: VecEnv, run_dir: Path, args: Args, checkpoint: Checkpoint | None
) -> BaseAlgorithm:
    algo = ALGOS[cfg.algo]
    policy, kwargs, _ = algo_kwargs(cfg.hyperparams, _n_actions(env))
    common: dict[str, Any] = {
        "tensorboard_log": str(run_dir / "tb"),
        "verbose": args.verbose,
        "device": args.device,
    }
    if checkpoint is None:
        return algo(policy, env, seed=cfg.seed, **common, **kwargs)
    model = algo.load(checkpoint.model, env=env, **common)
    if isinstance(model, OffPolicyAlgorithm) and checkpoint.replay_buffer is not None:
        model.load_replay_buffer(checkpoint.replay_buffer)
    return model


class Resumed(NamedTuple):
    """Where a resumed session continues: the run's folder and its last complete checkpoint."""

    run_dir: Path
    checkpoint: Checkpoint


@dataclass(frozen=True)
class Session:
    """One training session, its arguments checked (:func:`prepare`)."""

    args: Args
    """The session's arguments (resumed: the run's own, with this session's SESSION_ARGS)."""
    cfg: RunConfig
    resumed: Resumed | None = None
    """The run folder and checkpoint a resumed session continues from (``None``: a new run,
    whose folder the session creates)."""


def prepare(args: Args) -> Session:
    """Check ``args`` and what they name (env, config file, hyperparameters, env settings,
    evaluation tracks, the run folder to resume) before anything is built or written.

    Raises
    ------
    ValueError
        Naming the argument at fault.
    """
    for name in ("eval_episodes", "torch_threads"):
        if getattr(args, name) < 1:
            raise ValueError(f"{name} must be >= 1, got {getattr(args, name)}")
    if args.task_pool is not None and (args.vec_env != "native" or args.task_pool < 0):
        raise ValueError(
            f"task_pool must be an int >= 0 and needs vec_env='native', got "
            f"task_pool={args.task_pool!r} with vec_env={args.vec_env!r}"
        )
    if not args.resume:
        return Session(args, RunConfig.from_args(args))
    run_dir = Path(args.resume)
    try:
        cfg = RunConfig.load(run_dir)
    except ValueError as exc:
        raise ValueError(f"resume: {exc}") from None
    session = {k: getattr(args, k) for k in SESSION_ARGS}
    run_args = Args(**{**cfg.args, **session})
    checkpoint = latest_checkpoint(run_dir, cfg)
    if checkpoint is None:
        raise ValueError(
            f"resume: run folder {str(run_dir)!r} has no complete checkpoint to resume"
        )
    return Session(run_args, cfg, Resumed(run_dir, checkpoint))


def train(args: Args, callbacks: Sequence[BaseCallback] = ()) -> Path:
    """Train (or, with ``args.resume``, continue) a run; returns the run folder.

    ``callbacks`` are appended to the script's own (e.g. to stop early or to observe training).
    Bad arguments raise ``ValueError`` (:func:`prepare`) before anything is written.
    """
    return run_session(prepare(args), callbacks)


def run_session(session: Session, callbacks: Sequence[BaseCallback] = ()) -> Path:
    """Run a session :func:`prepare` made; returns the run folder (see :func:`train`)."""
    args, cfg = session.args, session.cfg
    torch.set_num_threads(args.torch_threads)
    checkpoint: Checkpoint | None = None
    if session.resumed is not None:
        run_dir, checkpoint = session.resumed
        if checkpoint.steps >= cfg.total_timesteps:
            echo(f"{run_dir}: already trained {checkpoint.steps} of {cfg.total_timesteps} steps")
            return run_dir
        echo(f"resuming {run_dir} at {checkpoint.steps} of {cfg.total_timesteps} steps")
    else:
        if args.eval_tasks in COMPARISON_TASKS:
            echo(
                f"warning: --eval-tasks {args.eval_tasks} are comparison tracks (train.compare); "
                "the best model is then selected on tracks it is compared on"
            )
        run_dir = new_run_folder(cfg, args.run_dir)
        cfg.save(run_dir)
        write_json(
            run_dir / META_FILE,
            run_metadata(disturbances=resolved_disturbances(cfg.env_kwargs)),
        )
        echo(f"run folder: {run_dir}")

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
    _, _, normalize = algo_kwargs(cfg.hyperparams, _n_actions(env))
    if normalize is not None:
        if checkpoint is not None:
            env = VecNormalize.load(str(checkpoint.vecnormalize), env)
        else:
            env = VecNormalize(env, **normalize)
    model = _build_model(cfg, env, run_dir, args, checkpoint)
    budget = rounded_budget(model, cfg.total_timesteps)
    if budget > cfg.total_timesteps:
        echo(
            f"timesteps: {cfg.total_timesteps} is not a whole number of rollouts "
            f"({rollout_steps(model)} steps: {_rollout_text(model)}); training runs to {budget}"
        )

    own: list[BaseCallback] = [EpisodeMetricsCallback()]
    eval_env = None
    if args.eval_freq > 0:
        episodes, seed = args.eval_episodes, args.eval_seed

        def score(policy: Any) -> dict[str, Any]:
            return evaluate(policy, cfg.env_id, cfg.eval_env_kwargs, episodes, seed)

        baseline = baseline_score(cfg, run_dir, episodes, seed)
        echo(f"baseline on the evaluation tracks: {describe(baseline)}")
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
                cfg.env_id,
                history=resume_history(run_dir, checkpoint.steps) if checkpoint else (),
            )
        )

    # after the evaluation: a checkpoint at a step the evaluation shares is saved once that
    # evaluation is logged, so a run resumed from it never lacks the evaluation at its step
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
        echo(f"interrupted: checkpoint at {saved.steps} steps; continue with --resume {run_dir}")
        raise
    finally:
        wall = time.perf_counter() - start_time
        steps = model.num_timesteps - start_steps
        write_json(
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
    save_model(model, run_dir / FINAL_MODEL, cfg.env_kwargs, cfg.env_id)
    echo(
        f"done: {model.num_timesteps} steps in {wall:.0f} s ({steps / max(wall, 1e-9):.0f} steps/s)"
    )
    return run_dir


def main(argv: Sequence[str] | None = None) -> Path:
    """Train as the command line ``argv`` says; a bad argument ends it with one ``error:`` line
    (exit status 2) before anything is written."""
    args = parse_args(argv)
    with usage_errors():
        session = prepare(args)
    return run_session(session)


if __name__ == "__main__":
    main()
