"""Evaluate the classical baseline (or trained agents) on the Robotino environments.

Usage::

    python -m baselines.evaluate              # baseline, example tracks, thesis settings
    python -m baselines.evaluate --tracks thesis --disturbances realistic   # tables C.1-C.3
    python -m baselines.evaluate --ablation   # one row per disturbance item alone
    python -m baselines.evaluate --policy baseline --policy runs/x/model.zip --algo ppo

Thesis settings (section 6.2): v_m 0.5 m/s and a_m 0.35 m/s^2 (the built-in tracks' own limits and
the default of planned LLSF tasks), k_p 8 and dt 0.02 s (passed to the env explicitly).

Each finished episode is appended to ``OUT/episodes.jsonl`` at once (flushed and synced), so an
interrupted run keeps what it measured; ``--resume`` skips the episodes recorded with the same
policy and env settings. The summary is written atomically to ``OUT/results.json`` (``--json``),
pictures to ``OUT/*.png``.

Reusable functions (for training and comparison code):

* :func:`run_episodes` drives a policy through episodes and returns one record per episode;
* :func:`summarise` turns records into per-track statistics (the JSON's ``tracks``);
* :func:`load_policy` builds a predictor from ``"baseline"`` or an SB3 ``.zip``.

Episode ``i`` of every track is reset with seed ``seed + i``.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import itertools
import json
import logging
import os
import pickle
import subprocess
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import robotino_gym  # registers the environments
from baselines import report
from baselines.policy import CascadePolicy, robotino_base
from robotino_gym._optional import require
from robotino_gym.envs.config import DISTURBANCE_ITEMS, NONE, PLANTS, REALISTIC
from robotino_gym.field import example_tracks, load_tracks, thesis_tracks, validation_tracks
from robotino_gym.io import atomic_write_json
from robotino_gym.metrics import METRIC_UNITS

log = logging.getLogger("baselines.evaluate")

ENV_NAMES = tuple(i.removeprefix("robotino_gym/") for i in robotino_gym.ENV_IDS)
TRACK_SOURCES = ("examples", "thesis", "validation", "llsf")
#: Settings of the thesis' validation passed to every env (section 6.2); v_m and a_m are the
#: tracks' own (0.5 m/s, 0.35 m/s^2 for the built-in tracks and planned LLSF tasks).
THESIS_SETTINGS: dict[str, float] = {"dt": 0.02, "k_p": 8.0}
#: Episodes per track when ``--episodes`` is not given.
DEFAULT_EPISODES = {"thesis": 10, "llsf": 20, "deterministic": 1, "random": 10}
ALGOS = {"ppo": "PPO", "sac": "SAC", "td3": "TD3"}
VECNORMALIZE_FILE = "vecnormalize.pkl"
#: Training env settings stored beside a shipped model (see :func:`training_env_kwargs`).
TRAINING_SETTINGS_FILE = "env_kwargs.json"
#: EnvConfig fields of a training distribution only: an evaluation in a named disturbance setting
#: leaves them out (``clean_fraction`` would otherwise mix clean episodes into "realistic").
TRAINING_ONLY_FIELDS = ("clean_fraction",)
#: EnvConfig fields that change what an action does or an observation means.
ACTION_MEANING_FIELDS = (
    "action",
    "residual_scale",
    "k_p",
    "time_warp",
    "dt",
    "preview_points",
    "preview_time",
    "preview_distance",
    "max_deviation",
    "history",
)
RECORDS_FILE = "episodes.jsonl"
#: Half-width of the arc-length window of the nearest-point search [m] (as the env's).
SEARCH_WINDOW = 0.3
#: Metrics measured on the robot's own pose estimate (odometry and localisation), the only
#: measurement the thesis had on the robot (6.3: the deviation "cannot be recorded during the run
#: with the available measuring equipment"); equal to the true ones without disturbances.
ESTIMATE_METRICS = (
    "mse_path_est_mm2",
    "max_path_error_est_mm",
    "goal_error_est_mm",
    "mse_tracking_est_mm2",
    "max_tracking_error_est_mm",
)


# ============================================================================ arguments
@dataclass
class Args:
    """Options of ``python -m baselines.evaluate`` (each is a command-line flag)."""

    policy: list[str] = field(default_factory=lambda: ["baseline"])
    """``baseline`` or the path of an SB3 model ``.zip`` (a ``vecnormalize.pkl`` beside it is
    loaded); repeat to compare several policies."""
    algo: str | None = None
    """SB3 algorithm of the ``.zip`` policies (ppo, sac, td3); default: guessed from the path."""
    env: str = "SplineTracking-v1"
    """Environment: SplineTracking-v1 or PathFollowing-v1 (v0: the same tasks with the earlier
    cost reward, for agents trained on it)."""
    tracks: str | None = None
    """``examples``, ``thesis``, ``validation`` (planned tasks from a fixed seed, which select
    the best model in training), ``llsf`` (random planned transport tasks) or a track FILE.json;
    default examples (thesis with --ablation)."""
    episodes: int | None = None
    """Episodes per track; default 10 for thesis, 20 for llsf, otherwise 1 without randomness
    (no disturbances, no start noise) and 10 with."""
    plant: str = "first_order"
    """Plant model: kinematic, first_order (the identified response) or motor."""
    disturbances: str = "none"
    """Disturbance preset: none or realistic."""
    env_kwargs: str = "{}"
    """Further EnvConfig fields as a JSON object, e.g. '{"action": "residual"}'."""
    seed: int = 0
    """Base seed: episode i of every track is reset with seed + i."""
    out: str = "results"
    """Output folder (episodes.jsonl, results.json, PNGs)."""
    json: str | None = None
    """Summary JSON file; default OUT/results.json (OUT/ablation.json with --ablation)."""
    no_plots: bool = False
    """Skip the pictures (and the per-step traces they need)."""
    resume: bool = False
    """Skip episodes already recorded in OUT/episodes.jsonl with the same settings."""
    ablation: bool = False
    """One row per disturbance item switched on alone (realistic value), plus none, all, and
    all but one item."""
    no_progress: bool = False
    """No progress bar or progress lines."""


def parse_args(argv: Sequence[str] | None = None) -> Args:
    """Command line to :class:`Args`; every field is a flag with its docstring as help."""
    parser = argparse.ArgumentParser(
        prog="python -m baselines.evaluate",
        description=(__doc__ or "").split("\nReusable functions")[0].replace("``", ""),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    docs = field_docs(Args)
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        help_text = docs.get(f.name, "").replace("``", "")
        if default is not None and default is not False and "default" not in help_text:
            help_text += f" Default: {default if not isinstance(default, list) else default[0]}."
        if f.type in ("bool", bool):
            parser.add_argument(flag, action="store_true", help=help_text)
        elif f.name == "policy":
            parser.add_argument(flag, action="append", default=None, help=help_text)
        elif f.name in ("episodes", "seed"):
            parser.add_argument(flag, type=int, default=default, help=help_text)
        else:
            kwargs: dict[str, Any] = {}
            if f.name == "env":
                kwargs["choices"] = ENV_NAMES
            elif f.name == "plant":
                kwargs["choices"] = tuple(PLANTS)
            elif f.name == "disturbances":
                kwargs["choices"] = ("none", "realistic")
            elif f.name == "algo":
                kwargs["choices"] = tuple(ALGOS)
            parser.add_argument(flag, default=default, help=help_text, **kwargs)
    ns = parser.parse_args(argv)
    values = vars(ns)
    if values["policy"] is None:
        values["policy"] = ["baseline"]
    args = Args(**values)
    if args.episodes is not None and args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    return args


def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings (the string literal after each field) of a dataclass."""
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, nxt in itertools.pairwise(body):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


