"""train.train: configuration parsing, tiny-budget runs of PPO, SAC and TD3, and resuming."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.utils import LinearSchedule

from baselines.saved_model import NormalizedPolicy, load_policy, trained_env_id
from robotino_gym.scripting import build_parser, canonical_env_id, field_docs
from train import callbacks, run_folder, zoo
from train import train as tt

#: Tiny hyperparameters per algorithm (zoo layout), 2 workers, 16-unit networks.
TINY = {
    "ppo": {
        "n_steps": 250,
        "batch_size": 100,
        "n_epochs": 2,
        "learning_rate": "lin_3e-4",
        "normalize": "dict(norm_obs=True, norm_reward=True)",
        "policy_kwargs": "dict(net_arch=[16, 16], log_std_init=-2.0, activation_fn=nn.Tanh)",
    },
    "sac": {
        "buffer_size": 5000,
        "learning_starts": 200,
        "batch_size": 64,
        "train_freq": 4,
        "gradient_steps": 2,
        "learning_rate": "lin_7.3e-4",
        "normalize": "dict(norm_obs=True, norm_reward=False)",
        "policy_kwargs": "dict(net_arch=[16, 16])",
    },
    "td3": {
        "buffer_size": 5000,
        "learning_starts": 200,
        "batch_size": 64,
        "train_freq": 4,
        "gradient_steps": 2,
        "noise_type": "normal",
        "noise_std": 0.1,
        "normalize": True,
        "policy_kwargs": "dict(net_arch=[16, 16])",
    },
}
ENV_ID = "robotino_gym/SplineTracking-v0"


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory, short_track_file: Path) -> dict[str, Path]:
    """A one-track evaluation file and a tiny config per algorithm."""
    root = tmp_path_factory.mktemp("train_files")
    track = short_track_file
    out = {"track": track}
    for algo, hp in TINY.items():
        entry = {
            "n_envs": 2,
            "n_timesteps": 2000,
            "policy": "MlpPolicy",
            "env_kwargs": {"action": "residual"},
            **hp,
        }
        path = root / f"{algo}.yml"
        path.write_text(yaml.safe_dump({ENV_ID: entry, ENV_ID.replace("-v0", "-v1"): entry}))
        out[algo] = path
    return out


def _args(files: dict[str, Path], algo: str, run_dir: Path, **changes) -> tt.Args:
    base = {
        "algo": algo,
        "env": "SplineTracking-v0",
        "config": str(files[algo]),
        "run_dir": str(run_dir),
        "eval_freq": 1000,
        "eval_episodes": 1,
        "eval_tasks": str(files["track"]),
        "checkpoint_freq": 1000,
        "progress_bar": "off",
    }
    return tt.Args(**(base | changes))


class StopAt(BaseCallback):
    """Raise ``error`` once ``steps`` environment steps are done (KeyboardInterrupt: as Ctrl-C
    would; anything else: a crash, with no chance to save)."""

    def __init__(self, steps: int, error: type[BaseException] = KeyboardInterrupt) -> None:
        super().__init__()
        self.steps = steps
        self.error = error

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.steps:
            raise self.error
        return True


class Recorder(BaseCallback):
    """Timestep counter and learning rate as the resumed session sees them."""

    def __init__(self) -> None:
        super().__init__()
        self.start: int | None = None
        self.total: int | None = None
        self.buffer_size: int | None = None
        self.rollouts: list[tuple[int, float]] = []

    def _on_training_start(self) -> None:
        self.start = self.model.num_timesteps
        self.total = self.model._total_timesteps
        if getattr(self.model, "replay_buffer", None) is not None:
            rb = self.model.replay_buffer
            self.buffer_size = rb.size() * rb.n_envs

    def _on_rollout_start(self) -> None:
        optimizer = getattr(self.model.policy, "optimizer", None)  # PPO's (SAC: actor, critic)
        if optimizer is not None:
            self.rollouts.append((self.model.num_timesteps, optimizer.param_groups[0]["lr"]))

    def _on_step(self) -> bool:
        return True


# ---------------------------------------------------------------------------- configuration
def test_help_documents_every_option() -> None:
    text = build_parser(tt.Args, "python -m train.train").format_help()
    for name in (
        "algo", "env", "env-kwargs", "timesteps", "n-envs", "seed", "config", "run-dir",
        "resume", "eval-freq", "eval-episodes", "checkpoint-freq", "hyperparams",
    ):  # fmt: skip
        assert f"--{name}" in text
    docs = field_docs(tt.Args)
    assert set(docs) == {f for f in tt.Args.__dataclass_fields__}
    assert all(docs.values())


def test_parse_args_json_and_defaults() -> None:
    args = tt.parse_args(["--algo", "sac", "--env-kwargs", '{"action": "twist"}', "--seed", "3"])
    assert (args.algo, args.env_kwargs, args.seed, args.timesteps) == (
        "sac",
        {"action": "twist"},
        3,
        None,
    )
    with pytest.raises(SystemExit):
        tt.parse_args(["--env-kwargs", "[1, 2]"])
    with pytest.raises(SystemExit):
        tt.parse_args(["--algo", "dqn"])


def test_env_id_prefix_is_optional() -> None:
    assert canonical_env_id("PathFollowing-v0") == "robotino_gym/PathFollowing-v0"
    assert canonical_env_id(ENV_ID) == ENV_ID
    with pytest.raises(ValueError, match="env must be one of"):
        canonical_env_id("CartPole-v1")


def test_zoo_strings_are_parsed_without_eval() -> None:
    import torch

    kw = zoo.parse_python_literal(
        "dict(log_std_init=-2.0, net_arch=dict(pi=[64, 64], vf=[32]), activation_fn=nn.Tanh)",
        "policy_kwargs",
    )
    assert kw == {
        "log_std_init": -2.0,
        "net_arch": {"pi": [64, 64], "vf": [32]},
        "activation_fn": torch.nn.Tanh,
    }
    with pytest.raises(ValueError, match="policy_kwargs: unsupported expression"):
        zoo.parse_python_literal("__import__('os').getcwd()", "policy_kwargs")


def test_algo_kwargs_follow_rl_zoo() -> None:
    policy, kw, normalize = zoo.algo_kwargs(
        {
            "policy": "MlpPolicy",
            "normalize": True,
            "gamma": 0.98,
            "learning_rate": "lin_1e-3",
            "clip_range": 0.2,
            "train_freq": [1, "episode"],
            "noise_type": "normal",
            "noise_std": 0.3,
        },
        n_actions=3,
    )
    assert policy == "MlpPolicy"
    assert normalize == {"gamma": 0.98}  # the return normalisation uses the algorithm's gamma
    assert isinstance(kw["learning_rate"], LinearSchedule)
    assert kw["learning_rate"](1.0) == pytest.approx(1e-3)
    assert kw["learning_rate"](0.25) == pytest.approx(2.5e-4)
    assert kw["clip_range"] == 0.2 and kw["train_freq"] == (1, "episode")
    assert isinstance(kw["action_noise"], NormalActionNoise)
    assert "noise_std" not in kw and "normalize" not in kw
    with pytest.raises(ValueError, match="frame_stack"):
        zoo.algo_kwargs({"frame_stack": 4}, 3)
    with pytest.raises(ValueError, match="learning_rate"):
        zoo.algo_kwargs({"learning_rate": "exp_1e-3"}, 3)


def test_shipped_configs_cover_both_envs_in_zoo_layout() -> None:
    for algo in zoo.ALGOS:
        table = yaml.safe_load((zoo.CONFIG_DIR / f"{algo}.yml").read_text())
        for env_id in ("robotino_gym/SplineTracking-v0", "robotino_gym/PathFollowing-v0"):
            entry = dict(table[env_id])
            assert entry["env_kwargs"]["action"] == "residual"
            assert {"n_envs", "n_timesteps", "policy", "normalize", "policy_kwargs"} <= set(entry)
            for key in ("n_envs", "n_timesteps", "env_kwargs"):
                entry.pop(key)
            zoo.algo_kwargs(entry, 3)  # every entry is understood
    ppo = yaml.safe_load((zoo.CONFIG_DIR / "ppo.yml").read_text())
    for env_id in ("robotino_gym/SplineTracking-v1", "robotino_gym/PathFollowing-v1"):
        entry = dict(ppo[env_id])
        assert entry["env_kwargs"]["action"] == "twist"  # plain agents on the bounded reward
        assert "norm_obs=False" in entry["normalize"]
        for key in ("n_envs", "n_timesteps", "env_kwargs"):
            entry.pop(key)
        zoo.algo_kwargs(entry, 3)


# ---------------------------------------------------------------------------- tiny runs
def test_tiny_run_without_observation_statistics_on_a_task_pool(
    files: dict[str, Path], tmp_path: Path
) -> None:
    """norm_obs=False (the v1 configs): evaluation and the saved models work without the
    observation statistics VecNormalize then does not keep; the log carries wall times."""
    hp = {"normalize": "dict(norm_obs=False, norm_reward=True)"}
    args = _args(files, "ppo", tmp_path, env="SplineTracking-v1", hyperparams=hp)
    args = dataclasses.replace(args, vec_env="native", task_pool=4, env_kwargs={"action": "twist"})
    run = tt.train(args)
    lines = [json.loads(x) for x in (run / "evaluations.jsonl").read_text().splitlines()]
    assert [x["timesteps"] for x in lines] == [1000, 2000]
    assert 0.0 < lines[0]["time_s"] < lines[1]["time_s"]
    env = gym.make("robotino_gym/SplineTracking-v1", tasks=str(files["track"]), action="twist")
    policy = load_policy(str(run / "best" / "model.zip"), env, "ppo")
    obs, _ = env.reset(seed=0)
    assert policy.predict(obs, deterministic=True)[0].shape == (3,)
    with pytest.raises(ValueError, match="task_pool"):
        tt.train(_args(files, "ppo", tmp_path, vec_env="dummy", task_pool=4))


@pytest.mark.parametrize(
    ("algo", "vec_env"), [("ppo", "native"), ("sac", "dummy"), ("td3", "native")]
)
def test_tiny_run_writes_a_complete_run_folder(
    files: dict[str, Path], tmp_path: Path, algo: str, vec_env: str
) -> None:
    bar = "on" if algo == "ppo" else "off"
    run = tt.train(_args(files, algo, tmp_path, progress_bar=bar, vec_env=vec_env))

    assert [p.name for p in tmp_path.iterdir()] == [run.name]
    assert re.fullmatch(rf"SplineTracking-v0__{algo}__0__\d+", run.name)
    cfg = tt.RunConfig.load(run)
    assert (cfg.algo, cfg.env_id, cfg.total_timesteps, cfg.n_envs) == (algo, ENV_ID, 2000, 2)
    assert cfg.env_kwargs == {"action": "residual"}
    assert cfg.eval_env_kwargs == {"action": "residual", "tasks": str(files["track"])}
    meta = json.loads((run / "meta.json").read_text())
    assert re.fullmatch(r"[0-9a-f]{40}", meta["git"]["commit"])
    assert isinstance(meta["git"]["dirty"], bool)
    for name in ("python", "numpy", "gymnasium", "stable_baselines3", "torch", "robotino_gym"):
        assert meta["versions"][name]

    ckpt = run / "checkpoints"
    for steps in (1000, 2000):
        assert (ckpt / f"rl_model_{steps}_steps.zip").is_file()
        assert (ckpt / f"rl_model_vecnormalize_{steps}_steps.pkl").is_file()
        assert (ckpt / f"rl_model_replay_buffer_{steps}_steps.pkl").is_file() == (algo != "ppo")
    assert not list(run.rglob("*.tmp*"))
    for sub in ("best", "final"):
        assert (run / sub / "model.zip").is_file() and (run / sub / "vecnormalize.pkl").is_file()
        settings = json.loads((run / sub / "env_kwargs.json").read_text())
        assert settings == cfg.env_kwargs and settings["action"] == "residual"
    # the env id beside the best and the final model, so that it is known without the run
    # folder around them; a checkpoint's is the run's own (config.yml)
    checkpoint = run / "checkpoints" / "rl_model_1000_steps.zip"
    assert trained_env_id(checkpoint) == ENV_ID and not checkpoint.with_name("env_id.json").exists()
    (run / "config.yml").rename(run / "config.yml.away")
    for model in ("best/model.zip", "final/model.zip"):
        recorded = json.loads((run / model).with_name("env_id.json").read_text())
        assert recorded == {"env_id": ENV_ID} and trained_env_id(run / model) == ENV_ID
    (run / "config.yml.away").rename(run / "config.yml")
    assert list((run / "tb").rglob("events.out.tfevents.*"))
    monitors = {"native": ["native_0.monitor.csv"], "dummy": ["0.monitor.csv", "1.monitor.csv"]}
    assert sorted(p.name for p in (run / "monitor").iterdir()) == monitors[vec_env]
    stats = json.loads((run / "train_stats.json").read_text())
    assert stats["timesteps"] == 2000 and stats["steps_per_s"] > 0

    lines = [json.loads(x) for x in (run / "evaluations.jsonl").read_text().splitlines()]
    assert [x["timesteps"] for x in lines] == [1000, 2000]
    baseline = json.loads((run / "baseline_eval.json").read_text())
    assert baseline["success"] == 1.0 and baseline["episodes"] == 1
    assert all(x["baseline"] == baseline for x in lines)
    npz = np.load(run / "evaluations.npz")
    assert list(npz["timesteps"]) == [1000, 2000]

    # the saved best model, with its statistics, reproduces the score it was kept for
    env = gym.make(ENV_ID, **cfg.eval_env_kwargs)
    policy = load_policy(str(run / "best" / "model.zip"), env, algo)
    assert isinstance(policy, NormalizedPolicy)
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs, deterministic=True)
    assert action.shape == (3,) and np.all(np.abs(action) <= 1.0)
    best = max(lines, key=lambda x: x["agent"]["selection_score"])["agent"]
    again = callbacks.evaluate(policy, ENV_ID, cfg.eval_env_kwargs, 1, cfg.args["eval_seed"])
    for key in callbacks.EVAL_METRICS:
        assert again[key] == pytest.approx(best[key], rel=1e-6, abs=1e-9)
    final = zoo.ALGOS[algo].load(run / "final" / "model.zip")
    assert final.num_timesteps == 2000


def test_resume_continues_the_step_counter_and_the_schedule(
    files: dict[str, Path], tmp_path: Path
) -> None:
    args = _args(files, "ppo", tmp_path, timesteps=3000)
    with pytest.raises(KeyboardInterrupt):
        tt.train(args, callbacks=[StopAt(1500)])
    run = next(tmp_path.iterdir())
    assert not (run / "final" / "model.zip").exists()
    assert tt.latest_checkpoint(run, tt.RunConfig.load(run)).steps == 1500  # written on Ctrl-C
    history = (run / "evaluations.jsonl").read_text()
    # a checkpoint whose set of files is incomplete is skipped
    shutil.copy(
        run / "checkpoints" / "rl_model_1500_steps.zip",
        run / "checkpoints" / "rl_model_9000_steps.zip",
    )

    recorder = Recorder()
    assert tt.train(tt.Args(resume=str(run), progress_bar="off"), callbacks=[recorder]) == run
    assert (recorder.start, recorder.total) == (1500, 3000)
    lr0 = 3e-4
    steps, lr = recorder.rollouts[1]  # after the first update of the resumed session
    assert steps == 2000
    assert lr == pytest.approx(lr0 * (1 - 2000 / 3000))  # as if never interrupted
    model = PPO.load(run / "final" / "model.zip")
    assert (model.num_timesteps, model._total_timesteps) == (3000, 3000)
    lines = (run / "evaluations.jsonl").read_text()
    assert lines.startswith(history)
    assert [json.loads(x)["timesteps"] for x in lines.splitlines()] == [1000, 2000, 3000]


def test_resume_after_a_crash_drops_the_lost_evaluations(
    files: dict[str, Path], tmp_path: Path
) -> None:
    args = _args(files, "ppo", tmp_path, timesteps=3000, eval_freq=500)
    with pytest.raises(RuntimeError):
        tt.train(args, callbacks=[StopAt(1600, RuntimeError)])
    run = next(tmp_path.iterdir())
    assert tt.latest_checkpoint(run, tt.RunConfig.load(run)).steps == 1000
    before = [json.loads(x) for x in (run / "evaluations.jsonl").read_text().splitlines()]
    assert [x["timesteps"] for x in before] == [500, 1000, 1500]

    tt.train(tt.Args(resume=str(run), progress_bar="off"))
    after = [json.loads(x) for x in (run / "evaluations.jsonl").read_text().splitlines()]
    assert [x["timesteps"] for x in after] == [500, 1000, 1500, 2000, 2500, 3000]
    assert after[:2] == before[:2]
    assert list(np.load(run / "evaluations.npz")["timesteps"]) == [
        500,
        1000,
        1500,
        2000,
        2500,
        3000,
    ]
    best = json.loads((run / "best" / "score.json").read_text())
    scores = [x["agent"]["selection_score"] for x in (*before, *after)]
    assert best["selection_score"] == max(scores)  # the model on disk is the best one seen


def test_resume_restores_the_replay_buffer(files: dict[str, Path], tmp_path: Path) -> None:
    args = _args(files, "sac", tmp_path, timesteps=2000, eval_freq=0)
    with pytest.raises(KeyboardInterrupt):
        tt.train(args, callbacks=[StopAt(1200)])
    run = next(tmp_path.iterdir())
    recorder = Recorder()
    tt.train(tt.Args(resume=str(run), progress_bar="off"), callbacks=[recorder])
    # SB3 stores a step's transition after the step's callbacks: the last one is not saved
    assert (recorder.start, recorder.total, recorder.buffer_size) == (1200, 2000, 1200 - 2)
    assert SAC.load(run / "final" / "model.zip").num_timesteps == 2000


def test_a_session_is_new_or_resumes_a_run_at_its_checkpoint(
    files: dict[str, Path], tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    args = _args(files, "ppo", tmp_path)
    assert tt.prepare(args).resumed is None
    cfg = tt.RunConfig.from_args(args)
    run = run_folder.new_run_folder(cfg, tmp_path)
    cfg.save(run)
    folder = run / run_folder.CHECKPOINT_DIR
    folder.mkdir()
    for name in ("rl_model_2000_steps.zip", "rl_model_vecnormalize_2000_steps.pkl"):
        (folder / name).write_bytes(b"")  # complete as far as the names go; never loaded
    session = tt.prepare(tt.Args(resume=str(run)))
    assert session.resumed == tt.Resumed(run, tt.latest_checkpoint(run, cfg))
    assert session.resumed.checkpoint.steps == cfg.total_timesteps == 2000
    # a run trained to its budget: nothing is built or written
    before = sorted(p.relative_to(run) for p in run.rglob("*"))
    assert tt.run_session(session) == run
    assert "already trained 2000 of 2000 steps" in capfd.readouterr().out
    assert sorted(p.relative_to(run) for p in run.rglob("*")) == before


def test_resume_needs_a_checkpoint(files: dict[str, Path], tmp_path: Path) -> None:
    cfg = tt.RunConfig.from_args(_args(files, "ppo", tmp_path))
    run = run_folder.new_run_folder(cfg, tmp_path)
    cfg.save(run)
    with pytest.raises(ValueError, match="no complete checkpoint"):
        tt.train(tt.Args(resume=str(run)))


def test_help_says_each_default_once_and_refuses_abbreviations(capsys) -> None:
    text = " ".join(build_parser(tt.Args, "python -m train.train").format_help().split())
    # before: "(default: the config's n_timesteps). (default: None)"
    assert "(default: None)" not in text and "n_timesteps); training stops" in text
    assert "(default: ppo)" in text and "(default: 0)" in text
    for argv in (["--timestep", "100"], ["--env-kwarg", "{}"], ["--algo", "ppo", "--se", "1"]):
        with pytest.raises(SystemExit):
            tt.parse_args(argv)
        assert "unrecognized arguments" in capsys.readouterr().err


def test_the_budget_rounds_up_to_whole_rollouts() -> None:
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env("robotino_gym/SplineTracking-v1", n_envs=2, seed=0)
    ppo = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, policy_kwargs={"net_arch": [8]})
    assert tt.rollout_steps(ppo) == 128
    assert tt.rounded_budget(ppo, 100) == 128 and tt.rounded_budget(ppo, 256) == 256
    assert tt.rounded_budget(ppo, 257) == 384
    sac = SAC("MlpPolicy", venv, buffer_size=100, policy_kwargs={"net_arch": [8]})
    assert tt.rounded_budget(sac, 101) == 102 and tt.rounded_budget(sac, 100) == 100


def test_train_says_when_the_budget_is_rounded_up(
    files: dict[str, Path], tmp_path: Path, capsys
) -> None:
    args = _args(files, "ppo", tmp_path, timesteps=600, eval_freq=0, checkpoint_freq=0)
    run = tt.train(args)  # rollouts of n_steps 250 x 2 envs
    out = capsys.readouterr().out
    assert "timesteps: 600 is not a whole number of rollouts (500 steps" in out
    assert "training runs to 1000" in out
    assert json.loads((run / "train_stats.json").read_text())["timesteps"] == 1000


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--n-envs", "-1"], "error: n_envs must be >= 1, got -1"),
        (["--n-envs", "0"], "error: n_envs must be >= 1, got 0"),  # not the config's
        (["--env", "CartPole-v1"], "error: env must be one of"),
        (["--config", "nope.yml"], "error: config: no file 'nope.yml'"),
        (["--hyperparams", '{"learnin_rate": 1}'], "error: hyperparams: ['learnin_rate'] are not"),
        (["--hyperparams", '{"seed": 1}'], "error: hyperparams: ['seed'] are set by train.train"),
        (["--env-kwargs", '{"actoin": "twist"}'], "error: env_kwargs: unknown config field"),
        (
            ["--env", "SplineTracking-v1", "--env-kwargs", '{"path_reward": "path"}'],
            "error: env_kwargs: path_reward='path' is a setting of PathFollowing",
        ),
        (["--eval-tasks", "nope.json"], "error: eval_tasks: tasks must be one of"),
        (["--resume", "nope"], "error: resume: run folder 'nope' has no config.yml"),
        (["--task-pool", "4", "--vec-env", "dummy"], "error: task_pool must be"),
    ],
)
def test_a_bad_command_line_is_one_error_line(
    argv: list[str], message: str, refused_here: Callable[..., str]
) -> None:
    command = [*argv, "--timesteps", "1000"] if "--timesteps" not in argv else argv
    assert refused_here(tt.main, command).startswith(message)  # before the run folder is made


def test_an_error_inside_training_keeps_its_traceback(
    files: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(*args: object, **kwargs: object) -> None:
        raise ValueError("a bug")

    monkeypatch.setattr(tt, "make_vec", broken)
    argv = ["--config", str(files["ppo"]), "--env", "SplineTracking-v0", "--run-dir", str(tmp_path)]
    with pytest.raises(ValueError, match="a bug"):
        tt.main([*argv, "--eval-tasks", str(files["track"]), "--progress-bar", "off"])


@pytest.mark.parametrize("name", ["train", "compare", "heldout", "card"])
def test_help_says_what_the_script_does(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    import importlib

    module = importlib.import_module(f"train.{name}")
    with pytest.raises(SystemExit) as exit_info:
        module.parse_args(["--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    description = text.split("\n\n")[1]  # after the usage lines
    assert description == module.__doc__.splitlines()[0].replace("``", "")
    assert "docstrings are the help" not in text and "``" not in text and ":mod:" not in text
    assert f"python -m train.{name} --" in text  # the usage examples, their lines unjoined
