"""Time the batch env's step and its compiled kernel alone, by Numba thread count.

Usage::

    python -m benchmarks.kernel                        # N = 4096, first_order, 1 and 2 threads
    python -m benchmarks.kernel --plant motor --task-pool 8

The native batch env steps with random actions, resetting ended episodes as it goes (as in
``python -m benchmarks.run``). Beside the env-steps/s of ``env.step`` it reports those of the
compiled step alone (:func:`robotino_gym.envs.kernels.step_batch`, or
:func:`~robotino_gym.envs.kernels.step_robots` below
:data:`~robotino_gym.envs.kernels.PARALLEL_MIN` robots), timed around each call; the
difference is the step's Python part (validation, autoreset, infos). Each figure is the median
of ``--repeats`` runs of ``--seconds``. To compare two commits, run it from a worktree of each
(``PYTHONPATH=WORKTREE``, each with its own ``NUMBA_CACHE_DIR``), alternating them in both orders:
the machine's speed drifts.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numba
import numpy as np

import robotino_gym  # noqa: F401  (registers the environments)
from benchmarks.run import ENV_ID, _box_actions
from robotino_gym.envs import kernels
from robotino_gym.scripting import build_parser, parse_dataclass


@dataclass
class Args:
    num_envs: int = 4096
    """robots in the batch"""
    plant: str = "first_order"
    """plant model"""
    task_pool: int = -1
    """tasks in the pool (0: a fresh task per episode; -1: the vector env's default)"""
    threads: str = "1,2"
    """Numba thread counts, comma-separated (those above the machine's are left out)"""
    repeats: int = 5
    """timed runs per thread count (the median is reported)"""
    seconds: float = 1.0
    """length of each timed run [s]"""
    seed: int = 0
    """seed of the env and of the random actions"""


def parse_args(argv: list[str] | None = None) -> Args:
    description = (__doc__ or "").split("\n\n")[0]
    args = parse_dataclass(
        Args, argv, build_parser(Args, "python -m benchmarks.kernel", description)
    )
    if args.num_envs < 1:
        raise SystemExit(f"--num-envs must be >= 1, got {args.num_envs}")
    if args.repeats < 1 or not args.seconds > 0:
        raise SystemExit(
            f"--repeats must be >= 1 and --seconds > 0, got {args.repeats}, {args.seconds}"
        )
    return args


@contextlib.contextmanager
def _timed_kernels(clock: list[float]) -> Iterator[None]:
    """Add the time spent in the step kernels to ``clock[0]`` while inside."""
    names = ("step_batch", "step_robots")
    originals = {name: getattr(kernels, name) for name in names}

    def timed(kernel: Callable[..., None]) -> Callable[..., None]:
        def call(*args: Any) -> None:
            start = time.perf_counter()
            kernel(*args)
            clock[0] += time.perf_counter() - start

        return call

    try:
        for name, kernel in originals.items():
            setattr(kernels, name, timed(kernel))
        yield
    finally:
        for name, kernel in originals.items():
            setattr(kernels, name, kernel)


def run(args: Args) -> list[dict[str, float]]:
    """One row per thread count: ``threads``, ``env_steps_per_s`` and ``kernel_steps_per_s``
    (medians)."""
    kwargs: dict[str, Any] = {"plant": args.plant}
    if args.task_pool >= 0:
        kwargs["task_pool"] = args.task_pool
    envs = gym.make_vec(
        ENV_ID, num_envs=args.num_envs, vectorization_mode="vector_entry_point", **kwargs
    )
    actions = _box_actions(envs.action_space, 8, np.random.default_rng(args.seed))
    counts = [int(t) for t in args.threads.split(",") if t.strip()]
    rows = []
    most = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]  # set at import
    for threads in (t for t in counts if 1 <= t <= most):
        numba.set_num_threads(threads)
        envs.reset(seed=args.seed)
        for k in range(30):  # warm up: compile or load the kernels, fill the episodes
            envs.step(actions[k % len(actions)])
        env_rates, kernel_rates = [], []
        for _ in range(args.repeats):
            clock, n = [0.0], 0
            with _timed_kernels(clock):
                start = time.perf_counter()
                while time.perf_counter() - start < args.seconds:
                    envs.step(actions[n % len(actions)])
                    n += 1
                elapsed = time.perf_counter() - start
            env_rates.append(args.num_envs * n / elapsed)
            kernel_rates.append(args.num_envs * n / clock[0])
        rows.append(
            {
                "threads": threads,
                "env_steps_per_s": float(np.median(env_rates)),
                "kernel_steps_per_s": float(np.median(kernel_rates)),
            }
        )
    envs.close()
    return rows


def main(argv: list[str] | None = None) -> list[dict[str, float]]:
    args = parse_args(argv)
    rows = run(args)
    pool = "default" if args.task_pool < 0 else args.task_pool
    print(
        f"{args.plant} N={args.num_envs} task pool {pool}: env-steps/s, medians of "
        f"{args.repeats} x {args.seconds:g} s"
    )
    for r in rows:
        print(
            f"  threads={r['threads']}: env.step {r['env_steps_per_s']:,.0f}; "
            f"kernel alone {r['kernel_steps_per_s']:,.0f}"
        )
    return rows


if __name__ == "__main__":
    main()
