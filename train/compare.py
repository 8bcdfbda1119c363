r"""Compare trained agents with the classical baseline on the same episodes.

    python -m train.compare --runs runs/SplineTracking-v0__ppo__* --tracks examples thesis \
        --episodes 3 --seeds 0 1 --disturbances realistic

Every policy (the baseline, and the best model of each run with its VecNormalize statistics)
drives the same tracks with the same seeds and disturbances, in the env settings the run was
trained with (``config.yml``; ``--disturbances`` replaces the preset); the baseline is run in each
distinct setting of the agents. Runs that differ only in their training seed form one group.

Per group: mean +- std over all episodes (training seeds x evaluation seeds x episodes x tracks)
of every metric of ``baselines.evaluate``, the success rate, the CVaR of the maximum path
deviation over the worst 10 % of episodes, the change against the baseline, per-track means,
and (groups of several runs) mean +- std over training seeds of the per-run means.

Each comparison writes into its own folder: ``--out DIR``, or ``results/comparison__{time}``
by default. A folder that holds an earlier comparison's files is refused unless ``--force``,
which removes them first (so that no picture of a track the new comparison does not drive is
left beside it). Writes ``OUT/comparison.json``, ``OUT/comparison.md``, ``OUT/episodes.jsonl``
and, unless ``--no-plots``, bar charts ``OUT/bars_*.png``, driven-path overlays
``OUT/paths_*.png``, per-track charts ``OUT/tracks_*.png`` and the learning curves
``OUT/curves.png``: per group, the median and the range over its runs of the validation scores
logged during training (``evaluations.jsonl``), against steps and against training wall-clock
minutes. ``--curves-only`` writes only ``OUT/curves.png`` and ``OUT/curves.json``.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from baselines import report
from baselines.rollout import run_episodes, summarise, track_source
from baselines.saved_model import TRAINING_ONLY_FIELDS, check_action_meaning
from robotino_gym.envs import EnvConfig
from robotino_gym.envs.config import DISTURBANCE_PRESETS
from robotino_gym.io import atomic_write_text
from robotino_gym.metrics import (
    ESTIMATE_METRICS,
    METRIC_UNITS,
    cvar,
    metric_axis_label,
    metric_unit,
)
from robotino_gym.scripting import (
    build_parser,
    git_info,
    new_folder,
    parse_dataclass,
    pyplot,
    script_description,
    short_env_id,
    usage_errors,
    write_json,
)
from train.run_folder import BEST_MODEL, FINAL_MODEL, META_FILE, RunConfig, resolved_disturbances

#: Metrics reported per policy: the env's episode metrics and the evaluation script's
#: pose-estimate metrics.
METRICS = (*METRIC_UNITS, *ESTIMATE_METRICS)
#: Fraction of worst episodes in the CVaR of the maximum path deviation.
CVAR_ALPHA = 0.1
#: Evaluation seed ``s`` resets episode ``i`` of a track with ``s * SEED_STRIDE + i``.
SEED_STRIDE = 10_000
#: Metrics of the per-track table, the bar charts and the change against the baseline.
KEY_METRICS = ("rms_path_error_mm", "max_path_error_mm", "transport_time_s")
#: Env settings that only concern the action (the baseline is run once per other setting).
ACTION_KEYS = ("action", "residual_scale", "time_warp")
#: Parent of the default output folder ``comparison__{time}``.
RESULTS_DIR = "results"
#: The files a comparison writes (glob patterns in OUT): an earlier comparison's, if OUT holds any.
OUTPUT_FILES = (
    "comparison.json",
    "comparison.md",
    "episodes.jsonl",
    "curves.json",
    "curves.png",
    "bars_*.png",
    "paths_*.png",
    "tracks_*.png",
)


@dataclass
class Args:
    """Command-line arguments of ``python -m train.compare`` (the docstrings are the help)."""

    runs: list[str] = field(default_factory=list, metadata={"required": True})
    """Run folders of train.train; runs that differ only in their seed form one group."""
    tracks: list[str] = field(default_factory=lambda: ["examples", "thesis"])
    """Track sources: examples and thesis (held out from training and model selection),
    validation (the tracks that select the best model), llsf (random planned tasks, the training
    distribution) or track files."""
    episodes: int = 3
    """Episodes per track and evaluation seed."""
    seeds: list[int] = field(default_factory=lambda: [0])
    """Evaluation seeds; seed s resets episode i of a track with s * 10000 + i."""
    disturbances: list[str] | None = field(default=None, metadata={"choices": DISTURBANCE_PRESETS})
    """Disturbance presets to compare under (none, realistic); default: each run's own."""
    env_kwargs: dict = field(default_factory=dict)
    """JSON object of EnvConfig fields applied to every policy's env after the run's settings
    and --disturbances, e.g. '{"latency_steps": 2}'."""
    followers: list[str] = field(default_factory=list)
    """Settings files of tuned classical followers (``best.json`` of ``python -m baselines.tune``,
    or any JSON object with an ``env_kwargs`` entry): each adds a row that drives the baseline
    with those env settings (profile, v_max, a_max, k_p, ...) beside the baseline."""
    model: str = field(default="best", metadata={"choices": ("best", "final")})
    """Which model of each run: the best on the held-out tracks during training, or the final."""
    out: str | None = None
    """Output folder; default a new results/comparison__{time}. One that holds an earlier
    comparison's files needs --force."""
    force: bool = False
    """Remove an earlier comparison's files from --out (JSON, Markdown, episodes, pictures)
    before writing."""
    plots: bool = True
    """Draw bar charts and driven-path overlays (matplotlib)."""
    curves_only: bool = False
    """Only draw the runs' learning curves (OUT/curves.png, OUT/curves.json); no episodes."""
    progress: bool = False
    """Progress bars over episodes (stderr)."""


