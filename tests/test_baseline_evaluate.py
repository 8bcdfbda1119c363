"""The evaluation script: acceptance of the baseline, output files, resume, statistics."""

from __future__ import annotations

import json
import math
import sys

import numpy as np
import pytest

from baselines import evaluate, report, rollout, saved_model
from robotino_gym.envs.config import DISTURBANCE_ITEMS, NONE, REALISTIC, EnvConfig
from robotino_gym.field import example_tracks, thesis_tracks
from robotino_gym.scripting import build_parser, field_docs

THESIS = {"plant": "first_order", "disturbances": "none", "dt": 0.02, "k_p": 8.0}
JSON_TRACK_KEYS = {
    "name": str,
    "episodes": int,
    "success_rate": float,
    "mse_path_mm2": float,
    "rms_path_error_mm": float,
    "max_path_error_mm": float,
    "goal_error_mm": float,
    "transport_time_s": float,
    "planned_time_s": float,
}


# --------------------------------------------------------------------------- acceptance
@pytest.mark.parametrize(
    ("source", "tracks"), [("examples", example_tracks()), ("thesis", thesis_tracks())]
)
def test_baseline_meets_the_thesis_bounds(source, tracks):
    """First-order plant, no disturbances, thesis settings: 100 % success, max path deviation
    <= 20 mm, goal deviation <= 1.04 mm (the thesis' real-robot bounds) on every track."""
    names = [t.name for t in tracks]
    assert all(t.v_max == 0.5 and t.a_max == 0.35 for t in tracks)
    records = rollout.run_episodes(
        "baseline",
        "SplineTracking-v0",
        {**THESIS, "tasks": source},
        names,
        episodes=1,
        seed=0,
        progress=False,
    )
    assert [r["track"] for r in records] == names
    for r in records:
        assert r["success"] and not r["collision"], r
        assert r["max_path_error_mm"] <= 20.0, r
        assert r["goal_error_mm"] <= 1.04, r
        # without disturbances the estimate is the truth
        assert r["max_path_error_est_mm"] == pytest.approx(r["max_path_error_mm"], abs=1e-4)
        assert r["goal_error_est_mm"] == pytest.approx(r["goal_error_mm"], abs=1e-4)


# --------------------------------------------------------------------------- smoke run
@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    result = evaluate.main(
        ["--episodes", "1", "--tracks", "examples", "--out", str(out), "--no-progress"]
    )
    return out, result


def test_smoke_json(smoke):
    out, result = smoke
    data = json.loads((out / "results.json").read_text())
    assert data == json.loads(json.dumps(result))
    assert data["policy"] == "baseline"
    assert data["plant"] == "first_order"
    assert data["disturbances"] == "none"
    assert data["env_kwargs"]["dt"] == 0.02 and data["env_kwargs"]["k_p"] == 8.0
    assert [t["name"] for t in data["tracks"]] == [t.name for t in example_tracks()]
    for t in data["tracks"]:
        for key, kind in JSON_TRACK_KEYS.items():
            assert isinstance(t[key], kind), (key, t[key])
        assert t["episodes"] == 1 and t["success_rate"] == 1.0
        assert 0 < t["max_path_error_mm"] <= 20.0
        assert t["rms_path_error_mm"] == pytest.approx(math.sqrt(t["mse_path_mm2"]))
        assert t["transport_time_s"] == pytest.approx(t["planned_time_s"], abs=0.1)


def test_smoke_jsonl(smoke):
    out, result = smoke
    records = rollout.read_records(out / evaluate.RECORDS_FILE)
    assert len(records) == 3
    by_name = {t["name"]: t for t in result["tracks"]}
    for r in records:
        assert r["policy"] == "baseline" and r["episode"] == 0 and r["seed"] == 0
        assert r["success"] is True
        assert r["mse_path_mm2"] == pytest.approx(by_name[r["track"]]["mse_path_mm2"])
        trace = r["trace"]
        n = r["steps"] + 1
        assert len(trace["time"]) == len(trace["driven_path"]) == len(trace["reference_path"]) == n
        dev = np.asarray(trace["path_deviation_mm"][1:])
        assert dev.max() == pytest.approx(r["max_path_error_mm"], abs=1e-3)
        assert np.mean(dev**2) == pytest.approx(r["mse_path_mm2"], rel=1e-3)


