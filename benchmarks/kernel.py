"""Time the batch env's step and its compiled kernel alone, by Numba thread count.

Usage::

    python -m benchmarks.kernel                        # N = 4096, first_order, 1 and 2 threads
    python -m benchmarks.kernel --plant motor --task-pool 8

The native batch env steps with random actions, resetting ended episodes as it goes (as in
``python -m benchmarks.run``). Beside the env-steps/s of ``env.step`` it reports those of the
compiled step alone (:func:`robotino_gym.envs.kernels.step_batch`, or
:func:`~robotino_gym.envs.kernels.step_robots` below
:data:`~robotino_gym.envs.kernels.PARALLEL_MIN` robots), timed around each call; the
difference is the rest of the step (validation, autoreset, infos). It also splits the time of
one batch step [us]: the step kernel, the autoreset's compiled restart of the ended episodes
(:func:`~robotino_gym.envs.kernels.restart_robots`, with the robots it restarts per step; it
runs where every reset draw is a pool row, as with the default task pool) and the rest, the
step's Python and NumPy work. Each figure is the median of ``--repeats`` runs of
``--seconds``. To compare two commits, run it from a worktree of each
(``PYTHONPATH=WORKTREE``, each with its own ``NUMBA_CACHE_DIR``), alternating them in both orders:
the machine's speed drifts.

``--compare-prefetch`` times every run twice in the same process, with the kernels' table
prefetch (:data:`~robotino_gym.envs.kernels.PREFETCH_AHEAD`) and without it, in alternating
order, and reports the median ratio of the paired runs.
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
    compare_prefetch: bool = False
    """also time each run without the table prefetch, paired in the same process"""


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


#: The kernels timed by :func:`_timed_kernels`, by clock: the step, the autoreset's restart.
TIMED = {"step_batch": "step", "step_robots": "step", "restart_robots": "restart"}


@contextlib.contextmanager
def _timed_kernels(clock: dict[str, float]) -> Iterator[None]:
    """While inside, add the time spent in each kernel of :data:`TIMED` to its entry of
    ``clock`` and the robots that ``restart_robots`` restarts to ``clock["restarts"]``."""
    originals = {name: getattr(kernels, name) for name in TIMED}

    def timed(name: str, kernel: Callable[..., Any]) -> Callable[..., Any]:
        def call(*args: Any) -> Any:
            start = time.perf_counter()
            result = kernel(*args)
            clock[TIMED[name]] += time.perf_counter() - start
            if name == "restart_robots":
                clock["restarts"] += len(args[0])
            return result

        return call

    try:
        for name, kernel in originals.items():
            setattr(kernels, name, timed(name, kernel))
        yield
    finally:
        for name, kernel in originals.items():
            setattr(kernels, name, kernel)


def run(args: Args) -> list[dict[str, float]]:
    """One row per thread count: ``threads``, ``env_steps_per_s`` and ``kernel_steps_per_s``,
    and per batch step ``step_us`` (the step kernel), ``restart_us`` (the compiled restart),
    ``rest_us`` (the remainder of ``env.step``) and ``restarts`` (robots restarted), all
    medians; with ``compare_prefetch`` also ``kernel_no_prefetch_steps_per_s`` and
    ``prefetch_ratio`` (the median of the paired runs' ratios, with over without)."""
    kwargs: dict[str, Any] = {"plant": args.plant}
    if args.task_pool >= 0:
        kwargs["task_pool"] = args.task_pool
    envs = gym.make_vec(
        ENV_ID, num_envs=args.num_envs, vectorization_mode="vector_entry_point", **kwargs
    )
    icfg = envs.unwrapped.core.icfg  # type: ignore[attr-defined]
    actions = _box_actions(envs.action_space, 8, np.random.default_rng(args.seed))
    counts = [int(t) for t in args.threads.split(",") if t.strip()]
    rows = []
    most = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]  # set at import
    ahead = int(icfg[kernels.K_PREFETCH])

    def timed_run() -> tuple[float, float, dict[str, float]]:
        clock, n = dict.fromkeys(("step", "restart", "restarts"), 0.0), 0
        with _timed_kernels(clock):
            start = time.perf_counter()
            while time.perf_counter() - start < args.seconds:
                envs.step(actions[n % len(actions)])
                n += 1
            elapsed = time.perf_counter() - start
        split = {
            "step_us": 1e6 * clock["step"] / n,
            "restart_us": 1e6 * clock["restart"] / n,
            "rest_us": 1e6 * (elapsed - clock["step"] - clock["restart"]) / n,
            "restarts": clock["restarts"] / n,
        }
        return args.num_envs * n / elapsed, args.num_envs * n / clock["step"], split

    for threads in (t for t in counts if 1 <= t <= most):
        numba.set_num_threads(threads)
        envs.reset(seed=args.seed)
        for k in range(30):  # warm up: compile or load the kernels, fill the episodes
            envs.step(actions[k % len(actions)])
        env_rates, kernel_rates, plain_rates, ratios = [], [], [], []
        splits: dict[str, list[float]] = {}
        for r in range(args.repeats):
            paired = {}
            order = (ahead, 0) if r % 2 == 0 else (0, ahead)
            for setting in order if args.compare_prefetch else (ahead,):
                icfg[kernels.K_PREFETCH] = setting
                paired[setting] = timed_run()
            icfg[kernels.K_PREFETCH] = ahead
            env_rates.append(paired[ahead][0])
            kernel_rates.append(paired[ahead][1])
            for key, value in paired[ahead][2].items():
                splits.setdefault(key, []).append(value)
            if args.compare_prefetch:
                plain_rates.append(paired[0][1])
                ratios.append(paired[ahead][1] / paired[0][1])
        row = {
            "threads": threads,
            "env_steps_per_s": float(np.median(env_rates)),
            "kernel_steps_per_s": float(np.median(kernel_rates)),
            **{key: float(np.median(values)) for key, values in splits.items()},
        }
        if args.compare_prefetch:
            row["kernel_no_prefetch_steps_per_s"] = float(np.median(plain_rates))
            row["prefetch_ratio"] = float(np.median(ratios))
        rows.append(row)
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
        line = (
            f"  threads={r['threads']}: env.step {r['env_steps_per_s']:,.0f}; "
            f"kernel alone {r['kernel_steps_per_s']:,.0f}; per batch step: kernel "
            f"{r['step_us']:,.0f} us, restart {r['restart_us']:,.0f} us ({r['restarts']:.1f} "
            f"robots), rest {r['rest_us']:,.0f} us"
        )
        if "prefetch_ratio" in r:
            line += (
                f"; without prefetch {r['kernel_no_prefetch_steps_per_s']:,.0f} "
                f"(paired ratio {r['prefetch_ratio']:.3f})"
            )
        print(line)
    return rows


if __name__ == "__main__":
    main()
