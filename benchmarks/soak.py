"""Soak test of the native batch env: long runs with random actions over every plant and action.

Usage::

    python -m benchmarks.soak                          # 10^6 env-steps, N = 1024
    python -m benchmarks.soak --steps 20000 --num-envs 64 --task-pool 8

The budget of ``--steps`` env-steps (sub-env steps: a batch step of N robots counts N) is split
evenly over the cases of :data:`CASES`: every valid plant x action pair (``voltage`` only with
the ``motor`` plant), each on one of the two tasks (SplineTracking / PathFollowing, whose
``residual`` action has the extra time-warp input) and with or without the ``realistic``
disturbances, plus the default configuration with fresh planned tasks at every reset
(``task_pool=0``, at most 64 robots since each reset plans). Actions are uniform in the action
space, a tenth of them pushed to the corners (+-1) to drive the limits.

Checked: every observation (including the final observation of finished episodes) and every
reward is finite and the observations lie in the observation space; resident memory (``VmRSS``
from ``/proc/self/status``), sampled after every round, stays within ``--max-growth`` (5 %) of
its value after the warm-up. All cases are created and warmed up first, then stepped in rounds,
so every case runs across the whole span over which memory is watched. Prints a summary; the
exit code is 1 on any failure.
"""

from __future__ import annotations

import gc
import math
import sys
import time
import traceback
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import robotino_gym  # registers the environments
from robotino_gym.scripting import build_parser, parse_dataclass

TRACKING, PATH = robotino_gym.ENV_IDS[:2]  # the current versions
#: Robots of the fresh-task case at most (every reset of it plans a task, ~10 ms).
FRESH_MAX_ENVS = 64
#: Rounds in which the cases are stepped (memory is sampled after each).
ROUNDS = 20


@dataclass
class Args:
    steps: int = 1_000_000
    """env-steps in total, split evenly over the cases (N per batch step)"""
    num_envs: int = 1024
    """robots per batch env"""
    task_pool: int = -1
    """task pool of the batch envs (-1: the env's default, 256 tasks above 16 robots)"""
    warmup: int = 20
    """untimed batch steps per case before the memory baseline is taken"""
    max_growth: float = 0.05
    """allowed relative growth of the resident memory after warm-up"""
    seed: int = 0
    """seed of the envs and of the action generator"""


@dataclass(frozen=True)
class Case:
    """One soaked configuration."""

    env_id: str
    kwargs: dict[str, Any]
    fresh_tasks: bool = False

    @property
    def name(self) -> str:
        task = "tracking" if self.env_id == TRACKING else "path"
        parts = [task, self.kwargs.get("plant", "first_order"), self.kwargs.get("action", "twist")]
        if self.kwargs.get("disturbances") == "realistic":
            parts.append("realistic")
        if self.fresh_tasks:
            parts.append("fresh-tasks")
        return "/".join(parts)


def _case(env_id: str, plant: str, action: str, realistic: bool) -> Case:
    kwargs = {"plant": plant, "action": action}
    if realistic:
        kwargs["disturbances"] = "realistic"
    return Case(env_id, kwargs)


#: Every plant x action pair; the env and the disturbances vary so that each of them meets
#: every plant and both residual variants (3 inputs on SplineTracking, 4 on PathFollowing) run.
CASES: tuple[Case, ...] = (
    _case(TRACKING, "first_order", "twist", False),
    _case(PATH, "first_order", "wheel_speed", True),
    _case(PATH, "first_order", "residual", False),
    _case(PATH, "kinematic", "twist", False),
    _case(TRACKING, "kinematic", "wheel_speed", True),
    _case(TRACKING, "kinematic", "residual", True),
    _case(TRACKING, "motor", "twist", True),
    _case(PATH, "motor", "wheel_speed", False),
    _case(TRACKING, "motor", "voltage", False),
    _case(PATH, "motor", "residual", True),
    Case(TRACKING, {}, fresh_tasks=True),
)