def test_smoke_pictures(smoke):
    out, _ = smoke
    pngs = sorted(out.glob("*.png"))
    assert [p.name for p in pngs] == sorted(f"track_{t.name}.png" for t in example_tracks())
    for p in pngs:
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_resume_skips_finished_episodes(tmp_path):
    args = ["--tracks", "examples", "--episodes", "1", "--out", str(tmp_path)]
    args += ["--no-plots", "--no-progress"]
    evaluate.main(args)
    path = tmp_path / evaluate.RECORDS_FILE
    lines = path.read_text().splitlines()
    assert len(lines) == 3
    # an interrupted run: two complete lines and a torn third one
    path.write_text(lines[0] + "\n" + lines[1] + "\n" + lines[2][: len(lines[2]) // 2])
    result = evaluate.main([*args, "--resume"])
    records = rollout.read_records(path)
    assert len(records) == 3  # the torn line is skipped, only the missing episode was run
    assert records[:2] == [json.loads(lines[0]), json.loads(lines[1])]
    redo, first = records[2], json.loads(lines[2])
    assert redo["track"] == first["track"]
    assert redo["mse_path_mm2"] == first["mse_path_mm2"]  # same seed, same episode
    assert [t["episodes"] for t in result["tracks"]] == [1, 1, 1]
    evaluate.main([*args, "--resume"])  # nothing left to do
    assert len(path.read_text().splitlines()) == 4  # 3 records + the torn line's remains
    with pytest.raises(ValueError, match="other settings"):  # never two settings in one file
        evaluate.main([*args, "--resume", "--plant", "kinematic"])
    assert len(rollout.read_records(path)) == 3


# --------------------------------------------------------------------------- statistics
def record(track, episode, mse, max_err, goal, success=True):
    return {
        "track": track,
        "episode": episode,
        "seed": episode,
        "mse_path_mm2": mse,
        "rms_path_error_mm": math.sqrt(mse),
        "max_path_error_mm": max_err,
        "goal_error_mm": goal,
        "rms_tracking_error_mm": 1.0,
        "max_tracking_error_mm": 2.0,
        "rms_heading_error_deg": 0.1,
        "transport_time_s": 10.0 + episode,
        "planned_time_s": 10.0,
        "success": success,
        "collision": False,
        "goal_error_est_mm": None,
    }


def test_summarise_means_max_and_std():
    records = [
        record("a", 0, 80.0, 15.0, 0.5),
        record("a", 1, 100.0, 19.0, 1.0, success=False),
        record("b", 0, 50.0, 10.0, 0.2),
    ]
    s = rollout.summarise(records)
    assert s["episodes"] == 3 and s["success_rate"] == pytest.approx(2 / 3)
    a, b = s["tracks"]
    assert (a["name"], b["name"]) == ("a", "b")
    assert a["episodes"] == 2 and a["success_rate"] == 0.5
    assert a["mse_path_mm2"] == 90.0 and a["mse_path_mm2_std"] == 10.0
    assert a["max_path_error_mm"] == 19.0 and a["max_path_error_mm_mean"] == 17.0
    assert a["goal_error_mm"] == 0.75 and a["transport_time_s"] == 10.5
    assert a["goal_error_est_mm"] is None
    assert a["seeds"] == [0, 1]
    assert b["max_path_error_mm"] == 10.0 and b["mse_path_mm2_std"] == 0.0


def test_ablation_switches_one_item_at_a_time():
    settings = evaluate.ablation_settings()
    names = [name for name, _ in settings]
    n = len(DISTURBANCE_ITEMS)
    assert names[0] == "none" and names[n + 1] == "realistic (all)"
    assert len(settings) == 2 * n + 2
    alone, leave_out = settings[1 : n + 1], settings[n + 2 :]
    for (_, overrides), item in zip(alone, DISTURBANCE_ITEMS, strict=True):
        resolved = EnvConfig(plant="motor", **overrides).resolved_disturbances
        changed = [f for f in DISTURBANCE_ITEMS if getattr(resolved, f) != getattr(NONE, f)]
        assert changed == [item]
    for (name, overrides), item in zip(leave_out, DISTURBANCE_ITEMS, strict=True):
        assert name == f"all but {item}"
        resolved = EnvConfig(plant="motor", **overrides).resolved_disturbances
        same = [f for f in DISTURBANCE_ITEMS if getattr(resolved, f) == getattr(REALISTIC, f)]
        assert sorted(set(DISTURBANCE_ITEMS) - set(same)) == [item]
        assert getattr(resolved, item) == getattr(NONE, item)


def test_args_all_have_help_and_defaults():
    docs = field_docs(evaluate.Args)
    assert set(docs) == {f for f in evaluate.Args.__dataclass_fields__}
    args = evaluate.parse_args([])
    assert args.policy == ["baseline"] and args.tracks is None and args.out is None
    args = evaluate.parse_args(
        ["--policy", "baseline", "--policy", "m.zip", "--resume", "--out", "x"]
    )
    assert args.policy == ["baseline", "m.zip"] and args.resume


def test_default_episodes():
    assert rollout.default_episodes("thesis", {}) == 10
    assert rollout.default_episodes("llsf", {}) == 20
    assert rollout.default_episodes("examples", {"disturbances": "none"}) == 1
    assert rollout.default_episodes("examples", {"start_noise": 0.01}) == 10
    assert rollout.default_episodes("examples", {"disturbances": "realistic"}) == 10


# --------------------------------------------------------------------------- thesis numbers
def test_thesis_ranges_match_the_runs():
    for number, runs in report.THESIS_RUNS.items():
        for key, values in runs.items():
            assert len(values) == 10
            lo, hi = report.THESIS_RANGES[number][key]
            assert min(values) == pytest.approx(lo, abs=0.051)
            assert max(values) == pytest.approx(hi, abs=0.051)


def test_thesis_table_layout():
    records = [
        {**record(name, i, 10.0 + i, 12.0, 0.5), "track": name}
        for name in ("t1", "t2", "t3")
        for i in range(10)
    ]
    text = report.format_thesis_tables(records, ["t1", "t2", "t3"])
    assert "thesis table C.1" in text and "thesis table C.3" in text
    assert "run 10" in text and "107.89" in text and "118.07" in text  # thesis values
    assert "19.00" in text  # run 10 of t1: 10 + 9
    assert text.count("10/10 runs succeeded") == 3


# --------------------------------------------------------------------------- SB3 models
def test_load_sb3_model_with_vecnormalize(tmp_path):
    sb3 = pytest.importorskip("stable_baselines3")
    import pickle

    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    kwargs = {"tasks": "examples", "max_deviation": 0.05}
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("robotino_gym/SplineTracking-v0", **kwargs)]))
    model = sb3.PPO("MlpPolicy", venv, n_steps=64, policy_kwargs={"net_arch": [8]}, seed=0)
    run = tmp_path / "SplineTracking-v0__ppo__0__1"
    run.mkdir()
    model.save(run / "model.zip")
    venv.obs_rms.mean[:] = 0.5  # statistics that must be applied
    with (run / "vecnormalize.pkl").open("wb") as f:
        pickle.dump(venv, f)

    env = gym.make("robotino_gym/SplineTracking-v0", **kwargs)
    policy = saved_model.load_policy(str(run / "model.zip"), env)  # algo from the folder name
    assert isinstance(policy, saved_model.NormalizedPolicy)
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs)
    expected, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
    np.testing.assert_array_equal(action, expected)
    records = rollout.run_episodes(
        policy, "SplineTracking-v0", kwargs, ["lane_change"], 1, seed=0, progress=False
    )
    assert len(records) == 1 and records[0]["track"] == "lane_change"
    # settings that change what an action means are checked against the model's record
    (run / "env_kwargs.json").write_text(json.dumps({**kwargs, "time_warp": 1.0}))
    with pytest.raises(ValueError, match=r"time_warp=1.0 \(env: 0.5\).*--env-kwargs"):
        saved_model.load_policy(str(run / "model.zip"), env)
    warped = gym.make("robotino_gym/SplineTracking-v0", **kwargs, time_warp=1.0)
    assert isinstance(
        saved_model.load_policy(str(run / "model.zip"), warped), saved_model.NormalizedPolicy
    )
    residual = gym.make("robotino_gym/SplineTracking-v0", **kwargs, action="residual")
    with pytest.raises(ValueError, match=r"action='twist' \(env: 'residual'\)"):
        saved_model.check_training_settings("m", residual, {**kwargs, "time_warp": 0.5})
    unnamed = tmp_path / "model.zip"
    unnamed.write_bytes(b"")
    with pytest.raises(ValueError, match="algo"):
        saved_model.load_policy(str(unnamed), env)
    with pytest.raises(ValueError, match="policy must be"):
        saved_model.load_policy(str(tmp_path / "missing.zip"), env)


