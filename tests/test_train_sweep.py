"""train.sweep: grids and searches of tiny train.train runs, by real worker processes, on the
embedded journal file and on a real PostgreSQL server; a worker killed mid-trial."""

from __future__ import annotations

import dataclasses
import glob
import json
import os
import pwd
import re
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import yaml

from baselines.rollout import read_records
from train import sweep as sw
from train.sweep_storage import open_storage
from train.train import Args as TrainArgs
from train.train import RunConfig

optuna = pytest.importorskip("optuna")

ENV_ID = "robotino_gym/SplineTracking-v1"
#: A PPO entry that trains 256 steps on 2 robots in a few seconds.
TINY = {
    "n_envs": 2,
    "n_timesteps": 256,
    "policy": "MlpPolicy",
    "normalize": "dict(norm_obs=False, norm_reward=True)",
    "env_kwargs": {"action": "twist"},
    "n_steps": 64,
    "batch_size": 64,
    "n_epochs": 1,
    "learning_rate": "lin_5e-4",
    "policy_kwargs": "dict(log_std_init=-1.0, net_arch=[16], activation_fn=nn.Tanh)",
}
GRID = {"action": ["twist", "residual"]}
SEEDS = [0, 1]


@pytest.fixture(scope="module")
def tiny_config(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("sweep_config") / "ppo.yml"
    path.write_text(yaml.safe_dump({ENV_ID: TINY}))
    return path


def _options(config: Path, tracks: Path, **changes: object) -> list[str]:
    """Training and sweep options of a tiny sweep (``changes``: --option value)."""
    options = {
        "config": config,
        "eval_freq": 128,
        "checkpoint_freq": 128,
        "eval_tasks": tracks,
        "heartbeat_interval": 1,
        "grace_period": 4,
        **changes,
    }
    argv = []
    for key, value in options.items():
        argv.append("--" + key.replace("_", "-"))
        if isinstance(value, (list, tuple)):
            argv += [str(v) for v in value]
        elif isinstance(value, dict):
            argv.append(json.dumps(value))
        else:
            argv.append(str(value))
    return argv


def _sweep(argv: list[str], timeout: float = 300) -> subprocess.CompletedProcess:
    env = os.environ | {"OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    return subprocess.run(
        [sys.executable, "-m", "train.sweep", *argv],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
        check=False,
    )


def _trials(storage: str, study: str, **kwargs: object) -> list[optuna.trial.FrozenTrial]:
    """The trials of ``study``, read with a connection closed again (a database's)."""
    opened = open_storage(storage, 1, 4, 3)
    try:
        return optuna.load_study(study_name=study, storage=opened).get_trials(**kwargs)
    finally:
        if isinstance(opened, optuna.storages.RDBStorage):
            opened.remove_session()
            opened.engine.dispose()


def _check_grid_sweep(run_dir: Path, storage: str, study: str, report: Path) -> None:
    """Every grid point ran exactly once as one complete run, and sweep.json says so."""
    trials = _trials(storage, study)
    expected = sw.grid_points(GRID, SEEDS)
    assert len(trials) == len(expected) == 4
    assert all(t.state == optuna.trial.TrialState.COMPLETE for t in trials)
    assert sorted(json.dumps(t.params, sort_keys=True) for t in trials) == sorted(
        json.dumps(p, sort_keys=True) for p in expected
    )
    summary = json.loads((report / "sweep.json").read_text())
    assert summary["study"] == study and summary["mode"] == "grid"
    assert summary["states"] == {"complete": 4}
    by_number = {t["number"]: t for t in summary["trials"]}
    assert sorted(by_number) == [t.number for t in trials]
    for trial in trials:
        record = by_number[trial.number]
        assert record["state"] == "complete" and record["params"] == trial.params
        assert record["seeds"] == [trial.params["seed"]]
        assert record["host"] == socket.gethostname() and record["error"] is None
        assert record["duration_s"] > 0
        # one run folder per trial, trained once to the end with the trial's settings
        runs = [p for p in (run_dir / f"trial_{trial.number:04d}").iterdir() if p.is_dir()]
        assert len(runs) == 1 and record["run_dirs"] == [str(runs[0].relative_to(run_dir))]
        cfg = RunConfig.load(runs[0])
        assert cfg.seed == trial.params["seed"]
        assert cfg.env_kwargs["action"] == trial.params["action"]
        stats = json.loads((runs[0] / "train_stats.json").read_text())
        assert stats["timesteps"] == stats["session_timesteps"] == cfg.total_timesteps == 256
        lines = read_records(runs[0] / "evaluations.jsonl")
        assert [line["timesteps"] for line in lines] == [128, 256]
        value = max(line["agent"]["selection_score"] for line in lines)
        assert record["value"] == pytest.approx(value) == pytest.approx(trial.value)
    best = max(summary["trials"], key=lambda t: t["value"])
    assert summary["best"]["number"] == best["number"]
    table = (report / "sweep.md").read_text()
    assert table.count("| complete |") == 4
    assert (report / "history.png").stat().st_size > 0


# ---------------------------------------------------------------------------- fast checks
def test_help_documents_every_option() -> None:
    parser = sw.build_parser()
    helps = {a.option_strings[0]: a.help for a in parser._actions if a.option_strings}
    own = [f.name for f in dataclasses.fields(sw.Args) if f.metadata.get("cli", True)]
    training = [f.name for f in dataclasses.fields(TrainArgs) if f.name not in sw.OWN_TRAIN_OPTIONS]
    expected = {"--" + name.replace("_", "-") for name in own + training}
    assert set(helps) - {"-h"} == expected  # the sweep sets seed, run_dir, resume itself
    assert all(helps[option] for option in expected)
    assert "--heartbeat-interval" in parser.format_help()


def test_grid_points_and_overrides() -> None:
    points = sw.grid_points({"action": ["twist", "residual"], "timesteps": [100]}, [0, 1, 2])
    assert points[:3] == [{"action": "twist", "timesteps": 100, "seed": s} for s in (0, 1, 2)]
    assert len(points) == 6 and points[3]["action"] == "residual"
    base = {
        "env": "SplineTracking-v1",
        "env_kwargs": {"disturbances": "realistic"},
        "hyperparams": {"gamma": 0.9},
    }
    out = sw.apply_overrides(
        base, {"action": "twist", "hyperparams": {"n_steps": 8}, "n_envs": 4, "seed": 3}
    )
    assert out["env_kwargs"] == {"disturbances": "realistic", "action": "twist"}
    assert out["hyperparams"] == {"gamma": 0.9, "n_steps": 8}
    assert out["n_envs"] == 4 and out["seed"] == 3
    assert base["env_kwargs"] == {"disturbances": "realistic"}  # not changed in place


def test_search_hyperparams_follow_the_config() -> None:
    cfg = RunConfig.from_args(TrainArgs(env="SplineTracking-v1"))
    hp = sw.hyperparams_of(
        {
            "learning_rate": 1e-4,
            "n_steps": 32,
            "batch_size": 8192,
            "n_envs": 16,
            "net_arch": "tiny",
            "log_std_init": -2.0,
        },
        {},
        cfg,
    )
    assert hp["learning_rate"] == "lin_0.0001"  # the config's linear schedule, another start
    assert hp["batch_size"] == 32 * 16  # at most one rollout
    assert hp["policy_kwargs"] == (
        "dict(log_std_init=-2, net_arch=dict(pi=[32, 32], vf=[32, 32]), activation_fn=nn.Tanh)"
    )
    assert RunConfig.from_args(TrainArgs(hyperparams=hp)).hyperparams["batch_size"] == 512


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--grid", '{"colour": [1]}'], "grid key 'colour'"),
        (["--grid", '{"action": "twist"}'], r"grid\['action'\] must be a non-empty list"),
        (["--grid", '{"action": ["twist", "twist"]}'], "repeats a value"),
        (["--grid", '{"seed": [1]}'], "grid key 'seed'"),
        (["--seeds", "0", "0"], "seeds must be distinct"),
        (["--workers", "0"], "workers must be an int >= 1"),
        (["--eval-freq", "0"], "eval_freq must be > 0"),
        (["--optimize", "2", "--eval-tasks", "examples"], "eval_tasks must be 'validation'"),
        (["--optimize", "2", "--space", '{"lr": [1]}'], r"space keys \['lr'\]"),
        (["--optimize", "2", "--space", '{"gamma": {"low": 1, "high": 0}}'], "low < high"),
        (["--optimize", "2", "--env-space", '{"action": ["fly"]}'], "action"),
        (["--optimize", "2", "--seeds", "1"], "seeds is for grid mode"),
        (["--seeds-per-trial", "2"], "need optimize > 0"),
        (["--optimize", "2", "--algo", "sac"], "algo must be 'ppo'"),
        (["--env", "Nope-v0"], "env must be one of"),
        (["--heartbeat-interval", "10", "--grace-period", "10"], "grace_period larger"),
    ],
)
def test_bad_options_name_the_argument(argv: list[str], message: str, tmp_path: Path) -> None:
    args = sw.parse_args([*argv, "--run-dir", str(tmp_path)])
    with pytest.raises(ValueError, match=message):
        sweep = sw.Sweep.from_args(args)
        sw.create_or_join(args, sweep)


