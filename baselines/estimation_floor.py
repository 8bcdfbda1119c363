"""How much of the baseline's path deviation comes from the pose estimate.

    python -m baselines.estimation_floor                  # examples and thesis tracks
    python -m baselines.estimation_floor --plant motor --episodes 2

Drives the baseline on SplineTracking-v1 with the realistic disturbances and prints, per track
source: the RMS of the estimate's error across the path (true minus estimated position, along
the reference's normal; pooled over every step), and the baseline's mean RMS path deviation with
the realistic preset and with its estimation errors switched off (no odometry scale error,
encoder quantisation, localisation fixes or slip). A controller that acts on the estimate cannot
see the first figure, so it bounds from below what such a controller can reach.
"""

from __future__ import annotations

import argparse
import itertools
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from baselines.policy import CascadePolicy, robotino_base
from baselines.rollout import run_episodes, track_source
from robotino_gym.envs.config import PLANTS

ENV_ID = "robotino_gym/SplineTracking-v1"
#: The realistic preset without the items that make the estimate differ from the truth.
NO_ESTIMATION_ERRORS = {
    "odometry_scale_error": 0.0,
    "encoder_quantisation": False,
    "localisation_noise": False,
    "wheel_slip": False,
}


def lateral_estimate_error(tracks: str, plant: str, episodes: int) -> float:
    """RMS of the estimate's position error across the path [m], pooled over the steps of
    ``episodes`` baseline episodes (seeds 0, 1, ...) on every track of ``tracks``."""
    tasks, names = track_source(tracks)
    env = gym.make(ENV_ID, tasks=tasks, plant=plant, disturbances="realistic")
    policy, core = CascadePolicy.for_env(env), robotino_base(env).core
    squares = []
    for name, seed in itertools.product(names, range(episodes)):
        obs, _ = env.reset(seed=seed, options=None if name is None else {"track": name})
        state, start = None, True
        while True:
            action, state = policy.predict(obs, state=state, episode_start=np.array([start]))
            obs, _, terminated, truncated, _ = env.step(action)
            start = False
            dx, dy = core.state[0, :2] - core.est_pose[0, :2]
            phi = core.ref_pose[0, 2]
            squares.append((np.cos(phi) * dy - np.sin(phi) * dx) ** 2)
            if terminated or truncated:
                break
    return float(np.sqrt(np.mean(squares)))


def mean_rms_path_error(tracks: str, plant: str, episodes: int, extra: Mapping[str, Any]) -> float:
    """The baseline's RMS path deviation [mm], mean over ``episodes`` per track of ``tracks``."""
    tasks, names = track_source(tracks)
    kwargs = {"tasks": tasks, "plant": plant, "disturbances": "realistic", **extra}
    records = run_episodes("baseline", ENV_ID, kwargs, names, episodes, seed=0, progress=False)
    return float(np.mean([r["rms_path_error_mm"] for r in records]))


def main(argv: Sequence[str] | None = None) -> dict[str, dict[str, float]]:
    """Print and return the three figures per track source."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], allow_abbrev=False)
    parser.add_argument("--tracks", nargs="+", default=["examples", "thesis"],
                        help="examples, thesis, validation, llsf or track files")  # fmt: skip
    parser.add_argument("--plant", choices=PLANTS, default="first_order", help="plant model")
    parser.add_argument("--episodes", type=int, default=5,
                        help="episodes per track (default 5)")  # fmt: skip
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    out = {}
    for tasks in args.tracks:
        out[tasks] = {
            "lateral_estimate_error_mm": 1000.0 * lateral_estimate_error(tasks, args.plant,
                                                                         args.episodes),
            "rms_path_error_mm": mean_rms_path_error(tasks, args.plant, args.episodes, {}),
            "rms_path_error_without_estimation_errors_mm": mean_rms_path_error(
                tasks, args.plant, args.episodes, NO_ESTIMATION_ERRORS
            ),
        }  # fmt: skip
        f = out[tasks]
        print(
            f"{tasks} ({args.plant}, realistic, {args.episodes} episodes per track): "
            f"estimate error across the path {f['lateral_estimate_error_mm']:.2f} mm RMS; "
            f"baseline RMS path deviation {f['rms_path_error_mm']:.2f} mm, without the "
            f"estimation errors {f['rms_path_error_without_estimation_errors_mm']:.2f} mm"
        )
    return out


if __name__ == "__main__":
    main()
