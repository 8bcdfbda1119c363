"""Golden rollouts of the Robotino environments: record them, compare two recordings.

A rollout is recorded through the public API only (``gym.make`` and ``gym.make_vec``), so the
same file records the code at any commit: ``tests/test_golden_rollouts.py`` runs it on the code
of :data:`PINNED` (extracted from git history into a temporary directory) and on the working
tree, and compares the two to :data:`ATOL`.

Every case is one configuration: every valid (plant, action) pair times disturbances
none/realistic times the four env ids (v1: bounded reward, v0: cost reward), plus the ramp and
curvature profiles. Each is driven for :data:`STEPS` steps with actions from a fixed generator,
as a single env and as a batch of :data:`BATCH` robots seeded ``seed + i``, across resets (the
settings below make episodes short, so every case ends at least one).

Record with the code importable as ``robotino_gym``::

    python tests/golden.py OUT.npz [CASE ...]
"""

from __future__ import annotations

import os
import subprocess
import sys
import zlib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import robotino_gym  # noqa: F401  (registers the ids)

#: The commit whose code the goldens are recorded from (main before the compiled-core work).
PINNED = "a72341b2d6b80230e6b1c97c0b4cdfdeebc723f2"
#: Largest absolute difference allowed between the pinned code's rollouts and today's.
ATOL = 1e-9
STEPS = 200
BATCH = 3
ENV_IDS = (
    "robotino_gym/SplineTracking-v1",
    "robotino_gym/PathFollowing-v1",
    "robotino_gym/SplineTracking-v0",
    "robotino_gym/PathFollowing-v0",
)
MODES = (
    ("kinematic", "twist"),
    ("kinematic", "wheel_speed"),
    ("kinematic", "residual"),
    ("first_order", "twist"),
    ("first_order", "wheel_speed"),
    ("first_order", "residual"),
    ("motor", "twist"),
    ("motor", "wheel_speed"),
    ("motor", "voltage"),
    ("motor", "residual"),
)
#: Short episodes: a tight deviation bound, fast references and a short time limit.
COMMON = {
    "max_deviation": 0.05,
    "v_max": 1.0,
    "a_max": 1.0,
    "time_limit_factor": 1.0,
    "settle_time": 0.5,
}


def cases() -> dict[str, tuple[str, dict[str, Any]]]:
    """Every golden case: name -> (env id, config keywords)."""
    out: dict[str, tuple[str, dict[str, Any]]] = {}
    for env_id in ENV_IDS:
        short = env_id.split("/")[1]
        for plant, action in MODES:
            for dist in ("none", "realistic"):
                tasks = "examples" if dist == "none" else "llsf"
                kwargs = {"plant": plant, "action": action, "disturbances": dist, "tasks": tasks}
                if action == "residual":  # corrections as large as the limits: episodes end
                    kwargs["residual_scale"] = 1.0
                out[f"{short}:{plant}:{action}:{dist}"] = (env_id, {**COMMON, **kwargs})
        for profile in ("ramp", "curvature"):
            kwargs = {"profile": profile, "tasks": "llsf", "disturbances": "realistic"}
            out[f"{short}:profile={profile}"] = (env_id, {**COMMON, **kwargs})
    return out


def _seed(name: str) -> int:
    return zlib.crc32(name.encode())


def _flat(prefix: str, value: Any, out: dict[str, Any]) -> None:
    """Numeric leaves of an info dict, keyed by path (strings are kept as they are)."""
    if isinstance(value, dict):
        for k in sorted(value):
            if not k.startswith("_"):
                _flat(f"{prefix}.{k}" if prefix else k, value[k], out)
    else:
        out[prefix] = value


def _stack(rows: list[dict[str, Any]], prefix: str, out: dict[str, np.ndarray]) -> None:
    keys = sorted({k for r in rows for k in r})
    for k in keys:
        out[f"{prefix}{k}"] = np.array([r[k] for r in rows])


def record_single(env_id: str, kwargs: dict[str, Any], seed: int) -> dict[str, np.ndarray]:
    """One single env driven for :data:`STEPS` steps (reset at each episode end)."""
    env = gym.make(env_id, **kwargs)
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    resets, reset_infos, reset_steps = [obs], [], [0]
    _flat("", info, row := {})
    reset_infos.append(row)
    steps: dict[str, list] = {"obs": [], "reward": [], "terminated": [], "truncated": []}
    infos, metrics, ends = [], [], []
    for t in range(STEPS):
        action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        for k, v in zip(steps, (obs, reward, terminated, truncated), strict=True):
            steps[k].append(v)
        info = dict(info)
        if terminated or truncated:
            _flat("", info.pop("episode_metrics"), row := {})
            metrics.append(row)
            ends.append(t)
        _flat("", info, row := {})
        infos.append(row)
        if terminated or truncated:
            obs, info = env.reset()
            resets.append(obs)
            reset_steps.append(t + 1)
            _flat("", info, row := {})
            reset_infos.append(row)
    env.close()
    out = {k: np.array(v) for k, v in steps.items()}
    out["reset_obs"] = np.array(resets)
    out["reset_step"] = np.array(reset_steps)
    out["end_step"] = np.array(ends, dtype=np.int64)
    _stack(infos, "info.", out)
    _stack(reset_infos, "reset_info.", out)
    _stack(metrics, "episode_metrics.", out)
    return out


