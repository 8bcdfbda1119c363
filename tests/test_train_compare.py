"""train.compare on a tiny run: grouping by seed, statistics, JSON, Markdown and pictures."""

from __future__ import annotations

import dataclasses
import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml

from robotino_gym.metrics import METRIC_UNITS, cvar
from train import compare, run_folder
from train import train as tt

ENV_ID = "robotino_gym/SplineTracking-v1"


@pytest.fixture(scope="module")
def runs(
    tmp_path_factory: pytest.TempPathFactory, short_track_file: Path
) -> tuple[list[Path], Path]:
    """A tiny PPO run and a copy of it posing as the same configuration's seed 1."""
    root = tmp_path_factory.mktemp("compare")
    track = short_track_file
    config = root / "ppo.yml"
    entry = {
        "n_envs": 2,
        "n_timesteps": 1000,
        "policy": "MlpPolicy",
        "normalize": True,
        "env_kwargs": {"action": "residual"},
        "n_steps": 250,
        "batch_size": 100,
        "n_epochs": 2,
        "policy_kwargs": "dict(net_arch=[16, 16], log_std_init=-2.0)",
    }
    config.write_text(yaml.safe_dump({ENV_ID: entry}))
    run = tt.train(
        tt.Args(
            algo="ppo",
            config=str(config),
            run_dir=str(root / "runs"),
            eval_freq=1000,
            eval_tasks=str(track),
            checkpoint_freq=0,
            progress_bar="off",
        )
    )
    twin = run.with_name(run.name.replace("__ppo__0__", "__ppo__1__"))
    shutil.copytree(run, twin)
    cfg = yaml.safe_load((twin / run_folder.CONFIG_FILE).read_text())
    cfg["seed"] = cfg["args"]["seed"] = 1
    (twin / run_folder.CONFIG_FILE).write_text(yaml.safe_dump(cfg, sort_keys=False))
    return [run, twin], track


def test_runs_differing_only_in_seed_form_one_group(runs: tuple[list[Path], Path]) -> None:
    folders, _ = runs
    baselines, agents = compare.group_runs(folders, None, "best")
    assert [a.label for a in agents] == ["ppo residual"]
    assert agents[0].seeds == (0, 1) and len(agents[0].runs) == 2
    assert [b.label for b in baselines] == ["baseline"]
    assert baselines[0].env_kwargs == {}  # the run's settings without the action ones
    _, trained = compare.group_runs(folders, "realistic", "best")
    assert trained[0].label == "ppo residual (trained: none)"
    assert trained[0].env_kwargs == {"action": "residual", "disturbances": "realistic"}


