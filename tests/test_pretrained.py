"""The shipped agents load with their recorded settings and do what their README says."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from baselines import evaluate

pytest.importorskip("stable_baselines3")
PRETRAINED = Path(__file__).resolve().parents[1] / "train" / "pretrained"


def run(folder: str, env: str, policy: str, **kwargs) -> dict:
    settings = json.loads((PRETRAINED / folder / "env_kwargs.json").read_text())
    records = evaluate.run_episodes(
        policy, env, {**settings, "tasks": "examples", **kwargs}, ["lane_change"], 1, seed=0,
        progress=False,
    )  # fmt: skip
    return records[0]


def test_path_following_agent_arrives_sooner_than_the_baseline_within_20_mm():
    model = str(PRETRAINED / "ppo_residual_pathfollowing" / "model.zip")
    agent = run("ppo_residual_pathfollowing", "PathFollowing-v0", model)
    base = run("ppo_residual_pathfollowing", "PathFollowing-v0", "baseline")
    assert agent["success"] and base["success"]
    assert agent["transport_time_s"] < 0.8 * base["transport_time_s"]
    assert agent["max_path_error_mm"] < 20.0


def test_spline_tracking_agent_tracks_the_reference_closer_than_the_baseline():
    model = str(PRETRAINED / "ppo_residual_splinetracking_realistic" / "model.zip")
    agent = run("ppo_residual_splinetracking_realistic", "SplineTracking-v0", model)
    base = run("ppo_residual_splinetracking_realistic", "SplineTracking-v0", "baseline")
    assert agent["success"] and base["success"]
    assert agent["rms_tracking_error_mm"] < 0.5 * base["rms_tracking_error_mm"]
    assert agent["max_path_error_mm"] < 10.0


def test_a_shipped_agent_refuses_other_action_settings():
    model = str(PRETRAINED / "ppo_residual_pathfollowing" / "model.zip")
    with pytest.raises(ValueError, match=r"time_warp=1.0 \(env: 0.5\)"):
        evaluate.run_episodes(
            model, "PathFollowing-v0", {"action": "residual", "tasks": "examples"},
            ["lane_change"], 1, seed=0, progress=False,
        )  # fmt: skip
