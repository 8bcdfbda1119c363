"""baselines.saved_model: the env id a saved model was trained on, read from what lies beside it,
and the refusal to run it in another."""

from __future__ import annotations

import json
import runpy
import shutil
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from baselines import evaluate, saved_model
from baselines.saved_model import check_env_id, trained_env_id, write_env_id

pytest.importorskip("stable_baselines3")

PRETRAINED = Path(__file__).resolve().parents[1] / "train" / "pretrained"
SPLINE = PRETRAINED / "ppo_plain_splinetracking"  # card.json: SplineTracking-v1
PATH_V0 = PRETRAINED / "ppo_residual_pathfollowing"  # card.json: PathFollowing-v0
PATH_V1 = PRETRAINED / "ppo_plain_pathfollowing"  # card.json: PathFollowing-v1


def evaluate_script(monkeypatch: pytest.MonkeyPatch) -> Callable[[list[str]], object]:
    """``python -m baselines.evaluate ARGV``, its ``__main__`` block run in this process."""

    def script(argv: list[str]) -> object:
        monkeypatch.setattr(sys, "argv", ["baselines.evaluate", *argv])
        monkeypatch.delitem(sys.modules, "baselines.evaluate", raising=False)  # a new copy
        return runpy.run_module("baselines.evaluate", run_name="__main__", alter_sys=True)

    return script


# ------------------------------------------------------------------ what records the env id
def test_the_shipped_agents_record_their_cards_env_id() -> None:
    folders = sorted(p.parent for p in PRETRAINED.glob(f"*/{saved_model.MODEL_FILE}"))
    assert folders
    for folder in folders:
        card = json.loads((folder / saved_model.CARD_FILE).read_text())
        assert trained_env_id(folder / saved_model.MODEL_FILE) == f"robotino_gym/{card['env_id']}"


def test_the_env_id_is_read_beside_the_model_then_the_card_then_the_run(tmp_path: Path) -> None:
    run = tmp_path / "PathFollowing-v0__ppo__0__1"
    for name in ("best", "final", "checkpoints"):
        (run / name).mkdir(parents=True)
    best, checkpoint = run / "best" / "model.zip", run / "checkpoints" / "rl_model_8_steps.zip"
    for model in (best, checkpoint):
        model.write_bytes(b"")
    assert trained_env_id(best) is None  # a run folder without its config.yml
    (run / "config.yml").write_text("algo: ppo\nenv_id: robotino_gym/PathFollowing-v0\n")
    assert trained_env_id(best) is None  # nor its meta.json: not taken for a run folder
    (run / "meta.json").write_text("{}")
    assert trained_env_id(best) == "robotino_gym/PathFollowing-v0"
    assert trained_env_id(checkpoint) == "robotino_gym/PathFollowing-v0"
    (run / "best" / saved_model.CARD_FILE).write_text(json.dumps({"env_id": "PathFollowing-v1"}))
    assert trained_env_id(best) == "robotino_gym/PathFollowing-v1"
    assert write_env_id(best, "SplineTracking-v1") == run / "best" / saved_model.ENV_ID_FILE
    assert json.loads((run / "best" / "env_id.json").read_text()) == {
        "env_id": "robotino_gym/SplineTracking-v1"
    }
    assert trained_env_id(best) == "robotino_gym/SplineTracking-v1"
    # a model outside a run's model folders is not taken for the run's
    (run / "model.zip").write_bytes(b"")
    assert trained_env_id(run / "model.zip") is None
    bare = tmp_path / "model.zip"
    bare.write_bytes(b"")
    assert trained_env_id(bare) is None


def test_an_unreadable_run_config_records_nothing(tmp_path: Path) -> None:
    """The run's config.yml is the run's record, not one beside the model: one that cannot be
    read leaves the model without a recorded env id, as if it were not there."""
    (tmp_path / "best").mkdir()
    (tmp_path / "meta.json").write_text("{}")
    (tmp_path / "config.yml").write_text("env_id: [unclosed\n")
    assert trained_env_id(tmp_path / "best" / "model.zip") is None


