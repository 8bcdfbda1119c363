"""train.heldout: held-out LLSF tasks apart from the runs' training pools, the comparison and
validation tracks; refusal of runs whose training tasks cannot be enumerated."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from stable_baselines3.common.callbacks import BaseCallback

from robotino_gym.envs.sb3 import make_sb3_vec_env
from robotino_gym.field import (
    ROBOT_RADIUS,
    LLSFField,
    Track,
    check_track,
    example_tracks,
    load_tracks,
    thesis_tracks,
    validation_tracks,
)
from robotino_gym.field.validation import keeps_clearance
from train import heldout as ho
from train import train as tt

ENV = "SplineTracking-v1"
POOL = 8
RUN_SEED = 0
#: Candidates from this seed on include a task of the run's pool (seed 1021) and a validation
#: track (seed 1017).
CANDIDATE_SEED = 1010
TASKS = 12


def _run(root: Path, name: str, **changes) -> Path:
    """A run folder holding the config.yml train.train would write for these arguments."""
    args = tt.Args(env=ENV, n_envs=2, timesteps=1000, seed=RUN_SEED, task_pool=POOL)
    cfg = tt.RunConfig.from_args(tt.Args(**(vars(args) | changes)))
    run = root / name
    run.mkdir()
    cfg.save(run)
    return run


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _run(tmp_path_factory.mktemp("heldout"), "run")


def _pool(run: Path) -> list[np.ndarray]:
    """The run's training pool, built independently of train.heldout."""
    cfg = tt.RunConfig.load(run)
    env = make_sb3_vec_env(
        cfg.env_id, cfg.n_envs, seed=cfg.seed, task_pool=cfg.args["task_pool"], **cfg.env_kwargs
    )
    env.reset()
    return [np.asarray(ep.path.waypoints) for ep in env.env.core.tables.episodes]


def _near(a: np.ndarray, b: np.ndarray, tol: float = 1e-3) -> bool:
    return a.shape == b.shape and float(np.max(np.abs(a - b))) <= tol


def test_help_documents_every_option() -> None:
    text = " ".join(ho.build_parser(ho.Args, "python -m train.heldout").format_help().split())
    for option in ("--runs", "--tasks", "--seed", "--max-draws", "--out", "--force"):
        assert option in text
    assert "task_pool 0" in text and "resumed run" in text
    args = ho.parse_args(["--runs", "a", "b"])
    assert (args.runs, args.tasks, args.seed, args.out) == (
        ["a", "b"],
        200,
        90_000,
        "runs/heldout.json",
    )
    with pytest.raises(SystemExit):
        ho.parse_args([])  # --runs is required