# ============================================================================ policies
class NormalizedPolicy:
    """An SB3 model behind VecNormalize observation statistics (frozen, evaluation mode)."""

    def __init__(self, model: Any, vecnormalize: Any) -> None:
        self.model = model
        self.vecnormalize = vecnormalize
        vecnormalize.training = False
        vecnormalize.norm_reward = False

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        obs = self.vecnormalize.normalize_obs(np.asarray(observation, dtype=np.float32))
        return self.model.predict(
            obs, state=state, episode_start=episode_start, deterministic=deterministic
        )


def policy_label(spec: str) -> str:
    """Short name of a policy spec: ``baseline`` or the model file's stem (with its folder)."""
    if spec == "baseline":
        return "baseline"
    p = Path(spec)
    return f"{p.parent.name}/{p.stem}" if p.parent.name else p.stem


def _guess_algo(path: Path) -> str:
    parts = [s.lower() for s in (*path.parent.parts[-2:], path.stem)]
    found = {a for a in ALGOS for part in parts if a in part.replace("-", "_").split("_")}
    if len(found) != 1:
        raise ValueError(
            f"algo: cannot tell the SB3 algorithm of {str(path)!r} from its path; pass "
            f"--algo (one of {list(ALGOS)})"
        )
    return found.pop()


def load_policy(spec: str, env: Any, algo: str | None = None) -> Any:
    """A predictor (``predict(obs, state, episode_start, deterministic)``) for ``env``.

    Parameters
    ----------
    spec:
        ``"baseline"`` (:meth:`CascadePolicy.for_env`) or the path of an SB3 model ``.zip``. A
        ``vecnormalize.pkl`` in the same folder is applied to the observations.
    env:
        The environment the policy will act in (its spaces are checked against the model's).
    algo:
        ``"ppo"``, ``"sac"`` or ``"td3"``; default: guessed from the path (run folders are
        named ``{env}__{algo}__{seed}__{time}``).
    """
    if spec == "baseline":
        return CascadePolicy.for_env(env)
    path = Path(spec)
    if not path.is_file():
        raise ValueError(f"policy must be 'baseline' or an existing SB3 .zip file, got {spec!r}")
    algo = _guess_algo(path) if algo is None else algo.lower()
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {list(ALGOS)}, got {algo!r}")
    check_training_settings(spec, env, training_env_kwargs(path))
    sb3 = require("stable_baselines3")
    model = getattr(sb3, ALGOS[algo]).load(str(path), device="cpu")
    expected = env.observation_space.shape
    if model.observation_space.shape != expected:
        raise ValueError(
            f"policy {spec!r} expects observations of shape {model.observation_space.shape}, "
            f"the env gives {expected}; evaluate it with the env settings it was trained on"
        )
    stats = path.with_name(VECNORMALIZE_FILE)
    if stats.is_file():
        with stats.open("rb") as f:
            return NormalizedPolicy(model, pickle.load(f))
    return model


