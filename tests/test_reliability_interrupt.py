"""Interrupted work and determinism across processes.

* ``python -m baselines.evaluate`` killed with SIGKILL after its first episodes: every line of
  ``episodes.jsonl`` written so far is complete, ``--resume`` runs only the missing episodes, and
  the final JSON has the numbers of an uninterrupted run.
* The same evaluation command with the same seed in two processes writes the same results JSON
  and episode records, byte for byte once the timing and commit fields are removed (realistic
  disturbances on the motor plant: every random draw of the episodes is in there).
* ``python -m train.train`` killed with SIGKILL after a checkpoint: ``--resume`` continues from
  it with the right timestep counter, VecNormalize statistics and learning-rate schedule.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
#: The thesis tracks, 3 episodes each, motor plant with every realistic disturbance.
EVALUATION = ["--tracks", "thesis", "--episodes", "3", "--no-plots", "--no-progress",
              "--disturbances", "realistic", "--plant", "motor", "--seed", "0"]  # fmt: skip
EPISODES = 9
#: Fields that differ between runs of one command: wall-clock times, the commit, --resume.
VOLATILE = ("elapsed_s", "wall_time_s", "git_commit", "resume")
TIMEOUT = 180.0  # [s] for any one subprocess


def stable(value: Any) -> Any:
    """``value`` without the :data:`VOLATILE` keys, at any depth."""
    if isinstance(value, dict):
        return {k: stable(v) for k, v in value.items() if k not in VOLATILE}
    if isinstance(value, list):
        return [stable(v) for v in value]
    return value


def canonical(path: Path) -> str:
    """The JSON file as text without its volatile fields (keys in file order, no spaces)."""
    return json.dumps(stable(json.loads(path.read_text())), separators=(",", ":"))


def evaluate(out: Path, *extra: str) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "baselines.evaluate", *EVALUATION, "--out", str(out), *extra]
    return subprocess.run(
        command, cwd=REPO, capture_output=True, text=True, check=True, timeout=TIMEOUT
    )


def complete_lines(path: Path) -> tuple[list[str], str]:
    """Lines of a JSON-lines file that end with a newline, and the unterminated rest."""
    text = path.read_text(encoding="utf-8") if path.is_file() else ""
    *lines, rest = text.split("\n")
    return lines, rest


def kill_when(process: subprocess.Popen, ready, timeout: float = TIMEOUT) -> None:
    """SIGKILL ``process`` as soon as ``ready()`` is true; fail if it ends by itself first."""
    deadline = time.monotonic() + timeout
    while not ready():
        assert process.poll() is None, "the run ended before it could be interrupted"
        assert time.monotonic() < deadline, "the run did not reach the point to interrupt it"
        time.sleep(0.005)
    os.kill(process.pid, signal.SIGKILL)
    assert process.wait(timeout=30) == -signal.SIGKILL


# ------------------------------------------------------------------------------ evaluation
@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder for the runs; each is made in ``runs/out`` (so --out is the same for all) and
    then moved aside under its own name."""
    return tmp_path_factory.mktemp("evaluation")


@pytest.fixture(scope="module")
def clean(runs: Path) -> Path:
    out = runs / "out"
    evaluate(out)
    return out.rename(runs / "clean")


def test_evaluation_is_byte_identical_across_processes(runs: Path, clean: Path) -> None:
    out = runs / "out"
    evaluate(out)
    again = out.rename(runs / "again")
    first, second = canonical(clean / "results.json"), canonical(again / "results.json")
    assert hashlib.sha256(first.encode()).hexdigest() == hashlib.sha256(second.encode()).hexdigest()
    records = [
        [stable(json.loads(line)) for line in complete_lines(run / "episodes.jsonl")[0]]
        for run in (clean, again)
    ]
    assert len(records[0]) == EPISODES and records[0] == records[1]
    # the disturbances are really drawn per episode: the episodes of one track differ
    slalom = [r["mse_path_mm2"] for r in records[0] if r["track"] == "thesis_1_slalom"]
    assert len(set(slalom)) == 3