def test_a_bad_record_is_refused_naming_its_file(tmp_path: Path) -> None:
    model = tmp_path / "model.zip"
    (tmp_path / "env_id.json").write_text('{"env_id": "CartPole-v1"}')
    with pytest.raises(ValueError, match=r"env_id.json' records env_id 'CartPole-v1', which must"):
        trained_env_id(model)
    (tmp_path / "env_id.json").write_text("{")
    with pytest.raises(ValueError, match=r"^policy: cannot read '.*env_id\.json'"):
        trained_env_id(model)
    with pytest.raises(ValueError, match="env must be one of"):
        write_env_id(model, "CartPole-v1")


def test_env_ids_are_compared_canonical() -> None:
    check_env_id("m", "SplineTracking-v1", "robotino_gym/SplineTracking-v1")
    check_env_id("m", None, "robotino_gym/PathFollowing-v1")  # no record: nothing to check
    with pytest.raises(ValueError) as refused:
        check_env_id("m", "robotino_gym/PathFollowing-v0", "PathFollowing-v1")
    assert str(refused.value) == (
        "policy 'm' was trained on PathFollowing-v0, not PathFollowing-v1; pass --env "
        "PathFollowing-v0"
    )


def test_the_loader_refuses_another_env_id() -> None:
    import gymnasium as gym

    env = gym.make("robotino_gym/PathFollowing-v1", action="twist")
    with pytest.raises(ValueError, match=r"trained on SplineTracking-v1, not PathFollowing-v1"):
        saved_model.load_policy(str(SPLINE), env)
    env.close()


# ---------------------------------------------------------------------- baselines.evaluate
@pytest.mark.parametrize(
    ("policies", "env", "trained"),
    [
        ([SPLINE], "PathFollowing-v1", "SplineTracking-v1"),  # the spaces match
        ([PATH_V0], "PathFollowing-v1", "PathFollowing-v0"),  # another version of the task
        (["baseline", PATH_V1], None, "PathFollowing-v1"),  # --env left at SplineTracking-v1
    ],
)
def test_evaluate_refuses_a_model_under_another_env_id(
    policies: list[Path | str],
    env: str | None,
    trained: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    usage_error: Callable[..., str],
) -> None:
    monkeypatch.chdir(tmp_path)  # where results/ would be made without --out
    argv = [a for p in policies for a in ("--policy", str(p))] + ["--no-progress"]
    argv += [] if env is None else ["--env", env]
    model = str(policies[-1])
    expected = (
        f"error: policy {model!r} was trained on {trained}, not {env or 'SplineTracking-v1'}; "
        f"pass --env {trained}\n"
    )
    # before: the spline tracker drove the path-following episodes without a word
    assert usage_error(evaluate_script(monkeypatch), argv) == expected
    assert usage_error(evaluate_script(monkeypatch), [*argv, "--out", "out"]) == expected
    assert list(tmp_path.iterdir()) == []


def test_evaluate_runs_a_model_under_its_own_env_id_or_one_that_records_none(
    tmp_path: Path, short_track_file: Path
) -> None:
    argv = ["--tracks", str(short_track_file), "--episodes", "1", "--disturbances", "none"]
    argv += ["--no-plots", "--no-progress"]
    result = evaluate.main(
        ["--policy", str(SPLINE), "--env", "SplineTracking-v1", *argv, "--out", str(tmp_path / "a")]
    )
    assert result["env"] == "robotino_gym/SplineTracking-v1"
    assert result["overall"]["episodes"] == 1
    # the same model without its card records no env id: it runs where its spaces fit, as before
    bare = tmp_path / "agent"
    bare.mkdir()
    for name in saved_model.AGENT_FILES:
        shutil.copyfile(SPLINE / name, bare / name)
    assert trained_env_id(bare / saved_model.MODEL_FILE) is None
    result = evaluate.main(
        ["--policy", str(bare), "--env", "PathFollowing-v1", *argv, "--out", str(tmp_path / "b")]
    )
    assert result["env"] == "robotino_gym/PathFollowing-v1"
    assert result["overall"]["episodes"] == 1