def parse_args(argv: Sequence[str] | None = None) -> Args:
    parser = build_parser(Args, "python -m train.compare", script_description(__doc__))
    return parse_dataclass(Args, argv, parser)


# ---------------------------------------------------------------------------- policies
@dataclass(frozen=True)
class Policy:
    """One row of the comparison: the baseline, or a group of runs (one model per run)."""

    label: str
    kind: str  # "baseline" or "agent"
    env_id: str
    env_kwargs: dict[str, Any]
    algo: str | None = None
    runs: tuple[str, ...] = ()
    seeds: tuple[int, ...] = ()

    def specs(self, model: str) -> list[tuple[str, str]]:
        """``(policy spec for run_episodes, run name)`` per run (the baseline: one)."""
        if self.kind == "baseline":
            return [("baseline", "baseline")]
        name = BEST_MODEL if model == "best" else FINAL_MODEL
        return [(str(Path(run) / name), Path(run).name) for run in self.runs]


def follower_policies(files: Sequence[str], baselines: Sequence[Policy]) -> list[Policy]:
    """One classical row per settings file and baseline: the baseline's env settings with the
    file's ``env_kwargs`` over them (the tuned follower drives the same tasks)."""
    rows = []
    for file in files:
        path = Path(file)
        try:
            settings = json.loads(path.read_text())["env_kwargs"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(
                f"followers: {file!r} is not a JSON file with an 'env_kwargs' object ({exc})"
            ) from None
        if not isinstance(settings, dict):
            raise ValueError(f"followers: 'env_kwargs' of {file!r} must be an object")
        settings = {k: v for k, v in settings.items() if k not in ("tasks", "disturbances")}
        for base in baselines:
            label = f"tuned follower ({path.parent.name or path.stem})"
            if len(baselines) > 1:
                label += f" / {base.label}"
            rows.append(
                dataclasses.replace(base, label=label, env_kwargs=base.env_kwargs | settings)
            )
    return rows


def group_key(cfg: RunConfig) -> str:
    """Runs with the same key differ only in their seed: algorithm, env, env settings,
    hyperparameters and budget."""
    return _canonical([cfg.algo, cfg.env_id, cfg.env_kwargs, cfg.hyperparams, cfg.total_timesteps])


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=str)