def training_env_kwargs(model_path: Path) -> dict[str, Any] | None:
    """The env settings a model was trained with: ``env_kwargs.json`` beside it (written by
    ``train.train`` with every saved model), or ``None`` when there is none."""
    beside = model_path.with_name(TRAINING_SETTINGS_FILE)
    return dict(json.loads(beside.read_text())) if beside.is_file() else None


def check_training_settings(spec: str, env: Any, trained: Mapping[str, Any] | None) -> None:
    """Refuse to run a model in an env whose actions or observations mean something else.

    The settings in :data:`ACTION_MEANING_FIELDS` change what an action does (or what an
    observation component is) without changing the spaces' shapes, so a mismatch would not
    otherwise be caught; fields the model's record does not name take the ``EnvConfig`` default.
    """
    config = getattr(env.unwrapped, "config", None)
    if trained is None or config is None:
        return
    defaults = type(config)()
    wrong = {
        name: (trained.get(name, getattr(defaults, name)), getattr(config, name))
        for name in ACTION_MEANING_FIELDS
        if trained.get(name, getattr(defaults, name)) != getattr(config, name)
    }
    if wrong:
        detail = ", ".join(f"{k}={t!r} (env: {e!r})" for k, (t, e) in wrong.items())
        fix = json.dumps({k: t for k, (t, _) in wrong.items()})
        raise ValueError(
            f"policy {spec!r} was trained with {detail}; evaluate it in the same setting, "
            f"e.g. --env-kwargs '{fix}'"
        )


