"""The time-optimal bound against closed forms, the a_lat_max setting, python -m baselines.tune."""

import dataclasses
import json
import math
import runpy
import sys
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import baselines.rollout
import robotino_gym  # noqa: F401  (registers the environments)
from baselines import tune
from baselines.rollout import run_episodes
from robotino_gym.envs.config import EnvConfig
from robotino_gym.field.validation import packaged_paths
from robotino_gym.scripting import field_docs
from robotino_gym.trajectory import (
    CurvatureLimitedProfile,
    SinoidProfile,
    SplinePath,
    time_optimal_profile,
)

COS30 = math.sqrt(3.0) / 2.0  # forward speed per wheel speed of the two front wheels
L_WHEEL = 0.132  # [m]
SLALOM = [[1.0, 1.0], [1.5, 1.0], [1.5, 1.5], [1.0, 1.5], [1.0, 2.0], [1.5, 2.0]]


class Arc:
    """A circular arc of radius R, parametrised by arc length (exact, unlike a spline)."""

    def __init__(self, radius: float, length: float) -> None:
        self.radius, self.length = radius, length

    def derivatives(self, s):
        s = np.asarray(s, dtype=float)
        a, r = s / self.radius, self.radius
        pos = np.stack([r * np.sin(a), r * (1.0 - np.cos(a))], axis=-1)
        d1 = np.stack([np.cos(a), np.sin(a)], axis=-1)
        d2 = np.stack([-np.sin(a) / r, np.cos(a) / r], axis=-1)
        return pos, d1, d2


# ------------------------------------------------------------------------------- the bound
@pytest.mark.parametrize("grid_step", [0.3, 0.01, 0.0017])
def test_bound_straight_line_acceleration_only(grid_step):
    """Top speed not reached: accelerate half way, brake half way, t = 2 sqrt(L / a)."""
    length, a = 1.0, 1.0  # sqrt(a L) = 1 m/s < 1 / cos 30 = 1.155 m/s
    p = time_optimal_profile(SplinePath([[0.0, 0.0], [length, 0.0]]), a, 1.0, grid_step=grid_step)
    assert p.duration == pytest.approx(2.0 * math.sqrt(length / a), rel=1e-9)
    # the peak lies between nodes unless a node is at L / 2
    ds = p.s[1] - p.s[0]
    assert math.sqrt(a * (length - ds)) * (1 - 1e-12) <= p.v_peak <= math.sqrt(a * length)
    assert p.v[0] == 0.0 and p.v[-1] == 0.0


@pytest.mark.parametrize("length, a", [(3.0, 1.0), (5.5, 0.35), (2.0, 5.886)])
def test_bound_straight_line_trapezoid_at_the_wheel_limit(length, a):
    """Forward, the two front wheels carry cos 30 of the speed: v = w_max / cos 30."""
    w_max = 0.942
    v = w_max / COS30
    assert a * length > v**2  # the top speed is reached
    p = time_optimal_profile(SplinePath([[0.0, 0.0], [length, 0.0]]), a, w_max)
    assert p.duration == pytest.approx(length / v + v / a, rel=1e-9)
    assert p.v_peak == pytest.approx(v, rel=1e-9)


def test_bound_trapezoid_with_a_translation_limit():
    p = time_optimal_profile(SplinePath([[0.0, 0.0], [3.0, 0.0]]), 1.0, v_max=0.5, grid_step=0.37)
    assert p.duration == pytest.approx(3.0 / 0.5 + 0.5 / 1.0, rel=1e-12)


@pytest.mark.parametrize("radius", [0.2, 0.5, 2.0])
def test_bound_circular_arc(radius):
    """Constant curvature: yaw rate v / R, wheel j at v |cos(Theta_j) + l / R|; a trapezoid."""
    w_max, a, length = 0.942, 2.0, 3.0
    worst = max(abs(math.cos(math.radians(t)) + L_WHEEL / radius) for t in (150, 270, 30))
    v = w_max / worst
    p = time_optimal_profile(Arc(radius, length), a, w_max)
    assert p.duration == pytest.approx(length / v + v / a, rel=1e-9)
    np.testing.assert_allclose(p.limit, v, rtol=1e-12)