def _eval_kwargs(
    cfg: RunConfig, disturbances: str | None, extra: Mapping[str, Any]
) -> dict[str, Any]:
    kwargs = {k: v for k, v in cfg.env_kwargs.items() if k != "tasks"}
    if disturbances is not None:  # the named setting, without a training mix of clean episodes
        kwargs = {k: v for k, v in kwargs.items() if k not in TRAINING_ONLY_FIELDS}
        kwargs["disturbances"] = disturbances
    return kwargs | dict(extra)


def preset_drift(run: Path, cfg: RunConfig) -> str | None:
    """A note if the run's disturbance settings resolve differently now than when it trained
    (a preset changed in the library since), else ``None``."""
    meta_file = run / META_FILE
    if not meta_file.is_file():
        return None
    then = json.loads(meta_file.read_text()).get("disturbances")
    now = resolved_disturbances(cfg.env_kwargs)
    if then is None or then == now:
        return None
    changed = {k: (then.get(k), now[k]) for k in now if then.get(k) != now[k]}
    commit = (json.loads(meta_file.read_text()).get("git") or {}).get("commit") or "?"
    return (
        f"{run.name} trained at commit {commit[:10]} where its disturbance settings meant "
        f"something else; changed since (then, now): {changed}"
    )


def group_runs(
    runs: Sequence[str | Path],
    disturbances: str | None,
    model: str,
    extra: Mapping[str, Any] | None = None,
) -> tuple[list[Policy], list[Policy]]:
    """``(baselines, agent groups)`` for one evaluation condition.

    Runs with equal algorithm, env, env settings, hyperparameters and budget form a group;
    one baseline is made per distinct env setting of the groups (action settings aside).
    Evaluation settings (``extra``) under which a group's actions or observations mean something
    else than in its training raise ``ValueError`` (:func:`check_action_meaning`).
    """
    groups: dict[str, list[tuple[Path, RunConfig]]] = {}
    for run in runs:
        path = Path(run)
        try:
            cfg = RunConfig.load(path)
        except ValueError as exc:
            raise ValueError(f"runs: {exc}") from None
        name = BEST_MODEL if model == "best" else FINAL_MODEL
        if not (path / name).is_file():
            raise ValueError(f"runs: run {str(path)!r} has no {name} (is it still training?)")
        groups.setdefault(group_key(cfg), []).append((path, cfg))
    agents: list[Policy] = []
    for members in groups.values():
        cfg = members[0][1]
        kwargs = _eval_kwargs(cfg, disturbances, extra or {})
        # the members share their training settings (group_key): refuse evaluation settings
        # under which their actions or observations mean something else, before any runs
        check_action_meaning(
            str(members[0][0]), cfg.env_kwargs, EnvConfig.from_kwargs(**kwargs), "env_kwargs"
        )
        label = f"{cfg.algo} {cfg.env_kwargs.get('action', 'twist')}"
        trained = cfg.env_kwargs.get("disturbances", "none")
        if disturbances is not None and trained != disturbances:
            label += f" (trained: {trained})"
        agents.append(
            Policy(
                label=label,
                kind="agent",
                env_id=cfg.env_id,
                env_kwargs=kwargs,
                algo=cfg.algo,
                runs=tuple(str(p) for p, _ in members),
                seeds=tuple(c.seed for _, c in members),
            )
        )
    _unique_labels(agents)
    baselines: dict[str, Policy] = {}
    for agent in agents:
        settings = {k: v for k, v in agent.env_kwargs.items() if k not in ACTION_KEYS}
        key = _canonical([agent.env_id, settings])
        if key not in baselines:
            baselines[key] = Policy(
                label="baseline", kind="baseline", env_id=agent.env_id, env_kwargs=settings
            )
    base = list(baselines.values())
    if len(base) > 1:
        base = [dataclasses.replace(b, label=f"baseline #{i + 1}") for i, b in enumerate(base)]
    return base, agents


def _unique_labels(policies: list[Policy]) -> list[Policy]:
    seen: dict[str, int] = {}
    for i, p in enumerate(policies):
        n = seen.get(p.label, 0) + 1
        seen[p.label] = n
        if n > 1:
            policies[i] = dataclasses.replace(p, label=f"{p.label} #{n}")
    return policies


