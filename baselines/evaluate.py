"""Evaluate the classical baseline (or trained agents) on the Robotino environments.

Usage::

    python -m baselines.evaluate              # baseline, example tracks, thesis settings
    python -m baselines.evaluate --tracks thesis --disturbances realistic   # tables C.1-C.3
    python -m baselines.evaluate --ablation   # one row per disturbance item alone
    python -m baselines.evaluate --policy baseline --policy runs/RUN   # a train.train run

Thesis settings (section 6.2): v_m 0.5 m/s and a_m 0.35 m/s^2 (the built-in tracks' own limits and
the default of planned LLSF tasks), k_p 8 and dt 0.02 s (passed to the env explicitly).

A trained model (``--policy`` a model.zip, its folder, or a train.train run folder, which
evaluates best/ if there is one, else final/) runs with the env settings it was trained with
(its env_kwargs.json) unless told otherwise: --plant, --disturbances and --env-kwargs fields
that set only the evaluation's conditions (the plant and the disturbances) are applied and
printed; --env-kwargs that contradict an action- or observation-defining setting are refused,
and so is an --env other than the one the model was trained on, when that is recorded (its
env_id.json, its card.json or its run's config.yml; see baselines.saved_model).
Several policies are compared under the same conditions (plant, disturbances, runs per track,
tracks, seeds, and the settings that grade an episode, such as goal_tolerance and
max_deviation): policies whose own settings would give different ones are refused unless the
command sets them (e.g. --disturbances realistic), which then holds for all of them alike.
Every policy is loaded in its env before anything is written.

Each run writes into its own folder: --out DIR, or results/{env}__{tracks}__{time} by default.
A folder that already holds results is refused unless --resume (run only the episodes missing
from its episodes.jsonl, same policy and settings) or --force (start it afresh). Each finished
episode is appended to OUT/episodes.jsonl at once (flushed and synced), so an interrupted run
keeps what it measured. The summary is written atomically to OUT/results.json (--json),
pictures to OUT/*.png.

Episode i of every track is reset with seed + i. The engine is :mod:`baselines.rollout`, the
model files :mod:`baselines.saved_model`.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym

from baselines import report
from baselines.rollout import (
    TRACK_SOURCES,
    default_episodes,
    overall,
    run_episodes,
    summarise,
    track_source,
)
from baselines.saved_model import (
    ACTION_MEANING_FIELDS,
    ALGOS,
    EVALUATION_FIELDS,
    TRAINING_ONLY_FIELDS,
    check_env_id,
    load_policy,
    resolve_model,
    trained_env_id,
    training_env_kwargs,
)
from robotino_gym.envs.config import DISTURBANCE_ITEMS, NONE, PLANTS, REALISTIC, EnvConfig
from robotino_gym.io import atomic_write_json
from robotino_gym.scripting import (
    ENV_NAMES,
    build_parser,
    canonical_env_id,
    git_info,
    new_folder,
    parse_dataclass,
    script_description,
    short_env_id,
    usage_errors,
)

log = logging.getLogger("baselines.evaluate")

#: Settings of the thesis' validation passed to every env (section 6.2); v_m and a_m are the
#: tracks' own (0.5 m/s, 0.35 m/s^2 for the built-in tracks and planned LLSF tasks).
THESIS_SETTINGS: dict[str, float] = {"dt": 0.02, "k_p": 8.0}
#: Plant and disturbances of an evaluation when neither the command nor the model sets them.
DEFAULT_CONDITIONS = {"plant": "first_order", "disturbances": "none"}
RECORDS_FILE = "episodes.jsonl"
#: What a run folder was made with (``--resume`` continues only the same settings).
SETTINGS_FILE = "settings.json"
#: Options that do not change what a run measures.
SESSION_OPTIONS = ("out", "json", "resume", "force", "no_progress")
#: Folder of a run without --out: ``{RESULTS_DIR}/{env}__{tracks}__{time}``.
RESULTS_DIR = "results"


# ============================================================================ arguments
@dataclass
class Args:
    """Options of ``python -m baselines.evaluate`` (each is a command-line flag)."""

    policy: list[str] = field(default_factory=lambda: ["baseline"], metadata={"repeat": True})
    """``baseline``, an SB3 model ``.zip`` (a ``vecnormalize.pkl`` beside it is loaded), its
    folder, or a train.train run folder (its best/ model, else final/); repeat to compare
    several policies. Default: baseline."""
    algo: str | None = field(default=None, metadata={"choices": tuple(ALGOS)})
    """SB3 algorithm of the model policies; default: the one a model file records, else
    guessed from the path."""
    env: str = field(default="SplineTracking-v1", metadata={"choices": ENV_NAMES})
    """Environment: SplineTracking-v1 or PathFollowing-v1 (v0: the same tasks with the earlier
    cost reward, for agents trained on it); a model that records another env id is refused."""
    tracks: str | None = None
    """``examples``, ``thesis``, ``validation`` (planned tasks from a fixed seed, which select
    the best model in training), ``llsf`` (random planned transport tasks) or a track FILE.json;
    default examples (thesis with --ablation)."""
    episodes: int | None = None
    """Episodes per track; default 10 for thesis, 20 for llsf, otherwise 1 without randomness
    (no disturbances, no start noise) and 10 with."""
    plant: str | None = field(default=None, metadata={"choices": tuple(PLANTS)})
    """Plant model: kinematic, first_order (the identified response) or motor; default: a
    model's own, else first_order."""
    disturbances: str | None = field(default=None, metadata={"choices": ("none", "realistic")})
    """Disturbance preset: none or realistic; default: a model's own, else none."""
    env_kwargs: dict = field(default_factory=dict)
    """Further EnvConfig fields as a JSON object, e.g. '{"start_noise": 0.02}'."""
    seed: int = 0
    """Base seed: episode i of every track is reset with seed + i."""
    out: str | None = None
    """Output folder (episodes.jsonl, results.json, PNGs); default a new
    results/{env}__{tracks}__{time}. One that holds results needs --resume or --force."""
    json: str | None = None
    """Summary JSON file; default OUT/results.json (OUT/ablation.json with --ablation)."""
    no_plots: bool = False
    """Skip the pictures (and the per-step traces they need)."""
    resume: bool = False
    """Continue --out: skip the episodes already recorded in its episodes.jsonl with the same
    policy and settings."""
    force: bool = False
    """Start --out afresh: remove its episodes.jsonl, results and pictures first."""
    ablation: bool = False
    """One row per disturbance item switched on alone (realistic value), plus none, all, and
    all but one item."""
    no_progress: bool = False
    """No progress bar or progress lines."""


