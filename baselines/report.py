"""Tables and pictures of evaluation results (:mod:`baselines.evaluate`, :mod:`baselines.rollout`).

Tables are plain text. Pictures are PNG files drawn with matplotlib, imported only inside the
functions that draw (the ``render`` extra).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from robotino_gym.metrics import metric_axis_label
from robotino_gym.scripting import pyplot

#: Panels of :func:`plot_comparison` per task: tracking a timed reference is judged by how
#: closely it is followed (the thesis' three numbers); following a path, also by how fast.
COMPARISON_METRICS: dict[str, tuple[str, ...]] = {
    "SplineTracking": ("mse_path_mm2", "max_path_error_mm", "goal_error_mm"),
    "PathFollowing": ("transport_time_s", "rms_path_error_mm", "max_path_error_mm"),
}


def comparison_metrics(env: str) -> tuple[str, ...]:
    """The metrics that matter for ``env`` (an env id, with or without prefix and version)."""
    task = env.removeprefix("robotino_gym/").split("-")[0]
    if task not in COMPARISON_METRICS:
        raise ValueError(f"env must name one of {list(COMPARISON_METRICS)}, got {env!r}")
    return COMPARISON_METRICS[task]


# --------------------------------------------------------------------------- thesis numbers
#: Per-run results of the thesis' validation on the real robot (v_m 0.5 m/s, a_m 0.35 m/s^2,
#: k_p 8, dt 0.02 s), thesis appendix C, tables C.1-C.3 ("Fehlerbestimmung", runs 1-10):
#: mean squared path error [mm^2], maximum path deviation [mm], deviation at the goal [mm].
THESIS_RUNS: dict[int, dict[str, tuple[float, ...]]] = {
    1: {  # table C.1
        "mse_path_mm2": (85.46, 88.24, 90.61, 107.89, 83.35, 86.02, 83.22, 86.23, 83.19, 106.18),
        "max_path_error_mm": (17.73, 18.56, 19.11, 17.67, 19.05, 16.58, 18.65, 18.92, 17.56, 17.94),
        "goal_error_mm": (0.75, 0.53, 0.76, 0.90, 0.40, 0.56, 0.68, 0.81, 0.35, 1.04),
    },
    2: {  # table C.2
        "mse_path_mm2": (75.79, 107.82, 75.84, 75.08, 91.92, 74.60, 75.37, 74.55, 75.51, 76.03),
        "max_path_error_mm": (16.31, 17.39, 15.51, 15.11, 17.11, 14.79, 15.82, 14.73, 14.58, 15.40),
        "goal_error_mm": (0.40, 1.37, 0.27, 0.64, 0.45, 0.53, 0.53, 0.26, 0.77, 0.59),
    },
    3: {  # table C.3
        "mse_path_mm2": (
            116.89, 117.05, 115.07, 115.08, 115.92, 117.75, 118.07, 115.85, 114.67, 115.33
        ),
        "max_path_error_mm": (19.50, 19.24, 19.28, 20.44, 19.10, 20.43, 20.07, 20.11, 19.49, 18.80),
        "goal_error_mm": (0.74, 0.93, 0.83, 0.82, 0.50, 1.03, 0.73, 0.52, 0.43, 0.77),
    },
}  # fmt: skip

#: Ranges (min, max) over the ten runs per thesis track, as quoted in SPEC section 8 (from the
#: thesis' tables C.1-C.3).
THESIS_RANGES: dict[int, dict[str, tuple[float, float]]] = {
    1: {
        "mse_path_mm2": (83.2, 107.9),
        "max_path_error_mm": (16.6, 19.1),
        "goal_error_mm": (0.35, 1.04),
    },
    2: {
        "mse_path_mm2": (74.6, 107.8),
        "max_path_error_mm": (14.6, 17.4),
        "goal_error_mm": (0.26, 1.37),
    },
    3: {
        "mse_path_mm2": (114.7, 118.1),
        "max_path_error_mm": (18.8, 20.4),
        "goal_error_mm": (0.43, 1.03),
    },
}

#: The three numbers of the thesis' tables, with their row labels.
THESIS_METRICS: dict[str, str] = {
    "mse_path_mm2": "mean squared error [mm^2]",
    "max_path_error_mm": "max path deviation [mm]",
    "goal_error_mm": "goal deviation [mm]",
}
#: The simulated counterparts printed under each thesis metric: the thesis measured its
#: "Bahnfehler" as the distance between the robot's own (odometry) pose and the desired pose of
#: the time-indexed reference (sections 4.2.2, 6.3), so the first row is that; the second the
#: true distance to the nearest point of the path, which the robot could not measure.
THESIS_COUNTERPARTS: dict[str, tuple[tuple[str, str], ...]] = {
    "mse_path_mm2": (("mse_tracking_est_mm2", "est. vs ref."), ("mse_path_mm2", "true path")),
    "max_path_error_mm": (
        ("max_tracking_error_est_mm", "est. vs ref."),
        ("max_path_error_mm", "true path"),
    ),
    "goal_error_mm": (("goal_error_est_mm", "estimate"), ("goal_error_mm", "true")),
}

#: Columns of the summary table: (key, header, format).
SUMMARY_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("episodes", "runs", "{:d}"),
    ("success_rate", "success", "{:.0%}"),
    ("mse_path_mm2", "MSE mm^2", "{:.2f}"),
    ("rms_path_error_mm", "RMS mm", "{:.2f}"),
    ("max_path_error_mm", "max mm", "{:.2f}"),
    ("goal_error_mm", "goal mm", "{:.3f}"),
    ("rms_tracking_error_mm", "track mm", "{:.2f}"),
    ("rms_heading_error_deg", "head deg", "{:.3f}"),
    ("transport_time_s", "time s", "{:.2f}"),
    ("planned_time_s", "plan s", "{:.2f}"),
)


# --------------------------------------------------------------------------- tables
def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    widths = [
        max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)
    ]
    line = "  ".join(
        h.ljust(w) if i == 0 else h.rjust(w)
        for i, (h, w) in enumerate(zip(header, widths, strict=True))
    )
    out = [line, "-" * len(line)]
    for r in rows:
        out.append(
            "  ".join(
                c.ljust(w) if i == 0 else c.rjust(w)
                for i, (c, w) in enumerate(zip(r, widths, strict=True))
            )
        )
    return "\n".join(out)


def _cell(value: Any, fmt: str) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    return fmt.format(value)


def format_summary(summary: Mapping[str, Any], title: str | None = None) -> str:
    """One row per track of a :func:`baselines.rollout.summarise` result (means; max of max)."""
    header = ["track", *(h for _, h, _ in SUMMARY_COLUMNS)]
    rows = [
        [t["name"], *(_cell(t.get(k), f) for k, _, f in SUMMARY_COLUMNS)] for t in summary["tracks"]
    ]
    text = _table(header, rows)
    return f"{title}\n{text}" if title else text


def format_thesis_tables(records: Sequence[Mapping[str, Any]], track_order: Sequence[str]) -> str:
    """The layout of the thesis' tables C.1-C.3: per track, per run, beside the thesis' runs.

    ``track_order`` names the simulated tracks in the order of the thesis' tracks 1-3. Each table
    has one column per run (the simulated run ``i`` is episode ``i``) and, per metric, a row of
    simulated values and a row of the thesis' values, with their mean and range.
    """
    blocks = []
    for number, name in enumerate(track_order, start=1):
        runs = sorted((r for r in records if r["track"] == name), key=lambda r: r["episode"])
        thesis = THESIS_RUNS.get(number)
        n = max(len(runs), len(thesis["mse_path_mm2"]) if thesis else 0)
        header = ["", *(f"run {i + 1}" for i in range(n)), "mean", "min-max"]
        rows = []
        for key, label in THESIS_METRICS.items():
            fmt = "{:.2f}"
            for sim_key, what in THESIS_COUNTERPARTS[key]:
                sim = [float(r[sim_key]) for r in runs if r.get(sim_key) is not None]
                rows.append(
                    [f"{label} sim, {what}", *(_cell(v, fmt) for v in sim), *[""] * (n - len(sim)),
                     _cell(float(np.mean(sim)) if sim else None, fmt),
                     f"{min(sim):.2f}-{max(sim):.2f}" if sim else "-"]
                )  # fmt: skip
            if thesis:
                ref = thesis[key]
                lo, hi = THESIS_RANGES[number][key]
                rows.append(
                    [f"{label} thesis", *(_cell(v, fmt) for v in ref), *[""] * (n - len(ref)),
                     _cell(float(np.mean(ref)), fmt), f"{lo:g}-{hi:g}"]
                )  # fmt: skip
        ok = sum(bool(r["success"]) for r in runs)
        title = f"Track {number}: {name} (thesis table C.{number}); {ok}/{len(runs)} runs succeeded"
        blocks.append(f"{title}\n{_table(header, rows)}")
    return "\n\n".join(blocks)


#: Columns of the ablation table: (key of the pooled summary, header, format).
ABLATION_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("episodes", "runs", "{:d}"),
    ("success_rate", "success", "{:.0%}"),
    ("mse_path_mm2", "MSE mm^2", "{:.2f}"),
    ("max_path_error_mm", "max mm", "{:.2f}"),
    ("max_path_error_mm_mean", "mean max mm", "{:.2f}"),
    ("goal_error_mm", "goal mm", "{:.3f}"),
    ("mse_path_est_mm2", "MSE est", "{:.2f}"),
    ("goal_error_est_mm", "goal est", "{:.3f}"),
    ("rms_tracking_error_mm", "track rms", "{:.2f}"),
    ("max_tracking_error_mm_mean", "track max", "{:.2f}"),
    ("transport_time_s", "time s", "{:.2f}"),
)


def format_ablation(rows: Sequence[Mapping[str, Any]]) -> str:
    """One line per disturbance setting, all its episodes pooled: means, except ``max mm`` (the
    maximum). ``est``: measured on the robot's pose estimate; ``track``: the RMS and (mean)
    maximum distance to the time-indexed reference point."""
    header = ["disturbance", *(h for _, h, _ in ABLATION_COLUMNS)]
    body = [
        [row["setting"], *(_cell(row["overall"].get(k), f) for k, _, f in ABLATION_COLUMNS)]
        for row in rows
    ]
    return _table(header, body)


# --------------------------------------------------------------------------- pictures
def plot_track(
    name: str, runs: Mapping[str, Sequence[Mapping[str, Any]]], path: str | Path
) -> Path | None:
    """Field with the reference and the driven paths, and path deviation over time (fig. 6.1).

    ``runs`` maps a policy label to its records of this track that carry a trace (see
    :func:`baselines.rollout.run_episodes` with ``record_path=True``). Draws every episode of
    the first episode's task (random LLSF tasks differ per episode). Returns the PNG path, or
    ``None`` if no record has a trace.
    """
    traced = {label: [r for r in rs if r.get("trace")] for label, rs in runs.items()}
    traced = {label: rs for label, rs in traced.items() if rs}
    if not traced:
        return None
    plt = pyplot()
    from robotino_gym.envs.render import draw_field
    from robotino_gym.field import LLSFField

    first = next(iter(traced.values()))[0]
    task = first["task"]
    field_spec = first["trace"]["field"]
    field = LLSFField(side=field_spec["side"], facings_deg=tuple(field_spec["facings_deg"]))
    reference = np.asarray(first["trace"]["reference_path"])

    fig = plt.figure(figsize=(11, 8.5), constrained_layout=True)
    grid = fig.add_gridspec(2, 2, height_ratios=[2.2, 1.0])
    ax_field = fig.add_subplot(grid[0, 0])
    ax_zoom = fig.add_subplot(grid[0, 1])
    ax_dev = fig.add_subplot(grid[1, :])
    draw_field(ax_field, field)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    worst = (0.0, reference[0, :2])
    for ax in (ax_field, ax_zoom):
        ax.plot(reference[:, 0], reference[:, 1], "k--", lw=1.0, label="reference", zorder=4)
    for k, (label, rs) in enumerate(traced.items()):
        colour = colours[(k + 1) % len(colours)]
        for j, r in enumerate(x for x in rs if x["task"] == task):
            tr = r["trace"]
            driven = np.asarray(tr["driven_path"])
            dev = np.asarray(tr["path_deviation_mm"])
            kw = {"color": colour, "lw": 1.2 if j == 0 else 0.6, "alpha": 1.0 if j == 0 else 0.5}
            lab = f"{label} (driven)" if j == 0 else None
            ax_field.plot(driven[:, 0], driven[:, 1], zorder=5, label=lab, **kw)
            ax_zoom.plot(driven[:, 0], driven[:, 1], zorder=5, label=lab, **kw)
            ax_dev.plot(tr["time"], dev, label=f"{label}" if j == 0 else None, **kw)
            i = int(np.argmax(dev))
            if dev[i] > worst[0]:
                worst = (float(dev[i]), driven[i, :2])
    ax_field.plot(*reference[0, :2], "go", ms=5, zorder=6, label="start")
    ax_field.plot(*reference[-1, :2], "rs", ms=5, zorder=6, label="goal")
    ax_field.legend(loc="upper right", fontsize=7)
    ax_field.set_title(f"{name}: reference and driven path")
    centre, half = worst[1], max(0.03, 4e-3 * worst[0])
    ax_zoom.set_xlim(centre[0] - half, centre[0] + half)
    ax_zoom.set_ylim(centre[1] - half, centre[1] + half)
    ax_zoom.set_aspect("equal")
    ax_zoom.set_title(f"zoom at the largest deviation ({worst[0]:.1f} mm)")
    ax_zoom.set_xlabel("x [m]")
    ax_zoom.set_ylabel("y [m]")
    ax_zoom.legend(loc="best", fontsize=7)
    ax_dev.set_xlabel("time [s]")
    ax_dev.set_ylabel("path deviation [mm]")
    ax_dev.grid(True, alpha=0.3)
    ax_dev.legend(loc="upper right", fontsize=7)
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_comparison(
    summaries: Mapping[str, Mapping[str, Any]],
    path: str | Path,
    env: str = "SplineTracking-v1",
    metrics: Sequence[str] | None = None,
) -> Path:
    """Grouped bar chart: per metric one panel, per track a group, per policy (or setting) a bar.

    ``summaries`` maps a label to a :func:`baselines.rollout.summarise` result; ``metrics``
    default to those that matter for ``env`` (:func:`comparison_metrics`). Each panel is titled
    with what its metric measures and its y axis carries the unit.
    """
    metrics = comparison_metrics(env) if metrics is None else tuple(metrics)
    plt = pyplot()
    labels = list(summaries)
    tracks: list[str] = []
    for s in summaries.values():
        tracks += [t["name"] for t in s["tracks"] if t["name"] not in tracks]
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.5 * len(metrics), 4.0), squeeze=False)
    width = 0.8 / max(1, len(labels))
    x = np.arange(len(tracks))
    for ax, key in zip(axes[0], metrics, strict=True):
        for k, label in enumerate(labels):
            by_name = {t["name"]: t for t in summaries[label]["tracks"]}
            values = [by_name.get(n, {}).get(key, np.nan) for n in tracks]
            ax.bar(x + (k - (len(labels) - 1) / 2) * width, values, width, label=label)
        ax.set_xticks(x, tracks, rotation=20, ha="right", fontsize=7)
        label = metric_axis_label(key)
        ax.set_title(label.split(" [")[0], fontsize=9)
        ax.set_ylabel(label)
        ax.set_xlabel("track")
        ax.grid(True, axis="y", alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(env.removeprefix("robotino_gym/"), fontsize=10)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_ablation(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """Horizontal bars per disturbance setting (all episodes pooled), log scale, with the span of
    the thesis' real-robot results (tables C.1-C.3, all three tracks) shaded."""
    plt = pyplot()
    metrics = (
        ("mse_path_mm2", "mean squared path error [mm^2]"),
        ("max_path_error_mm_mean", "max path deviation [mm] (mean over runs)"),
        ("goal_error_mm", "goal deviation [mm]"),
    )
    thesis_key = {"max_path_error_mm_mean": "max_path_error_mm"}
    labels = [f"{r['policy']}: {r['setting']}" if r.get("policy") != "baseline" else r["setting"]
              for r in rows]  # fmt: skip
    y = np.arange(len(rows))[::-1]
    fig, axes = plt.subplots(1, 3, figsize=(15, 0.35 * len(rows) + 1.6), sharey=True)
    for ax, (key, title) in zip(axes, metrics, strict=True):
        values = [max(float(r["overall"].get(key) or np.nan), 1e-3) for r in rows]
        ax.barh(y, values, color="#4c72b0")
        spans = [THESIS_RANGES[n][thesis_key.get(key, key)] for n in THESIS_RANGES]
        ax.axvspan(min(s[0] for s in spans), max(s[1] for s in spans), color="#dd8452",
                   alpha=0.3, label="thesis, real robot")  # fmt: skip
        ax.set_xscale("log")
        ax.set_title(title, fontsize=9)
        ax.grid(True, axis="x", alpha=0.3, which="both")
    axes[0].set_yticks(y, labels, fontsize=8)
    axes[0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