def matching_baseline(agent: Policy, baselines: Sequence[Policy]) -> Policy:
    settings = {k: v for k, v in agent.env_kwargs.items() if k not in ACTION_KEYS}
    return next(b for b in baselines if b.env_id == agent.env_id and b.env_kwargs == settings)


# ---------------------------------------------------------------------------- episodes
def run_policy(
    policy: Policy,
    tracks: Sequence[str],
    episodes: int,
    seeds: Sequence[int],
    model: str,
    traces: bool,
    progress: bool,
) -> list[dict[str, Any]]:
    """Records of every run of ``policy`` on every track and seed (traces: first seed only)."""
    records = []
    for spec, run_name in policy.specs(model):
        for source in tracks:
            tasks, names = track_source(source)
            for k, seed in enumerate(seeds):
                rs = run_episodes(
                    spec,
                    policy.env_id,
                    {**policy.env_kwargs, "tasks": tasks},
                    names,
                    episodes,
                    seed * SEED_STRIDE,
                    progress=progress,
                    label=policy.label,
                    algo=policy.algo,
                    record_path=traces and k == 0,
                )
                records += [{**r, "run": run_name, "eval_seed": seed} for r in rs]
    return records


# ---------------------------------------------------------------------------- statistics
def _mean_std(values: Sequence[float | None]) -> dict[str, float | int | None]:
    v = np.array([float(x) for x in values if x is not None])
    if v.size == 0:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": float(v.mean()), "std": float(v.std()), "n": int(v.size)}


