"""The validation tracks: packaged file, its generator, distinctness from the comparison tracks,
clearance, the baseline on them, and their use as a task source and for model selection."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from baselines import rollout
from robotino_gym.envs import SplineTrackingEnv
from robotino_gym.envs.config import TASK_SOURCES, EnvConfig
from robotino_gym.envs.tasks import DEFAULT_A_MAX, DEFAULT_V_MAX
from robotino_gym.field import (
    ROBOT_RADIUS,
    LLSFField,
    check_track,
    example_tracks,
    thesis_tracks,
    validation_tracks,
)
from robotino_gym.field import validation as gen
from robotino_gym.trajectory import SplinePath


def _same(a, b) -> bool:
    return a.points.shape == b.points.shape and bool(np.allclose(a.points, b.points, atol=1e-3))


def test_packaged_file_loads():
    tracks = validation_tracks()
    assert 8 <= len(tracks) <= 12
    assert len({t.name for t in tracks}) == len(tracks)
    assert all(t.v_max == DEFAULT_V_MAX == 0.5 for t in tracks)
    assert all(t.a_max == DEFAULT_A_MAX == 0.35 for t in tracks)


def test_generator_rewrites_the_packaged_file_byte_for_byte(tmp_path):
    out = gen.main(["--out", str(tmp_path / "validation.json")])
    packaged = resources.files("robotino_gym.field").joinpath("data/validation.json")
    assert out.read_bytes() == packaged.read_bytes()
    assert gen.draw_validation_tracks() == validation_tracks()


@pytest.mark.parametrize(("name", "value"), [("seed", -1), ("seed", 1.5), ("n", 0), ("n", True)])
def test_generator_refuses_bad_arguments(name, value):
    with pytest.raises(ValueError, match=name):
        gen.draw_validation_tracks(**{name: value})


def test_tracks_differ_from_the_comparison_tracks_and_each_other():
    tracks = validation_tracks()
    comparison = example_tracks() + thesis_tracks()
    assert not {t.name for t in tracks} & {t.name for t in comparison}
    for i, t in enumerate(tracks):
        assert not any(_same(t, c) for c in comparison), t.name
        assert not any(_same(t, u) for u in tracks[i + 1 :]), t.name


def test_tracks_are_varied():
    tracks = validation_tracks()
    lengths = [SplinePath(t.points).length for t in tracks]
    assert min(lengths) < 2.0 and max(lengths) > 4.5
    assert len({t.name.split("_to_")[0] for t in tracks}) >= 6  # starts
    assert sum(len(t.waypoints) > 2 for t in tracks) >= len(tracks) // 2  # paths that bend


def test_tracks_keep_the_planners_clearance_on_the_default_field():
    """Track sources are driven on the default layout: every spline keeps the robot radius plus
    the planner's spline margin from its walls and machines."""
    field = LLSFField()
    for t in validation_tracks():
        assert check_track(t, field, robot_radius=ROBOT_RADIUS + 0.025) >= ROBOT_RADIUS + 0.025


def test_validation_is_a_task_source():
    assert "validation" in TASK_SOURCES and "validation" in rollout.TRACK_SOURCES
    EnvConfig(tasks="validation")
    env = SplineTrackingEnv(tasks="validation")
    assert env.tasks.track_names == [t.name for t in validation_tracks()]
    tasks, names = rollout.track_source("validation")
    assert tasks == "validation" and names == env.tasks.track_names


@pytest.mark.parametrize(
    ("disturbances", "names"),
    [("none", None), ("realistic", ["M6_to_M2", "T_to_M8"])],
)
def test_baseline_succeeds_on_validation_tracks(disturbances, names):
    """Every track without disturbances; with them, the shortest bending track and the longest
    (the full check: ``python -m baselines.evaluate --tracks validation --disturbances
    realistic``, 10 runs per track)."""
    names = names or [t.name for t in validation_tracks()]
    records = rollout.run_episodes(
        "baseline",
        "SplineTracking-v1",
        {"tasks": "validation", "disturbances": disturbances},
        names,
        episodes=1,
        seed=0,
        progress=False,
    )
    assert [r["track"] for r in records] == names
    for r in records:
        assert r["success"] and not r["collision"], r
        assert r["max_path_error_mm"] <= 20.0, r


def test_training_selects_on_validation_and_warns_on_comparison_tracks(monkeypatch, capsys):
    tt = pytest.importorskip("train.train")
    assert tt.Args().eval_tasks == "validation"
    assert tt.parse_args([]).eval_tasks == "validation"

    class Stop(Exception):
        pass

    def stop(*args, **kwargs):
        raise Stop

    monkeypatch.setattr(tt, "new_run_folder", stop)
    for tasks, warned in (("validation", False), ("thesis", True)):
        with pytest.raises(Stop):
            tt.train(tt.Args(eval_tasks=tasks))
        out = capsys.readouterr().out
        assert ("comparison tracks" in out) is warned, out
