"""python -m train.card: the card of a run's model, shipping it, updating a card, bad input."""

from __future__ import annotations

import json
import re
import runpy
import shutil
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
import baselines.rollout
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
    assert json.loads((shipped / "pf" / "env_id.json").read_text()) == {
        "env_id": "robotino_gym/PathFollowing-v0"
    }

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
        agent_card.write_card(
            agent_card.parse_args([*argv, str(shipped), *options(short_track_file)])
        )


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


def run_script(monkeypatch: pytest.MonkeyPatch) -> Callable[[list[str]], object]:
    """``python -m train.card ARGV``, run in this process (so that the test can patch what the
    script imports)."""

    def script(argv: list[str]) -> object:
        monkeypatch.setattr(sys, "argv", ["train.card", *argv])
        monkeypatch.delitem(sys.modules, "train.card", raising=False)  # runpy runs a new copy
        return runpy.run_module("train.card", run_name="__main__", alter_sys=True)

    return script


def no_measuring(*args: object, **kwargs: object) -> None:
    raise AssertionError("the claims were measured")


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--episodes", "0"], "episodes must be >= 1"),
        (["--metrics", "speed"], "metrics must be some of"),
        (["--min-success", "2"], "min_success must be in [0, 1]"),
        (["--sample-episodes", "0"], "sample_episodes must be an int >= 1"),
        (["--ship", "x"], "ship needs a run folder"),
        (["--tracks", "nowhere.json"], "tracks must be"),
        (["--tolerances", '{"speed": 1}'], "tolerances: unknown metric"),
    ],
)
def test_a_bad_command_line_is_a_usage_error_before_any_measuring(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    usage_error: Callable[..., str],
    argv: list[str],
    match: str,
) -> None:
    folder = tmp_path / "agent"
    shutil.copytree(AGENT, folder)
    shipped_card = (AGENT / agent_card.CARD_FILE).read_text()
    monkeypatch.setattr(baselines.rollout, "run_episodes", no_measuring)
    monkeypatch.setattr(agent_card, "run_episodes", no_measuring)
    with pytest.raises(ValueError, match=re.escape(match)):  # the library's error
        agent_card.write_card(agent_card.parse_args(["--folder", str(folder), *argv]))
    line = usage_error(agent_card.main, ["--folder", str(folder), *argv])
    assert match in line
    line = usage_error(run_script(monkeypatch), ["--folder", str(folder), *argv])
    assert match in line
    assert (folder / agent_card.CARD_FILE).read_text() == shipped_card


def test_a_folder_that_is_no_run_or_agent_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="folder must be a run folder"):
        agent_card.write_card(agent_card.parse_args(["--folder", str(tmp_path / "nowhere")]))


def test_shipping_over_another_model_is_refused_before_anything_is_copied(
    run: Path, tmp_path: Path, usage_error: Callable[..., str]
) -> None:
    dest = tmp_path / "pretrained" / "pf"
    dest.mkdir(parents=True)
    (dest / agent_card.MODEL_FILE).write_bytes(b"another model")
    argv = ["--folder", str(run), "--model", "final", "--ship", "pf", "--pretrained-dir"]
    line = usage_error(agent_card.main, [*argv, str(dest.parent)])
    assert "--force" in line
    assert sorted(p.name for p in dest.iterdir()) == [agent_card.MODEL_FILE]
    assert (dest / agent_card.MODEL_FILE).read_bytes() == b"another model"


