"""The shipped agents load with their recorded settings and do what their cards claim.

Every ``train/pretrained/*/card.json`` (format: ``train/pretrained/README.md``) is checked for
its fields and against the files beside it; each of its claims is re-measured on its sample (the
first episodes of the claim command's first track) in the default suite, and in full with
``-m slow``. A claim that does not hold fails; the ones known to fail are listed in
:data:`KNOWN_FAILING` and marked ``xfail(strict=True)``, so that they are seen in every run and
a fixed one must be taken off the list.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path
from typing import Any

import pytest

import robotino_gym
from baselines import evaluate

pytest.importorskip("stable_baselines3")
from baselines import rollout, saved_model
from robotino_gym.scripting import canonical_env_id
from train import card as agent_card
from train import train as tt

PRETRAINED = Path(__file__).resolve().parents[1] / "train" / "pretrained"
CARDS = sorted(PRETRAINED.glob(f"*/{agent_card.CARD_FILE}"))
#: Claims every shipped agent makes: success and errors on the comparison tracks with and
#: without disturbances, and on held-out random LLSF tasks.
REQUIRED_CLAIMS = tuple(
    f"{tracks}/{dist}" for tracks in agent_card.DEFAULT_TRACKS for dist in ("none", "realistic")
)
#: ``(agent, claim id) -> reason`` of the claims known not to hold (see the agent's card).
KNOWN_FAILING: dict[tuple[str, str], str] = {}


def load(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text())


def claim_params() -> list[Any]:
    params = []
    for path in CARDS:
        name = path.parent.name
        for claim in load(path)["claims"]:
            reason = KNOWN_FAILING.get((name, claim["id"]))
            marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
            params.append(pytest.param(path, claim["id"], id=f"{name}:{claim['id']}", marks=marks))
    return params


def get_claim(path: Path, claim_id: str) -> dict[str, Any]:
    return next(c for c in load(path)["claims"] if c["id"] == claim_id)


def command_args(command: str, prefix: tuple[str, ...]) -> list[str]:
    argv = shlex.split(command)
    assert tuple(argv[: len(prefix)]) == prefix, command
    return argv[len(prefix) :]


# ============================================================================ the cards
def test_every_shipped_agent_has_a_card() -> None:
    agents = sorted(p.parent for p in PRETRAINED.glob(f"*/{agent_card.MODEL_FILE}"))
    assert agents, "no shipped agents"
    assert [p.parent for p in CARDS] == agents


def test_known_failing_claims_name_existing_claims() -> None:
    ids = {(p.parent.name, c["id"]) for p in CARDS for c in load(p)["claims"]}
    assert set(KNOWN_FAILING) <= ids


@pytest.mark.parametrize("path", CARDS, ids=[p.parent.name for p in CARDS])
def test_card_fields_match_the_agent_folder(path: Path) -> None:
    card = load(path)
    folder = path.parent
    assert list(card) == list(agent_card.CARD_FIELDS)
    assert card["card_format"] == agent_card.CARD_FORMAT
    assert card["name"] == folder.name
    for key in agent_card.REQUIRED_FIELDS:
        assert card[key] is not None, key
    assert f"robotino_gym/{card['env_id']}" in robotino_gym.ENV_IDS
    assert card["algo"] in saved_model.ALGOS
    assert card["model"] in ("best", "final")
    assert isinstance(card["seed"], int) and isinstance(card["timesteps"], int)
    if card["model_timesteps"] is not None:
        assert 0 < card["model_timesteps"] <= card["timesteps"]
    assert card["train_minutes"] > 0
    # the files the claims were measured with are the ones in the folder
    assert card["files"] == agent_card.file_digests(folder)
    assert set(card["files"]) >= {agent_card.MODEL_FILE, saved_model.TRAINING_SETTINGS_FILE}
    trained = load(folder / saved_model.TRAINING_SETTINGS_FILE)
    assert card["env_kwargs"] == trained
    # the training command trains this agent: env, algorithm, seed, budget, env settings
    args = tt.parse_args(command_args(card["command"], agent_card.TRAIN_PREFIX))
    assert canonical_env_id(args.env) == f"robotino_gym/{card['env_id']}"
    assert (args.algo, args.seed) == (card["algo"], card["seed"])
    assert args.timesteps in (None, card["timesteps"])
    assert args.env_kwargs.items() <= trained.items()


@pytest.mark.parametrize("path", CARDS, ids=[p.parent.name for p in CARDS])
def test_card_claims_are_complete_and_consistent(path: Path) -> None:
    card = load(path)
    trained = card["env_kwargs"]
    claims = card["claims"]
    assert {c["id"] for c in claims} >= set(REQUIRED_CLAIMS)
    assert len({c["id"] for c in claims}) == len(claims)
    for claim in claims:
        run = agent_card.parse_claim_command(claim["command"])
        where = f"{card['name']} {claim['id']}"
        assert run.policy == f"train/pretrained/{card['name']}/model.zip", where
        assert run.env_id == card["env_id"] and run.algo == card["algo"], where
        dist = run.env_kwargs["disturbances"]
        assert agent_card.claim_id(run.tracks_spec, dist) == claim["id"], where
        if run.tracks_spec == "llsf":
            assert run.seed >= agent_card.DEFAULT_LLSF_SEED, f"{where}: seeds not held out"
        for key in saved_model.ACTION_MEANING_FIELDS:  # the settings the agent was trained with
            if key in trained:
                assert run.env_kwargs[key] == trained[key], (where, key)
        for part in (claim, claim["sample"]):
            metrics = part["metrics"]
            assert "success_rate" in metrics, where
            # every agent must succeed: the bound is a requirement, never loosened
            assert metrics["success_rate"]["at_least"] >= agent_card.DEFAULT_MIN_SUCCESS, where
            for name, entry in metrics.items():
                assert name in agent_card.claimable_metrics(), (where, name)
                assert ("at_least" in entry) != ("at_most" in entry), (where, name)
                assert entry["holds"] == agent_card.within(entry, entry["value"]), (where, name)
        assert claim["holds"] == all(m["holds"] for m in claim["metrics"].values()), where
        sample = claim["sample"]
        names = [rollout.track_label(t) for t in run.tracks]
        assert sample["tracks"] and set(sample["tracks"]) <= set(names), where
        assert 1 <= sample["episodes"] <= run.episodes, where
        assert claim["measured"]["episodes"] == len(run.tracks) * run.episodes, where
    assert card["failing_claims"] == agent_card.failing_claims(claims)


# ============================================================================ the claims
def recorded_failures(claim: dict[str, Any]) -> list[str]:
    return agent_card.check(claim["metrics"], {k: e["value"] for k, e in claim["metrics"].items()})


@pytest.mark.parametrize(("path", "claim_id"), claim_params())
def test_claim_holds_on_its_sample(path: Path, claim_id: str) -> None:
    """Re-measure the claim's sample, check it against the sample's bounds, and the claim's
    recorded figures against the claim's bounds."""
    claim = get_claim(path, claim_id)
    sample = claim["sample"]
    records = agent_card.run_claim(claim["command"], sample["tracks"], sample["episodes"])
    measured = agent_card.measure(records, list(sample["metrics"]))
    failures = [f"sample: {t}" for t in agent_card.check(sample["metrics"], measured)]
    failures += [f"recorded: {t}" for t in recorded_failures(claim)]
    assert not failures, f"{path.parent.name} {claim_id} does not hold: " + "; ".join(failures)


