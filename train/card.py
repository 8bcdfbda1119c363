r"""Agent cards: what a shipped agent is, how it was trained, and the figures it claims.

    python -m train.card --folder runs/pf_residual/PathFollowing-v0__ppo__0__1734100000 \
        --model final --ship ppo_residual_pathfollowing
    python -m train.card --folder train/pretrained/ppo_residual_pathfollowing

A card is ``card.json`` beside the agent's ``model.zip`` (format: ``train/pretrained/README.md``):
the env id, algorithm, training seed, budget, wall time, training command and git commit, the
agent's files (SHA-256) and its *claims*. A claim is one ``python -m baselines.evaluate`` command
line with ``--policy`` the agent's ``model.zip`` and figures of its ``results.json`` (the keys of
``overall``: all episodes of the command pooled), each with the measured value and a bound
(``at_least`` for the success rate, ``at_most`` for the errors and times), and a small sample of
the same command (the first episodes of its first track) with its own values and bounds, which
``tests/test_pretrained.py`` re-measures in the default suite.

Given a run folder of ``train.train`` (``config.yml``, ``meta.json``, ``train_stats.json``), the
training record is read from it; given an agent folder without a run record, from its existing
card and the options. ``--ship NAME`` first copies the run's ``best/`` (or ``final/``) model with
its ``vecnormalize.pkl`` and ``env_kwargs.json`` to ``train/pretrained/NAME/`` and writes the
run's env id beside it (``env_id.json``). A card never changes the env id its model records
(beside it, in the card it replaces or in its run's ``config.yml``): an ``--env`` that
contradicts it is refused. The claims are
measured in-process with :func:`baselines.rollout.run_episodes` and
:func:`baselines.rollout.overall`, exactly as the command would; the card is written atomically.
By default every agent claims success (at least :data:`DEFAULT_MIN_SUCCESS`) and its errors on
the example and thesis tracks with the disturbance presets ``none`` and ``realistic``, and on
held-out random LLSF tasks (``--llsf-episodes`` episodes from ``--llsf-seed``) with both.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import logging
import math
import os
import shlex
import shutil
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from baselines import evaluate
from baselines.rollout import (
    SUMMARY_METRICS,
    TRACK_SOURCES,
    default_episodes,
    overall,
    run_episodes,
    track_label,
    track_source,
)
from baselines.saved_model import (
    AGENT_FILES,
    ALGOS,
    CARD_FILE,
    MODEL_FILE,
    TRAINING_ONLY_FIELDS,
    TRAINING_SETTINGS_FILE,
    VECNORMALIZE_FILE,
    read_card,
    trained_env_id,
    training_env_kwargs,
    write_env_id,
)
from robotino_gym.envs.config import DISTURBANCE_ITEMS
from robotino_gym.io import atomic_write_json
from robotino_gym.metrics import ESTIMATE_METRICS
from robotino_gym.scripting import (
    build_parser,
    canonical_env_id,
    git_info,
    parse_dataclass,
    script_description,
    short_env_id,
    usage_errors,
)
from train.run_folder import CONFIG_FILE, META_FILE, STATS_FILE

log = logging.getLogger("train.card")

REPO_ROOT = Path(__file__).resolve().parents[1]
PRETRAINED_DIR = REPO_ROOT / "train" / "pretrained"
CARD_FORMAT = 1
#: The command every claim runs (its arguments follow).
EVALUATE_PREFIX = ("python", "-m", "baselines.evaluate")
TRAIN_PREFIX = ("python", "-m", "train.train")
#: Fields every card holds (``git_commit``, ``git_dirty``, ``model_timesteps``, ``run`` and
#: ``notes`` may be ``None``).
CARD_FIELDS = (
    "card_format",
    "name",
    "env_id",
    "algo",
    "seed",
    "timesteps",
    "model",
    "model_timesteps",
    "train_minutes",
    "command",
    "git_commit",
    "git_dirty",
    "run",
    "notes",
    "env_kwargs",
    "files",
    "claims",
    "failing_claims",
)
#: Metrics claimed by default (keys of ``results.json``'s ``overall``).
DEFAULT_METRICS = (
    "success_rate",
    "rms_path_error_mm",
    "max_path_error_mm",
    "rms_tracking_error_mm",
    "transport_time_s",
)
#: Metrics where higher is better (bounded by ``at_least``); all others by ``at_most``.
HIGHER_IS_BETTER = ("success_rate",)
#: The success rate every claim must reach (a requirement, not derived from the measurement).
DEFAULT_MIN_SUCCESS = 0.98
#: ``at_most = value * (1 + relative) + absolute`` per metric, rounded up to 0.01.
DEFAULT_TOLERANCES: dict[str, tuple[float, float]] = {
    "rms_path_error_mm": (0.2, 0.1),
    "max_path_error_mm": (0.2, 0.5),
    "max_path_error_mm_mean": (0.2, 0.5),
    "goal_error_mm": (0.5, 0.5),
    "rms_tracking_error_mm": (0.2, 0.1),
    "max_tracking_error_mm": (0.2, 0.5),
    "mse_path_mm2": (0.5, 0.1),
    "rms_heading_error_deg": (0.2, 0.05),
    "transport_time_s": (0.05, 0.1),
    "collision_rate": (0.0, 0.0),
}
#: Tolerance of a metric :data:`DEFAULT_TOLERANCES` does not list.
FALLBACK_TOLERANCE = (0.2, 0.1)
DEFAULT_TRACKS = ("examples", "thesis", "llsf")
DEFAULT_DISTURBANCES = ("none", "realistic")
#: Episodes per track of the examples and thesis claims without randomness (no disturbances,
#: no start noise: every episode is the same) and with.
DETERMINISTIC_EPISODES = 1
RANDOM_EPISODES = 10
#: First seed of the held-out random LLSF tasks (training envs are seeded from 0 up).
DEFAULT_LLSF_SEED = 100_000
DEFAULT_LLSF_EPISODES = 20


def claimable_metrics() -> tuple[str, ...]:
    """Names a claim may bound: the numeric figures of ``results.json``'s ``overall``."""
    names = ("success_rate", "collision_rate", *SUMMARY_METRICS)
    names += tuple(ESTIMATE_METRICS)
    names += tuple(f"{k}_mean" for k in names if k.startswith("max_"))
    return names


