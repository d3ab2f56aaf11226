"""The experiment's outputs: ``summary.json``, the result tables in the paper's format (Markdown; one column
per registered method), the report of each method that acts on diagnoses (one JSON line per diagnosed
rejection, ``<method>_report_<jpt>.jsonl``) and PNG plots (pi_i(v) curves per cause, a top-down map of the
attempted plans in the deployment world, attempts per iteration)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pandas as pd

from robot.experiment.config import DEPLOYMENT_WORLD, ExperimentConfig
from robot.experiment.episodes import EpisodeStore
from robot.experiment.methods import METHODS
from robot.experiment.planner import JPT_SETTINGS
from robot.worlds.loader import World, load_world

ROWS = (  # (metric, label, digits) in the order of the paper's tables
    ("successful_plans", "Successful plans", 1),
    ("failed_iterations", "Failed iterations (cap reached)", 1),
    ("total_failed_attempts", "Total failed attempts", 1),
    ("recovery_attempts", "Recovery attempts", 1),
    ("corrected_attempts", "Corrected attempts", 1),
    ("avg_attempts_per_recovery", "Avg. attempts per recovery", 2),
    ("avg_time_per_recovery_s", "Avg. time per recovery (ms)", 1),
    ("max_attempts", "Max attempts in one iteration", 1),
    ("tester_calls", "Tester calls", 1),
    ("out_of_support", "Out-of-support rejections", 1),
)
TITLES = {"high": "High-quality JPT", "degraded": "Degraded JPT"}


def _cell(stat: dict[str, Any], digits: int, scale: float = 1.0) -> str:
    if stat["mean"] is None:
        return "n/a"
    text = f"{stat['mean'] * scale:.{digits}f}"
    if stat["ci95"] is not None:
        low, high = (v * scale for v in stat["ci95"])
        text += f" [{low:.{digits}f}, {high:.{digits}f}]"
    return text


def _row(cells: list[str]) -> str:
    """A Markdown table row; an empty cell is written as a single space."""
    return "|" + "|".join(f" {cell} " if cell else " " for cell in cells) + "|"


def table(summary: dict[str, Any], name: str) -> str:
    """The Markdown table of one JPT: a metric per row, a column per registered method (means with [95% CI]
    over seeds), and the retry-attempt reduction of each method that has a reference."""
    setting = JPT_SETTINGS[name]
    runs = summary[name]
    methods = list(METHODS)
    n_seeds = runs[methods[0].name]["tester_calls"]["n_seeds"]
    lines = [
        f"**{TITLES[name]}** (precision {setting.precision}, min_samples_leaf {setting.min_samples_leaf}, "
        f"training noise sigma {setting.noise} m; {summary['settings']['iterations']} iterations, "
        f"mean [95% CI] over {n_seeds} seeds)",
        "",
        _row(["Metric", *(method.label for method in methods)]),
        _row(["---", *("---:" for _ in methods)]),
    ]
    for metric, label, digits in ROWS:
        scale = 1000.0 if metric.endswith("_s") else 1.0
        lines.append(_row([label, *(_cell(runs[method.name][metric], digits, scale) for method in methods)]))
    reductions = [_cell(runs[m.reduction_key], 1) if m.reference is not None else "" for m in methods]
    lines.append(_row(["Retry-attempt reduction (%)", *reductions]))
    return "\n".join(lines)


def tables(summary: dict[str, Any]) -> str:
    return "\n\n".join(table(summary, name) for name in summary["settings"]["jpts"]) + "\n"


def write_summary(summary: dict[str, Any], path: Path) -> None:
    path.write_text(json.dumps(_finite(summary), indent=2) + "\n")


def _finite(value: Any) -> Any:
    """JSON-safe copy: non-finite floats become null."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_diagnosis_report(episodes: pd.DataFrame, path: Path) -> int:
    """One JSON line per rejection of ``episodes`` (one method's) that carries a diagnosis; returns the line
    count."""
    diagnosed = episodes[episodes["diagnosis"].notna()]
    with path.open("w") as stream:
        for row in diagnosed.itertuples(index=False):
            stream.write(
                json.dumps(
                    {
                        "plan_id": row.plan_id,
                        "jpt": row.jpt,
                        "seed": row.seed,
                        "iteration": row.iteration,
                        "attempt": row.attempt,
                        "first_failing_stage": row.first_failing_stage,
                        "plan": {
                            "pick_arm": row.pick_arm,
                            "pick_approach_x": row.pick_approach_x,
                            "pick_approach_y": row.pick_approach_y,
                            "place_approach_x": row.place_approach_x,
                            "place_approach_y": row.place_approach_y,
                        },
                        "diagnosis": json.loads(row.diagnosis),
                    }
                )
                + "\n"
            )
    return len(diagnosed)


def _pyplot():
    import matplotlib  # lazy: matplotlib only when plots are drawn (--no-plots runs never load it)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: as above, after choosing the Agg backend

    return plt