@pytest.mark.slow
@pytest.mark.parametrize(("path", "claim_id"), claim_params())
def test_claim_holds_in_full(path: Path, claim_id: str) -> None:
    """Re-measure the claim's whole command and check every figure against its bound."""
    claim = get_claim(path, claim_id)
    measured = agent_card.measure(agent_card.run_claim(claim["command"]), list(claim["metrics"]))
    failures = agent_card.check(claim["metrics"], measured)
    assert not failures, f"{path.parent.name} {claim_id} does not hold: " + "; ".join(failures)


def test_claims_measure_what_the_evaluate_command_writes(
    tmp_path: Path, short_track_file: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The in-process measurement of a claim command equals ``results.json`` of the command
    (run, as the commands are, from the repository root)."""
    monkeypatch.chdir(agent_card.REPO_ROOT)
    card = load(PRETRAINED / "ppo_residual_pathfollowing" / agent_card.CARD_FILE)
    command = agent_card.claim_command(
        PRETRAINED / "ppo_residual_pathfollowing" / agent_card.MODEL_FILE,
        card["env_id"], card["algo"], card["env_kwargs"], str(short_track_file), "none", 1, 3,
    )  # fmt: skip
    argv = command_args(command, agent_card.EVALUATE_PREFIX)
    written = evaluate.main([*argv, "--out", str(tmp_path), "--no-plots", "--no-progress"])
    run = agent_card.parse_claim_command(command)
    assert run.env_kwargs == written["env_kwargs"]
    assert (run.tracks, run.episodes, run.seed) == ([t["name"] for t in written["tracks"]], 1, 3)
    metrics = list(agent_card.DEFAULT_METRICS)
    assert agent_card.measure(agent_card.run_claim(command), metrics) == {
        m: written["overall"][m] for m in metrics
    }


# ============================================================================ behaviour
def agent_and_baseline(folder: str, env: str) -> tuple[dict, dict]:
    """One episode on lane_change each for the shipped agent and the baseline, both in the env
    settings recorded beside the agent."""
    settings = json.loads((PRETRAINED / folder / "env_kwargs.json").read_text())
    kwargs = {**settings, "tasks": "examples"}
    model = str(PRETRAINED / folder / "model.zip")
    agent, base = (
        rollout.run_episodes(p, env, kwargs, ["lane_change"], 1, seed=0, progress=False)[0]
        for p in (model, "baseline")
    )
    assert agent["success"] and base["success"]
    return agent, base


def test_path_following_agent_arrives_sooner_than_the_baseline_within_20_mm():
    agent, base = agent_and_baseline("ppo_residual_pathfollowing", "PathFollowing-v0")
    assert agent["transport_time_s"] < 0.8 * base["transport_time_s"]
    assert agent["max_path_error_mm"] < 20.0


def test_spline_tracking_agent_tracks_the_reference_closer_than_the_baseline():
    agent, base = agent_and_baseline("ppo_residual_splinetracking_realistic", "SplineTracking-v1")
    assert agent["rms_tracking_error_mm"] < 0.5 * base["rms_tracking_error_mm"]
    assert agent["max_path_error_mm"] < 10.0


def test_a_shipped_agent_refuses_other_action_settings():
    model = str(PRETRAINED / "ppo_residual_pathfollowing" / "model.zip")
    with pytest.raises(ValueError, match=r"time_warp=1.0 \(env: 0.5\)"):
        rollout.run_episodes(
            model, "PathFollowing-v0", {"action": "residual", "tasks": "examples"},
            ["lane_change"], 1, seed=0, progress=False,
        )  # fmt: skip