# ============================================================================ arguments
@dataclass
class Args:
    """Command-line arguments of ``python -m train.card`` (the docstrings are the help)."""

    folder: str = field(default="", metadata={"required": True})
    """A run folder of train.train (runs/...) or an agent folder (train/pretrained/NAME)."""
    ship: str | None = None
    """Copy the run's model (with vecnormalize.pkl and env_kwargs.json) to
    PRETRAINED_DIR/SHIP first, then write its card there; needs a run folder."""
    model: str | None = field(default=None, metadata={"choices": ("best", "final")})
    """Which model of the run: the best on the held-out tracks during training, or the final
    one (default best; for an agent folder without a run record: what its card records)."""
    pretrained_dir: str = str(PRETRAINED_DIR)
    """Folder of the shipped agents (for --ship)."""
    force: bool = False
    """With --ship: replace an agent folder holding a different model."""
    tracks: list[str] = field(default_factory=lambda: list(DEFAULT_TRACKS))
    """Track sources of the claims: examples, thesis, llsf (random planned tasks, from
    --llsf-seed) or track files; one claim per source and disturbance preset, named
    {source}/{preset}, a track file by its stem (two sources of one name are refused)."""
    disturbances: list[str] = field(
        default_factory=lambda: list(DEFAULT_DISTURBANCES),
        metadata={"choices": ("none", "realistic")},
    )
    """Disturbance presets of the claims."""
    episodes: int | None = None
    """Episodes per track for the track sources other than llsf (default: 1 without randomness,
    i.e. no disturbances and no start noise, else 10)."""
    seed: int = 0
    """Base seed of the claims on examples, thesis and track files."""
    llsf_episodes: int = DEFAULT_LLSF_EPISODES
    """Random LLSF tasks per llsf claim."""
    llsf_seed: int = DEFAULT_LLSF_SEED
    """Base seed of the llsf claims (episode i: seed + i), apart from the training seeds."""
    metrics: list[str] = field(default_factory=lambda: list(DEFAULT_METRICS))
    """Figures claimed (keys of results.json's overall)."""
    min_success: float = DEFAULT_MIN_SUCCESS
    """Success rate every claim must reach."""
    tolerances: dict = field(default_factory=dict)
    """JSON object metric -> [relative, absolute] (or a relative number) overriding the
    default margins: at_most = value * (1 + relative) + absolute."""
    sample_episodes: int = 1
    """Episodes of the first track that form each claim's sample (re-measured by the tests)."""
    env: str | None = None
    """Env id the agent was trained on (agent folder without a run record or card)."""
    algo: str | None = field(default=None, metadata={"choices": tuple(ALGOS)})
    """SB3 algorithm (agent folder without a run record or card)."""
    train_seed: int | None = None
    """Training seed (agent folder without a run record or card)."""
    timesteps: int | None = None
    """Training budget in environment steps (agent folder without a run record or card)."""
    model_timesteps: int | None = None
    """Steps the saved model was trained for (agent folder without a run record or card)."""
    train_minutes: float | None = None
    """Wall time of the training [min] (agent folder without a run record or card)."""
    command: str | None = None
    """The training command line (agent folder without a run record or card)."""
    git_commit: str | None = None
    """Commit the agent was trained at (agent folder without a run record or card)."""
    notes: str | None = None
    """Free text kept in the card."""
    progress: bool = False
    """Progress bars over episodes (stderr)."""


