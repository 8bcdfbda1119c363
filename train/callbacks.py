"""The callbacks of a training run: checkpoints, evaluations beside the baseline, episode metrics.

Each acts on the model's step count (:class:`StepAligned`), so a resumed session checkpoints and
evaluates at the same steps as an uninterrupted one. The evaluation runs the rollout engine
(:func:`baselines.rollout.run_episodes`) on the held-out tracks; :func:`score_records` turns its
records into the logged score and the selection score of the best model.
"""

from __future__ import annotations

import copy
import json
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from baselines.policy import CascadePolicy, robotino_base
from baselines.rollout import run_episodes
from baselines.saved_model import NormalizedPolicy, save_model
from robotino_gym.io import atomic_path
from robotino_gym.scripting import write_json
from train.run_folder import (
    BASELINE_FILE,
    BEST_MODEL,
    BEST_SCORE,
    EVAL_LOG,
    RunConfig,
    save_checkpoint,
)

#: Metrics of the evaluation log line and of TensorBoard's ``eval/`` section.
EVAL_METRICS = ("rms_path_error_mm", "max_path_error_mm", "transport_time_s", "success")


def echo(text: str) -> None:
    """A log line that does not tear the progress bar (tqdm's write when it is loaded)."""
    tqdm = sys.modules.get("tqdm")
    if tqdm is not None and hasattr(tqdm, "tqdm"):
        tqdm.tqdm.write(text)
    else:
        print(text, flush=True)


class StepAligned:
    """Mixin for callbacks acting every ``k`` calls: count calls from the model's timestep, so a
    resumed session checkpoints and evaluates at the same steps as an uninterrupted one."""

    model: BaseAlgorithm
    n_calls: int

    def _on_training_start(self) -> None:
        self.n_calls = self.model.num_timesteps // self.model.n_envs


class AtomicCheckpointCallback(StepAligned, CheckpointCallback):
    """SB3's CheckpointCallback (same file names) writing each file whole."""

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            save_checkpoint(self.model, Path(self.save_path))
        return True


def track_names(env_id: str, env_kwargs: Mapping[str, Any]) -> list[str | None]:
    """The tracks of ``env_kwargs["tasks"]`` (``[None]``: random planned LLSF tasks)."""
    env = gym.make(env_id, **env_kwargs)
    names = list(robotino_base(env).tasks.track_names)
    env.close()
    return names or [None]


def score_records(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Means of the evaluation records, the per-episode returns and the selection score.

    The selection score (higher is better) is the mean episode return when the records carry
    it (``reward``); otherwise ``1000 * success_rate - mean RMS path error [mm]``.
    """
    has_reward = all(r.get("reward") is not None for r in records)
    rewards = [float(r["reward"]) for r in records] if has_reward else []
    score: dict[str, Any] = {
        "episodes": len(records),
        "mean_reward": float(np.mean(rewards)) if has_reward else None,
        **{k: float(np.mean([float(r[k]) for r in records])) for k in EVAL_METRICS},
        "rewards": rewards,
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


class BaselineEvalCallback(StepAligned, EvalCallback):
    """EvalCallback on the held-out tracks, scored like the baseline and logged beside it.

    Each evaluation runs the agent (deterministic, through a frozen copy of the training env's
    observation statistics) on the same seeded episodes as ``baseline``, appends a line to
    ``evaluations.jsonl`` and ``evaluations.npz``, prints one line, records ``eval/*`` in
    TensorBoard and keeps the best model by selection score (see :func:`score_records`), with
    its VecNormalize statistics, the env settings ``env_kwargs`` and the env id ``env_id`` it
    trains with (:func:`~baselines.saved_model.save_model`).
    """

    def __init__(
        self,
        eval_env: VecEnv,
        score: Callable[[Any], dict[str, Any]],
        baseline: Mapping[str, Any],
        run_dir: Path,
        eval_freq: int,
        env_kwargs: Mapping[str, Any],
        env_id: str,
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
        self.env_id = env_id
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
            eval_norm = cast(VecNormalize, self.eval_env)
            if train_norm.norm_obs:  # without it, VecNormalize keeps no observation statistics
                eval_norm.obs_rms = copy.deepcopy(train_norm.obs_rms)
            eval_norm.ret_rms = copy.deepcopy(train_norm.ret_rms)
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
        with atomic_path(Path(f"{self.log_path}.npz")) as tmp:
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
            save_model(self.model, self.run_dir / BEST_MODEL, self.env_kwargs, self.env_id)
            write_json(self.run_dir / BEST_SCORE, {"timesteps": self.num_timesteps, **agent})
        echo(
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


def baseline_score(cfg: RunConfig, run_dir: Path, episodes: int, seed: int) -> dict[str, Any]:
    """The baseline's score on the evaluation episodes (computed once, kept in the run)."""
    path = run_dir / BASELINE_FILE
    if path.is_file():
        return json.loads(path.read_text())
    env = gym.make(cfg.env_id, **cfg.eval_env_kwargs)
    policy = CascadePolicy.for_env(env)
    env.close()
    score = evaluate(policy, cfg.env_id, cfg.eval_env_kwargs, episodes, seed)
    write_json(path, score)
    return score
