"""Benchmark suite of robotino_gym: every figure next to a reference measured in the same run.

Usage::

    python -m benchmarks.run                      # full run (a few minutes)
    python -m benchmarks.run --quick              # under two minutes, every key measured
    python -m benchmarks.run --json results.json --repeats 7 --plot scaling.png

Measured, each as the median over ``--repeats`` repeats; within a repeat the figure and its
reference are timed back to back, so load from other processes affects both alike:

* single env (``gym.make``, default config: ``first_order`` plant, dt 0.02 s, planned LLSF tasks)
  steps/s with random actions, episodes reset as they end, against ``CartPole-v1``;
* full episodes (reset included) per second, and the reset latency (median, p95), against
  CartPole-v1 and against the plan + spline + profile time of :mod:`benchmarks.plan_task`;
* the native batch env (``vectorization_mode="vector_entry_point"``) at N = 1, 64, 1024, 4096,
  env-steps/s (N x batch steps/s), against ``gym.make_vec("CartPole-v1", N, "sync")``;
* the ``motor`` plant (inner loop at 900 Hz) in the batch env at N = 4096, against the default
  plant at the same N;
* SB3 PPO training steps/s on ``make_vec_env`` (DummyVecEnv over ``gym.make``, the path rl_zoo3
  takes) and on :func:`robotino_gym.envs.sb3.make_sb3_vec_env`, each against the same on
  CartPole-v1 (same n_envs, n_steps, batch size, epochs, network; torch on one thread);
* the start of a fresh process: ``import gymnasium, robotino_gym`` + ``gym.make`` + reset + one
  step, wall time of the whole process, with a cold Numba cache (``NUMBA_CACHE_DIR`` a new empty
  folder: every kernel compiles) and then warm (a second process on the same folder), against a
  fresh process that imports gymnasium and resets CartPole-v1;
* peak RSS (``VmHWM``) of a fresh process holding the batch env at N = 4096 after some steps,
  against the same process right after its imports;
* a scaling table: the native batch env's env-steps/s against N at 1 and 2 Numba threads
  (``numba.set_num_threads``), beside the ideal line (k threads: k x the 1-thread figure at the
  same N) and the efficiency (measured / ideal); ``--plot`` draws it.

Actions are sampled uniformly in the action space before timing (not timed); every timed loop is
preceded by an untimed warm-up. The table ends with the targets of issue 11, PASS or MISS;
``--json`` writes every figure, the raw per-repeat samples, the targets and machine information
atomically.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import robotino_gym  # registers the environments
from benchmarks import plan_task
from robotino_gym.io import atomic_write_json
from robotino_gym.scripting import git_info, package_versions, pyplot

ENV_ID = "robotino_gym/SplineTracking-v1"
CARTPOLE_ID = "CartPole-v1"
BATCH_SIZES = (1, 64, 1024, 4096)
RSS_N = 4096
#: Batch sizes and Numba thread counts of the scaling table (thread counts above
#: ``numba.config.NUMBA_NUM_THREADS`` are left out).
SCALING_SIZES = (1, 16, 256, 4096, 65536)
SCALING_THREADS = (1, 2)
#: What a fresh process runs for the start time (``{env_id}`` filled in), and its reference.
START_CODE = (
    "import gymnasium as gym, robotino_gym; env = gym.make({env_id!r}); "
    "env.reset(seed=0); env.step(env.action_space.sample())"
)
START_REFERENCE_CODE = f"import gymnasium as gym; gym.make({CARTPOLE_ID!r}).reset(seed=0)"
ROOT = Path(__file__).resolve().parents[1]


@dataclass
class Args:
    quick: bool = False
    """short budget: the whole run in under two minutes, every key still measured"""
    json: str = ""
    """write the results to this JSON file (atomically)"""
    plot: str = ""
    """draw the scaling table into this PNG file"""
    repeats: int = 0
    """repeats per figure (0: the budget's own, 5 full, 3 quick)"""
    smoke: bool = False
    """tiny budget for the test suite (seconds; figures not meaningful)"""
    rss_child: int = 0
    """internal: measure the peak RSS of a batch env of this size and print it as JSON"""
    rss_steps: int = 100
    """internal: batch steps taken by the RSS child"""
    task_pool: int = -1
    """internal: task pool of the RSS child's batch env (-1: the env's default)"""


@dataclass(frozen=True)
class Budget:
    """How long each figure is measured."""

    repeats: int
    """repeats per figure; every figure is the median over them"""
    min_time: float
    """timed seconds per figure and repeat (rates: as many steps as fit, at least one)"""
    warmup_time: float
    """untimed seconds before the first timed repeat of each figure"""
    reset_samples: int
    """timed resets per repeat for the reset latency"""
    plan_tasks: int
    """tasks timed by benchmarks.plan_task (reference of the reset latency)"""
    ppo_repeats: int
    """timed PPO runs per variant (after one untimed warm-up iteration)"""
    ppo_iterations: int = 2
    """PPO iterations (rollout + update) per timed run"""
    ppo_n_envs: int = 8
    ppo_n_steps: int = 256
    """rollout length per env; n_envs * n_steps samples per iteration (2048: SB3's default)"""
    ppo_batch_size: int = 64
    ppo_n_epochs: int = 10
    rss_steps: int = 100
    """batch steps of the N = 4096 env before its peak RSS is read"""
    task_pool: int | None = None
    """task pool of the batch envs (None: the env's default, 256 tasks above 16 envs)"""
    start_repeats: int = 3
    """fresh-process starts per kind (cold, warm, reference); each cold start gets a new cache"""
    scaling_sizes: tuple[int, ...] = SCALING_SIZES
    """batch sizes of the scaling table (each point timed ``min_time`` per repeat and thread
    count, at least one batch step)"""


FULL = Budget(
    repeats=5, min_time=1.0, warmup_time=0.3, reset_samples=100, plan_tasks=300, ppo_repeats=3
)
QUICK = Budget(
    repeats=3,
    min_time=0.25,
    warmup_time=0.1,
    reset_samples=30,
    plan_tasks=100,
    ppo_repeats=1,
    ppo_iterations=1,
    rss_steps=30,
    start_repeats=1,
)
SMOKE = Budget(
    repeats=1,
    min_time=0.0,
    warmup_time=0.0,
    reset_samples=3,
    plan_tasks=3,
    ppo_repeats=1,
    ppo_iterations=1,
    ppo_n_envs=2,
    ppo_n_steps=16,
    ppo_batch_size=32,
    ppo_n_epochs=1,
    rss_steps=2,
    task_pool=4,
    start_repeats=1,
    scaling_sizes=(1, 16),
)


@dataclass(frozen=True)
class Target:
    """A target of the issue on one figure of the results."""

    name: str
    text: str
    bound: str
    """``"min"`` (figure at least threshold) or ``"max"`` (at most)"""
    threshold: float
    measure: Callable[[dict[str, Any]], float]
    unit: str
    """of the threshold: ``"x"`` (a ratio), ``"env-steps/s"``, ``"ms"``, ``"s"``, ``"MB"``"""

    def met(self, results: dict[str, Any]) -> bool:
        value = self.measure(results)
        return value >= self.threshold if self.bound == "min" else value <= self.threshold

    @property
    def short(self) -> str:
        """The bound as the table's target column shows it (``>= 0.5x``, ``<= 2 ms``)."""
        op = ">=" if self.bound == "min" else "<="
        t = self.threshold
        if self.unit == "x":
            return f"{op} {t:.1f}x" if t < 10 else f"{op} {t:.0f}x"
        if self.unit == "env-steps/s":
            return f"{op} {t / 1e6:.1f}M"
        return f"{op} {t:g} {self.unit}"


TARGETS = (
    Target(
        "single_env_vs_cartpole",
        "single env (gym.make) >= 0.5x CartPole-v1 (gym.make) steps/s",
        "min",
        0.5,
        lambda r: r["single_env_steps_per_s"] / r["cartpole_steps_per_s"],
        unit="x",
    ),
    Target(
        "batch_4096_steps_per_s",
        "batch env N=4096 first_order >= 4,000,000 env-steps/s",
        "min",
        4e6,
        lambda r: r["batch_env_steps_per_s"]["4096"],
        unit="env-steps/s",
    ),
    Target(
        "batch_4096_vs_cartpole_vec",
        "batch env N=4096 >= 30x CartPole sync-vector N=4096",
        "min",
        30.0,
        lambda r: r["batch_env_steps_per_s"]["4096"] / r["cartpole_vec_steps_per_s"]["4096"],
        unit="x",
    ),
    Target(
        "motor_4096_steps_per_s",
        "motor plant N=4096 >= 1,000,000 env-steps/s",
        "min",
        1e6,
        lambda r: r["motor_batch_env_steps_per_s"],
        unit="env-steps/s",
    ),
    Target(
        "ppo_vs_cartpole_ppo",
        "PPO through DummyVecEnv(gym.make) >= 0.9x PPO on CartPole-v1",
        "min",
        0.9,
        lambda r: r["ppo_steps_per_s"] / r["cartpole_ppo_steps_per_s"],
        unit="x",
    ),
    Target(
        "ppo_sb3_vs_cartpole_ppo",
        "PPO through make_sb3_vec_env >= 1.0x PPO on CartPole-v1",
        "min",
        1.0,
        lambda r: r["ppo_sb3_batch_steps_per_s"] / r["cartpole_ppo_steps_per_s"],
        unit="x",
    ),
    Target(
        "reset_ms_median",
        "reset median <= 2 ms",
        "max",
        2.0,
        lambda r: r["reset_ms_median"],
        unit="ms",
    ),
    Target(
        "start_warm_s",
        "fresh process gym.make + reset + step, warm Numba cache <= 2 s",
        "max",
        2.0,
        lambda r: r["start_warm_s"],
        unit="s",
    ),
    Target(
        "batch_rss_mb",
        "batch env N=4096 peak RSS <= 300 MB",
        "max",
        300.0,
        lambda r: r["batch_rss_mb"],
        unit="MB",
    ),
)


# ---------------------------------------------------------------------- timing helpers
def _box_actions(space: gym.Space, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` actions drawn uniformly in ``space``."""
    assert isinstance(space, gym.spaces.Box), space
    return rng.uniform(space.low, space.high, (count, *space.shape)).astype(space.dtype)


def _single_rate(env: gym.Env, actions: list, seconds: float) -> float:
    """Steps/s of ``env`` over at least ``seconds`` (at least 64 steps), resetting as it ends
    (the first reset, before the clock starts, is not timed)."""
    env.reset()
    n, k = 0, len(actions)
    start = time.perf_counter()
    while True:
        for _ in range(64):
            _, _, terminated, truncated, _ = env.step(actions[n % k])
            n += 1
            if terminated or truncated:
                env.reset()
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return n / elapsed


def _batch_rate(envs: gym.vector.VectorEnv, actions: np.ndarray, seconds: float) -> float:
    """Env-steps/s (``num_envs`` x steps/s) of ``envs`` over at least ``seconds`` (one step)."""
    n, k = 0, len(actions)
    start = time.perf_counter()
    while True:
        envs.step(actions[n % k])
        n += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return envs.num_envs * n / elapsed


def _episode_rate(env: gym.Env, actions: list, seconds: float) -> tuple[float, float]:
    """Full episodes (reset + steps) per second over at least ``seconds`` (one episode), and
    the mean episode length in steps."""
    episodes = steps = 0
    k = len(actions)
    start = time.perf_counter()
    while True:
        env.reset()
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(actions[steps % k])
            steps += 1
            done = terminated or truncated
        episodes += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return episodes / elapsed, steps / episodes


def _reset_times_ms(env: gym.Env, count: int) -> list[float]:
    times = []
    for _ in range(count):
        start = time.perf_counter()
        env.reset()
        times.append(1e3 * (time.perf_counter() - start))
    return times


# ---------------------------------------------------------------------- measurements
def measure_single(budget: Budget, rng: np.random.Generator) -> dict[str, Any]:
    """Single env vs CartPole-v1: steps/s, episodes/s, reset latency."""
    env, cartpole = gym.make(ENV_ID), gym.make(CARTPOLE_ID)
    env.reset(seed=0)
    cartpole.reset(seed=0)
    cartpole.action_space.seed(0)
    actions = list(_box_actions(env.action_space, 4096, rng))
    assert isinstance(cartpole.action_space, gym.spaces.Discrete)
    cp_actions = rng.integers(0, cartpole.action_space.n, 4096).tolist()
    samples: dict[str, list[float]] = {
        k: []
        for k in (
            "single_env_steps_per_s",
            "cartpole_steps_per_s",
            "episodes_per_s",
            "cartpole_episodes_per_s",
            "episode_steps_mean",
            "cartpole_episode_steps_mean",
        )
    }
    _single_rate(env, actions, budget.warmup_time)
    _single_rate(cartpole, cp_actions, budget.warmup_time)
    for _ in range(budget.repeats):
        gc.collect()
        samples["single_env_steps_per_s"].append(_single_rate(env, actions, budget.min_time))
        samples["cartpole_steps_per_s"].append(_single_rate(cartpole, cp_actions, budget.min_time))
        rate, length = _episode_rate(env, actions, budget.min_time)
        samples["episodes_per_s"].append(rate)
        samples["episode_steps_mean"].append(length)
        rate, length = _episode_rate(cartpole, cp_actions, budget.min_time)
        samples["cartpole_episodes_per_s"].append(rate)
        samples["cartpole_episode_steps_mean"].append(length)

    # reset latency: unseeded resets of a fresh env, as in training (a new layout every
    # `layout_episodes` resets); CartPole's reset and the task generation alone as references
    reset_env = gym.make(ENV_ID)
    reset_env.reset(seed=1)
    _reset_times_ms(cartpole, 10)
    resets: list[float] = []
    cp_resets: list[float] = []
    for _ in range(budget.repeats):
        gc.collect()
        resets += _reset_times_ms(reset_env, budget.reset_samples)
        cp_resets += _reset_times_ms(cartpole, budget.reset_samples)
    planning = plan_task.run(
        plan_task.Args(
            tasks=budget.plan_tasks,
            warmup=min(20, budget.plan_tasks),
            random_facings=reset_env.get_wrapper_attr("config").randomize_facings,
        )
    )
    for e in (env, cartpole, reset_env):
        e.close()
    out: dict[str, Any] = {k: float(np.median(v)) for k, v in samples.items()}
    out.update(
        reset_ms_median=float(np.median(resets)),
        reset_ms_p95=float(np.percentile(resets, 95)),
        cartpole_reset_ms_median=float(np.median(cp_resets)),
        cartpole_reset_ms_p95=float(np.percentile(cp_resets, 95)),
        plan_task_ms_median=planning["task_median_ms"],
    )
    out["samples"] = samples
    return out


def measure_batch(budget: Budget, rng: np.random.Generator) -> dict[str, Any]:
    """Native batch env vs sync-vector CartPole at each N; the motor plant at N = 4096."""
    kwargs: dict[str, Any] = {} if budget.task_pool is None else {"task_pool": budget.task_pool}
    ours: dict[str, list[float]] = {}
    cart: dict[str, list[float]] = {}
    motor: list[float] = []
    for n in BATCH_SIZES:
        key = str(n)
        envs = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
        cartpole = gym.make_vec(CARTPOLE_ID, num_envs=n, vectorization_mode="sync")
        runs = [
            (ours.setdefault(key, []), envs, _box_actions(envs.action_space, 8, rng)),
            (cart.setdefault(key, []), cartpole, rng.integers(0, 2, (8, n))),
        ]
        if n == RSS_N:
            motor_envs = gym.make_vec(
                ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", plant="motor", **kwargs
            )
            runs.append((motor, motor_envs, _box_actions(motor_envs.action_space, 8, rng)))
        for _, e, actions in runs:
            e.reset(seed=0)
            _batch_rate(e, actions, budget.warmup_time)
        for _ in range(budget.repeats):
            gc.collect()
            for store, e, actions in runs:
                store.append(_batch_rate(e, actions, budget.min_time))
        for _, e, _ in runs:
            e.close()
        del runs, envs, cartpole
        gc.collect()
    return {
        "batch_env_steps_per_s": {k: float(np.median(v)) for k, v in ours.items()},
        "cartpole_vec_steps_per_s": {k: float(np.median(v)) for k, v in cart.items()},
        "motor_batch_env_steps_per_s": float(np.median(motor)),
        "samples": {
            "batch_env_steps_per_s": ours,
            "cartpole_vec_steps_per_s": cart,
            "motor_batch_env_steps_per_s": motor,
        },
    }


def measure_ppo(budget: Budget) -> dict[str, Any]:
    """SB3 PPO training steps/s: this env vs CartPole-v1 (DummyVecEnv), and on the batch
    adapter. Same hyper-parameters and network for all; torch on one thread."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecMonitor

    from robotino_gym.envs.sb3 import make_sb3_vec_env

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    b = budget
    settings: dict[str, Any] = dict(
        n_steps=b.ppo_n_steps,
        batch_size=b.ppo_batch_size,
        n_epochs=b.ppo_n_epochs,
        policy_kwargs={"net_arch": [64, 64]},
        device="cpu",
        seed=0,
        verbose=0,
    )
    variants = {
        "ppo_steps_per_s": make_vec_env(ENV_ID, n_envs=b.ppo_n_envs, seed=0),
        "cartpole_ppo_steps_per_s": make_vec_env(CARTPOLE_ID, n_envs=b.ppo_n_envs, seed=0),
        "ppo_sb3_batch_steps_per_s": VecMonitor(make_sb3_vec_env(ENV_ID, b.ppo_n_envs, seed=0)),
    }
    iteration = b.ppo_n_envs * b.ppo_n_steps
    try:
        models = {k: PPO("MlpPolicy", v, **settings) for k, v in variants.items()}
        for model in models.values():
            model.learn(iteration)
        samples: dict[str, list[float]] = {k: [] for k in models}
        for _ in range(b.ppo_repeats):
            for key, model in models.items():
                gc.collect()
                before = model.num_timesteps
                start = time.perf_counter()
                model.learn(b.ppo_iterations * iteration, reset_num_timesteps=False)
                elapsed = time.perf_counter() - start
                samples[key].append((model.num_timesteps - before) / elapsed)
    finally:
        torch.set_num_threads(threads)
        for v in variants.values():
            v.close()
    out: dict[str, Any] = {k: float(np.median(v)) for k, v in samples.items()}
    out["samples"] = samples
    out["ppo_settings"] = {k: v for k, v in settings.items() if k != "policy_kwargs"} | {
        "n_envs": b.ppo_n_envs,
        "net_arch": [64, 64],
        "torch_threads": 1,
    }
    return out


def _child_env(unset: tuple[str, ...] = (), **extra: str) -> dict[str, str]:
    """Environment of a child process: this one's without the variables ``unset``, this
    checkout first on ``PYTHONPATH``, plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if k not in unset}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.update(extra)
    return env


def measure_rss(budget: Budget) -> dict[str, float]:
    """Peak RSS of a fresh process holding the batch env at N = 4096 (after some steps)."""
    cmd = [
        sys.executable,
        "-m",
        "benchmarks.run",
        "--rss-child",
        str(RSS_N),
        "--rss-steps",
        str(budget.rss_steps),
        "--task-pool",
        str(-1 if budget.task_pool is None else budget.task_pool),
    ]
    done = subprocess.run(
        cmd, cwd=ROOT, env=_child_env(), capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        raise RuntimeError(f"RSS child failed ({done.returncode}):\n{done.stderr}")
    child = json.loads(done.stdout.strip().splitlines()[-1])
    return {"batch_rss_mb": child["peak_mb"], "batch_rss_baseline_mb": child["baseline_mb"]}


def _process_seconds(code: str, env: dict[str, str]) -> float:
    """Wall time of a fresh ``python -c code`` process, from its start to its exit."""
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, check=False
    )
    elapsed = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"child process failed ({done.returncode}): {code}\n{done.stderr}")
    return elapsed


def measure_start(budget: Budget) -> dict[str, Any]:
    """:data:`START_CODE` in a fresh process with a cold Numba cache (a new empty
    ``NUMBA_CACHE_DIR``: every kernel compiles) and then warm (a second process on the same
    folder), against :data:`START_REFERENCE_CODE` in a fresh process; whole-process wall times."""
    code = START_CODE.format(env_id=ENV_ID)
    unset = ("NUMBA_CACHE_DIR",)
    samples: dict[str, list[float]] = {
        k: [] for k in ("start_cold_s", "start_warm_s", "cartpole_start_s")
    }

    def cache_env(folder: str) -> dict[str, str]:
        return _child_env(NUMBA_CACHE_DIR=folder)

    if budget.warmup_time > 0:  # untimed: byte-code and the file system's cache made current
        with tempfile.TemporaryDirectory(prefix="robotino_gym_numba_") as folder:
            _process_seconds(code, cache_env(folder))
        _process_seconds(START_REFERENCE_CODE, _child_env(unset))
    for _ in range(budget.start_repeats):
        with tempfile.TemporaryDirectory(prefix="robotino_gym_numba_") as folder:
            samples["start_cold_s"].append(_process_seconds(code, cache_env(folder)))
            samples["start_warm_s"].append(_process_seconds(code, cache_env(folder)))
        samples["cartpole_start_s"].append(
            _process_seconds(START_REFERENCE_CODE, _child_env(unset))
        )
    out: dict[str, Any] = {k: float(np.median(v)) for k, v in samples.items()}
    out["samples"] = samples
    return out


def measure_scaling(budget: Budget, rng: np.random.Generator) -> dict[str, Any]:
    """Env-steps/s of the native batch env against N at each Numba thread count of
    :data:`SCALING_THREADS`, the ideal line (k x the 1-thread figure) and the efficiency."""
    import numba  # here, not at the top: the RSS child's figures are the env's own

    kwargs: dict[str, Any] = {} if budget.task_pool is None else {"task_pool": budget.task_pool}
    most = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]  # set at import
    threads = [k for k in SCALING_THREADS if k <= most]
    samples: dict[str, dict[str, list[float]]] = {str(k): {} for k in threads}
    before = numba.get_num_threads()
    try:
        for n in budget.scaling_sizes:
            envs = gym.make_vec(
                ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kwargs
            )
            actions = _box_actions(envs.action_space, 8, rng)
            envs.reset(seed=0)
            for k in threads:
                numba.set_num_threads(k)
                _batch_rate(envs, actions, budget.warmup_time)
            for _ in range(budget.repeats):
                gc.collect()
                for k in threads:
                    numba.set_num_threads(k)
                    rate = _batch_rate(envs, actions, budget.min_time)
                    samples[str(k)].setdefault(str(n), []).append(rate)
            envs.close()
            del envs, actions
            gc.collect()
    finally:
        numba.set_num_threads(before)
    rates = {k: {n: float(np.median(v)) for n, v in by_n.items()} for k, by_n in samples.items()}
    ideal = {k: {n: int(k) * rates["1"][n] for n in by_n} for k, by_n in rates.items()}
    return {
        "scaling_threads": threads,
        "scaling_env_steps_per_s": rates,
        "scaling_ideal_env_steps_per_s": ideal,
        "scaling_efficiency": {
            k: {n: v / ideal[k][n] for n, v in by_n.items()} for k, by_n in rates.items()
        },
        "samples": {"scaling_env_steps_per_s": samples},
    }


def _status_mb(field: str) -> float:
    """A ``/proc/self/status`` memory field (``VmRSS``, ``VmHWM``) in MB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    raise KeyError(field)


def rss_child(n: int, steps: int, task_pool: int) -> dict[str, float]:
    """In a fresh process: RSS after the imports, then peak RSS with a batch env of ``n``."""
    try:
        baseline = _status_mb("VmRSS")
    except (OSError, KeyError):
        import resource

        baseline = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    kwargs: dict[str, Any] = {} if task_pool < 0 else {"task_pool": task_pool}
    envs = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    envs.reset(seed=0)
    actions = _box_actions(envs.action_space, 8, np.random.default_rng(0))
    for k in range(steps):
        envs.step(actions[k % len(actions)])
    try:
        peak = _status_mb("VmHWM")
    except (OSError, KeyError):
        import resource

        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"baseline_mb": baseline, "peak_mb": peak}


def machine_info() -> dict[str, Any]:
    versions = {k: v or "absent" for k, v in package_versions().items()}
    cpu = ""
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), "")
    except OSError:
        pass
    commit = git_info(ROOT)["commit"] or ""
    return {
        "cpu_count": os.cpu_count(),
        "cpu_affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "cpu_model": cpu,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": versions["scipy"],
        "gymnasium": gym.__version__,
        "stable_baselines3": versions["stable_baselines3"],
        "torch": versions["torch"],
        "robotino_gym": robotino_gym.__version__,
        "git_commit": commit[:7],
        "load_average_start": list(os.getloadavg()),
    }


# ---------------------------------------------------------------------- suite
def run(budget: Budget, seed: int = 0) -> dict[str, Any]:
    """Measure everything; returns the results dict (see the module docstring)."""
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    results: dict[str, Any] = {"machine": machine_info()}
    samples: dict[str, Any] = {}
    for part in (
        measure_single(budget, rng),
        measure_batch(budget, rng),
        measure_scaling(budget, rng),
        measure_ppo(budget),
        measure_start(budget),
    ):
        samples.update(part.pop("samples"))
        results.update(part)
    results.update(measure_rss(budget))
    results["targets"] = {
        t.name: {
            "text": t.text,
            "bound": t.bound,
            "threshold": t.threshold,
            "measured": t.measure(results),
        }
        for t in TARGETS
    }
    results["met"] = {t.name: t.met(results) for t in TARGETS}
    results["samples"] = samples
    results["budget"] = asdict(budget)
    results["machine"]["load_average_end"] = list(os.getloadavg())
    results["wall_time_s"] = time.perf_counter() - start
    return results


def _fmt(value: float, unit: str) -> str:
    if unit in ("ms", "s"):
        return f"{value:.3g} {unit}"
    if unit == "MB":
        return f"{value:.0f} MB"
    return f"{value:,.0f}"


def table(r: dict[str, Any]) -> str:
    """The results as a text table: figure, reference, ratio, target, PASS/MISS."""
    met = r["met"]

    by_name = {t.name: t for t in TARGETS}

    def verdict(*names: str) -> tuple[str, str]:
        """The target column and the status column of a row checked by the targets ``names``."""
        return (
            ", ".join(by_name[n].short for n in names),
            " ".join("PASS" if met[n] else "MISS" for n in names),
        )

    rows: list[tuple[str, float, str, str, float, str, str]] = [
        (
            "single env steps/s (gym.make)",
            r["single_env_steps_per_s"],
            "",
            "CartPole-v1 (gym.make)",
            r["cartpole_steps_per_s"],
            *verdict("single_env_vs_cartpole"),
        ),
        (
            f"full episodes/s ({r['episode_steps_mean']:.0f} steps)",
            r["episodes_per_s"],
            "",
            f"CartPole-v1 ({r['cartpole_episode_steps_mean']:.0f} steps)",
            r["cartpole_episodes_per_s"],
            "",
            "",
        ),
        (
            "reset latency median",
            r["reset_ms_median"],
            "ms",
            "CartPole-v1 reset",
            r["cartpole_reset_ms_median"],
            *verdict("reset_ms_median"),
        ),
        (
            "reset latency p95",
            r["reset_ms_p95"],
            "ms",
            "CartPole-v1 reset p95",
            r["cartpole_reset_ms_p95"],
            "",
            "",
        ),
        (
            "  of which task (plan_task median)",
            r["plan_task_ms_median"],
            "ms",
            "reset latency median",
            r["reset_ms_median"],
            "",
            "",
        ),
    ]
    for n in BATCH_SIZES:
        k = str(n)
        target, st = "", ""
        if n == 4096:
            target, st = verdict("batch_4096_steps_per_s", "batch_4096_vs_cartpole_vec")
        rows.append(
            (
                f"batch env N={n} env-steps/s",
                r["batch_env_steps_per_s"][k],
                "",
                f"CartPole sync-vector N={n}",
                r["cartpole_vec_steps_per_s"][k],
                target,
                st,
            )
        )
    rows += [
        (
            "motor plant N=4096 env-steps/s",
            r["motor_batch_env_steps_per_s"],
            "",
            "first_order N=4096",
            r["batch_env_steps_per_s"]["4096"],
            *verdict("motor_4096_steps_per_s"),
        ),
        (
            "PPO steps/s (DummyVecEnv)",
            r["ppo_steps_per_s"],
            "",
            "PPO on CartPole-v1",
            r["cartpole_ppo_steps_per_s"],
            *verdict("ppo_vs_cartpole_ppo"),
        ),
        (
            "PPO steps/s (make_sb3_vec_env)",
            r["ppo_sb3_batch_steps_per_s"],
            "",
            "PPO on CartPole-v1",
            r["cartpole_ppo_steps_per_s"],
            *verdict("ppo_sb3_vs_cartpole_ppo"),
        ),
        (
            "fresh process make+reset+step, warm",
            r["start_warm_s"],
            "s",
            "CartPole-v1 fresh process",
            r["cartpole_start_s"],
            *verdict("start_warm_s"),
        ),
        (
            "  the same, cold Numba cache",
            r["start_cold_s"],
            "s",
            "CartPole-v1 fresh process",
            r["cartpole_start_s"],
            "",
            "",
        ),
        (
            "batch env N=4096 peak RSS",
            r["batch_rss_mb"],
            "MB",
            "same process after imports",
            r["batch_rss_baseline_mb"],
            *verdict("batch_rss_mb"),
        ),
    ]
    head = ("figure", "value", "reference (same run)", "ref. value", "ratio", "target", "status")
    body = [
        (label, _fmt(v, unit), ref, _fmt(rv, unit), f"{v / rv:.3g}x", target, st)
        for label, v, unit, ref, rv, target, st in rows
    ]
    widths = [max(len(row[i]) for row in [head, *body]) for i in range(len(head))]
    right = {1, 3, 4}

    def line(row: tuple[str, ...]) -> str:
        cells = [
            c.rjust(w) if i in right else c.ljust(w)
            for i, (c, w) in enumerate(zip(row, widths, strict=True))
        ]
        return "  ".join(cells).rstrip()

    m = r["machine"]
    out = [
        f"robotino_gym benchmarks ({r['budget']['repeats']} repeats, median; "
        f"{m['cpu_count']} CPUs, Python {m['python']}, NumPy {m['numpy']}, "
        f"load {m['load_average_start'][0]:.2f} -> {m['load_average_end'][0]:.2f})",
        line(head),
        line(tuple("-" * w for w in widths)),
        *(line(row) for row in body),
        "",
        "targets:",
    ]
    for name, t in r["targets"].items():
        out.append(
            f"  {'PASS' if met[name] else 'MISS'}  {t['text']} (measured {t['measured']:,.3g})"
        )
    missed = [n for n, ok in met.items() if not ok]
    out.append(
        f"{len(met) - len(missed)} of {len(met)} targets met"
        + (f"; missed: {', '.join(missed)}" if missed else "")
    )
    return "\n".join(out)


def scaling_table(r: dict[str, Any]) -> str:
    """The scaling table: env-steps/s per N at each thread count, the ideal and efficiency."""
    threads = [str(k) for k in r["scaling_threads"]]
    rates, ideal, eff = (
        r["scaling_env_steps_per_s"],
        r["scaling_ideal_env_steps_per_s"],
        r["scaling_efficiency"],
    )
    head = ["N"] + [f"{k} thread{'s' if k != '1' else ''}" for k in threads]
    for k in threads[1:]:
        head += [f"ideal ({k})", f"efficiency ({k})"]
    body = []
    for n in sorted(rates["1"], key=int):
        row = [f"{int(n):,}"] + [_fmt(rates[k][n], "") for k in threads]
        for k in threads[1:]:
            row += [_fmt(ideal[k][n], ""), f"{eff[k][n]:.2f}"]
        body.append(row)
    widths = [max(len(row[i]) for row in [head, *body]) for i in range(len(head))]

    def line(row: list[str]) -> str:
        return "  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True))

    return "\n".join(
        [
            "scaling: native batch env env-steps/s against N, by Numba threads "
            "(ideal: k x the 1-thread figure; efficiency: measured / ideal)",
            line(head),
            line(["-" * w for w in widths]),
            *(line(row) for row in body),
        ]
    )


def plot_scaling(r: dict[str, Any], path: str | os.PathLike[str]) -> None:
    """Draw the scaling table into the PNG ``path``: env-steps/s against N, log-log, one line
    per thread count, the ideal lines dashed."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    try:
        for i, k in enumerate(str(k) for k in r["scaling_threads"]):
            sizes = sorted(r["scaling_env_steps_per_s"][k], key=int)
            color = f"C{i}"
            ax.plot(
                [int(n) for n in sizes],
                [r["scaling_env_steps_per_s"][k][n] for n in sizes],
                "o-",
                color=color,
                label=f"{k} thread{'s' if k != '1' else ''}",
            )
            if k != "1":
                ax.plot(
                    [int(n) for n in sizes],
                    [r["scaling_ideal_env_steps_per_s"][k][n] for n in sizes],
                    "--",
                    color=color,
                    label=f"ideal, {k} threads",
                )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("batch size N [envs]")
        ax.set_ylabel("throughput [env-steps/s]")
        ax.set_title(f"{ENV_ID.removeprefix('robotino_gym/')} native batch env: throughput vs N")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(path, dpi=120)
    finally:
        plt.close(fig)


def parse_args(argv: list[str] | None = None) -> Args:
    defaults = Args()
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], allow_abbrev=False)
    parser.add_argument("--quick", action="store_true", help="under two minutes, every key")
    parser.add_argument("--json", default=defaults.json, help="write the results to this file")
    parser.add_argument("--repeats", type=int, default=defaults.repeats, help="repeats per figure")
    parser.add_argument("--plot", default=defaults.plot, help="draw the scaling table (PNG)")
    for name in ("smoke", "rss_child", "rss_steps", "task_pool"):
        value = getattr(defaults, name)
        flag = "--" + name.replace("_", "-")
        if isinstance(value, bool):
            parser.add_argument(flag, action="store_true", help=argparse.SUPPRESS)
        else:
            parser.add_argument(flag, type=type(value), default=value, help=argparse.SUPPRESS)
    return Args(**vars(parser.parse_args(argv)))


def main(argv: list[str] | None = None) -> dict[str, Any] | None:
    args = parse_args(argv)
    if args.rss_child:
        print(json.dumps(rss_child(args.rss_child, args.rss_steps, args.task_pool)))
        return None
    budget = SMOKE if args.smoke else QUICK if args.quick else FULL
    if args.repeats < 0:
        raise ValueError(f"repeats must be >= 0, got {args.repeats}")
    if args.repeats:
        budget = replace(budget, repeats=args.repeats, ppo_repeats=args.repeats)
    results = run(budget)
    for key, value in _numbers(results):
        if not math.isfinite(value):
            raise RuntimeError(f"benchmark figure {key} is not finite: {value}")
    print(table(results))
    print()
    print(scaling_table(results))
    if args.json:
        atomic_write_json(args.json, results, indent=2)
    if args.plot:
        plot_scaling(results, args.plot)
    return results


def _numbers(results: dict[str, Any]) -> list[tuple[str, float]]:
    """The top-level figures (and their per-N, per-thread entries) of ``results`` as
    ``(key, value)``."""

    def entries(key: str, value: Any) -> list[tuple[str, float]]:
        if isinstance(value, dict):
            return [e for n, v in value.items() for e in entries(f"{key}[{n}]", v)]
        return [(key, float(value))]

    out = []
    for key, value in results.items():
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            out.append((key, float(value)))
        elif key.endswith(("_per_s", "_efficiency")) and isinstance(value, dict):
            out += entries(key, value)
    return out


if __name__ == "__main__":
    main()