def parse_args(argv: Sequence[str] | None = None) -> Args:
    parser = build_parser(Args, "python -m train.card", script_description(__doc__))
    return parse_dataclass(Args, argv, parser)


# ============================================================================ claims
@dataclass(frozen=True)
class ClaimRun:
    """What a claim's ``baselines.evaluate`` command runs (as ``evaluate.main`` would)."""

    policy: str
    """Model path as written in the command."""
    algo: str | None
    env_id: str
    env_kwargs: dict[str, Any]
    tracks: list[str | None]
    episodes: int
    seed: int
    tracks_spec: str

    @property
    def policy_path(self) -> Path:
        """The model file: a relative path is taken from the repository root."""
        return _from_root(self.policy)


def _from_root(path: str) -> Path:
    p = Path(path)
    return p if p.is_absolute() else REPO_ROOT / p


def _relative(path: Path) -> str:
    """``path`` relative to the repository root if it lies inside, else absolute."""
    path = path.resolve()
    try:
        return path.relative_to(REPO_ROOT).as_posix()
    except ValueError:
        return str(path)


def parse_claim_command(command: str) -> ClaimRun:
    """The episodes a claim's command line runs.

    Parameters
    ----------
    command:
        ``python -m baselines.evaluate ...`` with one ``--policy`` (an SB3 ``.zip``); relative
        paths (policy, track file) are taken from the repository root.

    Returns
    -------
    ClaimRun
        Policy, env id and env settings, tracks, episodes and seed, built as
        ``baselines.evaluate.main`` builds them.
    """
    if not isinstance(command, str):
        raise ValueError(f"command must be a string, got {type(command).__name__}")
    argv = shlex.split(command)
    if tuple(argv[: len(EVALUATE_PREFIX)]) != EVALUATE_PREFIX:
        raise ValueError(f"command must start with {' '.join(EVALUATE_PREFIX)!r}, got {command!r}")
    try:
        args = evaluate.parse_args(argv[len(EVALUATE_PREFIX) :])
    except SystemExit:
        raise ValueError(f"command: baselines.evaluate rejects {command!r}") from None
    if args.ablation or len(args.policy) != 1 or args.policy[0] == "baseline":
        raise ValueError(
            f"command must evaluate one model (one --policy PATH.zip), got {command!r}"
        )
    spec = args.tracks or "examples"
    source = spec if spec in TRACK_SOURCES else str(_from_root(spec))
    tasks, names = track_source(source)
    policy = args.policy[0]
    setting = evaluate.env_setting(args, str(_from_root(policy)), tasks)
    return ClaimRun(
        policy=args.policy[0],
        algo=args.algo,
        env_id=args.env,
        env_kwargs=setting.env_kwargs,
        tracks=names,
        episodes=args.episodes or default_episodes(spec, setting.env_kwargs),
        seed=args.seed,
        tracks_spec=spec,
    )