def test_estimation_floor_separates_the_estimate_from_the_controller(capsys):
    from baselines import estimation_floor

    out = estimation_floor.main(["--tracks", "examples", "--episodes", "1"])["examples"]
    assert 0.5 < out["lateral_estimate_error_mm"] < 5.0
    assert out["rms_path_error_without_estimation_errors_mm"] < out["rms_path_error_mm"]
    assert "estimate error across the path" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        estimation_floor.main(["--episodes", "0"])


# ------------------------------------------------------------- trained models as they are
@pytest.fixture
def residual_run(tmp_path):
    """A train.train-like run folder with a residual PPO model in final/ (no best/)."""
    sb3 = pytest.importorskip("stable_baselines3")
    import gymnasium as gym

    from baselines.saved_model import save_model

    trained = {"action": "residual", "tasks": "llsf", "clean_fraction": 0.5}
    env = gym.make("robotino_gym/SplineTracking-v1", action="residual")
    model = sb3.PPO("MlpPolicy", env, n_steps=64, policy_kwargs={"net_arch": [8]}, seed=0)
    run = tmp_path / "SplineTracking-v1__ppo__0__1"
    save_model(model, run / "final" / "model.zip", trained)
    return run


def test_a_trained_model_evaluates_with_its_recorded_settings(residual_run, tmp_path, caplog):
    caplog.set_level("INFO")
    out = tmp_path / "out"
    argv = ["--policy", str(residual_run), "--tracks", "examples", "--episodes", "1"]
    result = evaluate.main([*argv, "--out", str(out), "--no-plots", "--no-progress"])
    # before: refused with "was trained with action='residual' (env: 'twist')"
    assert result["policy"] == "SplineTracking-v1__ppo__0__1/final"
    assert result["env_kwargs"]["action"] == "residual"
    assert "clean_fraction" not in result["env_kwargs"]  # training-only
    assert result["env_kwargs"]["tasks"] == "examples"
    assert result["disturbances"] == "none" and result["plant"] == "first_order"
    assert "evaluating final/model.zip (no best/ model)" in caplog.text
    # an evaluation-only setting is applied and said
    caplog.clear()
    result = evaluate.main(
        [*argv, "--disturbances", "realistic", "--env-kwargs", '{"plant": "kinematic"}',
         "--out", str(tmp_path / "out2"), "--no-plots", "--no-progress"]
    )  # fmt: skip
    assert result["env_kwargs"]["disturbances"] == "realistic"
    assert result["env_kwargs"]["plant"] == "kinematic"
    assert 'changed for this evaluation: {"plant": "kinematic", "disturbances": "realistic"}' in (
        caplog.text
    )
    # a contradicting action setting is refused, with the fix
    with pytest.raises(ValueError, match=r"action='residual' \(env: 'twist'\).*--env-kwargs"):
        evaluate.main(
            [*argv, "--env-kwargs", '{"action": "twist"}', "--out", str(tmp_path / "o3"),
             "--no-plots", "--no-progress"]
        )  # fmt: skip


