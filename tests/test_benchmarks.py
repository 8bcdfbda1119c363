"""The benchmark suite and the soak: every key measured, verdicts consistent, atomic output."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import robotino_gym
from benchmarks import run as bench
from benchmarks import soak
from robotino_gym.io import atomic_write_json

ROOT = Path(__file__).resolve().parents[1]
SCALARS = (
    "single_env_steps_per_s",
    "cartpole_steps_per_s",
    "motor_batch_env_steps_per_s",
    "reset_ms_median",
    "reset_ms_p95",
    "ppo_steps_per_s",
    "cartpole_ppo_steps_per_s",
    "ppo_sb3_batch_steps_per_s",
    "batch_rss_mb",
    "episodes_per_s",
    "start_cold_s",
    "start_warm_s",
    "cartpole_start_s",
)
PER_N = ("batch_env_steps_per_s", "cartpole_vec_steps_per_s")
SCALING = ("scaling_env_steps_per_s", "scaling_ideal_env_steps_per_s", "scaling_efficiency")


def _is_number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bench")
    out, plot = folder / "results.json", folder / "scaling.png"
    printed = bench.main(["--smoke", "--json", str(out), "--plot", str(plot)])
    return out, printed, json.loads(out.read_text())


def test_smoke_run_writes_every_key_as_a_number(smoke):
    path, _, data = smoke
    for key in SCALARS:
        assert _is_number(data[key]), key
    for key in PER_N:
        assert sorted(data[key], key=int) == ["1", "64", "1024", "4096"]
        assert all(_is_number(v) and v > 0 for v in data[key].values()), key
    assert data["reset_ms_p95"] >= data["reset_ms_median"] > 0
    assert data["batch_rss_mb"] > data["batch_rss_baseline_mb"] > 0
    # a fresh process that also imports this package and makes its env outlasts one that
    # only resets CartPole
    assert min(data["start_cold_s"], data["start_warm_s"]) > data["cartpole_start_s"] > 0
    assert data["budget"]["start_repeats"] == len(data["samples"]["start_cold_s"]) == 1
    machine = data["machine"]
    assert machine["cpu_count"] >= 1 and machine["python"] and machine["numpy"]
    # the write was atomic: no temporary file left beside the result (the plot is its own file)
    assert sorted(p.name for p in path.parent.iterdir()) == sorted([path.name, "scaling.png"])


def test_scaling_table_has_every_point_and_its_ideal(smoke):
    path, results, data = smoke
    threads = data["scaling_threads"]
    assert threads[0] == 1 and set(threads) <= set(bench.SCALING_THREADS)
    for key in SCALING:
        assert sorted(data[key], key=int) == [str(k) for k in threads], key
        for by_n in data[key].values():
            assert sorted(by_n, key=int) == ["1", "16"], key
            assert all(_is_number(v) and v > 0 for v in by_n.values()), key
    rates, ideal = data["scaling_env_steps_per_s"], data["scaling_ideal_env_steps_per_s"]
    for k in threads:
        for n, rate in rates[str(k)].items():
            assert ideal[str(k)][n] == pytest.approx(k * rates["1"][n])
            assert data["scaling_efficiency"][str(k)][n] == pytest.approx(rate / ideal[str(k)][n])
    assert data["scaling_efficiency"]["1"] == {"1": 1.0, "16": 1.0}
    text = bench.scaling_table(results)
    assert text.splitlines()[1].split()[:3] == ["N", "1", "thread"]
    assert len(text.splitlines()) == 3 + 2  # title, head, rule, one row per N
    png = (path.parent / "scaling.png").read_bytes()
    assert png.startswith(b"\x89PNG\r\n\x1a\n") and len(png) > 10_000


def test_targets_and_verdicts_follow_the_figures(smoke):
    _, _, d = smoke
    assert set(d["targets"]) == set(d["met"]) == {t.name for t in bench.TARGETS}
    measured = {
        "single_env_vs_cartpole": d["single_env_steps_per_s"] / d["cartpole_steps_per_s"],
        "batch_4096_steps_per_s": d["batch_env_steps_per_s"]["4096"],
        "batch_4096_vs_cartpole_vec": d["batch_env_steps_per_s"]["4096"]
        / d["cartpole_vec_steps_per_s"]["4096"],
        "motor_4096_steps_per_s": d["motor_batch_env_steps_per_s"],
        "ppo_vs_cartpole_ppo": d["ppo_steps_per_s"] / d["cartpole_ppo_steps_per_s"],
        "ppo_sb3_vs_cartpole_ppo": d["ppo_sb3_batch_steps_per_s"] / d["cartpole_ppo_steps_per_s"],
        "reset_ms_median": d["reset_ms_median"],
        "start_warm_s": d["start_warm_s"],
        "batch_rss_mb": d["batch_rss_mb"],
    }
    # issue 11's targets
    thresholds = {
        "single_env_vs_cartpole": 0.5,
        "batch_4096_steps_per_s": 4e6,
        "batch_4096_vs_cartpole_vec": 30.0,
        "motor_4096_steps_per_s": 1e6,
        "ppo_vs_cartpole_ppo": 0.9,
        "ppo_sb3_vs_cartpole_ppo": 1.0,
        "reset_ms_median": 2.0,
        "start_warm_s": 2.0,
        "batch_rss_mb": 300.0,
    }
    assert set(measured) == set(thresholds) == set(d["targets"])
    for name, value in measured.items():
        t = d["targets"][name]
        assert t["threshold"] == thresholds[name]
        assert t["measured"] == pytest.approx(value)
        at_most = name in ("reset_ms_median", "start_warm_s", "batch_rss_mb")
        assert d["met"][name] is (value <= t["threshold"] if at_most else value >= t["threshold"])


def test_table_shows_each_verdict(smoke):
    _, results, _ = smoke
    text = bench.table(results)
    for t in bench.TARGETS:
        assert ("PASS  " if results["met"][t.name] else "MISS  ") + t.text in text
    shorts = [t.short for t in bench.TARGETS]  # the target column, from the same thresholds
    assert shorts == (
        ">= 0.5x ; >= 4.0M ; >= 30x ; >= 1.0M ; >= 0.9x ; >= 1.0x ; <= 2 ms ; <= 2 s ; <= 300 MB"
    ).split(" ; ")
    assert all(s in text for s in shorts)
    assert "batch env N=4096 env-steps/s" in text and "CartPole sync-vector N=4096" in text
    assert "the same, cold Numba cache" in text  # reported, without a target


def test_atomic_write_json_replaces_atomically_and_keeps_old_file_on_error(tmp_path):
    path = tmp_path / "out.json"
    atomic_write_json(path, {"a": 1.0})
    atomic_write_json(path, {"a": 2.0})
    assert json.loads(path.read_text()) == {"a": 2.0}
    with pytest.raises(ValueError):
        atomic_write_json(path, {"a": float("nan")})
    assert json.loads(path.read_text()) == {"a": 2.0}
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]


def test_check_step_flags_nan_inf_and_out_of_space():
    obs = np.zeros((3, 4), dtype=np.float32)
    reward = np.zeros(3)
    assert soak.check_step(obs, reward, {}, 10.0) is None
    bad = obs.copy()
    bad[1, 2] = np.nan
    assert "observation" in soak.check_step(bad, reward, {}, 10.0)
    assert "outside" in soak.check_step(obs + 11.0, reward, {}, 10.0)
    assert "reward" in soak.check_step(obs, np.array([0.0, np.inf, 0.0]), {}, 10.0)
    final = np.empty(3, dtype=object)
    final[0] = np.full(4, -np.inf, dtype=np.float32)
    info = {"final_obs": final, "_final_obs": np.array([True, False, False])}
    assert "final" in soak.check_step(obs, reward, info, 10.0)


def test_memory_growth_is_relative_to_the_baseline():
    assert soak.memory_growth(100.0, [100.0, 99.0, 104.0]) == pytest.approx(0.04)
    assert soak.memory_growth(100.0, []) == 0.0
    report = soak.SoakReport([], 100.0, [101.0, 106.0])
    assert not report.ok and "grew by 6.0 %" in report.failures[0]
    with pytest.raises(ValueError, match="baseline"):
        soak.memory_growth(0.0, [1.0])


def test_soak_cases_cover_every_plant_and_action():
    from robotino_gym.envs.config import MODES

    pairs = {(c.kwargs.get("plant"), c.kwargs.get("action")) for c in soak.CASES}
    assert set(MODES) <= pairs and len(MODES) == 10
    residual = {c.env_id for c in soak.CASES if c.kwargs.get("action") == "residual"}
    assert residual == set(robotino_gym.ENV_IDS[:2])  # the current versions


def test_mini_soak_is_finite_and_flat():
    args = soak.Args(steps=20_000, num_envs=64, task_pool=8, warmup=5)
    report = soak.run(args)
    assert report.ok, soak.summary(report)
    assert report.env_steps >= args.steps
    assert all(c.batch_steps > 0 and not c.failure for c in report.cases)
    assert sum(c.episodes for c in report.cases) > 0
    assert len(report.rss_samples_mb) == soak.ROUNDS


@pytest.mark.slow
def test_full_soak():
    done = subprocess.run(
        [sys.executable, "-m", "benchmarks.soak"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=1800,
        check=False,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "PASS" in done.stdout


def test_kernel_benchmark_times_the_step_and_its_kernel():
    from benchmarks import kernel

    args = ["--num-envs", "16", "--threads", "1,64", "--repeats", "2", "--seconds", "0.05"]
    rows = kernel.main(args)
    assert [r["threads"] for r in rows] == [1]  # more threads than the machine's are left out
    (row,) = rows
    assert _is_number(row["env_steps_per_s"]) and row["env_steps_per_s"] > 0
    # the kernel alone is part of the step, so it runs at least as fast
    assert row["kernel_steps_per_s"] >= row["env_steps_per_s"]
    # the split of a batch step: its parts add up to the step's time
    parts = row["step_us"] + row["restart_us"] + row["rest_us"]
    assert all(row[k] >= 0 for k in ("step_us", "restart_us", "rest_us", "restarts"))
    assert parts == pytest.approx(16e6 / row["env_steps_per_s"], rel=0.2)
    # the timing wrappers are gone again: the kernels are Numba's dispatchers
    from numba.core.dispatcher import Dispatcher

    assert isinstance(kernel.kernels.step_robots, Dispatcher)
    assert isinstance(kernel.kernels.step_batch, Dispatcher)
    assert isinstance(kernel.kernels.restart_robots, Dispatcher)
    with pytest.raises(SystemExit, match="--num-envs"):
        kernel.parse_args(["--num-envs", "0"])
    # paired runs with and without the table prefetch; the prefetch is switched on again after
    rows = kernel.main([*args[:4], "--repeats", "2", "--seconds", "0.05", "--compare-prefetch"])
    (row,) = rows
    assert _is_number(row["kernel_no_prefetch_steps_per_s"]) and row["prefetch_ratio"] > 0