def run_claim(
    command: str,
    tracks: Sequence[str] | None = None,
    episodes: int | None = None,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """The episode records of a claim's command, or of a part of it.

    Parameters
    ----------
    command:
        The claim's ``python -m baselines.evaluate`` command line.
    tracks:
        Only these of the command's tracks (names as in the records; ``"llsf"`` for random
        tasks); default all.
    episodes:
        Only the first ``episodes`` episodes of each track (same seeds); default all.
    progress:
        Progress bar over episodes.
    """
    run = parse_claim_command(command)
    names = run.tracks
    if tracks is not None:
        known = {track_label(t): t for t in run.tracks}
        unknown = [t for t in tracks if t not in known]
        if unknown or not tracks:
            raise ValueError(f"tracks must be some of {list(known)}, got {list(tracks)!r}")
        names = [known[t] for t in tracks]
    n = run.episodes
    if episodes is not None:
        if not (isinstance(episodes, int) and 1 <= episodes <= run.episodes):
            raise ValueError(f"episodes must be an int in [1, {run.episodes}], got {episodes!r}")
        n = episodes
    return run_episodes(
        str(run.policy_path),
        run.env_id,
        run.env_kwargs,
        names,
        n,
        run.seed,
        progress=progress,
        label=run.policy,
        algo=run.algo,
    )


def measure(records: Sequence[Mapping[str, Any]], metrics: Sequence[str]) -> dict[str, float]:
    """The ``overall`` figures of ``results.json`` for ``records`` (all episodes pooled)."""
    pooled = overall(records)
    out = {}
    for name in metrics:
        value = pooled.get(name)
        if value is None:
            raise ValueError(f"metrics: {name!r} is not measured by these episodes")
        out[name] = float(value)
    return out


def resolve_tolerances(
    overrides: Mapping[str, Any] | None = None,
) -> dict[str, tuple[float, float]]:
    """:data:`DEFAULT_TOLERANCES` with ``overrides`` (metric -> [relative, absolute] or a
    relative number) applied."""
    out = dict(DEFAULT_TOLERANCES)
    for name, value in (overrides or {}).items():
        if name not in claimable_metrics():
            raise ValueError(f"tolerances: unknown metric {name!r}; known: {claimable_metrics()}")
        pair = (value, 0.0) if isinstance(value, (int, float)) else tuple(value)
        if len(pair) != 2 or not all(isinstance(x, (int, float)) and x >= 0 for x in pair):
            raise ValueError(
                f"tolerances[{name!r}] must be a number >= 0 or [relative, absolute] >= 0, "
                f"got {value!r}"
            )
        out[name] = (float(pair[0]), float(pair[1]))
    return out


def bound(
    name: str,
    value: float,
    min_success: float = DEFAULT_MIN_SUCCESS,
    tolerances: Mapping[str, tuple[float, float]] | None = None,
) -> dict[str, Any]:
    """``{"value", "at_least" | "at_most", "holds"}`` of one measured figure.

    Higher-is-better figures (:data:`HIGHER_IS_BETTER`) get ``at_least = min_success``, the
    others ``at_most = value * (1 + relative) + absolute`` rounded up to 0.01.
    """
    if name in HIGHER_IS_BETTER:
        entry = {"value": round(value, 4), "at_least": float(min_success)}
    else:
        rel, absolute = (tolerances or DEFAULT_TOLERANCES).get(name, FALLBACK_TOLERANCE)
        limit = math.ceil(round((value * (1 + rel) + absolute) * 100, 6)) / 100
        entry = {"value": round(value, 4), "at_most": limit}
    entry["holds"] = within(entry, entry["value"])
    return entry


def within(entry: Mapping[str, Any], value: float) -> bool:
    """Whether ``value`` satisfies the bound of a claim entry."""
    if "at_least" in entry and not value >= entry["at_least"]:
        return False
    return not ("at_most" in entry and not value <= entry["at_most"])


def check(entries: Mapping[str, Mapping[str, Any]], measured: Mapping[str, float]) -> list[str]:
    """The figures of ``measured`` that miss their bound in ``entries``, as text."""
    failures = []
    for name, entry in entries.items():
        value = measured[name]
        if not within(entry, value):
            side = f">= {entry['at_least']}" if "at_least" in entry else f"<= {entry['at_most']}"
            failures.append(f"{name} {value:.4g} (bound {side})")
    return failures


def claim_id(tracks: str, disturbances: str) -> str:
    """``examples/none``; a track file by its stem."""
    name = tracks if tracks in TRACK_SOURCES else Path(tracks).stem
    return f"{name}/{disturbances}"


def check_claim_ids(tracks: Sequence[str], disturbances: str) -> None:
    """Raise ``ValueError`` naming both if two of ``tracks`` give one claim id
    (:func:`claim_id`): two track files of one stem (``a/heldout.json``, ``b/heldout.json``),
    or a track file named after a track source (``my/examples.json``). One file named twice
    (``a.json``, ``./a.json``) is one claim."""
    seen: dict[str, tuple[str, str]] = {}
    for spec in tracks:
        cid = claim_id(spec, disturbances)
        where = spec if spec in TRACK_SOURCES else _relative(Path(spec))
        first, first_where = seen.setdefault(cid, (spec, where))
        if first_where != where:
            sources = first in TRACK_SOURCES or spec in TRACK_SOURCES
            raise ValueError(
                f"tracks: {first!r} and {spec!r} give the same claim id {cid!r}; "
                + ("rename the track file" if sources else "rename one")
            )


def claim_command(
    policy: Path,
    env_id: str,
    algo: str,
    trained: Mapping[str, Any],
    tracks: str,
    disturbances: str,
    episodes: int,
    seed: int,
) -> str:
    """The ``baselines.evaluate`` command line of one claim.

    The env settings are the training ones (``env_kwargs.json``) without their task source,
    disturbance settings (which the claim sets) and training-only fields
    (:data:`baselines.TRAINING_ONLY_FIELDS`).
    """
    extra = {
        k: v
        for k, v in trained.items()
        if k not in ("tasks", "plant", "disturbances", *DISTURBANCE_ITEMS)
        and k not in TRAINING_ONLY_FIELDS
    }
    argv = [
        *EVALUATE_PREFIX,
        "--env", short_env_id(canonical_env_id(env_id)),
        "--policy", _relative(policy),
        "--algo", algo,
        "--tracks", tracks if tracks in TRACK_SOURCES else _relative(Path(tracks)),
        "--plant", str(trained.get("plant", "first_order")),
        "--disturbances", disturbances,
        "--episodes", str(episodes),
        "--seed", str(seed),
    ]  # fmt: skip
    if extra:
        argv += ["--env-kwargs", json.dumps(extra)]
    return shlex.join(argv)


def check_claim_settings(metrics: Sequence[str], min_success: float, sample_episodes: int) -> None:
    """Raise ``ValueError`` naming the setting if :func:`make_claim` cannot claim ``metrics``
    with these bounds and sample."""
    bad = [m for m in metrics if m not in claimable_metrics()]
    if bad or not metrics:
        raise ValueError(f"metrics must be some of {claimable_metrics()}, got {list(metrics)!r}")
    if not (isinstance(sample_episodes, int) and sample_episodes >= 1):
        raise ValueError(f"sample_episodes must be an int >= 1, got {sample_episodes!r}")
    if not 0.0 <= min_success <= 1.0:
        raise ValueError(f"min_success must be in [0, 1], got {min_success!r}")


def make_claim(
    command: str,
    metrics: Sequence[str],
    min_success: float = DEFAULT_MIN_SUCCESS,
    tolerances: Mapping[str, tuple[float, float]] | None = None,
    sample_episodes: int = 1,
    progress: bool = False,
    claim: str | None = None,
) -> dict[str, Any]:
    """Measure a claim's command and return its card entry.

    The sample is the first ``sample_episodes`` episodes of the first track, taken from the
    same records (the same seeds), with bounds made by the same rule as the claim's. Bad
    settings raise ``ValueError`` (:func:`check_claim_settings`) before anything is measured.
    """
    check_claim_settings(metrics, min_success, sample_episodes)
    tol = dict(tolerances) if tolerances is not None else resolve_tolerances()
    start = time.perf_counter()
    records = run_claim(command, progress=progress)
    elapsed = time.perf_counter() - start
    first = records[0]["track"]
    sample = [r for r in records if r["track"] == first and r["episode"] < sample_episodes]
    full = measure(records, metrics)
    part = measure(sample, metrics)
    entry: dict[str, Any] = {
        "id": claim,
        "command": command,
        "metrics": {k: bound(k, v, min_success, tol) for k, v in full.items()},
        "sample": {
            "tracks": [first],
            "episodes": len({r["episode"] for r in sample}),
            "metrics": {k: bound(k, v, min_success, tol) for k, v in part.items()},
        },
    }
    git = git_info(REPO_ROOT)
    entry["holds"] = all(m["holds"] for m in entry["metrics"].values())
    entry["measured"] = {
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d"),
        "git_commit": git["commit"],
        "git_dirty": git["dirty"],
        "episodes": len(records),
        "elapsed_s": round(elapsed, 1),
    }
    return entry


def failing_claims(claims: Sequence[Mapping[str, Any]]) -> list[str]:
    """One line per claimed figure whose recorded value misses its bound."""
    lines = []
    for claim in claims:
        values = {k: e["value"] for k, e in claim["metrics"].items()}
        lines += [f"{claim['id']}: {text}" for text in check(claim["metrics"], values)]
    return lines


# ============================================================================ agent folders
def file_digests(folder: Path) -> dict[str, str]:
    """``{file: "sha256:<hex>"}`` of the agent files present in ``folder``."""
    out = {}
    for name in AGENT_FILES:
        path = folder / name
        if path.is_file():
            out[name] = "sha256:" + hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def _copy_atomic(src: Path, dst: Path) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=".tmp", dir=dst.parent)
    os.close(fd)
    try:
        shutil.copyfile(src, tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, dst)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_ship(model_dir: Path, dest: Path, force: bool = False) -> None:
    """Raise ``ValueError`` naming the problem if :func:`ship` refuses to copy the run's model
    folder ``model_dir`` to ``dest``: no ``model.zip`` or ``env_kwargs.json`` to copy, or
    ``dest`` holding another model without ``force``."""
    if not (model_dir / MODEL_FILE).is_file():
        raise ValueError(f"folder {str(model_dir)!r} has no {MODEL_FILE} (is the run finished?)")
    if not (model_dir / TRAINING_SETTINGS_FILE).is_file():
        raise ValueError(
            f"folder {str(model_dir)!r} has no {TRAINING_SETTINGS_FILE}; the evaluation "
            "needs the training settings beside the model"
        )
    if (
        (dest / MODEL_FILE).is_file()
        and file_digests(dest) != file_digests(model_dir)
        and not force
    ):
        raise ValueError(
            f"ship: {str(dest)!r} already holds a different model; pass --force to replace it"
        )


