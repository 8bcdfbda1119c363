"""The shipped agents load with their recorded settings and do what their README says."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from baselines import evaluate

pytest.importorskip("stable_baselines3")
PRETRAINED = Path(__file__).resolve().parents[1] / "train" / "pretrained"


def agent_and_baseline(folder: str, env: str) -> tuple[dict, dict]:
    """One episode on lane_change each for the shipped agent and the baseline, both in the env
    settings recorded beside the agent."""
    settings = json.loads((PRETRAINED / folder / "env_kwargs.json").read_text())
    kwargs = {**settings, "tasks": "examples"}
    model = str(PRETRAINED / folder / "model.zip")
    agent, base = (
        evaluate.run_episodes(p, env, kwargs, ["lane_change"], 1, seed=0, progress=False)[0]
        for p in (model, "baseline")
    )
    assert agent["success"] and base["success"]
    return agent, base


def test_path_following_agent_arrives_sooner_than_the_baseline_within_20_mm():
    agent, base = agent_and_baseline("ppo_residual_pathfollowing", "PathFollowing-v0")
    assert agent["transport_time_s"] < 0.8 * base["transport_time_s"]
    assert agent["max_path_error_mm"] < 20.0


def test_spline_tracking_agent_tracks_the_reference_closer_than_the_baseline():
    agent, base = agent_and_baseline("ppo_residual_splinetracking_realistic", "SplineTracking-v0")
    assert agent["rms_tracking_error_mm"] < 0.5 * base["rms_tracking_error_mm"]
    assert agent["max_path_error_mm"] < 10.0


def test_a_shipped_agent_refuses_other_action_settings():
    model = str(PRETRAINED / "ppo_residual_pathfollowing" / "model.zip")
    with pytest.raises(ValueError, match=r"time_warp=1.0 \(env: 0.5\)"):
        evaluate.run_episodes(
            model, "PathFollowing-v0", {"action": "residual", "tasks": "examples"},
            ["lane_change"], 1, seed=0, progress=False,
        )  # fmt: skip
