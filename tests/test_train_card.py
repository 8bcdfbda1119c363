"""python -m train.card: the card of a run's model, shipping it, updating a card, bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
from train import card as agent_card
from train import run_folder
from train import train as tt

AGENT = agent_card.PRETRAINED_DIR / "ppo_residual_pathfollowing"


@pytest.fixture
def run(tmp_path: Path) -> Path:
    """A run folder of train.train around the shipped path-following agent (its final model)."""
    folder = tmp_path / "runs" / "PathFollowing-v0__ppo__0__1"
    tt.RunConfig(
        algo="ppo",
        env_id="robotino_gym/PathFollowing-v0",
        seed=0,
        n_envs=8,
        total_timesteps=2_000_000,
        env_kwargs={"action": "residual", "time_warp": 1.0},
        eval_env_kwargs={"action": "residual", "time_warp": 1.0, "tasks": "examples"},
        hyperparams={"policy": "MlpPolicy"},
        args={"algo": "ppo", "env": "PathFollowing-v0", "seed": 0},
    ).save(folder)
    (folder / run_folder.META_FILE).write_text(
        json.dumps(
            {
                "git": {"commit": "0123abcd", "dirty": False},
                "command": ["/x/train/train.py", "--env", "PathFollowing-v0", "--seed", "0"],
            }
        )
    )
    (folder / run_folder.STATS_FILE).write_text(
        json.dumps({"timesteps": 2_000_000, "wall_time_s": 660})
    )
    (folder / "final").mkdir()
    for name in agent_card.AGENT_FILES:
        shutil.copyfile(AGENT / name, folder / "final" / name)
    return folder


def options(track: Path, *more: str) -> list[str]:
    return ["--tracks", str(track), "--disturbances", "none", *more]


def test_ship_copies_the_model_and_writes_its_card(
    run: Path, tmp_path: Path, short_track_file: Path
) -> None:
    shipped = tmp_path / "pretrained"
    argv = ["--folder", str(run), "--model", "final", "--ship", "pf", "--pretrained-dir"]
    path = agent_card.main([*argv, str(shipped), *options(short_track_file)])
    assert path == shipped / "pf" / agent_card.CARD_FILE
    card = json.loads(path.read_text())
    assert card["files"] == agent_card.file_digests(AGENT)
    assert {k: card[k] for k in ("env_id", "algo", "seed", "timesteps", "model")} == {
        "env_id": "PathFollowing-v0",
        "algo": "ppo",
        "seed": 0,
        "timesteps": 2_000_000,
        "model": "final",
    }
    assert card["model_timesteps"] == 2_000_000 and card["train_minutes"] == 11.0
    assert card["command"] == "python -m train.train --env PathFollowing-v0 --seed 0"
    assert (card["git_commit"], card["git_dirty"]) == ("0123abcd", False)
    assert card["env_kwargs"] == {"action": "residual", "time_warp": 1.0}
    (claim,) = card["claims"]
    assert claim["id"] == "short/none" and claim["holds"]
    assert f"--policy {shipped / 'pf' / 'model.zip'}" in claim["command"]
    assert '--env-kwargs \'{"action": "residual", "time_warp": 1.0}\'' in claim["command"]
    assert claim["sample"] == {**claim["sample"], "tracks": ["short_bend"], "episodes": 1}
    assert card["failing_claims"] == []

    # the agent folder alone: the record comes from its card, the claims are re-measured
    update = ["--folder", str(shipped / "pf"), "--notes", "x", "--seed", "5"]
    again = agent_card.main([*update, *options(short_track_file)])
    updated = json.loads(again.read_text())
    assert updated["notes"] == "x" and updated["command"] == card["command"]
    assert updated["claims"][0]["command"].endswith("--seed 5 --env-kwargs " + (
        "'{\"action\": \"residual\", \"time_warp\": 1.0}'"))  # fmt: skip

    # another model is not shipped over this one without --force
    (run / "final" / "env_kwargs.json").write_text('{"time_warp": 1.0, "action": "residual"}')
    with pytest.raises(ValueError, match="--force"):
        agent_card.main([*argv, str(shipped), *options(short_track_file)])


def test_a_failing_claim_is_written_and_marked(tmp_path: Path, short_track_file: Path) -> None:
    folder = tmp_path / "agent"
    shutil.copytree(AGENT, folder, ignore=shutil.ignore_patterns(agent_card.CARD_FILE))
    argv = ["--folder", str(folder), "--env", "PathFollowing-v0", "--algo", "ppo",
            "--train-seed", "0", "--timesteps", "10", "--model", "final", "--train-minutes", "1",
            "--command", "python -m train.train", "--min-success", "1.0",
            "--metrics", "success_rate", "goal_error_mm"]  # fmt: skip
    card = json.loads(agent_card.main(argv + options(short_track_file)).read_text())
    assert card["claims"][0]["metrics"]["success_rate"] == {
        "value": 1.0, "at_least": 1.0, "holds": True
    }  # fmt: skip
    assert set(card["claims"][0]["metrics"]) == {"success_rate", "goal_error_mm"}
    card["claims"][0]["metrics"]["goal_error_mm"]["at_most"] = 0.0
    assert agent_card.failing_claims(card["claims"])[0].startswith("short/none: goal_error_mm")


def test_bounds() -> None:
    assert agent_card.bound("success_rate", 0.9) == {"value": 0.9, "at_least": 0.98, "holds": False}
    assert agent_card.bound("rms_path_error_mm", 1.5) == {
        "value": 1.5, "at_most": 1.9, "holds": True
    }  # fmt: skip
    assert agent_card.bound("transport_time_s", 10.0)["at_most"] == 10.6
    tol = agent_card.resolve_tolerances({"transport_time_s": 0.5})
    assert agent_card.bound("transport_time_s", 10.0, tolerances=tol)["at_most"] == 15.0
    assert agent_card.check({"x": {"at_most": 1.0}}, {"x": 1.5}) == ["x 1.5 (bound <= 1.0)"]


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--ship", "x"], "ship needs a run folder"),
        (["--tolerances", '{"speed": 1}'], "tolerances: unknown metric"),
        (["--episodes", "0"], "episodes must be >= 1"),
        (["--tracks", "nowhere.json"], "tracks must be"),
        (["--metrics", "speed"], "metrics must be some of"),
    ],
)
def test_bad_input_names_the_option(tmp_path: Path, argv: list[str], match: str) -> None:
    folder = tmp_path / "agent"
    shutil.copytree(AGENT, folder)
    with pytest.raises(ValueError, match=match):
        agent_card.write_card(agent_card.parse_args(["--folder", str(folder), *argv]))
    with pytest.raises(ValueError, match="folder must be a run folder"):
        agent_card.write_card(agent_card.parse_args(["--folder", str(tmp_path / "nowhere")]))


def test_an_agent_without_record_or_card_needs_the_options(tmp_path: Path) -> None:
    folder = tmp_path / "agent"
    shutil.copytree(AGENT, folder, ignore=shutil.ignore_patterns(agent_card.CARD_FILE))
    with pytest.raises(ValueError, match="--env, --algo, --train-seed"):
        agent_card.write_card(agent_card.parse_args(["--folder", str(folder)]))


def test_options_are_not_abbreviated() -> None:
    with pytest.raises(SystemExit):
        agent_card.parse_args(["--fold", str(AGENT)])


@pytest.mark.parametrize(
    ("command", "match"),
    [
        ("python -m train.train --seed 0", "must start with"),
        ("python -m baselines.evaluate --policy baseline", "one model"),
        ("python -m baselines.evaluate --policy a.zip --bogus", "rejects"),
    ],
)
def test_bad_claim_commands(command: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        agent_card.parse_claim_command(command)