def ship(model_dir: Path, dest: Path, force: bool = False) -> Path:
    """Copy ``model.zip``, ``vecnormalize.pkl`` (if any) and ``env_kwargs.json`` of a run's model
    folder to the agent folder ``dest``; a folder holding another model needs ``force``
    (:func:`check_ship` raises ``ValueError`` before anything is copied)."""
    check_ship(model_dir, dest, force)
    return _copy_agent(model_dir, dest)


def _copy_agent(model_dir: Path, dest: Path) -> Path:
    """:func:`ship` after its checks."""
    dest.mkdir(parents=True, exist_ok=True)
    stale = dest / VECNORMALIZE_FILE
    if stale.is_file() and not (model_dir / VECNORMALIZE_FILE).is_file():
        stale.unlink()
    for name in AGENT_FILES:
        if (model_dir / name).is_file():
            _copy_atomic(model_dir / name, dest / name)
    log.info("shipped %s to %s", model_dir, dest)
    return dest


def _train_command(argv: Sequence[str]) -> str:
    """``sys.argv`` of a training session as the ``python -m train.train`` line."""
    return shlex.join([*TRAIN_PREFIX, *argv[1:]])


def run_record(run: Path, model: str) -> dict[str, Any]:
    """Card fields from a run folder's ``config.yml``, ``meta.json``, ``train_stats.json`` and
    the model's ``score.json``."""
    with (run / CONFIG_FILE).open() as f:
        cfg = yaml.safe_load(f)
    meta_file, stats_file = run / META_FILE, run / STATS_FILE
    meta = json.loads(meta_file.read_text()) if meta_file.is_file() else {}
    stats = json.loads(stats_file.read_text()) if stats_file.is_file() else {}
    score_file = run / model / "score.json"
    if score_file.is_file():
        model_steps = json.loads(score_file.read_text()).get("timesteps")
    elif model == "final":
        model_steps = stats.get("timesteps")
    else:
        model_steps = None
    git = meta.get("git") or {}
    wall = stats.get("wall_time_s")
    return {
        "env_id": short_env_id(cfg["env_id"]),
        "algo": cfg["algo"],
        "seed": int(cfg["seed"]),
        "timesteps": int(cfg["total_timesteps"]),
        "model": model,
        "model_timesteps": None if model_steps is None else int(model_steps),
        "train_minutes": None if wall is None else round(float(wall) / 60, 1),
        "command": _train_command(meta["command"]) if meta.get("command") else None,
        "git_commit": git.get("commit"),
        "git_dirty": git.get("dirty"),
        "run": _relative(run),
    }