def plot_curves(curves: dict[str, tuple[Any, Any, list[str] | None]], path: Path, title: str) -> None:
    """pi_i(v) = P(success | do(cause_i = v)), one panel per cause (bars for a symbolic cause)."""
    plt = _pyplot()
    figure, axes = plt.subplots(1, len(curves), figsize=(3.2 * len(curves), 3.0), squeeze=False)
    for axis, (cause, (values, probability, names)) in zip(axes[0], curves.items(), strict=True):
        if names is not None:
            axis.bar(names, probability.tolist(), color="tab:blue")
        else:
            axis.plot(values.tolist(), probability.tolist(), color="tab:blue")
        axis.set(title=cause, xlabel="v", ylim=(0, 1.05))
    axes[0][0].set_ylabel("P(z >= tau | do(cause = v))")
    figure.suptitle(title)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def plot_plan_map(per_method: dict[str, pd.DataFrame], world: World, path: Path, title: str) -> None:
    """Top-down maps (one panel per method) of the world's boxes and every attempted plan's two approach
    points (circles: counter, squares: table): passed green, failed red, corrected outlined blue."""
    plt = _pyplot()
    figure, axes = plt.subplots(1, len(per_method), figsize=(6.5 * len(per_method), 6), squeeze=False)
    for axis, (method, episodes) in zip(axes[0], per_method.items(), strict=True):
        for box in world.boxes:
            corners = box.corners()[[0, 2, 6, 4, 0], :2]
            axis.fill(corners[:, 0], corners[:, 1], color="0.8", edgecolor="0.4", linewidth=0.8)
        passed, corrected = episodes["passed"].to_numpy(), episodes["corrected"].to_numpy()
        for prefix, marker in (("pick", "o"), ("place", "s")):
            x, y = episodes[f"{prefix}_approach_x"].to_numpy(), episodes[f"{prefix}_approach_y"].to_numpy()
            axis.scatter(x[~passed], y[~passed], s=6, marker=marker, color="tab:red", alpha=0.5, linewidths=0)
            axis.scatter(x[passed], y[passed], s=6, marker=marker, color="tab:green", alpha=0.5, linewidths=0)
            axis.scatter(
                x[corrected],
                y[corrected],
                s=14,
                marker=marker,
                facecolors="none",
                edgecolors="tab:blue",
                linewidths=0.6,
            )
        axis.scatter([], [], color="tab:green", label="passed")
        axis.scatter([], [], color="tab:red", label="failed")
        axis.scatter([], [], facecolors="none", edgecolors="tab:blue", label="corrected")
        axis.set(title=f"{method}: {len(episodes)} attempts", xlabel="x (m)", ylabel="y (m)", aspect="equal")
        axis.legend(loc="upper left", fontsize=8)
    figure.suptitle(title)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def plot_attempts(per_method: dict[str, pd.DataFrame], path: Path, title: str, max_attempts: int) -> None:
    """Histogram of attempts per iteration, methods side by side."""
    plt = _pyplot()
    figure, axis = plt.subplots(figsize=(6, 3.5))
    width = 0.8 / len(per_method)
    offsets = [(k - (len(per_method) - 1) / 2) * width for k in range(len(per_method))]
    for offset, (method, episodes) in zip(offsets, per_method.items(), strict=True):
        attempts = episodes.groupby(["seed", "iteration"]).size()
        counts = attempts.value_counts().reindex(range(1, max_attempts + 1), fill_value=0)
        axis.bar([k + offset for k in counts.index], counts.to_numpy(), width=width, label=method)
    axis.set(title=title, xlabel="attempts in the iteration", ylabel="iterations (all seeds)")
    axis.set_xticks(range(1, max_attempts + 1))
    axis.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def write_reports(
    store: EpisodeStore, config: ExperimentConfig, summary: dict[str, Any], models: dict[str, dict]
) -> dict[str, Path]:
    """Every output file into ``config.out``; returns their paths by kind."""
    out = Path(config.out)
    paths = {"summary": out / "summary.json", "tables": out / "tables.md"}
    write_summary(summary, paths["summary"])
    paths["tables"].write_text(tables(summary))
    world = load_world(DEPLOYMENT_WORLD)
    for name in config.jpts:
        runs = {m: store.episodes(f"{name}/{m}") for m in METHODS.names()}
        runs = {
            m: e[(e["iteration"] < config.iterations) & (e["seed"] < config.seeds)] for m, e in runs.items()
        }
        for method in METHODS:
            if method.diagnoses:
                key = f"{method.name}_report_{name}"
                paths[key] = out / f"{key}.jsonl"
                write_diagnosis_report(runs[method.name], paths[key])
        if not config.plots:
            continue
        curves = getattr(models[name]["diagnoser"], "curves", None)
        if curves is not None:
            paths[f"pi_curves_{name}"] = out / f"pi_curves_{name}.png"
            plot_curves(curves(), paths[f"pi_curves_{name}"], f"{TITLES[name]}: interventional success")
        paths[f"plan_map_{name}"] = out / f"plan_map_{name}.png"
        plot_plan_map(
            runs, world, paths[f"plan_map_{name}"], f"{TITLES[name]}: attempted plans in the {world.name}"
        )
        paths[f"attempts_{name}"] = out / f"attempts_{name}.png"
        plot_attempts(
            runs, paths[f"attempts_{name}"], f"{TITLES[name]}: attempts per iteration", config.max_attempts
        )
    return paths