def record_batch(env_id: str, kwargs: dict[str, Any], seed: int) -> dict[str, np.ndarray]:
    """The native batch env of :data:`BATCH` robots (``seed + i``) driven for STEPS steps."""
    envs = gym.make_vec(env_id, num_envs=BATCH, vectorization_mode="vector_entry_point", **kwargs)
    rng = np.random.default_rng(seed)
    obs, info = envs.reset(seed=seed)
    out_rows: dict[str, list] = {"obs": [], "reward": [], "terminated": [], "truncated": []}
    infos: list[dict[str, Any]] = []
    final_obs, final_rows, final_at = [], [], []
    for t in range(STEPS):
        action = rng.uniform(-1.0, 1.0, envs.action_space.shape).astype(np.float32)
        obs, reward, terminated, truncated, info = envs.step(action)
        for k, v in zip(out_rows, (obs, reward, terminated, truncated), strict=True):
            out_rows[k].append(v)
        info = dict(info)
        final = info.pop("final_info", None)
        fo = info.pop("final_obs", None)
        for key in [k for k in info if k.startswith("_")]:
            info.pop(key)
        _flat("", info, row := {})
        infos.append(row)
        for i in np.flatnonzero(terminated | truncated):
            final_obs.append(fo[i])
            final_at.append((t, i))
            _flat("", final, frow := {})
            final_rows.append({k: np.asarray(v)[i] for k, v in frow.items()})
    envs.close()
    out = {k: np.array(v) for k, v in out_rows.items()}
    out["final_obs"] = np.array(final_obs)
    out["final_at"] = np.array(final_at, dtype=np.int64).reshape(-1, 2)
    _stack(infos, "info.", out)
    _stack(final_rows, "final_info.", out)
    return out


def record(names: Iterable[str] | None = None) -> dict[str, np.ndarray]:
    """The rollouts of the cases ``names`` (all by default), keyed ``case/path/field``."""
    table = cases()
    out: dict[str, np.ndarray] = {}
    for name in table if names is None else names:
        env_id, kwargs = table[name]
        for path, fn in (("single", record_single), ("batch", record_batch)):
            for k, v in fn(env_id, kwargs, _seed(name)).items():
                out[f"{name}/{path}/{k}"] = v
    return out


def record_in_process(
    names: Iterable[str], out: Path, code: Path, env: dict[str, str] | None = None
) -> dict[str, np.ndarray]:
    """:func:`record` run by this script in a fresh process on the package at ``code`` (with
    ``env`` added to the environment), written to ``out`` and read back."""
    done = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), str(out), *names],
        cwd=code,
        env={**os.environ, **(env or {}), "PYTHONPATH": str(code)},
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    with np.load(out) as data:
        return {k: data[k] for k in data.files}


def differences(golden: dict[str, np.ndarray], current: dict[str, np.ndarray]) -> list[str]:
    """Where ``current`` departs from ``golden``: missing or reshaped fields, numbers more than
    :data:`ATOL` apart, changed flags or strings. Fields only ``current`` has are allowed."""
    found = []
    for key, want in golden.items():
        if key not in current:
            found.append(f"{key}: missing")
            continue
        got = current[key]
        if got.shape != want.shape:
            found.append(f"{key}: shape {got.shape}, golden {want.shape}")
        elif want.dtype.kind == "f":
            err = np.abs(got.astype(np.float64) - want.astype(np.float64))
            bad = ~(err <= ATOL) & ~(np.isnan(got) & np.isnan(want))
            if bad.any():
                found.append(f"{key}: max abs difference {np.nanmax(err):.3g} > {ATOL:g}")
        elif not np.array_equal(got, want):
            found.append(f"{key}: differs")
    return found


def main(argv: list[str]) -> None:
    if not argv:
        raise SystemExit("usage: python tests/golden.py OUT.npz [CASE ...]")
    np.savez_compressed(argv[0], **record(argv[1:] or None))


if __name__ == "__main__":
    main(sys.argv[1:])