def test_comparison_outputs(
    runs: tuple[list[Path], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folders, track = runs
    out = tmp_path / "cmp"
    argv = ["--runs", *map(str, folders), "--tracks", str(track), "--episodes", "2"]
    argv += ["--seeds", "0", "1", "--disturbances", "none", "realistic", "--out", str(out)]
    result = compare.main(argv)

    saved = json.loads((out / "comparison.json").read_text())
    assert saved == json.loads(json.dumps(result))
    assert set(saved) == {
        "settings", "notes", "conditions", "learning_curves", "curves_plot", "out", "written",
    }  # fmt: skip
    # the closing line names every file written, and they are all the folder holds
    assert sorted(saved["written"]) == sorted(str(p) for p in out.iterdir())
    last = capsys.readouterr().out.splitlines()[-1]
    assert last.startswith(f"wrote {len(saved['written'])} files to {out}: episodes.jsonl, bars_")
    for name in ("curves.png", "comparison.json", "comparison.md", "paths_", "tracks_"):
        assert name in last
    (curves,) = saved["learning_curves"].values()  # both runs form one group
    assert len(curves["runs"]) == 2 and curves["runs"][0]["steps"] == [1000]
    assert curves["runs"][0]["minutes"][0] > 0 and Path(saved["curves_plot"]).is_file()
    assert saved["notes"] == []  # trained and compared with the same library
    assert [c["disturbances"] for c in saved["conditions"]] == ["none", "realistic"]
    episodes = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
    for cond in saved["conditions"]:
        assert cond["env_id"] == ENV_ID
        base, agent = cond["policies"]
        assert (base["label"], base["kind"], agent["kind"]) == ("baseline", "baseline", "agent")
        trained = "" if cond["disturbances"] == "none" else " (trained: none)"
        assert agent["label"] == "ppo residual" + trained
        # 1 track x 2 seeds x 2 episodes, per training run
        assert base["stats"]["episodes"] == 4 and agent["stats"]["episodes"] == 8
        assert agent["training_seeds"] == [0, 1] and len(agent["stats"]["runs"]) == 2
        for p in (base, agent):
            st = p["stats"]
            assert set(METRIC_UNITS) <= set(st["metrics"])
            assert {"mean", "std", "n"} == set(st["metrics"]["rms_path_error_mm"])
            name = f"SplineTracking-v1__{cond['disturbances']}"
            mine = [e for e in episodes if e["condition"] == name and e["policy"] == p["label"]]
            assert len(mine) == st["episodes"]
            maxima = [e["max_path_error_mm"] for e in mine]
            assert st["metrics"]["max_path_error_mm"]["mean"] == pytest.approx(np.mean(maxima))
            assert st["cvar10_max_path_error_mm"] == pytest.approx(cvar(maxima, 0.1))
            assert st["cvar10_max_path_error_mm"] == pytest.approx(max(maxima))  # 10 % of <10
            assert st["success_rate"] == np.mean([e["success"] for e in mine])
        # the twin is the same model: the spread over training seeds is zero
        assert agent["stats"]["over_seeds"]["rms_path_error_mm"]["std"] == pytest.approx(0.0)
        change = agent["vs_baseline"]["rms_path_error_mm_change_pct"]
        a, b = (p["stats"]["metrics"]["rms_path_error_mm"]["mean"] for p in (agent, base))
        assert change == pytest.approx(100 * (a - b) / b)
        for name in cond["plots"]:
            assert Path(name).is_file() and Path(name).stat().st_size > 0

    # without disturbances the episodes are deterministic: the comparison's baseline (twist
    # commands from the observation) equals the training's (the env's own cascade, residual 0)
    trained_baseline = json.loads((folders[0] / run_folder.BASELINE_FILE).read_text())
    none_base = saved["conditions"][0]["policies"][0]["stats"]["metrics"]
    for key in ("rms_path_error_mm", "max_path_error_mm", "transport_time_s"):
        assert none_base[key]["mean"] == pytest.approx(trained_baseline[key], rel=1e-4)
        assert none_base[key]["std"] == pytest.approx(0.0, abs=1e-9)

    md = (out / "comparison.md").read_text()
    assert "## SplineTracking-v1, disturbances: none" in md
    assert "## SplineTracking-v1, disturbances: realistic" in md
    assert "| metric | baseline | ppo residual |" in md
    for row in ("| success rate |", "| CVaR10 max path error [mm] |", "| track | baseline |"):
        assert row in md
    assert "| rms_path_error_mm [mm] |" in md and "Over training seeds" in md
    rms_row = next(line for line in md.splitlines() if line.startswith("| rms_path_error_mm [mm]"))
    assert rms_row.count("±") == 2


def test_a_tuned_follower_drives_beside_the_baseline(
    runs: tuple[list[Path], Path], tmp_path: Path
) -> None:
    folders, track = runs
    settings = tmp_path / "tuned" / "best.json"
    settings.parent.mkdir()
    settings.write_text(json.dumps({"env_kwargs": {"k_p": 20.0, "v_max": 0.6, "tasks": "x"}}))
    out = tmp_path / "cmp"
    argv = ["--runs", str(folders[0]), "--tracks", str(track), "--episodes", "1"]
    result = compare.main([*argv, "--followers", str(settings), "--out", str(out), "--no-plots"])
    base, tuned, agent = result["conditions"][0]["policies"]
    assert (tuned["label"], tuned["kind"]) == ("tuned follower (tuned)", "baseline")
    assert tuned["env_kwargs"] == base["env_kwargs"] | {"k_p": 20.0, "v_max": 0.6}
    assert agent["baseline"] == "baseline"
    # the higher gain follows the path more closely: the settings reached the follower
    assert tuned["stats"]["metrics"]["rms_path_error_mm"]["mean"] < (
        0.5 * base["stats"]["metrics"]["rms_path_error_mm"]["mean"]
    )
    settings.write_text("{}")
    with pytest.raises(ValueError, match="followers"):
        compare.plan(compare.parse_args(["--runs", str(folders[0]), "--followers", str(settings)]))


def test_curves_only_draws_without_driving(runs: tuple[list[Path], Path], tmp_path: Path) -> None:
    folders, _ = runs
    result = compare.main(["--runs", *map(str, folders), "--curves-only", "--out", str(tmp_path)])
    assert Path(result["curves_plot"]).is_file() and not (tmp_path / "episodes.jsonl").exists()
    saved = json.loads((tmp_path / "curves.json").read_text())
    assert [len(g["runs"]) for g in saved.values()] == [2]


def test_a_changed_preset_is_reported(runs: tuple[list[Path], Path], tmp_path: Path) -> None:
    folders, _ = runs
    run = tmp_path / folders[0].name
    shutil.copytree(folders[0], run)
    cfg = tt.RunConfig.load(run)
    assert compare.preset_drift(run, cfg) is None
    meta = json.loads((run / run_folder.META_FILE).read_text())
    assert meta["disturbances"] == run_folder.resolved_disturbances(cfg.env_kwargs)
    meta["disturbances"]["latency_steps"] = 3  # as if the preset had meant 3 steps then
    (run / run_folder.META_FILE).write_text(json.dumps(meta))
    note = compare.preset_drift(run, cfg)
    assert note is not None and "'latency_steps': (3, 0)" in note


def test_a_named_disturbance_setting_drops_the_training_mix(runs: tuple[list[Path], Path]) -> None:
    cfg = tt.RunConfig.load(runs[0][0])
    mixed = {**cfg.env_kwargs, "disturbances": "realistic", "clean_fraction": 0.5}
    cfg = dataclasses.replace(cfg, env_kwargs=mixed)
    assert compare._eval_kwargs(cfg, None, {})["clean_fraction"] == 0.5  # the run's own mix
    named = compare._eval_kwargs(cfg, "realistic", {})
    assert "clean_fraction" not in named and named["disturbances"] == "realistic"


def test_an_earlier_comparison_is_refused_unless_forced(
    runs: tuple[list[Path], Path],
    tmp_path: Path,
    usage_error: Callable[..., str],
    capsys: pytest.CaptureFixture[str],
) -> None:
    folders, _ = runs
    out = tmp_path / "cmp"
    argv = ["--runs", *map(str, folders), "--curves-only", "--out", str(out)]
    compare.main(argv)
    stale = out / "paths_SplineTracking-v1__none_thesis_1_slalom.png"  # an earlier track's
    stale.write_bytes(b"png")
    (out / "notes.txt").write_text("not a comparison's")
    err = usage_error(compare.main, argv)
    assert err.startswith(f"error: out: {str(out)!r} holds an earlier comparison (")
    assert "--force" in err
    assert stale.is_file()
    result = compare.main([*argv, "--force"])
    assert not stale.exists() and (out / "notes.txt").is_file()  # its own files only
    assert sorted(result["written"]) == [str(out / "curves.json"), str(out / "curves.png")]
    assert capsys.readouterr().out == f"wrote 2 files to {out}: curves.json, curves.png\n"


def test_the_default_output_is_a_new_folder(
    runs: tuple[list[Path], Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folders, _ = runs
    monkeypatch.chdir(tmp_path)
    argv = ["--runs", *map(str, folders), "--curves-only"]
    first, second = compare.main(argv), compare.main(argv)
    assert first["out"] != second["out"]
    for result in (first, second):
        out = Path(result["out"])
        assert out.parent == Path(compare.RESULTS_DIR) and out.name.startswith("comparison__")
        assert (out / "curves.json").is_file()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--runs", "nope"], "error: runs: run folder 'nope' has no config.yml"),
        (["--runs", "nope", "--tracks", "exmples"], "error: tracks must be one of"),
        (["--runs", "nope", "--episodes", "0"], "error: episodes must be >= 1, got 0"),
        (["--runs", "nope", "--force"], "error: force needs --out"),
        (["--runs", "nope", "--env-kwargs", '{"lat": 1}'], "error: env_kwargs: unknown"),
    ],
)
def test_a_bad_command_line_is_one_error_line(
    argv: list[str], message: str, refused_here: Callable[..., str]
) -> None:
    assert refused_here(compare.main, argv).startswith(message)  # before anything is written


def test_settings_that_change_an_agents_actions_are_refused_up_front(
    runs: tuple[list[Path], Path], tmp_path: Path, usage_error: Callable[..., str]
) -> None:
    folders, track = runs
    argv = ["--runs", str(folders[0]), "--tracks", str(track), "--out", str(tmp_path / "c")]
    argv += ["--env-kwargs", '{"dt": 0.01}']
    with pytest.raises(ValueError, match=r"env_kwargs: policy .* was trained with dt=0.02"):
        compare.plan(compare.parse_args(argv))
    assert """e.g. --env-kwargs '{"dt": 0.02}'""" in usage_error(compare.main, argv)
    assert not (tmp_path / "c").exists()


def test_an_error_inside_the_work_keeps_its_traceback(
    runs: tuple[list[Path], Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folders, track = runs

    def broken(*args: object, **kwargs: object) -> None:
        raise ValueError("a bug")

    monkeypatch.setattr(compare, "run_policy", broken)
    argv = ["--runs", str(folders[0]), "--tracks", str(track), "--out", str(tmp_path / "c")]
    with pytest.raises(ValueError, match="a bug"):
        compare.main(argv)
