"""Rollouts: drive a policy through episodes, record them, and summarise the records.

The engine of ``baselines.evaluate``, ``train.train``'s evaluations, ``train.compare`` and
``train.card`` (as SB3 keeps ``evaluate_policy`` in ``common/evaluation.py``):

* :func:`run_episodes` drives a policy through episodes and returns one record per episode;
* :func:`summarise` turns records into per-track statistics, :func:`overall` pools them;
* :func:`append_record` and :func:`read_records` keep records in a JSON-lines file that an
  interruption cannot corrupt;
* :func:`track_source` names the tracks of a ``--tracks`` value.

Episode ``i`` of every track is reset with seed ``seed + i``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from baselines.policy import robotino_base
from baselines.saved_model import load_policy
from robotino_gym.field import example_tracks, load_tracks, thesis_tracks, validation_tracks
from robotino_gym.metrics import ESTIMATE_METRICS, METRIC_UNITS, estimate_metrics
from robotino_gym.scripting import canonical_env_id, short_env_id

log = logging.getLogger("baselines.rollout")

#: ``--tracks`` values besides a track file.
TRACK_SOURCES = ("examples", "thesis", "validation", "llsf")


def predictor(policy: Any, env: Any, algo: str | None = None) -> Any:
    """A predictor for ``env`` from ``policy``: a spec string (:func:`load_policy`), an object
    with ``predict`` (as it is) or a callable ``env -> predictor``."""
    if isinstance(policy, str):
        return load_policy(policy, env, algo)
    if hasattr(policy, "predict"):
        return policy
    if callable(policy):
        return policy(env)
    raise ValueError(
        "policy must be 'baseline', a model path, an object with predict() or a callable "
        f"env -> predictor; got {type(policy).__name__}"
    )


def run_key(label: str, env_id: str, env_kwargs: Mapping[str, Any]) -> str:
    """Identifier of a policy + env settings; records with the same key are comparable."""
    text = json.dumps(
        {"policy": label, "env": env_id, "env_kwargs": env_kwargs}, sort_keys=True, default=str
    )
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def run_episodes(
    policy: Any,
    env_id: str,
    env_kwargs: Mapping[str, Any],
    tracks: Sequence[str | int | None] | None,
    episodes: int,
    seed: int,
    records_path: str | os.PathLike[str] | None = None,
    progress: bool = True,
    *,
    label: str | None = None,
    algo: str | None = None,
    record_path: bool = False,
    resume: bool = False,
) -> list[dict[str, Any]]:
    """Drive ``policy`` through ``episodes`` episodes of each track and record the results.

    Parameters
    ----------
    policy:
        ``"baseline"``, an SB3 model path (see :func:`load_policy`), an object with SB3's
        ``predict``, or a callable ``env -> predictor``.
    env_id:
        ``"SplineTracking-v1"``, ``"PathFollowing-v1"``, their v0 (or the full registered id).
    env_kwargs:
        EnvConfig fields for ``gym.make`` (JSON-serialisable, they go into the records' key).
    tracks:
        Track names or indices of the env's track source; ``None`` (or ``[None]``) for random
        tasks (``tasks="llsf"``), recorded under the track name ``"llsf"``.
    episodes:
        Episodes per track; episode ``i`` is reset with seed ``seed + i``.
    records_path:
        JSON-lines file; every finished episode is appended at once (flushed and synced).
    progress:
        Progress on stderr: a tqdm bar over episodes on a terminal, else one line per track
        (:class:`Progress`).
    label:
        Policy name in the records; default the spec string or the object's class name.
    algo:
        SB3 algorithm for a model path.
    record_path:
        Also record the per-step trace: ``time``, true ``driven_path`` poses (``info["pose"]``),
        ``reference_path`` poses, ``path_deviation_mm`` and the ``field`` (for the pictures).
    resume:
        Skip episodes already in ``records_path`` with the same key (policy, env, settings),
        track, episode and seed; their stored records are returned in their place.

    Returns
    -------
    One record per episode, in order (track, episode): ``policy``, ``key``, ``env``, ``track``,
    ``task``, ``episode``, ``seed``, every metric of ``info["episode_metrics"]`` (success and
    collision as booleans), the pose-estimate metrics of :data:`ESTIMATE_METRICS`, ``steps``,
    ``wall_time_s`` and, if requested, ``trace``.
    """
    if not (isinstance(episodes, int) and episodes >= 1):
        raise ValueError(f"episodes must be an int >= 1, got {episodes!r}")
    env_id = canonical_env_id(env_id)
    env_kwargs = dict(env_kwargs)
    label = label or (policy if isinstance(policy, str) else type(policy).__name__)
    key = run_key(str(label), env_id, env_kwargs)
    track_list = [None] if not tracks else list(tracks)
    jobs = [(t, i, seed + i) for t in track_list for i in range(episodes)]

    done: dict[tuple[str, int, int], dict[str, Any]] = {}
    if resume and records_path is not None:
        for r in read_records(records_path):
            if r.get("key") == key:
                done[(r["track"], r["episode"], r["seed"])] = r

    env = gym.make(env_id, **env_kwargs)
    try:
        predict = predictor(policy, env, algo)
        todo = [j for j in jobs if (track_label(j[0]), j[1], j[2]) not in done]
        bar = Progress(
            [(track_label(t), sum(1 for j in todo if j[0] == t)) for t in track_list],
            enabled=progress,
            what=f"{label} on {short_env_id(env_id)}",
        )
        if len(todo) < len(jobs):
            log.info("resume: %d of %d episodes already recorded", len(jobs) - len(todo), len(jobs))
        records = []
        for track, i, ep_seed in jobs:
            name = track_label(track)
            if (name, i, ep_seed) in done:
                records.append(done[(name, i, ep_seed)])
                continue
            record = _run_one(env, predict, track, ep_seed, record_path)
            record = {"policy": str(label), "key": key, "env": env_id, "track": name,
                      "episode": i, "seed": ep_seed, **record}  # fmt: skip
            if records_path is not None:
                append_record(records_path, record)
            records.append(record)
            bar.update(record)
        bar.close()
    finally:
        env.close()
    return records


def track_label(track: str | int | None) -> str:
    """The name of a track in the records (``"llsf"`` for random planned tasks)."""
    return "llsf" if track is None else str(track)


def _run_one(
    env: Any, predictor: Any, track: str | int | None, seed: int, record_path: bool
) -> dict[str, Any]:
    start = time.perf_counter()
    options = None if track is None else {"track": track}
    obs, info = env.reset(seed=seed, options=options)
    samples = [_sample(info)]
    state, first = None, True
    steps, episode_return = 0, 0.0
    while True:
        action, state = predictor.predict(
            obs, state=state, episode_start=np.array([first]), deterministic=True
        )
        first = False
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        episode_return += float(reward)
        samples.append(_sample(info))
        if terminated or truncated:
            break
    metrics = dict(info["episode_metrics"])
    record: dict[str, Any] = {"task": info["task"]}
    for k, v in metrics.items():
        record[k] = bool(v) if k in ("success", "collision") else float(v)
    record["success"] = bool(info["is_success"])
    geometry = _episode_geometry(env, info["task"])
    record.update(_estimate_metrics(geometry, samples))
    record["reward"] = episode_return  # the env's return (weighted reward terms)
    record["steps"] = steps
    record["wall_time_s"] = round(time.perf_counter() - start, 4)
    if record_path:
        record["trace"] = _trace(geometry, env, samples)
    return record


def _sample(info: Mapping[str, Any]) -> tuple[float, ...]:
    """One step of the trace: t, true pose, estimated x y, reference pose, arc length, deviation."""
    return (
        float(info["time"]),
        *map(float, info["pose"]),
        *map(float, info["pose_estimate"][:2]),
        *map(float, info["pose_reference"]),
        float(info["arc_length"]),
        float(info["path_deviation"]),
    )


def _estimate_metrics(
    geometry: tuple[Any, Any] | None, samples: Sequence[tuple[float, ...]]
) -> dict[str, float | None]:
    """:func:`robotino_gym.metrics.estimate_metrics` of a trace (``None`` without a path)."""
    if geometry is None:
        return dict.fromkeys(ESTIMATE_METRICS)
    a = np.asarray(samples)[1:]  # the steps after the reset
    return dict(estimate_metrics(geometry[1], a[:, 4:6], a[:, 6:8], a[:, 9]))


def _trace(
    geometry: tuple[Any, Any] | None, env: Any, samples: Sequence[tuple[float, ...]]
) -> dict[str, Any]:
    a = np.asarray(samples)
    field_ = geometry[0] if geometry is not None else robotino_base(env).tasks.field
    return {
        "time": np.round(a[:, 0], 4).tolist(),
        "driven_path": np.round(a[:, 1:4], 6).tolist(),
        "reference_path": np.round(a[:, 6:9], 6).tolist(),
        "path_deviation_mm": np.round(a[:, 10] * 1e3, 4).tolist(),
        "field": {"side": float(field_.side), "facings_deg": list(field_.facings_deg)},
    }


def _episode_geometry(env: Any, task: str) -> tuple[Any, Any] | None:
    """``(field, path)`` of the env's current episode (``env.unwrapped.episode``)."""
    episode = getattr(robotino_base(env), "episode", None)
    if episode is None:
        return None
    return episode.field, episode.path


class Progress:
    """Progress over the episodes of several tracks, on stderr.

    On a terminal (and with tqdm installed) a bar over the episodes; elsewhere (a log file, a
    pipe) one line per track when its last episode is done, so that no ``\\r`` frames end up
    in logs.
    """

    def __init__(self, tracks: Sequence[tuple[str, int]], enabled: bool, what: str) -> None:
        self.left = {name: n for name, n in tracks if n > 0}
        self.total = sum(self.left.values())
        self.what = what
        self.enabled = enabled and self.total > 0
        self.tracks_done = 0
        self.worst: dict[str, float] = {}
        self.start = time.perf_counter()
        self.bar: Any = None
        if self.enabled and sys.stderr.isatty():
            try:
                from tqdm import tqdm
            except ImportError:
                tqdm = None
            if tqdm is not None:
                self.bar = tqdm(
                    total=self.total, desc=what, unit="ep", file=sys.stderr, leave=False
                )

    def update(self, record: Mapping[str, Any]) -> None:
        if not self.enabled:
            return
        track = str(record["track"])
        worst = max(self.worst.get(track, 0.0), float(record["max_path_error_mm"]))
        self.worst[track] = worst
        if self.bar is not None:
            self.bar.set_postfix_str(f"{track} #{record['episode']}: max {worst:.1f} mm")
            self.bar.update(1)
            return
        self.left[track] = self.left.get(track, 1) - 1
        if self.left[track] == 0:
            self.tracks_done += 1
            print(
                f"[{self.tracks_done}/{len(self.left)} tracks] {self.what}: {track} done, max "
                f"path deviation {worst:.1f} mm ({time.perf_counter() - self.start:.1f} s)",
                file=sys.stderr,
                flush=True,
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def append_record(path: str | os.PathLike[str], record: Mapping[str, Any]) -> None:
    """Append one JSON line, flushed and synced (survives an interruption right after).

    A torn last line (a run killed mid-write) is closed with a newline first, so that it stays
    one unreadable line and does not swallow the new record.
    """
    line = json.dumps(record, separators=(",", ":"), allow_nan=False) + "\n"
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+b") as f:
        if f.seek(0, os.SEEK_END) > 0:
            f.seek(-1, os.SEEK_END)
            if f.read(1) != b"\n":
                line = "\n" + line
        f.write(line.encode("utf-8"))
        f.flush()
        os.fsync(f.fileno())


def read_records(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The records of a JSON-lines file (missing file: none; a torn last line is skipped)."""
    p = Path(path)
    if not p.is_file():
        return []
    records = []
    for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            log.warning("%s:%d is not a complete JSON line; skipped", p, n)
    return records


#: Metrics summarised per track (means, std; max_path_error_mm: maximum).
SUMMARY_METRICS = tuple(k for k in METRIC_UNITS if k not in ("success", "collision"))


def summarise(records: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Per-track statistics of episode records (of one policy and setting).

    Returns ``{"episodes", "success_rate", "tracks": [...]}``; per track: ``name``,
    ``episodes``, ``success_rate``, ``collision_rate``, for every metric of
    :data:`robotino_gym.metrics.METRIC_UNITS` and :data:`ESTIMATE_METRICS` the mean over the
    episodes (``max_path_error_mm``: the maximum; its mean is ``max_path_error_mm_mean``) and
    the standard deviation ``<metric>_std``, and the ``seeds``. Tracks keep their first-seen
    order.
    """
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for r in records:
        groups.setdefault(r["track"], []).append(r)
    tracks = []
    for name, rs in groups.items():
        row: dict[str, Any] = {
            "name": name,
            "episodes": len(rs),
            "success_rate": float(np.mean([bool(r["success"]) for r in rs])),
            "collision_rate": float(np.mean([bool(r.get("collision", False)) for r in rs])),
        }
        for key in (*SUMMARY_METRICS, *ESTIMATE_METRICS):
            values = [float(r[key]) for r in rs if r.get(key) is not None]
            if not values:
                row[key] = row[f"{key}_std"] = None
                continue
            row[key] = float(np.max(values) if key.startswith("max_") else np.mean(values))
            row[f"{key}_std"] = float(np.std(values))
            if key.startswith("max_"):
                row[f"{key}_mean"] = float(np.mean(values))
        row["seeds"] = sorted({int(r["seed"]) for r in rs})
        tracks.append(row)
    n = sum(t["episodes"] for t in tracks)
    success = sum(t["success_rate"] * t["episodes"] for t in tracks)
    return {"episodes": n, "success_rate": success / n if n else 0.0, "tracks": tracks}


def overall(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """All episodes of ``records`` pooled as one track (``name = "all"``)."""
    pooled = summarise([{**r, "track": "all"} for r in records])
    return pooled["tracks"][0] if pooled["tracks"] else {"name": "all", "episodes": 0}


def track_source(spec: str) -> tuple[Any, list[str | None]]:
    """``tasks`` for the env and the track names of a ``--tracks`` value."""
    if spec == "examples":
        return "examples", [t.name for t in example_tracks()]
    if spec == "thesis":
        return "thesis", [t.name for t in thesis_tracks()]
    if spec == "validation":
        return "validation", [t.name for t in validation_tracks()]
    if spec == "llsf":
        return "llsf", [None]
    path = Path(spec)
    if not path.is_file():
        raise ValueError(
            f"tracks must be one of {list(TRACK_SOURCES)} or an existing track file, got {spec!r}"
        )
    return str(path.resolve()), [t.name for t in load_tracks(path)]


#: Episodes per track of :func:`default_episodes`.
DEFAULT_EPISODES = {"thesis": 10, "llsf": 20, "deterministic": 1, "random": 10}


def default_episodes(tracks: str, env_kwargs: Mapping[str, Any]) -> int:
    """Episodes per track when none are given: 10 on the thesis tracks, 20 on random LLSF
    tasks, otherwise 1 without randomness (no disturbances, no start noise) and 10 with."""
    if tracks in ("thesis", "llsf"):
        return DEFAULT_EPISODES[tracks]
    random = env_kwargs.get("disturbances", "none") != "none" or (
        float(env_kwargs.get("start_noise", 0.0)) > 0
    )
    return DEFAULT_EPISODES["random" if random else "deterministic"]