@dataclass
class CaseReport:
    name: str
    num_envs: int
    batch_steps: int = 0
    episodes: int = 0
    terminated: int = 0
    truncated: int = 0
    successes: int = 0
    seconds: float = 0.0
    failure: str = ""

    @property
    def env_steps(self) -> int:
        return self.batch_steps * self.num_envs


@dataclass
class SoakReport:
    cases: list[CaseReport]
    rss_baseline_mb: float
    rss_samples_mb: list[float] = field(default_factory=list)
    max_growth: float = 0.05

    @property
    def growth(self) -> float:
        """Largest relative growth of the resident memory over its post-warm-up value."""
        return memory_growth(self.rss_baseline_mb, self.rss_samples_mb)

    @property
    def failures(self) -> list[str]:
        out = [f"{c.name}: {c.failure}" for c in self.cases if c.failure]
        if self.growth > self.max_growth:
            out.append(
                f"resident memory grew by {100 * self.growth:.1f} % after warm-up "
                f"({self.rss_baseline_mb:.0f} -> {max(self.rss_samples_mb):.0f} MB; "
                f"allowed {100 * self.max_growth:.0f} %)"
            )
        return out

    @property
    def ok(self) -> bool:
        return not self.failures

    @property
    def env_steps(self) -> int:
        return sum(c.env_steps for c in self.cases)


def memory_growth(baseline: float, samples: list[float]) -> float:
    """``max(samples) / baseline - 1`` (0 without samples)."""
    if baseline <= 0:
        raise ValueError(f"baseline must be > 0, got {baseline}")
    return max(samples, default=baseline) / baseline - 1.0


def rss_mb() -> float:
    """Resident memory of this process in MB (``VmRSS``)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def check_step(
    obs: np.ndarray, reward: np.ndarray, info: dict[str, Any], bound: float
) -> str | None:
    """A description of the first problem of a batch step's output, or ``None``."""
    if not np.all(np.isfinite(obs)):
        return f"non-finite observation at robots {np.flatnonzero(~np.isfinite(obs).all(1))[:5]}"
    if not np.all(np.abs(obs) <= bound):
        return f"observation outside the observation space (max |obs| {np.abs(obs).max():.3g})"
    if not np.all(np.isfinite(reward)):
        return f"non-finite reward at robots {np.flatnonzero(~np.isfinite(reward))[:5]}"
    if "final_obs" in info:
        final = np.stack(list(info["final_obs"][info["_final_obs"]]))
        if not np.all(np.isfinite(final)):
            return "non-finite final observation"
        if not np.all(np.abs(final) <= bound):
            return "final observation outside the observation space"
    return None