def test_killed_evaluation_keeps_its_records_and_resumes(runs: Path, clean: Path) -> None:
    out = runs / "out"
    records_path = out / "episodes.jsonl"
    command = [sys.executable, "-m", "baselines.evaluate", *EVALUATION, "--out", str(out)]
    process = subprocess.Popen(
        command, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    kill_when(process, lambda: len(complete_lines(records_path)[0]) >= 1)
    assert not (out / "results.json").exists()  # killed before the summary

    lines, rest = complete_lines(records_path)
    done = len(lines)
    assert 1 <= done < EPISODES
    if rest:  # killed in the middle of a line: only the last can be torn
        with pytest.raises(json.JSONDecodeError):
            json.loads(rest)
    reference = [json.loads(x) for x in complete_lines(clean / "episodes.jsonl")[0]]
    for line, expected in zip(lines, reference, strict=False):
        record = json.loads(line)  # every complete line parses ...
        assert list(record) == list(expected)  # ... has every field ...
        assert stable(record) == stable(expected)  # ... and the clean run's numbers
    before = records_path.read_bytes()

    result = evaluate(out, "--resume")
    assert f"resume: {done} of {EPISODES} episodes already recorded" in result.stderr
    after = records_path.read_bytes()
    assert after.startswith(before)  # appended only; what was there is untouched
    torn = rest
    lines, rest = complete_lines(records_path)
    assert rest == ""
    records = [json.loads(x) for x in lines if not (torn and x == torn)]
    keys = [(r["track"], r["episode"]) for r in records]
    assert len(records) == EPISODES and len(set(keys)) == EPISODES  # nothing ran twice
    assert [stable(r) for r in records] == [stable(r) for r in reference]
    assert canonical(out / "results.json") == canonical(clean / "results.json")
    summary = json.loads((out / "results.json").read_text())
    assert summary["args"]["resume"] is True and summary["episodes"] == EPISODES
    out.rename(runs / "resumed")


# ------------------------------------------------------------------------------ training
PPO_TINY = {
    "n_envs": 2,
    "n_timesteps": 6144,
    "policy": "MlpPolicy",
    "normalize": "dict(norm_obs=True, norm_reward=True)",
    "env_kwargs": {"action": "residual"},
    "n_steps": 128,
    "batch_size": 128,
    "n_epochs": 1,
    "learning_rate": "lin_3e-4",
    "policy_kwargs": "dict(net_arch=[16, 16], log_std_init=-2.0, activation_fn=nn.Tanh)",
}
EVAL_TRACK = {"tracks": [{"name": "short_bend", "waypoints": [[0.6, 1.12], [1.2, 1.05],
              [1.8, 1.2]], "v_max": 0.5, "a_max": 0.35}]}  # fmt: skip
TOTAL, CHECKPOINT_FREQ, EVAL_FREQ, LR0 = 6144, 2048, 512, 3e-4


def eval_steps(run: Path) -> list[int]:
    lines, _ = complete_lines(run / "evaluations.jsonl")
    return [json.loads(x)["timesteps"] for x in lines]


@pytest.fixture(scope="module")
def killed_training(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A PPO run killed after its first checkpoint and one evaluation past it, then resumed."""
    stable_baselines3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.callbacks import BaseCallback

    from train import train as tt

    root = tmp_path_factory.mktemp("training")
    config, track = root / "ppo.yml", root / "track.json"
    config.write_text(yaml.safe_dump({"robotino_gym/SplineTracking-v1": PPO_TINY}))
    track.write_text(json.dumps(EVAL_TRACK))
    command = [
        sys.executable, "-m", "train.train", "--algo", "ppo", "--config", str(config),
        "--timesteps", str(TOTAL), "--checkpoint-freq", str(CHECKPOINT_FREQ),
        "--eval-freq", str(EVAL_FREQ), "--eval-tasks", str(track), "--run-dir", str(root / "runs"),
        "--progress-bar", "off", "--seed", "0",
    ]  # fmt: skip
    process = subprocess.Popen(
        command, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )

    def past_checkpoint() -> bool:
        folders = list((root / "runs").glob("*/checkpoints/rl_model_*_steps.zip"))
        return bool(folders) and any(s > CHECKPOINT_FREQ for s in eval_steps(folders[0].parents[1]))

    kill_when(process, past_checkpoint)
    (run,) = (root / "runs").iterdir()
    cfg = tt.RunConfig.load(run)
    checkpoint = tt.latest_checkpoint(run, cfg)
    killed_evals = eval_steps(run)
    with open(checkpoint.vecnormalize, "rb") as f:
        saved_norm = pickle.load(f)
    saved_model = stable_baselines3.PPO.load(checkpoint.model, device="cpu")
    saved_params = {k: v.clone() for k, v in saved_model.policy.state_dict().items()}

    class Recorder(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.rollouts: list[tuple[int, float]] = []

        def _on_training_start(self) -> None:
            self.start = self.model.num_timesteps
            self.total = self.model._total_timesteps
            norm = self.model.get_vec_normalize_env()
            self.obs_count, self.obs_mean = norm.obs_rms.count, norm.obs_rms.mean.copy()
            self.ret_count = norm.ret_rms.count
            self.params = {k: v.clone() for k, v in self.model.policy.state_dict().items()}

        def _on_rollout_start(self) -> None:
            lr = self.model.policy.optimizer.param_groups[0]["lr"]
            self.rollouts.append((self.model.num_timesteps, lr))

        def _on_step(self) -> bool:
            return True

    recorder = Recorder()
    tt.train(tt.Args(resume=str(run), progress_bar="off"), callbacks=[recorder])
    with open(run / "final" / "vecnormalize.pkl", "rb") as f:
        final_norm = pickle.load(f)
    return {
        "run": run,
        "n_envs": cfg.n_envs,
        "checkpoint": checkpoint,
        "killed_evals": killed_evals,
        "saved_norm": saved_norm,
        "saved_params": saved_params,
        "recorder": recorder,
        "final_model": stable_baselines3.PPO.load(run / "final" / "model.zip", device="cpu"),
        "final_norm": final_norm,
    }


def test_killed_training_resumes_from_its_last_checkpoint(killed_training) -> None:
    k, rec = killed_training, killed_training["recorder"]
    assert k["checkpoint"].steps == CHECKPOINT_FREQ  # the first; the kill came before the next
    assert (rec.start, rec.total) == (CHECKPOINT_FREQ, TOTAL)
    for name, value in k["saved_params"].items():  # the weights of the checkpoint
        assert np.array_equal(rec.params[name].numpy(), value.numpy()), name
    model = k["final_model"]
    assert (model.num_timesteps, model._total_timesteps) == (TOTAL, TOTAL)


def test_killed_training_keeps_its_normalisation_statistics(killed_training) -> None:
    k, rec = killed_training, killed_training["recorder"]
    saved, n = k["saved_norm"], k["n_envs"]
    # the resumed session starts from the checkpoint's statistics (its first reset adds n
    # observations), not from fresh ones (a count of about n)
    assert rec.obs_count == pytest.approx(saved.obs_rms.count + n, abs=1e-9)
    assert rec.ret_count == saved.ret_rms.count  # returns: updated by steps only
    spread = np.sqrt(saved.obs_rms.var) + 1e-6
    assert np.all(np.abs(rec.obs_mean - saved.obs_rms.mean) <= 0.05 * spread)
    # ... and counts on: one observation per environment step until the end
    final = k["final_norm"].obs_rms.count
    assert final == pytest.approx(saved.obs_rms.count + n + (TOTAL - CHECKPOINT_FREQ), abs=1e-9)


def test_killed_training_continues_the_learning_rate_schedule(killed_training) -> None:
    rollouts = killed_training["recorder"].rollouts
    per_rollout = PPO_TINY["n_steps"] * PPO_TINY["n_envs"]
    steps, lr = rollouts[1]  # after the resumed session's first update
    assert steps == CHECKPOINT_FREQ + per_rollout
    assert lr == pytest.approx(LR0 * (1.0 - steps / TOTAL), rel=1e-9)  # as if never killed
    steps, lr = rollouts[-1]
    assert lr == pytest.approx(LR0 * (1.0 - steps / TOTAL), rel=1e-9)


def test_killed_training_logs_each_evaluation_once(killed_training) -> None:
    # the killed session had evaluated past its last checkpoint; the resumed one redoes those
    # steps, and the log keeps each evaluation once
    assert killed_training["killed_evals"][-1] > CHECKPOINT_FREQ
    steps = eval_steps(killed_training["run"])
    assert steps == list(range(EVAL_FREQ, TOTAL + 1, EVAL_FREQ)), steps


def test_killed_training_leaves_no_partial_checkpoint(killed_training) -> None:
    run = killed_training["run"]
    names = sorted(p.name for p in (run / "checkpoints").iterdir())
    complete = [n for n in names if not n.startswith(".")]
    steps = sorted({int(n.split("_")[-2]) for n in complete})
    assert steps == list(range(CHECKPOINT_FREQ, TOTAL + 1, CHECKPOINT_FREQ))
    for s in steps:  # each checkpoint is a whole set of files
        assert (
            f"rl_model_{s}_steps.zip" in names and f"rl_model_vecnormalize_{s}_steps.pkl" in names
        )