def test_a_run_folder_picks_best_then_final(residual_run):
    from baselines.saved_model import resolve_model

    final = resolve_model(residual_run)
    assert final.path == residual_run / "final" / "model.zip"
    assert final.label == "SplineTracking-v1__ppo__0__1/final" and "final/" in (final.note or "")
    (residual_run / "best").mkdir()
    for name in ("model.zip", "env_kwargs.json"):
        (residual_run / "best" / name).write_bytes((residual_run / "final" / name).read_bytes())
    best = resolve_model(residual_run)
    assert best.path == residual_run / "best" / "model.zip"
    assert best.label == "SplineTracking-v1__ppo__0__1/best"
    assert "best on the held-out tracks; final/ is there too" in (best.note or "")
    assert resolve_model(residual_run / "final" / "model.zip").label.endswith("__1/final")
    with pytest.raises(ValueError, match=r"holds no model\.zip"):
        resolve_model(residual_run.parent)


# --------------------------------------------------------------------------- command line
def test_abbreviated_options_are_refused(capsys):
    for argv in (["--track", "thesis"], ["--disturbance", "realistic"], ["--episode", "2"]):
        with pytest.raises(SystemExit):
            evaluate.parse_args(argv)
        assert "unrecognized arguments" in capsys.readouterr().err