def _actions(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    a = rng.uniform(-1.0, 1.0, shape)
    corners = rng.random(shape[0]) < 0.1
    a[corners] = np.where(a[corners] >= 0.0, 1.0, -1.0)
    return a.astype(np.float32)


class _Runner:
    """One case's batch env, stepped and checked."""

    def __init__(self, case: Case, args: Args, seed: int) -> None:
        n = min(args.num_envs, FRESH_MAX_ENVS) if case.fresh_tasks else args.num_envs
        kwargs = dict(case.kwargs)
        if case.fresh_tasks:
            kwargs["task_pool"] = 0
        elif args.task_pool >= 0:
            kwargs["task_pool"] = args.task_pool
        self.report = CaseReport(case.name, n)
        self.envs = gym.make_vec(
            case.env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs
        )
        self.rng = np.random.default_rng(seed)
        space = self.envs.single_observation_space
        assert isinstance(space, gym.spaces.Box), space
        self.bound = float(np.max(space.high))
        obs, _ = self.envs.reset(seed=seed)
        if not np.all(np.isfinite(obs)):
            self.report.failure = "non-finite observation after reset"

    def run(self, steps: int, count: bool = True) -> None:
        r = self.report
        if r.failure:
            return
        shape = self.envs.action_space.shape
        assert shape is not None
        start = time.perf_counter()
        try:
            for _ in range(steps):
                obs, reward, terminated, truncated, info = self.envs.step(_actions(self.rng, shape))
                problem = check_step(obs, reward, info, self.bound)
                if problem:
                    r.failure = f"batch step {r.batch_steps + 1}: {problem}"
                    return
                if count:
                    r.batch_steps += 1
                    r.terminated += int(terminated.sum())
                    r.truncated += int(truncated.sum())
                    r.episodes += int((terminated | truncated).sum())
                    if "final_info" in info:
                        done = info["_final_info"]
                        r.successes += int(np.sum(info["final_info"]["is_success"][done]))
        except Exception:
            r.failure = "exception:\n" + traceback.format_exc()
        finally:
            if count:
                r.seconds += time.perf_counter() - start

    def close(self) -> None:
        self.envs.close()


def run(args: Args) -> SoakReport:
    """Create and warm up every case, then step them in rounds, sampling memory (see module)."""
    if args.steps < 1 or args.num_envs < 1:
        raise ValueError(
            f"steps and num_envs must be >= 1, got steps={args.steps}, num_envs={args.num_envs}"
        )
    if args.warmup < 0:
        raise ValueError(f"warmup must be >= 0, got {args.warmup}")
    runners = [_Runner(case, args, args.seed + 1000 * k) for k, case in enumerate(CASES)]
    for runner in runners:
        runner.run(args.warmup, count=False)
    share = args.steps / len(runners)
    totals = [max(1, math.ceil(share / r.report.num_envs)) for r in runners]
    gc.collect()
    report = SoakReport([r.report for r in runners], rss_mb(), max_growth=args.max_growth)
    for k in range(ROUNDS):
        for runner, total in zip(runners, totals, strict=True):
            # this round's share of the case's steps (rounds beyond the total step nothing)
            runner.run(total * (k + 1) // ROUNDS - total * k // ROUNDS)
        report.rss_samples_mb.append(rss_mb())
    for runner in runners:
        runner.close()
    return report


def summary(report: SoakReport) -> str:
    head = f"{'case':<40} {'N':>5} {'env-steps':>10} {'episodes':>8} {'term':>6} {'trunc':>6} "
    head += f"{'success':>7} {'env-steps/s':>11}  status"
    lines = [head, "-" * len(head)]
    for c in report.cases:
        rate = c.env_steps / c.seconds if c.seconds > 0 else 0.0
        status = "ok" if not c.failure else "FAIL"
        lines.append(
            f"{c.name:<40} {c.num_envs:>5} {c.env_steps:>10,} {c.episodes:>8,} {c.terminated:>6,} "
            f"{c.truncated:>6,} {c.successes:>7,} {rate:>11,.0f}  {status}"
        )
    samples = report.rss_samples_mb
    lines.append(
        f"resident memory: {report.rss_baseline_mb:.0f} MB after warm-up, max {max(samples):.0f} "
        f"MB, last {samples[-1]:.0f} MB over {len(samples)} samples: growth "
        f"{100 * report.growth:+.1f} % (allowed {100 * report.max_growth:.0f} %)"
    )
    lines.append(f"{report.env_steps:,} env-steps in {len(report.cases)} cases")
    if report.ok:
        lines.append("PASS: all observations and rewards finite, memory flat")
    else:
        lines.append("FAIL:")
        lines += [f"  {f}" for f in report.failures]
    return "\n".join(lines)


def parse_args(argv: list[str] | None = None) -> Args:
    description = (__doc__ or "").split("\n\n")[0]
    return parse_dataclass(Args, argv, build_parser(Args, "python -m benchmarks.soak", description))


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    start = time.perf_counter()
    report = run(args)
    print(summary(report))
    print(f"wall time {time.perf_counter() - start:.1f} s")
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