def parse_args(argv: Sequence[str] | None = None) -> Args:
    """Command line to :class:`Args`; every field is a flag with its docstring as help."""
    description = script_description((__doc__ or "").split("\nEpisode i of every track")[0])
    parser = build_parser(Args, "python -m baselines.evaluate", description)
    args = parse_dataclass(Args, argv, parser)
    if args.episodes is not None and args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.resume and args.force:
        parser.error("--resume and --force exclude each other")
    if (args.resume or args.force) and args.out is None:
        parser.error("--resume and --force need --out (the folder to continue or replace)")
    return args


# ============================================================================ env settings
@dataclass(frozen=True)
class Setting:
    """The env settings one policy is evaluated with, and where they came from."""

    env_kwargs: dict[str, Any]
    """EnvConfig fields for ``gym.make``."""
    trained: dict[str, Any] | None = None
    """The model's recorded training settings (``None``: the baseline, or no record)."""
    changed: dict[str, Any] = field(default_factory=dict)
    """Evaluation conditions set differently from the model's training."""
    note: str | None = None
    """Which model of a run folder was picked."""
    env_id: str | None = None
    """The env id the model was trained on (``None``: the baseline, or no record; see
    :func:`~baselines.saved_model.trained_env_id`)."""

    def describe(self, label: str) -> str | None:
        """A line naming what the evaluation took from the model and what it changed."""
        if self.trained is None:
            return None
        text = f"{label}: the model's training settings {json.dumps(self.trained)}"
        if self.changed:
            text += f"; changed for this evaluation: {json.dumps(self.changed)}"
        return text


def env_setting(
    args: Args, spec: str, tasks: Any, explicit: Mapping[str, Any] | None = None
) -> Setting:
    """The env settings of policy ``spec``: the thesis settings, then a model's recorded
    training settings (without their tasks and training-only fields), then the command's
    plant, disturbances and ``--env-kwargs``.

    A disturbance preset set by the command replaces the model's preset and its item
    overrides together. ``--env-kwargs`` that contradict one of the model's
    :data:`~baselines.saved_model.ACTION_MEANING_FIELDS` are left for the policy's loader to
    refuse (with the fix).
    """
    extra = dict(args.env_kwargs if explicit is None else explicit)
    command = {k: v for k, v in (("plant", args.plant), ("disturbances", args.disturbances)) if v}
    trained = None
    note = None
    env_id = None
    recorded: dict[str, Any] = {}
    if spec != "baseline":
        model = resolve_model(spec)
        note = model.note
        env_id = trained_env_id(model.path)
        trained = training_env_kwargs(model.path)
        if trained is not None:
            recorded = {
                k: v
                for k, v in trained.items()
                if k != "tasks" and k not in TRAINING_ONLY_FIELDS and k not in extra
            }
            if "disturbances" in command or "disturbances" in extra:
                recorded = {k: v for k, v in recorded.items() if k not in DISTURBANCE_ITEMS}
    kwargs = {
        **THESIS_SETTINGS,
        **DEFAULT_CONDITIONS,
        **recorded,
        **command,
        "tasks": tasks,
        **extra,
    }
    changed = {}
    if trained is not None:
        for k in EVALUATION_FIELDS:
            if k in kwargs and kwargs[k] != trained.get(k, DEFAULT_CONDITIONS.get(k)):
                changed[k] = kwargs[k]
    return Setting(kwargs, trained, changed, note, env_id)