def _predictor(policy: Any, env: Any, algo: str | None) -> Any:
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


# ============================================================================ episodes
def env_id_of(name: str) -> str:
    """Full registered id: ``SplineTracking-v1`` -> ``robotino_gym/SplineTracking-v1``."""
    full = name if name.startswith("robotino_gym/") else f"robotino_gym/{name}"
    if full not in robotino_gym.ENV_IDS:
        raise ValueError(f"env must be one of {list(ENV_NAMES)}, got {name!r}")
    return full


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
        Progress bar over episodes on stderr (tqdm if installed, else log lines).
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
    env_id = env_id_of(env_id)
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
        predictor = _predictor(policy, env, algo)
        todo = [j for j in jobs if (_track_label(j[0]), j[1], j[2]) not in done]
        bar = _Progress(len(todo), enabled=progress, what=f"{label} on {env_id.split('/')[-1]}")
        if len(todo) < len(jobs):
            log.info("resume: %d of %d episodes already recorded", len(jobs) - len(todo), len(jobs))
        records = []
        for track, i, ep_seed in jobs:
            name = _track_label(track)
            if (name, i, ep_seed) in done:
                records.append(done[(name, i, ep_seed)])
                continue
            record = _run_one(env, predictor, track, ep_seed, record_path)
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


def _track_label(track: str | int | None) -> str:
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
    """Path, tracking and goal deviation of the pose *estimate* (:data:`ESTIMATE_METRICS`).

    Measured like the env's true metrics: distance to the nearest point of the reference path,
    searched within :data:`SEARCH_WINDOW` of the true pose's arc length, over the steps after
    reset; the goal deviation at the episode's end. The tracking error of the estimate is its
    distance to the time-indexed reference point: the thesis' "Bahnfehler", found "by comparing
    the current with the desired pose" (section 4.2.2) with the robot's own odometry, the only
    pose it had during a run (section 6.3). ``None`` without the episode's path.
    """
    if geometry is None:
        return dict.fromkeys(ESTIMATE_METRICS)
    a = np.asarray(samples)[1:]
    path = geometry[1]
    d, _ = path.deviation(a[:, 4:6], a[:, 9], SEARCH_WINDOW)
    goal = np.asarray(path.position(path.length), dtype=float)
    e = np.hypot(a[:, 4] - a[:, 6], a[:, 5] - a[:, 7])
    return {
        "mse_path_est_mm2": float(np.mean(np.square(d)) * 1e6),
        "max_path_error_est_mm": float(np.max(d) * 1e3),
        "goal_error_est_mm": float(np.hypot(*(a[-1, 4:6] - goal)) * 1e3),
        "mse_tracking_est_mm2": float(np.mean(np.square(e)) * 1e6),
        "max_tracking_error_est_mm": float(np.max(e) * 1e3),
    }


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