def test_bound_is_below_the_profiles_and_consistent():
    path = SplinePath(SLALOM)
    a = 1.0
    p = time_optimal_profile(path, a, 0.942, grid_step=0.002)
    ds = p.s[1] - p.s[0]
    assert np.all(p.v <= p.limit * (1 + 1e-12))
    assert np.all(np.abs(np.diff(p.v**2)) <= 2 * a * ds * (1 + 1e-9))
    assert np.all(np.diff(p.t) > 0) and p.t[-1] == p.duration
    curvature = CurvatureLimitedProfile(
        path, 1.0, a, a_lat_max=100.0, wheel_speed_max=0.942, yaw_rate_max=100.0
    )
    assert p.duration < curvature.duration
    # a finer grid changes the bound by little
    fine = time_optimal_profile(path, a, 0.942, grid_step=0.0005)
    assert fine.duration == pytest.approx(p.duration, rel=2e-3)
    straight = SinoidProfile(4.0, 0.942 / COS30, a)
    line = time_optimal_profile(SplinePath([[0.0, 0.0], [4.0, 0.0]]), a, 0.942)
    assert line.duration < straight.duration


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"a_max": 0.0}, "a_max"),
        ({"a_max": math.nan}, "a_max"),
        ({"wheel_speed_max": -1.0}, "wheel_speed_max"),
        ({"v_max": math.inf}, "v_max"),
        ({"grid_step": 0.0}, "grid_step"),
        ({"wheel_distance": "x"}, "wheel_distance"),
        ({"wheel_directions": []}, "wheel_directions"),
    ],
)
def test_bound_bad_input(kwargs, name):
    args = {"a_max": 1.0, **kwargs}
    with pytest.raises(ValueError, match=name):
        time_optimal_profile(SplinePath(SLALOM), **args)


# ------------------------------------------------------------------------------- a_lat_max
def test_a_lat_max_reaches_the_curvature_profile():
    env = gym.make("robotino_gym/PathFollowing-v1", profile="curvature", a_lat_max=2.5)
    env.reset(seed=3)
    assert env.unwrapped.episode.reference.profile.a_lat_max == 2.5
    env.close()
    with pytest.raises(ValueError, match=r"a_lat_max .*profile='curvature'"):
        EnvConfig(a_lat_max=2.5)
    with pytest.raises(ValueError, match=r"a_lat_max must be a finite number in \[0.001, 20.0\]"):
        EnvConfig(profile="curvature", a_lat_max=0.0)
    assert EnvConfig(profile="curvature").a_lat_max is None


# ------------------------------------------------------------------------------- the tuner
def test_batch_driver_matches_the_single_env_evaluation():
    args = tune.Args()
    params = {"profile": "curvature", "v_max": 0.9, "a_max": 2.0, "a_lat_max": 3.0, "k_p": 15.0}
    kwargs = tune.env_kwargs_of(params, args)
    tasks, skipped, _ = tune.llsf_tasks(args, 1000, 2)
    assert skipped == []
    batch = tune.drive(kwargs, tasks, batch_size=1)
    single = run_episodes(
        "baseline", "PathFollowing-v1", {**kwargs, "tasks": "llsf"}, None, 2, 1000, progress=False
    )
    for b, s in zip(batch, single, strict=True):
        assert b["task"] == s["task"]
        for key in ("transport_time_s", "max_path_error_mm", "success"):
            assert b[key] == s[key]


def test_llsf_tasks_skip_excluded_tracks():
    excluded = packaged_paths()
    args = tune.Args()
    first, _, paths = tune.llsf_tasks(args, 1001, 1)
    assert [t.seed for t in first] == [1001]
    tasks, skipped, _ = tune.llsf_tasks(args, 1001, 2, avoid=[*excluded, *paths])
    assert skipped == [1001]
    assert [t.seed for t in tasks] == [1002, 1003]


def test_tiny_tune_run(tmp_path, capsys, usage_error):
    out = tmp_path / "tune"
    argv = ["--trials", "3", "--train-tasks", "2", "--holdout-tasks", "2", "--budget-minutes",
            "1", "--out", str(out), "--no-progress"]  # fmt: skip
    summary = tune.main(argv)
    trials = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    assert [t["trial"] for t in trials] == [0, 1, 2]
    assert trials[0]["params"] == tune.DEFAULT_FOLLOWER
    best = json.loads((out / "best.json").read_text())
    assert best["max_deviation_mm"] <= 20.0 and best["success_rate"] == 1.0
    assert best["value"] == min(t["value"] for t in trials if t["feasible"])
    EnvConfig.from_kwargs(**best["env_kwargs"])  # usable as env settings as they are
    assert json.loads((out / "summary.json").read_text()) == json.loads(json.dumps(summary))
    rows = {(r["group"], r["track"]): r for r in summary["evaluation"]["tracks"]}
    assert ("thesis", "thesis_1_slalom") in rows and ("holdout", "llsf") in rows
    for row in rows.values():
        assert 0 < row["bound_s"] < row["default"]["mean_time_s"]
        assert row["tuned"]["mean_time_s"] > row["bound_s"]
    budget = summary["budget"]
    assert budget["trials"] == 3 and budget["search_episodes"] == 6
    printed = capsys.readouterr().out
    assert "bound s" in printed and "budget: search 3 trials" in printed

    # an existing record is not run into without --resume; with it, nothing is repeated
    assert "--resume" in usage_error(tune.main, argv)
    again = tune.main([*argv, "--resume"])
    assert len((out / "trials.jsonl").read_text().splitlines()) == 3
    assert again["best"] == summary["best"]
    assert again["evaluation"]["tracks"] == summary["evaluation"]["tracks"]