def conditions(
    env_id: str, env_kwargs: Mapping[str, Any], episodes: int | None, tracks: str, ablation: bool
) -> dict[str, Any]:
    """The conditions a policy with ``env_kwargs`` would be evaluated under, resolved: plant,
    disturbances (the preset with its item overrides; not with ``ablation``, whose rows set
    them) and runs per track (``episodes``, else the default for ``tracks``). Tracks and
    seeds come from the command, alike for every policy.

    Raises ``ValueError`` naming the field for settings the env refuses."""
    fixed = gym.spec(canonical_env_id(env_id)).kwargs  # the env version's own defaults
    config = EnvConfig.from_kwargs(**{**fixed, **env_kwargs})
    found: dict[str, Any] = {"plant": config.plant}
    if not ablation:
        found["disturbances"] = config.resolved_disturbances
    for f in dataclasses.fields(config):
        if f.name not in NOT_CONDITIONS:
            found[f.name] = getattr(config, f.name)
    found["runs per track"] = episodes or default_episodes(tracks, env_kwargs)
    return found


#: EnvConfig fields that are not conditions of an evaluation (:func:`conditions`): the tasks
#: (the command's), the plant and disturbances (compared resolved), what a policy's actions
#: and observations mean (its own; but ``max_deviation``, which also ends an episode, is a
#: condition), the reward (no metric reads it), training-only fields and the render mode.
NOT_CONDITIONS = frozenset(
    {"tasks", "plant", "disturbances", *DISTURBANCE_ITEMS, "reward", "path_reward"}
    | {"reward_weights"}
    | {"render_mode", *TRAINING_ONLY_FIELDS}
    | set(ACTION_MEANING_FIELDS) - {"max_deviation"}
)


#: The conditions every policy's description lists (:func:`check_same_conditions`); others
#: are listed where they differ.
_SHOWN = ("plant", "disturbances", "runs per track")


def check_same_conditions(
    labels: Sequence[str], settings: Sequence[Setting], found: Sequence[Mapping[str, Any]]
) -> None:
    """Refuse policies that would be evaluated under different conditions (see
    :func:`conditions`), naming each one's and the options that choose them for all."""
    differ = [k for k in found[0] if any(f[k] != found[0][k] for f in found[1:])]
    if not differ:
        return
    described = []
    for label, setting, f in zip(labels, settings, found, strict=True):
        parts = [f"plant {f['plant']}"]
        if "disturbances" in f:
            kw = setting.env_kwargs
            items = [f"{k}={json.dumps(kw[k])}" for k in DISTURBANCE_ITEMS if kw.get(k) is not None]
            parts.append(f"disturbances {' + '.join([kw['disturbances'], *items])}")
        parts += [f"{k} {json.dumps(f[k])}" for k in differ if k not in _SHOWN]
        parts.append(f"{f['runs per track']} run(s) per track")
        described.append(f"{label}: {', '.join(parts)}")
    choices = []
    if "plant" in differ:
        choices.append(" or ".join(sorted({f"--plant {f['plant']}" for f in found})))
    if "disturbances" in differ:
        presets = [s.env_kwargs["disturbances"] for s in settings]
        choices.append(" or ".join(f"--disturbances {p}" for p in dict.fromkeys(presets)))
    elif "runs per track" in differ:
        choices.append(f"--episodes {max(f['runs per track'] for f in found)}")
    fields = [k for k in differ if k not in _SHOWN]
    if fields:
        example = {k: found[0][k] for k in fields}
        choices.append(f"--env-kwargs '{json.dumps(example)}' (or the other policies' values)")
    raise ValueError(
        f"the policies would be compared under different conditions ({', '.join(differ)}): "
        f"{'; '.join(described)}; several policies are evaluated under the same conditions, "
        f"so choose them for all, e.g. pass {', '.join(choices)}"
    )