def test_a_study_refuses_other_settings_and_enqueues_once(
    tiny_config: Path, short_track_file: Path, tmp_path: Path
) -> None:
    argv = [*_options(tiny_config, short_track_file), "--run-dir", str(tmp_path), "--study", "s"]
    grid = ["--seeds", "0", "1", "--grid", json.dumps(GRID)]
    args = sw.parse_args([*argv, *grid])
    sw.create_or_join(args, sw.Sweep.from_args(args))
    sw.create_or_join(args, sw.Sweep.from_args(args))  # another machine joins
    trials = _trials(str(tmp_path / "optuna.journal"), "s")
    assert [t.system_attrs["fixed_params"] for t in trials] == sw.grid_points(GRID, [0, 1])
    assert all(t.state == optuna.trial.TrialState.WAITING for t in trials)
    other = sw.parse_args([*argv, "--seeds", "0", "1", "2", "--grid", json.dumps(GRID)])
    with pytest.raises(ValueError, match=r"created with other settings .*seeds"):
        sw.create_or_join(other, sw.Sweep.from_args(other))
    assert len(_trials(str(tmp_path / "optuna.journal"), "s")) == 4


def test_printed_command_joins_the_same_study(tmp_path: Path) -> None:
    argv = ["--seeds", "0", "1", "--workers", "2", "--study", "x", "--run-dir", str(tmp_path)]
    sweep = sw.Sweep.from_args(sw.parse_args(argv))
    line = sw.printed_command(sweep, argv)
    assert "--workers" not in line
    assert line.endswith(f"--storage {tmp_path / 'optuna.journal'} --study x")
    assert sw.Sweep.from_args(sw.parse_args(line.split()[3:])) == sweep