def test_help_names_each_default_once():
    text = build_parser(evaluate.Args, "x").format_help()
    assert "(default: None)" not in text and "(default: False)" not in text
    for line in text.split("\n  --")[1:]:
        assert line.lower().count("default") <= 1, line


def test_out_folders_never_mix_two_settings(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = ["--tracks", "examples", "--episodes", "1", "--no-plots", "--no-progress"]
    first = evaluate.main(argv)
    second = evaluate.main([*argv, "--plant", "kinematic"])
    folders = sorted((tmp_path / "results").iterdir())
    assert len(folders) == 2 and all(
        f.name.startswith("SplineTracking-v1__examples__") for f in folders
    )
    for folder, result in zip(folders, (first, second), strict=True):
        records = rollout.read_records(folder / evaluate.RECORDS_FILE)
        assert {r["key"] for r in records} == {records[0]["key"]}
        assert json.loads((folder / "results.json").read_text())["plant"] == result["plant"]
    out = ["--out", str(folders[0])]
    with pytest.raises(ValueError, match=r"already holds results.*--resume.*--force"):
        evaluate.main([*argv, *out, "--plant", "motor"])
    evaluate.main([*argv, *out, "--resume"])  # the same setting: nothing left to run
    evaluate.main([*argv, *out, "--force", "--plant", "kinematic"])
    records = rollout.read_records(folders[0] / evaluate.RECORDS_FILE)
    assert {r["key"] for r in records} == {second_key(folders[1])}


def second_key(folder):
    return rollout.read_records(folder / evaluate.RECORDS_FILE)[0]["key"]


def test_progress_is_one_line_per_track_off_a_terminal(capsys):
    records = rollout.run_episodes(
        "baseline", "SplineTracking-v1", {"tasks": "examples"}, ["lane_change", "around_m9"], 2,
        seed=0, progress=True,
    )  # fmt: skip
    err = capsys.readouterr().err  # pytest's stderr is not a terminal
    assert "\r" not in err
    lines = [x for x in err.splitlines() if "tracks]" in x]
    assert len(lines) == 2 and lines[0].startswith("[1/2 tracks]") and "lane_change" in lines[0]
    assert "around_m9" in lines[1] and len(records) == 4


def test_comparison_picture_labels_axes_with_units(tmp_path):
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    tracks = [{"name": "t", "mse_path_mm2": 1.0, "max_path_error_mm": 2.0, "goal_error_mm": 0.1,
               "transport_time_s": 9.0, "rms_path_error_mm": 1.0}]  # fmt: skip
    summaries = {"a": {"tracks": tracks}, "b": {"tracks": tracks}}
    seen = {}
    original = plt.Figure.savefig

    def keep(fig, *args, **kwargs):
        seen["axes"] = [(ax.get_title(), ax.get_ylabel()) for ax in fig.axes]
        return original(fig, *args, **kwargs)

    plt.Figure.savefig = keep
    try:
        report.plot_comparison(summaries, tmp_path / "pf.png", env="PathFollowing-v1")
        pf = seen["axes"]
        report.plot_comparison(summaries, tmp_path / "st.png", env="robotino_gym/SplineTracking-v1")
        st = seen["axes"]
    finally:
        plt.Figure.savefig = original
    assert pf[0] == ("transport time", "transport time [s]")
    assert ("max path deviation", "max path deviation [mm]") in pf
    assert st[0] == ("mean squared path deviation", "mean squared path deviation [mm^2]")
    assert all("_" not in title and "[" in ylabel for title, ylabel in pf + st)
    with pytest.raises(ValueError, match="env must name one of"):
        report.comparison_metrics("CartPole-v1")


# ------------------------------------------------------------- models of train.train runs
@pytest.fixture
def trained_run(tmp_path):
    """``trained_run(settings, algo="ppo", name=...)``: a train.train-like run folder whose
    final/ model (untrained, plain twist action) records ``settings`` as its training's."""
    sb3 = pytest.importorskip("stable_baselines3")
    import gymnasium as gym

    from baselines.saved_model import save_model

    def make(settings, algo="ppo", name=None):
        env = gym.make("robotino_gym/SplineTracking-v1", action="twist")
        extra = {"n_steps": 64} if algo == "ppo" else {"buffer_size": 100}
        model = getattr(sb3, saved_model.ALGOS[algo])(
            "MlpPolicy", env, policy_kwargs={"net_arch": [8]}, seed=0, **extra
        )
        run = tmp_path / (name or f"SplineTracking-v1__{algo}__0__{len(list(tmp_path.iterdir()))}")
        save_model(model, run / "final" / "model.zip", {"action": "twist", **settings})
        return run

    return make


def test_a_model_file_names_its_algorithm(trained_run, tmp_path):
    import gymnasium as gym

    ppo = trained_run({})
    assert saved_model.saved_algo(ppo / "final" / "model.zip") == "ppo"
    for algo, name in (("sac", "agent"), ("td3", "SplineTracking-v1__ppo__0__9")):
        run = trained_run({}, algo=algo, name=name)  # a path that names no algo, or another
        assert saved_model.saved_algo(run / "final" / "model.zip") == algo
    empty = tmp_path / "empty.zip"
    empty.write_bytes(b"")
    assert saved_model.saved_algo(empty) is None
    env = gym.make("robotino_gym/SplineTracking-v1", action="twist", tasks="examples")
    # without algo the file's record is used, whatever the path says
    assert type(saved_model.load_policy(str(tmp_path / "agent"), env)).__name__ == "SAC"
    named = tmp_path / "SplineTracking-v1__ppo__0__9"
    assert type(saved_model.load_policy(str(named), env)).__name__ == "TD3"
    # before: AttributeError: 'ActorCriticPolicy' object has no attribute 'actor'
    with pytest.raises(ValueError, match=r"^algo: .* was saved by PPO, not SAC; pass --algo ppo"):
        saved_model.load_policy(str(ppo), env, "sac")


def test_the_command_line_ends_a_bad_setting_with_one_error_line(tmp_path):
    """``python -m baselines.evaluate``: a bad setting is one ``error:`` line and exit status
    2, as argparse ends on a bad option; nothing is written."""
    import subprocess

    done = subprocess.run(
        [sys.executable, "-m", "baselines.evaluate", "--tracks", "exmples", "--no-progress"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert done.stderr.splitlines()[-1].startswith("error: tracks must be one of")
    assert "Traceback" not in done.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_refused_start_leaves_no_folder(tmp_path, monkeypatch, short_track_file):
    monkeypatch.chdir(tmp_path)
    argv = ["--tracks", str(short_track_file), "--episodes", "1", "--no-plots", "--no-progress"]
    out = tmp_path / "x" / "o1"
    with pytest.raises(ValueError, match=r"unknown config field 'plnt' \(did you mean 'plant'"):
        evaluate.main([*argv, "--out", str(out), "--env-kwargs", '{"plnt": "motor"}'])
    with pytest.raises(ValueError, match="unknown config field"):
        evaluate.main([*argv, "--env-kwargs", '{"plnt": "motor"}'])
    assert not (tmp_path / "x").exists() and not (tmp_path / "results").exists()
    # before: refused as "already holds results (settings.json)"
    result = evaluate.main([*argv, "--out", str(out), "--env-kwargs", '{"plant": "motor"}'])
    assert result["plant"] == "motor"
    # a run stopped before its first episode leaves only settings.json: nothing to keep
    (out / evaluate.RECORDS_FILE).unlink()
    (out / "results.json").unlink()
    evaluate.main([*argv, "--out", str(out)])
    assert {r["key"] for r in rollout.read_records(out / evaluate.RECORDS_FILE)} == {
        rollout.read_records(out / evaluate.RECORDS_FILE)[0]["key"]
    }
    with pytest.raises(ValueError, match=r"already holds results \(episodes\.jsonl"):
        evaluate.main([*argv, "--out", str(out), "--plant", "kinematic"])


def test_a_wrong_algo_is_refused_before_anything_runs(trained_run, tmp_path):
    ppo = trained_run({})
    out = tmp_path / "out"
    argv = ["--policy", str(ppo), "--tracks", "examples", "--out", str(out), "--no-plots"]
    with pytest.raises(ValueError, match=r"^algo: .* was saved by PPO, not SAC; pass --algo ppo"):
        evaluate.main([*argv, "--algo", "sac"])
    assert not out.exists()


# ------------------------------------------------ several policies, one set of conditions
def test_policies_with_different_conditions_are_refused_before_anything_runs(
    trained_run, tmp_path, short_track_file
):
    realistic = trained_run({"disturbances": "realistic", "clean_fraction": 0.5})
    out = tmp_path / "out"
    argv = ["--policy", "baseline", "--policy", str(realistic), "--tracks", str(short_track_file)]
    argv += ["--out", str(out), "--no-plots", "--no-progress"]
    with pytest.raises(ValueError) as refused:
        evaluate.main(argv)
    # before: the baseline ran without disturbances, the agent with its realistic ones
    message = str(refused.value)
    assert "different conditions (disturbances, runs per track)" in message
    assert "baseline: plant first_order, disturbances none, 1 run(s) per track" in message
    assert "/final: plant first_order, disturbances realistic, 10 run(s) per track" in message
    assert "pass --disturbances none or --disturbances realistic" in message
    assert "\n" not in message
    assert not out.exists()
    # chosen by the command, the conditions hold for both
    result = evaluate.main([*argv, "--disturbances", "realistic", "--episodes", "2"])
    baseline, agent = result["policies"]
    for summary in (baseline, agent):
        assert summary["env_kwargs"]["disturbances"] == "realistic"
        assert summary["plant"] == "first_order" and summary["episodes_per_track"] == 2
        assert summary["tracks"][0]["seeds"] == [0, 1]
    assert agent["env_kwargs"]["action"] == "twist"  # the agent's own action stays
    records = rollout.read_records(out / evaluate.RECORDS_FILE)
    assert sorted((r["policy"], r["seed"]) for r in records) == sorted(
        (p, s) for p in ("baseline", agent["policy"]) for s in (0, 1)
    )
    # the default runs per track follow the common conditions: 10 with disturbances
    args = evaluate.parse_args([*argv, "--env-kwargs", '{"disturbances": "realistic"}'])
    tasks, _ = rollout.track_source(str(short_track_file))
    found = [
        evaluate.conditions(
            "robotino_gym/SplineTracking-v1",
            evaluate.env_setting(args, spec, tasks).env_kwargs,
            None,
            str(short_track_file),
            ablation=False,
        )
        for spec in args.policy
    ]
    assert found[0] == found[1] and found[0]["runs per track"] == 10


def test_settings_that_decide_an_episode_count_as_conditions(trained_run, tmp_path):
    """A model trained with another goal tolerance or deviation limit would be graded by other
    rules than the baseline: refused, naming the field and its values; set for every policy by
    the command, they are the same conditions."""
    loose = trained_run({"goal_tolerance": 0.05, "max_deviation": 0.3})
    argv = ["--policy", "baseline", "--policy", str(loose), "--tracks", "examples"]
    argv += ["--episodes", "1", "--no-plots", "--no-progress", "--out", str(tmp_path / "out")]
    with pytest.raises(ValueError) as refused:
        evaluate.main(argv)
    message = str(refused.value)
    assert "different conditions (max_deviation, goal_tolerance)" in message
    assert "max_deviation 0.25, goal_tolerance 0.01" in message.split("; ")[0]
    assert "max_deviation 0.3, goal_tolerance 0.05" in message
    assert """--env-kwargs '{"max_deviation": 0.25, "goal_tolerance": 0.01}'""" in message
    args = evaluate.parse_args([*argv, "--env-kwargs", json.dumps(
        {"goal_tolerance": 0.05, "max_deviation": 0.3})])  # fmt: skip
    tasks, _ = rollout.track_source("examples")
    settings = [evaluate.env_setting(args, spec, tasks) for spec in args.policy]
    found = [
        evaluate.conditions("SplineTracking-v1", s.env_kwargs, 1, "examples", ablation=False)
        for s in settings
    ]
    evaluate.check_same_conditions(["baseline", "loose"], settings, found)  # not refused
    # the reward is not a condition: no metric reads it
    cost = trained_run({"reward": "cost"})
    settings = [evaluate.env_setting(evaluate.parse_args([]), str(cost), tasks)]
    assert evaluate.conditions(
        "SplineTracking-v1", settings[0].env_kwargs, 1, "examples", ablation=False
    ) == evaluate.conditions("SplineTracking-v1", {}, 1, "examples", ablation=False)
    path = {"path_reward": "path"}  # nor is what PathFollowing's reward follows
    assert evaluate.conditions(
        "PathFollowing-v1", path, 1, "examples", ablation=False
    ) == evaluate.conditions("PathFollowing-v1", {}, 1, "examples", ablation=False)


def test_disturbance_items_and_plants_count_as_conditions(trained_run, tmp_path):
    late = trained_run({"disturbances": "realistic", "latency_steps": 0})
    plain = trained_run({"disturbances": "realistic"})
    kinematic = trained_run({"plant": "kinematic"})
    argv = ["--tracks", "examples", "--episodes", "1", "--no-plots", "--no-progress"]
    argv += ["--out", str(tmp_path / "out")]
    with pytest.raises(ValueError, match="different conditions") as refused:
        evaluate.main(["--policy", str(late), "--policy", str(plain), *argv])
    assert "disturbances realistic + latency_steps=0, 1 run(s) per track" in str(refused.value)
    assert "pass --disturbances realistic" in str(refused.value)
    with pytest.raises(ValueError, match=r"\(plant\).*pass --plant first_order or --plant "):
        evaluate.main(["--policy", "baseline", "--policy", str(kinematic), *argv])
    # the same resolved disturbances are the same conditions, however they are written
    explicit = trained_run({"disturbances": "realistic", "latency_steps": 1})  # its value
    args = evaluate.parse_args([])
    tasks, _ = rollout.track_source("examples")
    settings = [evaluate.env_setting(args, str(run), tasks) for run in (plain, explicit)]
    assert settings[0].env_kwargs != settings[1].env_kwargs
    found = [
        evaluate.conditions("SplineTracking-v1", s.env_kwargs, None, "examples", ablation=False)
        for s in settings
    ]
    assert found[0] == found[1]
    evaluate.check_same_conditions(["plain", "explicit"], settings, found)  # not refused
    # an ablation sets the disturbances of each row itself: only the plant must agree
    assert evaluate.conditions(
        "SplineTracking-v1", {"disturbances": "none"}, 1, "thesis", ablation=True
    ) == evaluate.conditions(
        "SplineTracking-v1", {"disturbances": "realistic"}, 1, "thesis", ablation=True
    )