def load_policies(args: Args, env_id: str, settings: Sequence[Setting]) -> list[Any]:
    """Load every policy in an env of its settings (then closed): bad env settings, a model
    that does not fit them or a wrong ``--algo`` are refused before anything runs. Returns what
    :func:`~baselines.rollout.run_episodes` drives: each model's predictor, loaded once here,
    and ``"baseline"`` as it is (the cascade is built from each run's env)."""
    policies: list[Any] = []
    for spec, setting in zip(args.policy, settings, strict=True):
        env = gym.make(env_id, **setting.env_kwargs)
        try:
            loaded = load_policy(spec, env, args.algo)
        finally:
            env.close()
        policies.append(spec if spec == "baseline" else loaded)
    return policies


# ============================================================================ output folder
def output_folder(args: Args, env_id: str, tracks: str) -> Path:
    """The run's folder: ``--out`` (refused if it holds results, unless ``--resume`` or
    ``--force``, which clears it), or a new ``results/{env}__{tracks}__{time}``."""
    if args.out is None:
        name = tracks if tracks in TRACK_SOURCES else Path(tracks).stem
        return new_folder(RESULTS_DIR, f"{short_env_id(env_id)}__{name}")
    out = Path(args.out)
    held = _results_in(out)
    if held and args.force:
        for path in held:
            path.unlink()
    elif held and not args.resume:
        raise ValueError(
            f"out: {str(out)!r} already holds results ({', '.join(p.name for p in held[:3])}"
            f"{', ...' if len(held) > 3 else ''}); pass --resume to continue it, --force to "
            "start it afresh, or another --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    return out


def _claim_folder(out: Path, args: Args, settings: Sequence[Setting]) -> None:
    """Record the run's settings in ``out`` (a resumed run with episodes must have the
    same)."""
    mine = {
        "args": {k: v for k, v in dataclasses.asdict(args).items() if k not in SESSION_OPTIONS},
        "env_kwargs": [s.env_kwargs for s in settings],
    }
    mine = json.loads(json.dumps(mine, default=str))
    path = out / SETTINGS_FILE
    if args.resume and path.is_file() and (out / RECORDS_FILE).is_file():
        before = json.loads(path.read_text())
        if before != mine:
            changed = sorted(
                k
                for k in {*before["args"], *mine["args"]}
                if before["args"].get(k) != mine["args"].get(k)
            ) or ["env_kwargs"]
            raise ValueError(
                f"resume: {str(out)!r} holds a run with other settings ({', '.join(changed)} "
                "differ); its episodes.jsonl keeps one setting: use another --out"
            )
    atomic_write_json(path, mine)


def _results_in(folder: Path) -> list[Path]:
    """The files of ``folder`` that hold measurements (its settings.json alone does not: a
    run stopped before its first episode leaves nothing to keep)."""
    if not folder.is_dir():
        return []
    names = (RECORDS_FILE, "results.json", "ablation.json")
    return sorted(
        p for p in folder.iterdir() if p.is_file() and (p.name in names or p.suffix == ".png")
    )


# ============================================================================ main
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


def _plot_all(
    runs: Mapping[str, Sequence[Mapping[str, Any]]],
    summaries: Mapping[str, Mapping[str, Any]],
    out: Path,
    env: str,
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
        written.append(report.plot_comparison(summaries, out / "comparison.png", env=env))
    return written


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the evaluation of the command line ``argv``; returns what it wrote as JSON. A bad
    setting raises ``ValueError`` naming it, before anything is written (:func:`prepare`)."""
    return run_evaluation(prepare(parse_args(argv)))


@dataclass
class Prepared:
    """An evaluation checked and ready to run (:func:`prepare`): its policies' settings and
    labels, their shared conditions (:func:`conditions`) and its claimed output folder."""

    args: Args
    env_id: str
    tracks_spec: str
    names: list[str | None]
    settings: list[Setting]
    labels: list[str]
    found: list[dict[str, Any]]
    policies: list[Any]
    out: Path
    begin: float


def prepare(args: Args) -> Prepared:
    """Check ``args`` and what they name (tracks, policies and their env settings, the shared
    conditions, the output folder), then claim the folder; a bad one raises ``ValueError``
    naming it, with nothing written."""
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    begin = time.perf_counter()
    env_id = canonical_env_id(args.env)
    tracks_spec = args.tracks or ("thesis" if args.ablation else "examples")
    tasks, names = track_source(tracks_spec)
    settings = [env_setting(args, spec, tasks) for spec in args.policy]
    for spec, setting in zip(args.policy, settings, strict=True):
        check_env_id(spec, setting.env_id, env_id)
    labels = _unique_labels(args.policy)
    for setting, label in zip(settings, labels, strict=True):
        for line in (setting.note, setting.describe(label)):
            if line:
                log.info("%s", line)
    found = [
        conditions(env_id, s.env_kwargs, args.episodes, tracks_spec, args.ablation)
        for s in settings
    ]
    check_same_conditions(labels, settings, found)
    policies = load_policies(args, env_id, settings)
    out = output_folder(args, env_id, tracks_spec)
    _claim_folder(out, args, settings)
    return Prepared(
        args, env_id, tracks_spec, list(names), settings, labels, found, policies, out, begin
    )


def run_evaluation(prepared: Prepared) -> dict[str, Any]:
    """Run a prepared evaluation: every policy's episodes, the tables, the pictures and
    ``results.json``; returns what it wrote as JSON."""
    p = prepared
    args, env_id, tracks_spec, names = p.args, p.env_id, p.tracks_spec, p.names
    settings, labels, found, out, begin = p.settings, p.labels, p.found, p.out, p.begin
    policies = p.policies
    records_path = out / RECORDS_FILE
    first = settings[0].env_kwargs
    episodes = found[0]["runs per track"]
    common = {
        "env": env_id,
        "tracks_source": tracks_spec,
        "plant": first["plant"],
        "seed": args.seed,
        "episodes_per_track": episodes,
        "git_commit": git_info()["commit"],
        "args": dataclasses.asdict(args),
    }
    run: dict[str, Any] = dict(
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
        result = _ablation(policies, labels, settings, run, common, out, not args.no_plots)
    else:
        runs: dict[str, list[dict[str, Any]]] = {}
        summaries: dict[str, dict[str, Any]] = {}
        for spec, policy, label, setting in zip(
            args.policy, policies, labels, settings, strict=True
        ):
            t0 = time.perf_counter()
            records = run_episodes(
                policy,
                env_kwargs=setting.env_kwargs,
                label=label,
                record_path=not args.no_plots,
                **run,
            )
            runs[label] = records
            summaries[label] = {
                "policy": label,
                "policy_spec": spec,
                "disturbances": setting.env_kwargs["disturbances"],
                **common,
                "plant": setting.env_kwargs["plant"],
                "env_kwargs": setting.env_kwargs,
                **summarise(records),
                "overall": overall(records),
                "elapsed_s": round(time.perf_counter() - t0, 2),
            }
            print(report.format_summary(summaries[label], _title(summaries[label])))
            print()
            if tracks_spec == "thesis":
                print(report.format_thesis_tables(records, [str(n) for n in names]))
                print()
        result = (
            summaries[labels[0]] if len(labels) == 1 else {"policies": list(summaries.values())}
        )
        if not args.no_plots:
            for png in _plot_all(runs, summaries, out, short_env_id(env_id)):
                log.info("wrote %s", png)
    result["elapsed_s"] = round(time.perf_counter() - begin, 2)
    target = (
        Path(args.json)
        if args.json
        else out / ("ablation.json" if args.ablation else "results.json")
    )
    atomic_write_json(target, result)
    log.info("wrote %s and %s (%.1f s)", target, records_path, result["elapsed_s"])
    return result


def _ablation(
    policies: Sequence[Any],
    labels: Sequence[str],
    settings: Sequence[Setting],
    run: Mapping[str, Any],
    common: Mapping[str, Any],
    out: Path,
    plots: bool,
) -> dict[str, Any]:
    rows = []
    for policy, label, base in zip(policies, labels, settings, strict=True):
        for setting, overrides in ablation_settings():
            kwargs = {
                **{k: v for k, v in base.env_kwargs.items() if k not in DISTURBANCE_ITEMS},
                **overrides,
            }
            t0 = time.perf_counter()
            records = run_episodes(policy, env_kwargs=kwargs, label=label, **run)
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
    if plots:
        log.info("wrote %s", report.plot_ablation(rows, out / "ablation.png"))
    return {"ablation": rows, **common}


def _unique_labels(specs: Sequence[str]) -> list[str]:
    """The policies' names in results: ``baseline``, a run's ``{run name}/{best|final}`` or a
    model's ``{folder}/{file stem}``; repeats numbered ``#2``, ``#3``..."""
    labels: list[str] = []
    for spec in specs:
        base = "baseline" if spec == "baseline" else resolve_model(spec).label
        label, n = base, 2
        while label in labels:
            label, n = f"{base}#{n}", n + 1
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
    command = parse_args()
    with usage_errors():  # bad settings: one error line and exit status 2, as argparse
        checked = prepare(command)
    run_evaluation(checked)