def statistics(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Pooled, per-run and per-track statistics of one policy's records."""
    by_run: dict[str, list[Mapping[str, Any]]] = {}
    by_track: dict[str, list[Mapping[str, Any]]] = {}
    for r in records:
        by_run.setdefault(r["run"], []).append(r)
        by_track.setdefault(r["track"], []).append(r)
    pooled = {k: _mean_std([r.get(k) for r in records]) for k in METRICS}
    run_means = {
        run: {k: _mean_std([r.get(k) for r in rs])["mean"] for k in METRICS}
        for run, rs in by_run.items()
    }
    return {
        "episodes": len(records),
        "runs": sorted(by_run),
        "success_rate": float(np.mean([bool(r["success"]) for r in records])),
        "cvar10_max_path_error_mm": cvar([r["max_path_error_mm"] for r in records], CVAR_ALPHA),
        "metrics": pooled,
        "over_seeds": {k: _mean_std([m[k] for m in run_means.values()]) for k in METRICS},
        "per_run": run_means,
        "tracks": {
            name: {
                "episodes": len(rs),
                "success_rate": float(np.mean([bool(r["success"]) for r in rs])),
                **{k: _mean_std([r.get(k) for r in rs]) for k in KEY_METRICS},
            }
            for name, rs in by_track.items()
        },
    }


def versus(agent: Mapping[str, Any], baseline: Mapping[str, Any]) -> dict[str, float | None]:
    """Relative change of the agent's means against the baseline's [%] (negative: lower)."""
    out: dict[str, float | None] = {}
    for key in KEY_METRICS:
        a, b = agent["metrics"][key]["mean"], baseline["metrics"][key]["mean"]
        out[f"{key}_change_pct"] = None if a is None or not b else 100.0 * (a - b) / b
    a, b = agent["cvar10_max_path_error_mm"], baseline["cvar10_max_path_error_mm"]
    out["cvar10_max_path_error_mm_change_pct"] = 100.0 * (a - b) / b if b else None
    out["success_rate_diff"] = agent["success_rate"] - baseline["success_rate"]
    return out


# ---------------------------------------------------------------------------- output
def _fmt(value: float | None, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _pm(stat: Mapping[str, Any], digits: int = 2) -> str:
    if stat["mean"] is None:
        return "-"
    return f"{stat['mean']:.{digits}f} ± {stat['std']:.{digits}f}"


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


def markdown(result: Mapping[str, Any]) -> str:
    """The comparison as Markdown: one section per condition."""
    s = result["settings"]
    lines = [
        "# Comparison with the baseline",
        "",
        f"Tracks {', '.join(s['tracks'])}; {s['episodes']} episode(s) per track and seed; "
        f"evaluation seeds {s['seeds']}; {s['model']} model of each run; git "
        f"{(s['git']['commit'] or 'unknown')[:10]}{' (dirty)' if s['git']['dirty'] else ''}.",
        "Cells: mean ± std over all episodes (training seeds x evaluation seeds x episodes x "
        "tracks). CVaR10: mean of the worst 10 % of the episodes' maximum path deviation.",
    ]
    if s["env_kwargs"]:
        lines += ["", f"Env settings applied to every policy: `{json.dumps(s['env_kwargs'])}`."]
    lines += [f"\n**Note:** {note}" for note in result.get("notes", [])]
    for cond in result["conditions"]:
        policies = cond["policies"]
        labels = [p["label"] for p in policies]
        lines += ["", f"## {short_env_id(cond['env_id'])}, disturbances: {cond['disturbances']}"]
        lines += [""]
        rows = [
            ["training runs", *(str(len(p["stats"]["runs"])) if p["kind"] == "agent" else "-"
                                for p in policies)],
            ["episodes", *(str(p["stats"]["episodes"]) for p in policies)],
            ["success rate", *(_fmt(p["stats"]["success_rate"]) for p in policies)],
            ["CVaR10 max path error [mm]",
             *(_fmt(p["stats"]["cvar10_max_path_error_mm"]) for p in policies)],
        ]  # fmt: skip
        for key in METRICS:
            name = f"{key} [{metric_unit(key)}]" if metric_unit(key) else key
            rows.append([name, *(_pm(p["stats"]["metrics"][key]) for p in policies)])
        for key in (
            *(f"{k}_change_pct" for k in KEY_METRICS),
            "cvar10_max_path_error_mm_change_pct",
        ):
            rows.append(
                [f"{key.removesuffix('_change_pct')} vs baseline [%]",
                 *(_fmt(p["vs_baseline"].get(key), 1) if p.get("vs_baseline") else "-"
                   for p in policies)]
            )  # fmt: skip
        lines += _md_table(["metric", *labels], rows)
        tracks = list(dict.fromkeys(t for p in policies for t in p["stats"]["tracks"]))
        lines += ["", "Per track: RMS path error [mm] / max path error [mm] / transport time [s] "
                  "/ success rate (means).", ""]  # fmt: skip
        track_rows = []
        for t in tracks:
            cells = []
            for p in policies:
                st = p["stats"]["tracks"].get(t)
                cells.append(
                    "-" if st is None else
                    f"{_fmt(st['rms_path_error_mm']['mean'])} / "
                    f"{_fmt(st['max_path_error_mm']['mean'])} / "
                    f"{_fmt(st['transport_time_s']['mean'])} / {st['success_rate']:.2f}"
                )  # fmt: skip
            track_rows.append([t, *cells])
        lines += _md_table(["track", *labels], track_rows)
        multi = [p for p in policies if p["kind"] == "agent" and len(p["stats"]["runs"]) > 1]
        if multi:
            lines += ["", "Over training seeds: mean ± std of the per-run means.", ""]
            rows = [
                [k, *(_pm(p["stats"]["over_seeds"][k]) for p in multi)]
                for k in (*KEY_METRICS, "success")
            ]
            lines += _md_table(["metric", *(p["label"] for p in multi)], rows)
    return "\n".join(lines) + "\n"


def _safe(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text)


def plot_bars(cond: Mapping[str, Any], path: Path) -> Path:
    """One panel per key metric (and the CVaR), one bar per policy, error bar = std."""
    plt = pyplot()
    policies = cond["policies"]
    labels = [p["label"] for p in policies]
    panels = [*KEY_METRICS, "cvar10_max_path_error_mm", "success_rate"]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 3.6), squeeze=False)
    x = np.arange(len(labels))
    for ax, key in zip(axes[0], panels, strict=True):
        if key in KEY_METRICS:
            means = [p["stats"]["metrics"][key]["mean"] or np.nan for p in policies]
            stds = [p["stats"]["metrics"][key]["std"] or 0.0 for p in policies]
        else:
            means, stds = [p["stats"][key] for p in policies], [0.0] * len(policies)
        ax.bar(x, means, yerr=stds, capsize=3, color=[f"C{i}" for i in range(len(labels))])
        ax.set_xticks(x, labels, rotation=25, ha="right", fontsize=7)
        label = metric_axis_label("success" if key == "success_rate" else key)
        if key.startswith("cvar"):
            label = f"CVaR {CVAR_ALPHA:.0%}, max path deviation [mm]"
        ax.set_title(label.split(" [")[0], fontsize=8)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(f"{short_env_id(cond['env_id'])}, disturbances: {cond['disturbances']}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_paths(
    cond_name: str, records: Mapping[str, Sequence[Mapping[str, Any]]], out: Path
) -> list[Path]:
    """Driven paths of every policy over the reference, one picture per track."""
    written = []
    tracks = list(dict.fromkeys(r["track"] for rs in records.values() for r in rs))
    for track in tracks:
        per_policy = {
            label: [r for r in rs if r["track"] == track and r.get("trace")]
            for label, rs in records.items()
        }
        png = report.plot_track(track, per_policy, out / f"paths_{cond_name}_{_safe(track)}.png")
        if png is not None:
            written.append(png)
    return written