#: Card fields an option can set, with the option's name.
OPTION_FIELDS = {
    "env_id": "env",
    "algo": "algo",
    "seed": "train_seed",
    "timesteps": "timesteps",
    "model_timesteps": "model_timesteps",
    "train_minutes": "train_minutes",
    "command": "command",
    "git_commit": "git_commit",
    "notes": "notes",
}
#: Card fields that must not be ``None``.
REQUIRED_FIELDS = ("env_id", "algo", "seed", "timesteps", "model", "train_minutes", "command")


def claim_specs(args: Args, env_kwargs: Mapping[str, Any]) -> list[tuple[str, str, int, int]]:
    """``(tracks, disturbances, episodes, seed)`` of every claim of ``args``."""
    specs = []
    for tracks in args.tracks:
        if tracks not in TRACK_SOURCES and not _from_root(tracks).is_file():
            raise ValueError(f"tracks must be {list(TRACK_SOURCES)} or track files, got {tracks!r}")
        for disturbances in args.disturbances:
            if tracks == "llsf":
                specs.append((tracks, disturbances, args.llsf_episodes, args.llsf_seed))
                continue
            if args.episodes is not None:
                n = args.episodes
            else:
                random = disturbances != "none" or float(env_kwargs.get("start_noise", 0)) > 0
                n = RANDOM_EPISODES if random else DETERMINISTIC_EPISODES
            specs.append((tracks, disturbances, n, args.seed))
    return specs