def test_written_tasks_are_held_out_from_the_pool(
    run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "sub" / "heldout.json"
    argv = ["--runs", str(run), "--tasks", str(TASKS), "--seed", str(CANDIDATE_SEED)]
    assert ho.main([*argv, "--out", str(out)]) == out
    text = capsys.readouterr().out

    tracks = load_tracks(out)
    assert len(tracks) == TASKS and len({t.name for t in tracks}) == TASKS
    assert not list(out.parent.glob("*.tmp"))
    pool = _pool(run)
    assert len(pool) == POOL
    for t in tracks:
        assert not any(_near(t.points, p) for p in pool), t.name
        assert keeps_clearance(t)
    # the candidates, drawn here by single envs: the pooled one (seed 1021) and the one that
    # is a validation track (seed 1017, T_to_M8) are skipped, the others kept in order, each
    # named after its seed
    comparison = [t.points for t in (*example_tracks(), *thesis_tracks(), *validation_tracks())]
    env = gym.make(f"robotino_gym/{ENV}", tasks="llsf")
    expected, skipped, s = [], {"pooled": [], "comparison": []}, CANDIDATE_SEED
    while len(expected) < TASKS:
        env.reset(seed=s)
        w = env.unwrapped.episode.path.waypoints
        if any(_near(w, p) for p in pool):
            skipped["pooled"].append(s)
        elif any(_near(w, c) for c in comparison):
            skipped["comparison"].append(s)
        elif not any(_near(w, e) for _, e in expected):
            expected.append((s, w))
        s += 1
    assert skipped == {"pooled": [1021], "comparison": [1017]}
    assert [t.name.rsplit("_seed", 1)[1] for t in tracks] == [str(seed) for seed, _ in expected]
    for t, (_, w) in zip(tracks, expected, strict=True):
        assert _near(t.points, w, 1e-4)
        assert (t.v_max, t.a_max) == (0.5, 0.35)
    assert f"pool of {POOL} draws, {len(ho.PathSet(pool))} distinct paths" in text
    assert f"candidates drawn: {s - CANDIDATE_SEED} " in text and f"kept {TASKS};" in text
    assert "skipped 1 in a training pool, 0 duplicates, 1 example, thesis or validation" in text

    # usable as a track source
    names = gym.make(f"robotino_gym/{ENV}", tasks=str(out)).unwrapped.tasks.track_names
    assert names == [t.name for t in tracks]


def test_counts_add_up_and_comparison_tracks_are_skipped() -> None:
    # a single env reset with seed 0 draws the first validation track (the same generator)
    draw = ho.draw_heldout([], 3, 0, f"robotino_gym/{ENV}")
    assert draw.skipped["comparison"] >= 1
    assert len(draw.tracks) == 3
    assert draw.drawn == len(draw.tracks) + sum(draw.skipped.values())
    assert validation_tracks()[0].points.tolist() not in [t.points.tolist() for t in draw.tracks]
    with pytest.raises(ValueError, match="only 0 of 1 held-out tasks"):
        ho.draw_heldout([], 1, 0, f"robotino_gym/{ENV}", max_draws=1)


def test_path_set_matches_within_a_millimetre() -> None:
    w = np.array([[5.04, 3.15], [4.41375, 3.86050514], [2.8, 4.95]])
    paths = ho.PathSet([w])
    # the same path up to rounding errors on either side of a 0.1 mm rounding step
    assert w + np.array([[0.0, 0.0], [-1e-12, 0.0], [0.0, 0.0]]) in paths
    assert w + 0.0008 in paths
    assert w + np.array([[0.0, 0.0], [0.002, 0.0], [0.0, 0.0]]) not in paths
    assert w[:2] not in paths
    assert not paths.add(w + 1e-9) and len(paths) == 1


def test_clearance_on_the_default_layout() -> None:
    """The robot radius is not enough: the spline must also keep the planner's margin."""
    past_m5 = Track("past_m5", [[2.2, 3.075], [3.4, 3.075]], 0.5, 0.35)  # 0.195 m above M5
    assert check_track(past_m5) == pytest.approx(ROBOT_RADIUS + 0.01)
    assert not keeps_clearance(past_m5, LLSFField())
    assert keeps_clearance(past_m5, clearance=0.0)
    assert all(keeps_clearance(t) for t in validation_tracks())


def test_runs_without_an_enumerable_pool_are_refused(
    tmp_path: Path, usage_error: Callable[..., str]
) -> None:
    zero = _run(tmp_path, "zero", task_pool=0)
    with pytest.raises(ValueError, match=r"task_pool 0.*cannot be enumerated"):
        ho.run_pool(zero)
    default = _run(tmp_path, "default", task_pool=None)  # 2 envs: the vector env's default is 0
    with pytest.raises(ValueError, match=r"no task_pool and 2 <= 16 envs.*cannot be enumerated"):
        ho.run_pool(default)
    single = _run(tmp_path, "single", task_pool=None, vec_env="dummy")
    with pytest.raises(ValueError, match=r"single envs.*cannot be enumerated"):
        ho.run_pool(single)
    with pytest.raises(ValueError, match=r"no config\.yml"):
        ho.run_pool(tmp_path)
    out = tmp_path / "heldout.json"
    err = usage_error(ho.main, ["--runs", str(zero), "--tasks", "1", "--out", str(out)])
    assert err.startswith("error: runs: ") and "task_pool 0" in err
    assert not out.exists()
    with pytest.raises(ValueError, match=r"runs: run folder .* has no config\.yml"):
        ho.check(ho.Args(runs=[str(tmp_path)], out=str(out)))


def test_an_existing_out_file_needs_force(
    run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, usage_error: Callable[..., str]
) -> None:
    out = tmp_path / "heldout.json"
    out.write_text("an earlier held-out set")
    argv = ["--runs", str(run), "--tasks", "1", "--seed", str(CANDIDATE_SEED), "--out", str(out)]

    def no_drawing(*args: object, **kwargs: object) -> None:
        raise AssertionError("a pool was rebuilt or a task drawn")

    with monkeypatch.context() as patch:
        patch.setattr(ho, "run_pool", no_drawing)
        patch.setattr(ho, "draw_heldout", no_drawing)
        err = usage_error(ho.main, argv)
    assert err.startswith(f"error: out: {str(out)!r} already exists") and "--force" in err
    assert out.read_text() == "an earlier held-out set"

    assert ho.main([*argv, "--force"]) == out
    (track,) = load_tracks(out)
    assert track.name.endswith(f"_seed{CANDIDATE_SEED}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["heldout.json"]  # no temporary left
    folder = tmp_path / "folder.json"
    folder.mkdir()
    err = usage_error(ho.main, [*argv[:-1], str(folder), "--force"])
    assert err.startswith(f"error: out: {str(folder)!r} is a folder")


def test_default_pool_above_16_envs(tmp_path: Path) -> None:
    cfg = tt.RunConfig.load(_run(tmp_path, "big", n_envs=17, task_pool=None))
    assert ho.resolved_task_pool(cfg) == 256


@pytest.mark.parametrize(
    ("changes", "name"),
    [({"tasks": 0}, "tasks"), ({"seed": -1}, "seed"), ({"max_draws": 1}, "max_draws")],
)
def test_bad_arguments_are_named(run: Path, changes: dict, name: str) -> None:
    args = ho.Args(runs=[str(run)], tasks=2, out="unused.json")
    for key, value in changes.items():
        setattr(args, key, value)
    with pytest.raises(ValueError, match=name):
        ho.heldout(args)


def test_runs_must_draw_tasks_alike(tmp_path: Path) -> None:
    a = _run(tmp_path, "a")
    b = _run(tmp_path, "b", env_kwargs={"clearance": 0.08})
    with pytest.raises(ValueError, match="clearance"):
        ho.task_settings([a, b])
    assert ho.task_settings([a, a]) == (f"robotino_gym/{ENV}", {})


class PoolRecorder(BaseCallback):
    """The training pool a session trains on; with ``stop``, Ctrl-C once that many steps are
    done (the run then writes a checkpoint to resume from)."""

    def __init__(self, pools: list[list[np.ndarray]], stop: int | None = None) -> None:
        super().__init__()
        self.pools, self.stop = pools, stop

    def _on_training_start(self) -> None:
        episodes = self.training_env.unwrapped.env.core.tables.episodes
        self.pools.append([np.asarray(ep.path.waypoints) for ep in episodes])

    def _on_step(self) -> bool:
        if self.stop is not None and self.num_timesteps >= self.stop:
            raise KeyboardInterrupt
        return True


def test_a_resumed_run_trained_on_its_first_pool(tmp_path: Path) -> None:
    """Every session of a run trains on the pool of the run's seed, which train.heldout rebuilds
    (a resumed session's env is re-seeded with the model's seed when the checkpoint loads)."""
    config = tmp_path / "ppo.yml"
    entry = {
        "n_envs": 2,
        "n_timesteps": 1000,
        "policy": "MlpPolicy",
        "n_steps": 250,
        "batch_size": 100,
        "n_epochs": 1,
        "policy_kwargs": "dict(net_arch=[8])",
    }
    config.write_text(yaml.safe_dump({f"robotino_gym/{ENV}": entry}))
    args = tt.Args(env=ENV, config=str(config), run_dir=str(tmp_path / "runs"), task_pool=POOL,
                   seed=5, eval_freq=0, checkpoint_freq=0, progress_bar="off")  # fmt: skip
    pools: list[list[np.ndarray]] = []
    with pytest.raises(KeyboardInterrupt):
        tt.train(args, callbacks=[PoolRecorder(pools, stop=500)])
    run = next((tmp_path / "runs").iterdir())
    tt.train(tt.Args(resume=str(run), progress_bar="off"), callbacks=[PoolRecorder(pools)])

    rebuilt = ho.run_pool(run)
    assert rebuilt.sessions == 2 and rebuilt.task_pool == POOL
    assert len(pools) == 2
    for pool in pools:
        assert len(pool) == len(rebuilt.paths) == POOL
        assert all(_near(a, b, 1e-9) for a, b in zip(pool, rebuilt.paths, strict=True))
    # the seed train.train passes a resumed session's env would have drawn another pool
    steps = tt.latest_checkpoint(run, tt.RunConfig.load(run)).steps
    other = make_sb3_vec_env(ENV, 2, seed=5 + steps, task_pool=POOL)
    other.reset()
    paths = [ep.path.waypoints for ep in other.env.core.tables.episodes]
    assert not all(_near(a, b) for a, b in zip(paths, rebuilt.paths, strict=True))
