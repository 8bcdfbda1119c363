"""Time random transport tasks on the LLSF field: plan, spline, velocity profile.

Usage::

    python -m benchmarks.plan_task            # 500 tasks, default facings
    python -m benchmarks.plan_task --tasks 2000 --random-facings

Each task picks two distinct named locations with a seeded Generator, plans the path
(:func:`robotino_gym.field.plan`), builds the :class:`~robotino_gym.trajectory.SplinePath`
through its waypoints and a :class:`~robotino_gym.trajectory.SinoidProfile` over its length.
The layout cache (visibility graph) is built once before timing; ``--random-facings`` draws one
random field per run, not per task. Prints the median and 95th percentile in milliseconds of the
plan alone and of the whole task. Target: median of the whole task <= 5 ms.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from robotino_gym.field import LLSFField, random_task
from robotino_gym.scripting import build_parser, parse_dataclass
from robotino_gym.trajectory import SinoidProfile, SplinePath


@dataclass
class Args:
    tasks: int = 500
    """number of timed tasks"""
    warmup: int = 50
    """untimed tasks first (imports, caches)"""
    seed: int = 0
    """seed of the Generator that picks the tasks"""
    clearance: float = 0.05
    """planning clearance beyond the robot radius [m]"""
    v_max: float = 0.5
    """profile speed [m/s] (thesis 6.2)"""
    a_max: float = 0.35
    """profile acceleration [m/s^2] (thesis 6.2)"""
    random_facings: bool = False
    """one random field (machine facings) instead of the rulebook's example facings"""


def parse_args(argv: list[str] | None = None) -> Args:
    description = (__doc__ or "").split("\n\n")[0]
    return parse_dataclass(
        Args, argv, build_parser(Args, "python -m benchmarks.plan_task", description)
    )


def run(args: Args) -> dict[str, float]:
    """Time the tasks; returns the statistics in ms and the mean path length in m."""
    rng = np.random.default_rng(args.seed)
    field = LLSFField.random(rng) if args.random_facings else LLSFField()

    def task() -> tuple[float, float, float]:
        t0 = time.perf_counter()
        planned = random_task(field, rng, args.clearance)
        t1 = time.perf_counter()
        path = SplinePath(planned.waypoints)
        SinoidProfile(path.length, args.v_max, args.a_max)
        t2 = time.perf_counter()
        return t1 - t0, t2 - t0, planned.path.length

    for _ in range(args.warmup):
        task()
    times = np.array([task() for _ in range(args.tasks)])
    plan_ms, task_ms = 1e3 * times[:, 0], 1e3 * times[:, 1]
    return {
        "plan_median_ms": float(np.median(plan_ms)),
        "plan_p95_ms": float(np.percentile(plan_ms, 95)),
        "task_median_ms": float(np.median(task_ms)),
        "task_p95_ms": float(np.percentile(task_ms, 95)),
        "mean_length_m": float(np.mean(times[:, 2])),
    }


def main() -> None:
    args = parse_args()
    stats = run(args)
    print(f"{args.tasks} random transport tasks (seed {args.seed}, clearance {args.clearance} m)")
    print(
        f"  plan:                    median {stats['plan_median_ms']:.2f} ms, "
        f"p95 {stats['plan_p95_ms']:.2f} ms"
    )
    print(
        f"  plan + spline + profile: median {stats['task_median_ms']:.2f} ms, "
        f"p95 {stats['task_p95_ms']:.2f} ms (target median <= 5 ms)"
    )
    print(f"  mean shortest-path length {stats['mean_length_m']:.2f} m")


if __name__ == "__main__":
    main()