@dataclass(frozen=True)
class Prepared:
    """A card checked and ready to measure (:func:`prepare`)."""

    args: Args
    agent: Path
    """The agent folder the card is written to."""
    ship_from: Path | None
    """The run's model folder to copy to ``agent`` first (``None``: nothing to ship)."""
    card: dict[str, Any]
    """The card's fields other than its claims: the old card's, the run record's, the options'."""
    files: dict[str, str]
    """The agent's files (:func:`file_digests`) once shipped."""
    trained: dict[str, Any]
    """The agent's training settings (``env_kwargs.json``)."""
    tolerances: dict[str, tuple[float, float]]
    claims: dict[str, dict[str, Any]]
    """Claims of the old card kept (by id); those measured replace them."""
    commands: dict[str, str]
    """The ``baselines.evaluate`` command of each claim to measure (by id)."""


def prepare(args: Args) -> Prepared:
    """Check ``args`` and what they name (the run or agent folder, its record or card, the
    folder to ship to, the tracks, metrics and bounds) and build every claim's command, before
    anything is copied, measured or written.

    Raises
    ------
    ValueError
        Naming the argument at fault.
    """
    for name in ("episodes", "llsf_episodes"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise ValueError(f"{name} must be >= 1, got {value}")
    if not args.tracks or not args.disturbances:
        raise ValueError("tracks and disturbances must name at least one value each")
    check_claim_ids(args.tracks, args.disturbances[0])
    check_claim_settings(args.metrics, args.min_success, args.sample_episodes)
    tolerances = resolve_tolerances(args.tolerances)
    folder = Path(args.folder)
    is_run = (folder / CONFIG_FILE).is_file()
    if not is_run and not (folder / MODEL_FILE).is_file():
        raise ValueError(
            f"folder must be a run folder (with {CONFIG_FILE}) or an agent folder (with "
            f"{MODEL_FILE}), got {args.folder!r}"
        )
    record: dict[str, Any] = {}
    ship_from = None
    if is_run:
        record = run_record(folder, args.model or "best")
        model_dir = folder / record["model"]
        if args.ship:
            if Path(args.ship).name != args.ship or args.ship in ("", ".", ".."):
                raise ValueError(f"ship must be a folder name, got {args.ship!r}")
            agent = Path(args.pretrained_dir) / args.ship
            check_ship(model_dir, agent, args.force)
            ship_from = model_dir
        else:
            agent = model_dir
            if not (agent / MODEL_FILE).is_file():
                raise ValueError(f"run {args.folder!r} has no {record['model']}/{MODEL_FILE}")
    elif args.ship:
        raise ValueError(f"ship needs a run folder (with {CONFIG_FILE}), got {args.folder!r}")
    else:
        agent = folder
    source = agent if ship_from is None else ship_from
    old = read_card(agent) or {}
    files = file_digests(source)
    card: dict[str, Any] = {k: old.get(k) for k in CARD_FIELDS}
    if old.get("files") not in (None, files):
        log.info(
            "%s: the agent's files changed since its card; its claims and notes are dropped", agent
        )
        card["claims"] = []
        card["notes"] = None
    card.update(record)
    for key, option in OPTION_FIELDS.items():
        value = getattr(args, option)
        if value is not None:
            card[key] = value
    if card.get("env_id") is not None:
        card["env_id"] = short_env_id(canonical_env_id(card["env_id"]))
    if args.model is not None:
        card["model"] = args.model
    missing = [OPTION_FIELDS.get(k, k) for k in REQUIRED_FIELDS if card.get(k) is None]
    if missing:
        flags = ", ".join("--" + m.replace("_", "-") for m in missing)
        raise ValueError(
            f"{flags}: {str(agent)!r} has no run record and its card does not give them"
        )
    if card["algo"] not in ALGOS:
        raise ValueError(f"algo must be one of {list(ALGOS)}, got {card['algo']!r}")
    recorded = trained_env_id(source / MODEL_FILE)  # beside the model, its card or its run's
    if recorded is not None and short_env_id(recorded) != card["env_id"]:
        raise ValueError(
            f"env: {str(source)!r} records that its model was trained on "
            f"{short_env_id(recorded)}, not {card['env_id']}; a card does not change that record"
        )
    trained = training_env_kwargs(source / MODEL_FILE)
    if trained is None:
        raise ValueError(f"folder {str(source)!r} has no {TRAINING_SETTINGS_FILE}")
    commands: dict[str, str] = {}
    for tracks, disturbances, episodes, seed in claim_specs(args, trained):
        commands[claim_id(tracks, disturbances)] = claim_command(
            agent / MODEL_FILE, card["env_id"], card["algo"], trained, tracks, disturbances,
            episodes, seed,
        )  # fmt: skip
    claims = {c["id"]: c for c in card.get("claims") or []}
    return Prepared(args, agent, ship_from, card, files, trained, tolerances, claims, commands)


def run_card(prepared: Prepared) -> Path:
    """Ship the agent if :func:`prepare` said so (its files and ``env_id.json``), measure its
    claims and write its ``card.json`` (atomically); returns the card's path."""
    p, args = prepared, prepared.args
    if p.ship_from is not None:
        _copy_agent(p.ship_from, p.agent)
        # the env id beside the model, so that no card the folder held before is read for it
        write_env_id(p.agent / MODEL_FILE, p.card["env_id"])
    card, claims = dict(p.card), dict(p.claims)
    for cid, command in p.commands.items():
        log.info("measuring %s: %s", cid, command)
        claims[cid] = make_claim(
            command, args.metrics, args.min_success, p.tolerances, args.sample_episodes,
            args.progress, cid,
        )  # fmt: skip
        c = claims[cid]
        log.info(
            "%s: %s%s", cid,
            ", ".join(f"{k} {m['value']:.4g}" for k, m in c["metrics"].items()),
            "" if c["holds"] else "  (FAILS its bound)",
        )  # fmt: skip
    card.update(
        card_format=CARD_FORMAT,
        name=p.agent.name,
        env_kwargs=p.trained,
        files=p.files,
        claims=list(claims.values()),
    )
    card["failing_claims"] = failing_claims(card["claims"])
    path = atomic_write_json(p.agent / CARD_FILE, {k: card.get(k) for k in CARD_FIELDS})
    log.info("wrote %s", path)
    for line in card["failing_claims"]:
        log.warning("claim does not hold: %s", line)
    return path


def write_card(args: Args) -> Path:
    """Measure the claims of ``args`` and write (or update) the agent's ``card.json``.

    Returns the card's path. Claims of an existing card that are not re-measured are kept if
    the agent's files are unchanged, dropped otherwise. Bad arguments raise ``ValueError``
    (:func:`prepare`) before anything is copied, measured or written.
    """
    return run_card(prepare(args))


def main(argv: Sequence[str] | None = None) -> Path:
    """Write the card the command line ``argv`` asks for; a bad argument ends it with one
    ``error:`` line (exit status 2) before anything is copied, measured or written, while an
    error during the measuring keeps its traceback."""
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    args = parse_args(argv)
    with usage_errors():
        prepared = prepare(args)
    return run_card(prepared)


if __name__ == "__main__":
    main()