# ---------------------------------------------------------------------------- real sweeps
def test_two_workers_complete_a_grid_on_the_journal_file(
    tiny_config: Path, short_track_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    run_dir = tmp_path / "sweep"
    argv = [
        *_options(tiny_config, short_track_file),
        *["--run-dir", str(run_dir), "--study", "grid"],
        *["--seeds", "0", "1", "--grid", json.dumps(GRID)],
    ]
    done = _sweep([*argv, "--workers", "2"])
    assert done.returncode == 0, done.stdout + done.stderr
    storage = str(run_dir / "optuna.journal")
    assert f"storage: {storage}\nstudy: grid" in done.stdout
    pids = set(re.findall(r"worker \d, pid (\d+)\] trial \d complete", done.stdout))
    assert len(pids) == 2  # both workers trained
    # a late worker finds nothing left to train
    assert sw.main(argv) == 0
    assert "started" not in capsys.readouterr().out
    assert sw.main(["--report", "--run-dir", str(run_dir), "--study", "grid"]) == 0
    _check_grid_sweep(run_dir, storage, "grid", run_dir)


@pytest.mark.slow
def test_search_prunes_or_completes_and_reports_the_best(
    tiny_config: Path, short_track_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    run_dir = tmp_path / "search"
    space = {
        "n_envs": [2],
        "n_steps": [32, 64],
        "batch_size": [64],
        "net_arch": ["tiny"],
        "learning_rate": {"low": 1e-4, "high": 1e-2, "log": True},
    }
    fixed = dict.fromkeys(["gamma", "gae_lambda", "clip_range", "ent_coef", "log_std_init"])
    argv = [
        *_options(tiny_config, short_track_file, eval_freq=96),
        *["--run-dir", str(run_dir), "--study", "search", "--optimize", "3"],
        *[
            "--space",
            json.dumps(space | fixed),
            "--env-space",
            json.dumps({"clean_fraction": [0.0, 1.0]}),
        ],
        *["--prune-startup-trials", "1", "--report"],
    ]
    assert sw.main(argv[:-1]) == 0  # one worker, in this process
    assert sw.main(argv) == 0
    out = capsys.readouterr().out
    summary = json.loads((run_dir / "sweep.json").read_text())
    states = [t["state"] for t in summary["trials"]]
    assert len(states) == 3 and set(states) <= {"complete", "pruned"} and states[0] == "complete"
    for t in summary["trials"]:
        assert set(t["params"]) == {*space, "clean_fraction"}
        run = run_dir / t["run_dirs"][0]
        cfg = RunConfig.load(run)
        assert cfg.n_envs == 2 and cfg.hyperparams["n_steps"] == t["params"]["n_steps"]
        assert cfg.env_kwargs["clean_fraction"] == t["params"]["clean_fraction"]
        assert cfg.hyperparams["learning_rate"] == f"lin_{t['params']['learning_rate']:.6g}"
        lines = read_records(run / "evaluations.jsonl")
        assert t["intermediate"] == {
            str(line["timesteps"]): line["agent"]["selection_score"] for line in lines
        }
        if t["state"] == "complete":
            assert [line["timesteps"] for line in lines] == [96, 192]
            assert t["value"] == pytest.approx(max(v for v in t["intermediate"].values()))
        else:  # stopped where its best score was below the median of the earlier complete trials
            step = max(t["intermediate"], key=int)
            earlier = [
                u["intermediate"][step]
                for u in summary["trials"][: t["number"]]
                if u["state"] == "complete"
            ]
            assert earlier and max(t["intermediate"].values()) < statistics.median(earlier)
            assert len(lines) <= 2
    complete = [t for t in summary["trials"] if t["state"] == "complete"]
    assert summary["best"]["value"] == max(t["value"] for t in complete)
    text = (run_dir / "sweep.md").read_text()
    assert "## Best trials" in text and "## Parameter importances" in text
    assert f"best: trial {summary['best']['number']}" in out


@pytest.mark.slow
def test_a_killed_worker_s_trial_is_retried_from_its_checkpoint(
    tiny_config: Path, short_track_file: Path, tmp_path: Path
) -> None:
    run_dir = tmp_path / "fault"
    storage = str(run_dir / "optuna.journal")
    argv = [
        *_options(tiny_config, short_track_file, timesteps=1024, eval_freq=256),
        *["--run-dir", str(run_dir), "--study", "fault", "--workers", "2", "--seeds", "0", "1"],
    ]
    env = os.environ | {"OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    launcher = subprocess.Popen(
        [sys.executable, "-m", "train.sweep", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    try:
        killed = None
        deadline = time.monotonic() + 180
        while killed is None and time.monotonic() < deadline:
            time.sleep(0.5)
            if not Path(storage).is_file():
                continue
            for t in _trials(storage, "fault", states=(optuna.trial.TrialState.RUNNING,)):
                trial_dir = run_dir / t.user_attrs.get("trial_dir", "-")
                checkpoints = list(trial_dir.glob("*/checkpoints/rl_model_*_steps.zip"))
                if "pid" in t.user_attrs and checkpoints:
                    os.kill(t.user_attrs["pid"], signal.SIGKILL)
                    killed = t
                    break
        assert killed is not None, "no trial reached a checkpoint"
        out, _ = launcher.communicate(timeout=300)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    assert launcher.returncode == 1 and f"exited with {-signal.SIGKILL}" in out, out
    trials = _trials(storage, "fault")
    states = {t.number: t.state for t in trials}
    assert states[killed.number] == optuna.trial.TrialState.FAIL
    complete = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert sorted(t.params["seed"] for t in complete) == [0, 1]  # the grid, each point once
    assert len(trials) == 3
    (retry,) = [t for t in trials if t.system_attrs.get("failed_trial") == killed.number]
    assert retry.state == optuna.trial.TrialState.COMPLETE and retry.params == killed.params
    assert f"trial {retry.number} (retry of trial {killed.number}) started" in out
    # the retry continued the killed trial's run folder from its last checkpoint
    assert retry.user_attrs["trial_dir"] == killed.user_attrs["trial_dir"]
    (run,) = (run_dir / killed.user_attrs["trial_dir"]).iterdir()
    assert retry.user_attrs["runs"] == [str(run.relative_to(run_dir))]
    assert f"resuming {run}" in out
    stats = json.loads((run / "train_stats.json").read_text())
    assert stats["timesteps"] == 1024 and 0 < stats["session_timesteps"] < 1024
    steps = [line["timesteps"] for line in read_records(run / "evaluations.jsonl")]
    assert steps == [256, 512, 768, 1024]
    assert len(list((run / "monitor").glob("native_*"))) == 2  # two training sessions


# ---------------------------------------------------------------------------- PostgreSQL
def _pg_binary(name: str) -> str | None:
    found = shutil.which(name)
    if found:
        return found
    candidates = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    return candidates[-1] if candidates else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def postgres_url() -> Iterator[str]:
    """A PostgreSQL server on loopback in a temporary folder, stopped at the end (run as the
    ``postgres`` system user when the tests run as root: the server refuses root)."""
    initdb, pg_ctl = _pg_binary("initdb"), _pg_binary("pg_ctl")
    if initdb is None or pg_ctl is None:
        pytest.skip(
            "PostgreSQL server binaries (initdb, pg_ctl) not found on PATH or under "
            "/usr/lib/postgresql/*/bin"
        )
    pytest.importorskip("psycopg")
    prefix: list[str] = []
    folder = Path(tempfile.mkdtemp(prefix="sweep_pg_"))
    if os.geteuid() == 0:
        try:
            user = pwd.getpwnam("postgres")
        except KeyError:
            pytest.skip("the tests run as root and there is no postgres system user")
        os.chown(folder, user.pw_uid, user.pw_gid)
        prefix = ["runuser", "-u", "postgres", "--"]
    data, port = folder / "data", _free_port()

    def run(*cmd: str) -> None:
        subprocess.run([*prefix, *cmd], check=True, capture_output=True, timeout=120)

    run(initdb, "-D", str(data), "-A", "trust", "-U", "postgres")
    options = f"-p {port} -k {folder} -c listen_addresses=127.0.0.1"
    run(pg_ctl, "-D", str(data), "-l", str(folder / "server.log"), "-w", "-o", options, "start")
    try:
        yield f"postgresql://postgres@127.0.0.1:{port}/postgres"
    finally:
        run(pg_ctl, "-D", str(data), "-m", "fast", "-w", "stop")
        shutil.rmtree(folder, ignore_errors=True)


@pytest.mark.slow
def test_two_workers_complete_a_grid_on_postgresql(
    postgres_url: str, tiny_config: Path, short_track_file: Path, tmp_path: Path
) -> None:
    run_dir = tmp_path / "pg"
    argv = [
        *_options(tiny_config, short_track_file),
        *["--run-dir", str(run_dir), "--storage", postgres_url, "--study", "grid"],
        *["--seeds", "0", "1", "--grid", json.dumps(GRID)],
    ]
    first = subprocess.Popen(
        [sys.executable, "-m", "train.sweep", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=os.environ | {"OMP_NUM_THREADS": "1"},
    )
    second = _sweep(argv)  # a second machine: the same command
    out, _ = first.communicate(timeout=300)
    assert first.returncode == 0 and second.returncode == 0, out + second.stdout + second.stderr
    assert f"storage: {postgres_url}\nstudy: grid" in out
    assert "started" in out and "started" in second.stdout  # both workers took trials
    assert not list(run_dir.glob("*.journal"))
    report = _sweep(
        ["--report", "--storage", postgres_url, "--study", "grid", "--run-dir", str(run_dir)]
    )
    assert report.returncode == 0, report.stderr
    _check_grid_sweep(run_dir, postgres_url, "grid", run_dir)


@pytest.mark.parametrize(("values", "informative"), [([1.0, 2.0], True), ([1.0, 1.0], False)])
def test_importances_say_when_they_carry_no_information(values, informative):
    """With few completed trials Optuna's evaluator can give every parameter the same
    importance (and warn); the report says so instead of failing or drawing equal bars."""
    from optuna.distributions import FloatDistribution

    study = optuna.create_study(direction="maximize")
    space = {"x": FloatDistribution(0.0, 1.0), "y": FloatDistribution(0.0, 10.0)}
    for i, value in enumerate(values):
        params = {"x": 0.1 * (i + 1), "y": 1.0 * i}
        study.add_trial(optuna.trial.create_trial(params=params, distributions=space, value=value))
    importances, note = sw._importances(study, ["x", "y"])
    assert set(importances) == {"x", "y"}
    assert (note == "") == informative
    if not informative:
        assert "2 completed trials" in note


def test_a_bad_option_is_one_error_line(refused_here: Callable[..., str]) -> None:
    err = refused_here(sw.main, ["--optimize", "-1"])  # no study, no run folder
    assert err == "error: optimize must be an int >= 0, got -1\n"
    # the report's comparison sets its runs and folder itself: --out there would be --force'd
    for compare_args in ("--out elsewhere", "--episodes 1 --force", "--out=x"):
        argv = ["--report", "--compare", f"--compare-args={compare_args}"]
        assert refused_here(sw.main, argv).startswith("error: compare_args: [")