#: A search of one trial on one training task, no held-out tasks.
TINY = ["--trials", "1", "--train-tasks", "1", "--holdout-tasks", "0", "--budget-minutes", "1",
        "--no-progress"]  # fmt: skip


def run_script(monkeypatch: pytest.MonkeyPatch) -> Callable[[list[str]], object]:
    """``python -m baselines.tune ARGV``, run in this process (so that the test can patch what
    the script imports)."""

    def script(argv: list[str]) -> object:
        monkeypatch.setattr(sys, "argv", ["baselines.tune", *argv])
        monkeypatch.delitem(sys.modules, "baselines.tune", raising=False)  # runpy: a new copy
        return runpy.run_module("baselines.tune", run_name="__main__", alter_sys=True)

    return script


def _snapshot(path: Path) -> dict[str, str] | str | None:
    """The files of a folder, a file's text, or ``None`` if nothing is there."""
    if path.is_dir():
        return {p.name: p.read_text() for p in sorted(path.iterdir())}
    return path.read_text() if path.exists() else None


@pytest.mark.parametrize(
    ("record", "more", "message"),
    [
        pytest.param(
            {"key": "x", "trial": 0}, [], "already holds 1 trial(s); pass --resume", id="trials"
        ),
        pytest.param(
            {"key": "x", "trial": 0}, ["--resume"], "were run with other settings", id="resume"
        ),
        pytest.param(None, [], "is not a folder", id="out-file"),
        pytest.param(
            None,
            ["--holdout-tasks", "1", "--holdout-seed", "1001"],
            "overlap the training seeds",
            id="holdout-overlap",
        ),
    ],
)
def test_bad_settings_are_a_usage_error_before_anything_is_written(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    usage_error: Callable[..., str],
    record: dict | None,
    more: list[str],
    message: str,
) -> None:
    out = tmp_path / "tune"
    if message == "is not a folder":
        out.write_text("a file")
    elif record is not None:
        out.mkdir()
        (out / tune.TRIALS_FILE).write_text(json.dumps(record) + "\n")
    else:  # the held-out tasks overlap once seed 1000 is skipped: 1000 is in the training range
        monkeypatch.setattr(tune, "packaged_paths", lambda: [_waypoints(1000)])
    before = _snapshot(out)

    def no_trials(*args: object, **kwargs: object) -> None:
        raise AssertionError("a trial was run")

    monkeypatch.setattr(tune, "drive", no_trials)
    argv = [*TINY, "--out", str(out), *more]
    assert message in usage_error(tune.main, argv)
    if "overlap" not in message:  # the script itself (that one needs this module's patch)
        monkeypatch.setattr(baselines.rollout, "append_record", no_trials)
        assert message in usage_error(run_script(monkeypatch), argv)
    assert _snapshot(out) == before


def _waypoints(seed: int) -> np.ndarray:
    env = gym.make(tune.ENV_ID, tasks="llsf")
    env.reset(seed=seed)
    waypoints = np.asarray(env.unwrapped.episode.path.waypoints, dtype=float)
    env.close()
    return waypoints


def test_an_error_during_the_tuning_keeps_its_traceback(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(*args: object, **kwargs: object) -> None:
        raise ValueError("a bug inside the search")

    monkeypatch.setattr(tune, "append_record", broken)
    monkeypatch.setattr(baselines.rollout, "append_record", broken)  # for the script's own copy
    argv = [*TINY, "--comparison-episodes", "1", "--out", str(tmp_path / "tune")]
    with pytest.raises(ValueError, match="a bug inside the search"):
        tune.main(argv)
    with pytest.raises(ValueError, match="a bug inside the search"):
        run_script(monkeypatch)(argv)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--train-tasks", "0"], "--train-tasks must be an int >= 1"),
        (["--trials", "0"], "--trials must be an int >= 1"),
        (["--budget-minutes", "-1"], "--budget-minutes must be a number > 0"),
        (["--budget-minutes", "nan"], "--budget-minutes must be a number > 0"),
        (["--max-deviation-mm", "0"], "--max-deviation-mm must be in"),
        (["--bound-a-max", "0"], "--bound-a-max must be a number > 0"),
        (["--holdout-seed", "1010"], "overlap the training seeds 1000-1063"),
        (["--profiles", "ramp", "ramp"], "--profiles must name distinct profiles"),
        (["--profiles", "spline"], "invalid choice"),
        (["--disturbances", "some"], "invalid choice"),
        (["--budget", "1"], "unrecognized arguments"),  # no abbreviations
        (["--train-tasks", "two"], "invalid int value"),
    ],
)
def test_bad_arguments(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        tune.parse_args(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_help_documents_every_option(capsys):
    with pytest.raises(SystemExit):
        tune.parse_args(["--help"])
    text = capsys.readouterr().out
    for f in dataclasses.fields(tune.Args):
        assert "--" + f.name.replace("_", "-") in text
    docs = field_docs(tune.Args)
    assert set(docs) == {f.name for f in dataclasses.fields(tune.Args)}