@pytest.mark.parametrize(
    ("first", "second", "cid", "advice"),
    [
        ("a/heldout.json", "b/heldout.json", "heldout/none", "rename one"),
        ("examples", "b/examples.json", "examples/none", "rename the track file"),
        ("a/llsf.json", "llsf", "llsf/none", "rename the track file"),
    ],
)
def test_tracks_of_one_claim_id_are_a_usage_error(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    usage_error: Callable[..., str],
    short_track_file: Path,
    first: str,
    second: str,
    cid: str,
    advice: str,
) -> None:
    folder = tmp_path / "agent"
    shutil.copytree(AGENT, folder)
    shipped_card = (AGENT / agent_card.CARD_FILE).read_text()
    tracks = []
    for spec in (first, second):
        if spec in baselines.rollout.TRACK_SOURCES:
            tracks.append(spec)
            continue
        path = tmp_path / spec
        path.parent.mkdir(exist_ok=True)
        shutil.copyfile(short_track_file, path)
        tracks.append(str(path))
    monkeypatch.setattr(baselines.rollout, "run_episodes", no_measuring)
    monkeypatch.setattr(agent_card, "run_episodes", no_measuring)
    argv = ["--folder", str(folder), "--tracks", *tracks, "--disturbances", "none", "realistic"]
    line = usage_error(agent_card.main, argv)
    assert line == (
        f"error: tracks: {tracks[0]!r} and {tracks[1]!r} give the same claim id {cid!r}; {advice}\n"
    )
    assert (folder / agent_card.CARD_FILE).read_text() == shipped_card


def test_one_track_file_named_twice_is_one_claim(tmp_path: Path, short_track_file: Path) -> None:
    folder = tmp_path / "agent"
    shutil.copytree(AGENT, folder)
    path = tmp_path / "a" / "short.json"
    path.parent.mkdir()
    shutil.copyfile(short_track_file, path)
    again = str(tmp_path / "a" / "." / "short.json")
    args = agent_card.parse_args(["--folder", str(folder), "--tracks", str(path), again,
                                  "--disturbances", "none"])  # fmt: skip
    assert list(agent_card.prepare(args).commands) == ["short/none"]


def test_an_error_while_measuring_keeps_its_traceback(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, short_track_file: Path
) -> None:
    folder = tmp_path / "agent"
    shutil.copytree(AGENT, folder)
    shipped_card = (AGENT / agent_card.CARD_FILE).read_text()

    def broken(*args: object, **kwargs: object) -> None:
        raise ValueError("a bug inside the rollout")

    monkeypatch.setattr(baselines.rollout, "run_episodes", broken)
    monkeypatch.setattr(agent_card, "run_episodes", broken)
    argv = ["--folder", str(folder), *options(short_track_file)]
    with pytest.raises(ValueError, match="a bug inside the rollout"):
        agent_card.main(argv)
    with pytest.raises(ValueError, match="a bug inside the rollout"):
        run_script(monkeypatch)(argv)
    assert (folder / agent_card.CARD_FILE).read_text() == shipped_card


def test_a_card_does_not_change_the_env_id_its_model_records(
    run: Path, tmp_path: Path, short_track_file: Path, usage_error: Callable[..., str]
) -> None:
    """An --env that contradicts the record (the run's config.yml, the card it would replace)
    is refused before anything is copied or measured; shipping over an agent of another env id
    (--force) measures the new one under its own id, not the old card's."""
    shipped = tmp_path / "pretrained"
    ship = ["--folder", str(run), "--model", "final", "--ship", "pf", "--pretrained-dir"]
    ship += [str(shipped), *options(short_track_file)]
    message = usage_error(agent_card.main, [*ship, "--env", "PathFollowing-v1"])
    assert message.startswith("error: env: ") and "trained on PathFollowing-v0, not " in message
    assert not shipped.exists()
    agent = tmp_path / "agent"
    shutil.copytree(AGENT, agent)  # its card records PathFollowing-v0
    before = (agent / agent_card.CARD_FILE).read_text()
    update = ["--folder", str(agent), "--env", "SplineTracking-v1", *options(short_track_file)]
    assert "not SplineTracking-v1" in usage_error(agent_card.main, update)
    assert (agent / agent_card.CARD_FILE).read_text() == before
    # a folder whose old card names another env, replaced by a run of PathFollowing-v0
    (shipped / "pf").mkdir(parents=True)
    (shipped / "pf" / agent_card.CARD_FILE).write_text(json.dumps({"env_id": "SplineTracking-v1"}))
    (shipped / "pf" / "model.zip").write_bytes(b"another model")
    card = json.loads(agent_card.main([*ship, "--force"]).read_text())
    assert card["env_id"] == "PathFollowing-v0" and card["claims"][0]["holds"]