#: Validation metrics drawn as learning curves (keys of an ``evaluations.jsonl`` agent entry).
CURVE_METRICS = ("rms_path_error_mm", "success")


def learning_curves(runs: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Per group of runs (:func:`group_key`), each run's logged evaluations:
    ``{label: {"runs": [{"steps": [...], "minutes": [...], metric: [...]}, ...]}}``, the label
    naming the env, algorithm, action and disturbances. Runs without an evaluation log are
    left out."""
    groups: dict[str, dict[str, Any]] = {}
    labels: dict[str, str] = {}
    for run in runs:
        log = Path(run) / "evaluations.jsonl"
        if not log.is_file():
            continue
        lines = [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
        if not lines:
            continue
        cfg = RunConfig.load(run)
        key = group_key(cfg)
        if key not in labels:
            label = _group_label(cfg)
            same = sum(v == label or v.startswith(f"{label} #") for v in labels.values())
            labels[key] = label if not same else f"{label} #{same + 1}"
        curve = {
            "steps": [int(x["timesteps"]) for x in lines],
            "minutes": [float(x.get("time_s", np.nan)) / 60.0 for x in lines],
            **{m: [x["agent"][m] for x in lines] for m in CURVE_METRICS},
        }
        groups.setdefault(labels[key], {"runs": []})["runs"].append(curve)
    return groups


def _group_label(cfg: RunConfig) -> str:
    action = cfg.env_kwargs.get("action", "twist")
    setting = cfg.env_kwargs.get("disturbances", "none")
    return f"{short_env_id(cfg.env_id)} {cfg.algo} {action} ({setting})"


def plot_learning_curves(curves: Mapping[str, Mapping[str, Any]], path: Path) -> Path | None:
    """Median and range over each group's runs, against steps and wall-clock minutes (runs are
    aligned on their evaluation index: the same ``eval_freq`` gives the same steps)."""
    if not curves:
        return None
    plt = pyplot()
    fig, axes = plt.subplots(
        len(CURVE_METRICS), 2, figsize=(10, 3.2 * len(CURVE_METRICS)), squeeze=False
    )
    for label, group in curves.items():
        n = min(len(r["steps"]) for r in group["runs"])
        for row, metric in enumerate(CURVE_METRICS):
            values = np.array([r[metric][:n] for r in group["runs"]], dtype=float)
            med = np.median(values, axis=0)
            for col, x_key in enumerate(("steps", "minutes")):
                x = np.median(np.array([r[x_key][:n] for r in group["runs"]], dtype=float), 0)
                ax = axes[row][col]
                (line,) = ax.plot(x, med, label=f"{label}, {len(values)} runs")
                ax.fill_between(x, values.min(0), values.max(0), alpha=0.2, color=line.get_color())
                ax.set_xlabel("environment steps" if x_key == "steps" else "wall-clock minutes")
                ax.set_ylabel(metric.replace("_", " "))
                if metric.endswith("_mm"):
                    ax.set_yscale("log")
                ax.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle("validation tracks during training: median and range over training seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------- main
@dataclass(frozen=True)
class Condition:
    """The policies of one evaluation condition (a ``--disturbances`` value, one env id)."""

    env_id: str
    disturbances: str
    """The preset named (or the runs' own presets, joined by ``+``)."""
    baselines: list[Policy]
    policies: list[Policy]
    """The baselines, tuned followers and agent groups, in the order of the tables."""

    @property
    def name(self) -> str:
        return f"{short_env_id(self.env_id)}__{self.disturbances}"


@dataclass(frozen=True)
class Plan:
    """A comparison, its arguments checked (:func:`plan`)."""

    out: Path | None
    """The output folder (``None``: a new one under :data:`RESULTS_DIR`)."""
    earlier: list[Path]
    """An earlier comparison's files in ``out``, removed before writing (``--force``)."""
    conditions: list[Condition]
    curves: dict[str, dict[str, Any]]
    """The runs' learning curves (:func:`learning_curves`)."""


def earlier_files(out: Path) -> list[Path]:
    """The files of :data:`OUTPUT_FILES` in ``out`` (an earlier comparison's)."""
    if not out.is_dir():
        return []
    return sorted({p for pattern in OUTPUT_FILES for p in out.glob(pattern) if p.is_file()})


def plan(args: Args) -> Plan:
    """Check ``args`` and what they name (runs, tracks, followers, env settings, the output
    folder) before any episode is driven or any file written.

    Raises
    ------
    ValueError
        Naming the argument at fault.
    """
    if not args.runs:
        raise ValueError("runs must name at least one run folder")
    if args.episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {args.episodes}")
    if not args.seeds:
        raise ValueError("seeds must name at least one evaluation seed")
    if args.force and args.out is None:
        raise ValueError("force needs --out (the folder whose earlier comparison it replaces)")
    out = None if args.out is None else Path(args.out)
    earlier = [] if out is None else earlier_files(out)
    if earlier and not args.force:
        names = ", ".join(p.name for p in earlier[:3]) + (", ..." if len(earlier) > 3 else "")
        raise ValueError(
            f"out: {str(out)!r} holds an earlier comparison ({names}); pass --force to replace "
            "it, or another --out"
        )
    if out is not None and out.exists() and not out.is_dir():
        raise ValueError(f"out: {str(out)!r} is not a folder")
    if args.curves_only:
        curves = learning_curves(args.runs)
        if not curves:
            raise ValueError("curves_only: none of the runs has an evaluation log")
        return Plan(out, earlier, [], curves)
    for source in args.tracks:
        track_source(source)
    try:
        EnvConfig.from_kwargs(**args.env_kwargs)
    except ValueError as exc:
        raise ValueError(f"env_kwargs: {exc}") from None
    conditions = []
    settings: list[str | None] = [*args.disturbances] if args.disturbances else [None]
    for disturbances in settings:
        baselines, agents = group_runs(args.runs, disturbances, args.model, args.env_kwargs)
        followers = follower_policies(args.followers, baselines)
        for policy in followers:
            try:
                EnvConfig.from_kwargs(**policy.env_kwargs)
            except ValueError as exc:
                raise ValueError(f"followers: {exc}") from None
        by_env: dict[str, list[Policy]] = {}
        for p in (*baselines, *followers, *agents):
            by_env.setdefault(p.env_id, []).append(p)
        for env_id, policies in by_env.items():
            setting = disturbances or "+".join(
                sorted({p.env_kwargs.get("disturbances", "none") for p in policies})
            )
            conditions.append(Condition(env_id, setting, baselines, policies))
    return Plan(out, earlier, conditions, learning_curves(args.runs))


def compare(args: Args) -> dict[str, Any]:
    """Run the comparison of ``args``; writes the output files and returns the JSON data
    (``"written"``: the files, in the order written). Bad arguments raise ``ValueError``
    (:func:`plan`) before anything is written."""
    return run_plan(plan(args), args)


def run_plan(todo: Plan, args: Args) -> dict[str, Any]:
    """Carry out a comparison :func:`plan` made of ``args`` (see :func:`compare`)."""
    for path in todo.earlier:
        path.unlink()
    if todo.out is None:
        out = new_folder(RESULTS_DIR, "comparison")
    else:
        out = todo.out
        out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    curves = todo.curves
    if args.curves_only:
        png = plot_learning_curves(curves, out / "curves.png")
        written += [write_json(out / "curves.json", curves), *([png] if png else [])]
        return {
            "learning_curves": curves,
            "curves_plot": str(png),
            "out": str(out),
            "written": [str(p) for p in written],
        }
    episodes_file = out / "episodes.jsonl"
    episodes_file.write_text("")
    written.append(episodes_file)
    conditions = []
    for condition in todo.conditions:
        records: dict[str, list[dict[str, Any]]] = {}
        entries: list[dict[str, Any]] = []
        for p in condition.policies:
            rs = run_policy(
                p, args.tracks, args.episodes, args.seeds, args.model, args.plots, args.progress
            )
            records[p.label] = rs
            with episodes_file.open("a") as f:
                for r in rs:
                    line = {k: v for k, v in r.items() if k != "trace"}
                    f.write(json.dumps({"condition": condition.name, **line}) + "\n")
            entries.append(
                {
                    "label": p.label,
                    "kind": p.kind,
                    "algo": p.algo,
                    "env_kwargs": p.env_kwargs,
                    "runs": list(p.runs),
                    "training_seeds": list(p.seeds),
                    "stats": statistics(rs),
                }
            )
        for p, entry in zip(condition.policies, entries, strict=True):
            if p.kind == "agent":
                base = matching_baseline(p, condition.baselines)
                base_entry = next(e for e in entries if e["label"] == base.label)
                entry["baseline"] = base.label
                entry["vs_baseline"] = versus(entry["stats"], base_entry["stats"])
        cond: dict[str, Any] = {
            "env_id": condition.env_id,
            "disturbances": condition.disturbances,
            "policies": entries,
        }
        conditions.append(cond)
        if args.plots:
            pictures = [plot_bars(cond, out / f"bars_{condition.name}.png")]
            pictures += plot_paths(condition.name, records, out)
            summaries = {label: summarise(rs) for label, rs in records.items()}
            pictures.append(
                report.plot_comparison(
                    summaries, out / f"tracks_{condition.name}.png", env=condition.env_id
                )
            )
            cond["plots"] = [str(p) for p in pictures]
            written += pictures
    notes = [n for run in args.runs if (n := preset_drift(Path(run), RunConfig.load(run)))]
    result: dict[str, Any] = {
        "settings": {**dataclasses.asdict(args), "git": git_info()},
        "notes": notes,
        "conditions": conditions,
        "learning_curves": curves,
    }
    if args.plots and (png := plot_learning_curves(curves, out / "curves.png")) is not None:
        result["curves_plot"] = str(png)
        written.append(png)
    written.append(out / "comparison.json")
    written.append(out / "comparison.md")
    result["out"] = str(out)
    result["written"] = [str(p) for p in written]
    write_json(out / "comparison.json", result)
    atomic_write_text(out / "comparison.md", markdown(result))
    return result


def wrote_line(result: Mapping[str, Any]) -> str:
    """The closing line: the output folder and every file written into it."""
    out = Path(result["out"])
    names = [str(Path(p).relative_to(out)) for p in result["written"]]
    return f"wrote {len(names)} files to {out}: {', '.join(names)}"


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Compare as the command line ``argv`` says; a bad argument ends it with one ``error:``
    line (exit status 2) before anything is written."""
    args = parse_args(argv)
    with usage_errors():
        todo = plan(args)
    result = run_plan(todo, args)
    if not args.curves_only:
        print(markdown(result))
    print(wrote_line(result))
    return result


if __name__ == "__main__":
    main()