class _Progress:
    """tqdm over episodes if it is installed, else one log line per episode on stderr."""

    def __init__(self, total: int, enabled: bool, what: str) -> None:
        self.total, self.count, self.what = total, 0, what
        self.enabled = enabled and total > 0
        self.bar = None
        if self.enabled:
            try:
                from tqdm import tqdm
            except ImportError:
                tqdm = None
            if tqdm is not None:
                self.bar = tqdm(total=total, desc=what, unit="ep", file=sys.stderr, leave=False)

    def update(self, record: Mapping[str, Any]) -> None:
        self.count += 1
        if not self.enabled:
            return
        text = f"{record['track']} #{record['episode']}: max {record['max_path_error_mm']:.1f} mm"
        if self.bar is not None:
            self.bar.set_postfix_str(text)
            self.bar.update(1)
        else:
            print(f"[{self.count}/{self.total}] {self.what}: {text}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# ============================================================================ files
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


def write_json_atomic(path: str | os.PathLike[str], data: Any) -> Path:
    """Write the summary JSON atomically (:func:`robotino_gym.io.atomic_write_json`)."""
    return atomic_write_json(path, data)


# ============================================================================ statistics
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


# ============================================================================ main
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


def _episodes(args: Args, source: str, extra: Mapping[str, Any]) -> int:
    if args.episodes is not None:
        return args.episodes
    if source in ("thesis", "llsf"):
        return DEFAULT_EPISODES[source]
    random = args.disturbances != "none" or float(extra.get("start_noise", 0.0)) > 0
    return DEFAULT_EPISODES["random" if random else "deterministic"]


def ablation_settings() -> list[tuple[str, dict[str, Any]]]:
    """``(name, env overrides)`` of the ablation rows.

    ``none``; each disturbance item switched on alone at its realistic value; ``realistic
    (all)``; and each item switched off from the realistic preset (``all but <item>``), since
    the items interact (odometry drift, for one, is bounded only by the localisation fixes).
    """
    rows: list[tuple[str, dict[str, Any]]] = [("none", {"disturbances": "none"})]
    for item in DISTURBANCE_ITEMS:
        value = getattr(REALISTIC, item)
        value = list(value) if isinstance(value, tuple) else value
        rows.append((f"{item}={json.dumps(value)}", {"disturbances": "none", item: value}))
    rows.append(("realistic (all)", {"disturbances": "realistic"}))
    for item in DISTURBANCE_ITEMS:
        off = getattr(NONE, item)
        rows.append(
            (f"all but {item}", {"disturbances": "realistic", item: False if off is None else off})
        )
    return rows


def _git_commit() -> str | None:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).resolve().parent,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def _plot_all(
    runs: Mapping[str, Sequence[Mapping[str, Any]]],
    summaries: Mapping[str, Mapping[str, Any]],
    out: Path,
) -> list[Path]:
    written = []
    names = list(dict.fromkeys(r["track"] for rs in runs.values() for r in rs))
    for name in names:
        per_policy = {label: [r for r in rs if r["track"] == name] for label, rs in runs.items()}
        safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in name)
        png = report.plot_track(name, per_policy, out / f"track_{safe}.png")
        if png is not None:
            written.append(png)
    if len(summaries) > 1:
        written.append(report.plot_comparison(summaries, out / "comparison.png"))
    return written


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the evaluation of the command line ``argv``; returns what it wrote as JSON."""
    args = parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    begin = time.perf_counter()
    env_id = env_id_of(args.env)
    tracks_spec = args.tracks or ("thesis" if args.ablation else "examples")
    tasks, names = track_source(tracks_spec)
    try:
        extra = json.loads(args.env_kwargs)
    except json.JSONDecodeError as exc:
        raise SystemExit(f"--env-kwargs is not valid JSON: {exc}") from None
    if not isinstance(extra, dict):
        raise SystemExit(f"--env-kwargs must be a JSON object, got {args.env_kwargs!r}")
    base_kwargs = {
        **THESIS_SETTINGS,
        "plant": args.plant,
        "disturbances": args.disturbances,
        "tasks": tasks,
        **extra,
    }
    episodes = _episodes(args, tracks_spec, extra)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    records_path = out / RECORDS_FILE
    labels = _unique_labels(args.policy)
    common = {
        "env": env_id,
        "tracks_source": tracks_spec,
        "plant": base_kwargs["plant"],
        "seed": args.seed,
        "episodes_per_track": episodes,
        "git_commit": _git_commit(),
        "args": dataclasses.asdict(args),
    }
    run = dict(
        env_id=env_id,
        tracks=names,
        episodes=episodes,
        seed=args.seed,
        records_path=records_path,
        progress=not args.no_progress,
        algo=args.algo,
        resume=args.resume,
    )

    if args.ablation:
        result = _ablation(args, labels, base_kwargs, run, common, out)
    else:
        runs: dict[str, list[dict[str, Any]]] = {}
        summaries: dict[str, dict[str, Any]] = {}
        for spec, label in zip(args.policy, labels, strict=True):
            t0 = time.perf_counter()
            records = run_episodes(
                spec, env_kwargs=base_kwargs, label=label, record_path=not args.no_plots, **run
            )
            runs[label] = records
            summaries[label] = {
                "policy": label,
                "policy_spec": spec,
                "disturbances": base_kwargs["disturbances"],
                **common,
                "env_kwargs": base_kwargs,
                **summarise(records),
                "overall": overall(records),
                "elapsed_s": round(time.perf_counter() - t0, 2),
            }
            print(report.format_summary(summaries[label], _title(summaries[label])))
            print()
            if tracks_spec == "thesis":
                print(report.format_thesis_tables(records, names))
                print()
        result = (
            summaries[labels[0]] if len(labels) == 1 else {"policies": list(summaries.values())}
        )
        if not args.no_plots:
            for png in _plot_all(runs, summaries, out):
                log.info("wrote %s", png)
    result["elapsed_s"] = round(time.perf_counter() - begin, 2)
    target = (
        Path(args.json)
        if args.json
        else out / ("ablation.json" if args.ablation else "results.json")
    )
    write_json_atomic(target, result)
    log.info("wrote %s and %s (%.1f s)", target, records_path, result["elapsed_s"])
    return result


def _ablation(
    args: Args,
    labels: Sequence[str],
    base_kwargs: Mapping[str, Any],
    run: Mapping[str, Any],
    common: Mapping[str, Any],
    out: Path,
) -> dict[str, Any]:
    rows = []
    for spec, label in zip(args.policy, labels, strict=True):
        for setting, overrides in ablation_settings():
            kwargs = {
                **{k: v for k, v in base_kwargs.items() if k not in DISTURBANCE_ITEMS},
                **overrides,
            }
            t0 = time.perf_counter()
            records = run_episodes(spec, env_kwargs=kwargs, label=label, **run)
            summary = summarise(records)
            row = {
                "policy": label,
                "setting": setting,
                "env_kwargs": kwargs,
                "overall": overall(records),
                "tracks": summary["tracks"],
                "elapsed_s": round(time.perf_counter() - t0, 2),
            }
            rows.append(row)
        print(f"Ablation, {label} on {common['env'].split('/')[-1]}, plant {common['plant']}, "
              f"tracks {common['tracks_source']}, {run['episodes']} runs per track")  # fmt: skip
        print(report.format_ablation([r for r in rows if r["policy"] == label]))
        print()
    if not args.no_plots:
        log.info("wrote %s", report.plot_ablation(rows, out / "ablation.png"))
    return {"ablation": rows, **common}


def _unique_labels(specs: Sequence[str]) -> list[str]:
    labels: list[str] = []
    for spec in specs:
        label, n = policy_label(spec), 2
        while label in labels:
            label, n = f"{policy_label(spec)}#{n}", n + 1
        labels.append(label)
    return labels


def _title(summary: Mapping[str, Any]) -> str:
    kw = summary["env_kwargs"]
    return (
        f"{summary['policy']} on {summary['env'].split('/')[-1]}: "
        f"tracks {summary['tracks_source']}, "
        f"plant {kw['plant']}, disturbances {kw['disturbances']}, dt {kw['dt']} s, "
        f"k_p {kw['k_p']}, {summary['episodes_per_track']} run(s) per track, "
        f"{summary['elapsed_s']:.1f} s"
    )


if __name__ == "__main__":
    try:
        main()
    except ValueError as exc:  # bad settings: the message, not a traceback
        raise SystemExit(f"error: {exc}") from None
