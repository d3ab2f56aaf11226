"""The experiment's outputs: ``summary.json``, the result tables in the paper's format (Markdown; one column
per method of the run) with the anatomy tables, the report of each method that acts on diagnoses (one JSON
line per diagnosed rejection, ``<method>_report_<jpt>.jsonl``) and PNG plots (pi_i(v) curves per cause, a
top-down map of the attempted plans in the deployment world, attempts per iteration, failed attempts per
100 iterations over the run)."""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from robot.experiment.anatomy import RULES
from robot.experiment.config import ExperimentConfig
from robot.experiment.episodes import EpisodeStore
from robot.experiment.methods import METHODS, reduction_key
from robot.experiment.training import JPT_SETTINGS
from robot.worlds.loader import World, as_world
from torch_causal_pc.core.files import atomic_write

ROWS = (  # (metric, label, digits) in the order of the paper's tables
    ("successful_plans", "Successful plans", 1),
    ("failed_iterations", "Failed iterations (cap reached)", 1),
    ("total_failed_attempts", "Total failed attempts", 1),
    ("recovery_attempts", "Recovery attempts", 1),
    ("corrected_attempts", "Corrected attempts", 1),
    ("avg_attempts_per_recovery", "Avg. attempts per recovery", 2),
    ("avg_time_per_recovery_s", "Avg. time per recovery (ms)", 1),
    ("learning_time_s", "Learning time (ms)", 1),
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
    """The Markdown table of one JPT: a metric per row, a column per method of the run (means with [95% CI]
    over seeds), a row per reference method with the retry-attempt reduction against it, then the anatomy."""
    setting = JPT_SETTINGS[name]
    runs = summary[name]
    methods = [m for m in METHODS if m.name in summary["settings"]["methods"]]
    n_seeds = runs[methods[0].name]["tester_calls"]["n_seeds"]
    lines = [
        f"**{TITLES[name]}** (precision {setting.precision}, min_samples_leaf {setting.min_samples_leaf}, "
        f"training noise sigma {setting.noise} m; {summary['settings']['iterations']} iterations, "
        + (f"mean [95% CI] over {n_seeds} seeds)" if n_seeds > 1 else "one seed, so no interval)"),
        "",
        _row(["Metric", *(method.label for method in methods)]),
        _row(["---", *("---:" for _ in methods)]),
    ]
    for metric, label, digits in ROWS:
        scale = 1000.0 if metric.endswith("_s") else 1.0
        lines.append(_row([label, *(_cell(runs[method.name][metric], digits, scale) for method in methods)]))
    for reference in [m for m in methods if any(m.name in other.references for other in methods)]:
        key = reduction_key(reference.name)
        cells = [_cell(runs[m.name][key], 1) if key in runs[m.name] else "" for m in methods]
        lines.append(_row([f"Retry-attempt reduction vs {reference.label} (%)", *cells]))
    anatomy = runs.get("anatomy")
    if anatomy:
        lines += ["", anatomy_tables(anatomy, methods, summary["settings"].get("prior_weight") == "auto")]
    return "\n".join(lines)


KIND_LABELS = (("first", "First attempts"), ("retry", "Unconstrained retries"), ("corrected", "Corrected"))


def anatomy_tables(anatomy: dict[str, Any], methods: list, chosen_weights: bool = False) -> str:
    """The anatomy (``robot.experiment.anatomy``) as Markdown: failed attempts by stage and by kind of attempt,
    and pass rates per method, the latter also per block of iterations where a run has several, the prior
    weights the adaptive methods chose (``chosen_weights``: the run chose them, ``--prior-weight auto``), and
    what one cause alone would have fixed."""
    stages = sorted({s for m in methods for s in anatomy["stages"][m.name]},
                    key=lambda s: -max(anatomy["stages"][m.name].get(s, 0.0) for m in methods))
    lines = ["*Failed attempts by first failing stage (mean per seed)*", "",
             _row(["Stage", *(m.label for m in methods)]), _row(["---", *("---:" for _ in methods)])]
    lines += [_row([s, *(f"{anatomy['stages'][m.name].get(s, 0.0):.1f}" for m in methods)]) for s in stages]
    lines += ["", "*Failed attempts by kind of attempt (mean per seed)*", "",
              _row(["Attempt", *(m.label for m in methods)]), _row(["---", *("---:" for _ in methods)])]
    lines += [_row([label, *(f"{anatomy['kinds'][m.name][kind]:.1f}" for m in methods)]) for kind, label in KIND_LABELS]
    lines += ["", "*Pass rate by kind of attempt (attempts)*", "",
              _row(["Attempt", *(m.label for m in methods)]), _row(["---", *("---:" for _ in methods)])]
    predicted = anatomy.get("predicted_correction_success", {})
    if predicted:
        cells = [_percent(predicted.get(m.name)) for m in methods]
        lines_predicted = [_row(["Corrected, as the model predicted", *cells])]
    else:
        lines_predicted = []
    fresh = anatomy.get("predicted_fresh_success")
    if fresh is not None:  # the training JPT's planner: the methods that do not adapt
        cells = ["n/a" if m.adapts else _percent(fresh) for m in methods]
        lines_predicted.insert(0, _row(["Unconstrained, as the model predicted", *cells]))
    for kind, label in KIND_LABELS:
        cells = []
        for m in methods:
            rate = anatomy["pass_rates"][m.name][kind]
            cells.append("n/a" if rate["pass_rate"] is None else f"{_percent(rate['pass_rate'])} ({rate['attempts']})")
        lines.append(_row([label, *cells]))
    lines += lines_predicted
    lines += _block_table(anatomy.get("blocks", {}), methods)
    if chosen_weights:
        lines += _prior_weight_table(anatomy.get("prior_weights", {}), anatomy.get("blocks", {}), methods)
    single = anatomy.get("single_cause")
    if single:
        lines += ["", f"*One cause moved alone to the centre of its recommended cell, the rest kept "
                      f"({single['plans']} rejected unconstrained plans)*", "",
                  _row(["Moved cause", "Fixed"]), _row(["---", "---:"])]
        lines += [_row([c, _percent(share)]) for c, share in single["fixed_by_cause"].items()]
        lines.append(_row(["the best single cause", _percent(single["fixed_by_best_cause"])]))
        for rule in RULES:
            named = single[rule]
            gain = "n/a" if named["mean_repair_gain"] is None else f"{named['mean_repair_gain']:.3f}"
            lines.append(_row([f"the primary cause, rule {rule} (mean predicted gain {gain})",
                               _percent(named["fixed_by_named_cause"])]))
    lines += _own_diagnoses_table(anatomy.get("own_diagnoses", {}), methods)
    return "\n".join(lines)


def _own_diagnoses_table(by_method: dict[str, dict | None], methods: list) -> list[str]:
    """What one cause moved alone would have fixed on each diagnosing method's own diagnoses, against what
    the attempt that followed them did (``robot.experiment.anatomy.own_diagnoses``)."""
    shown = [m for m in methods if by_method.get(m.name)]
    if not shown:
        return []
    own = {m.name: by_method[m.name] for m in shown}
    plans = ", ".join(f"{m.label} {own[m.name]['plans']}" for m in shown)
    causes = list(dict.fromkeys(c for m in shown for c in own[m.name]["fixed_by_cause"]))

    def row(label: str, value: Callable[[dict], float | None]) -> str:
        return _row([label, *(_percent(value(own[m.name])) for m in shown)])

    return [
        "", f"*One cause moved alone, on each method's own diagnoses (the circuit it held then; {plans} diagnosed "
            "rejections): share of them fixed, and what the attempt that followed did*", "",
        _row(["Moved cause", *(m.label for m in shown)]), _row(["---", *("---:" for _ in shown)]),
        *(row(cause, lambda d, c=cause: d["fixed_by_cause"].get(c)) for cause in causes),
        row("the best single cause", lambda d: d["fixed_by_best_cause"]),
        row("the primary cause it named", lambda d: d["fixed_by_named_cause"]),
        *(row(f"the cause rule {rule} names among the implicated", lambda d, r=rule: _among(d, r)) for rule in RULES),
        row("the attempt that followed (passed)", lambda d: d["followed_pass_rate"]),
        row("rejections whose verdict vouched for part of the plan", lambda d: d["vouched"]["share"]),
        row("there: the best single cause", lambda d: d["vouched"]["fixed_by_best_cause"]),
        row("there: the primary cause it named", lambda d: d["vouched"]["fixed_by_named_cause"]),
        *(row(f"there: the cause rule {rule} names among the implicated", lambda d, r=rule: _among(d["vouched"], r))
          for rule in RULES),
        row("there: the attempt that followed (passed)", lambda d: d["vouched"]["followed_pass_rate"]),
    ]


def _among(shares: dict, rule: str) -> float | None:
    """The share fixed by the cause ``rule`` names among the implicated (None in summaries written before
    it was measured)."""
    return shares.get("fixed_among_implicated", {}).get(rule)


def _percent(share: float | None) -> str:
    return "n/a" if share is None else f"{100 * share:.1f}%"


def _block_table(by_method: dict[str, list], methods: list) -> list[str]:
    """The per-block anatomy as Markdown rows (nothing where the run is a single block)."""
    if not by_method or len(next(iter(by_method.values()))) < 2:
        return []

    def cell(method, k: int) -> str:
        own = by_method[method.name][k]
        retry, corrected = (_percent(own["pass_rates"][kind]["pass_rate"]) for kind in ("retry", "corrected"))
        return f"{own['failed_per_seed']:.1f} ({retry} / {corrected})"

    return _per_block("*By block of iterations (the adaptive methods' refit interval): failed attempts per seed; "
                      "pass rate of unconstrained retries / of corrected attempts*",
                      by_method[methods[0].name], methods, cell)


def _prior_weight_table(by_method: dict[str, list], blocks: dict[str, list], methods: list) -> list[str]:
    """The prior weight each adaptive method held at the end of each block as Markdown rows: median over
    seeds [min, max] (nothing where no adaptive method ran)."""
    adaptive = [m for m in methods if m.name in by_method]
    if not adaptive:
        return []

    def cell(method, k: int) -> str:
        held = [w for w in by_method[method.name][k] if w is not None]
        return f"{statistics.median(held):.3g} [{min(held):.3g}, {max(held):.3g}]" if held else "n/a"

    return _per_block("*Prior weight a0 chosen by `--prior-weight auto`, as held at the end of each block: median "
                      "over seeds [min, max]*", blocks[adaptive[0].name], adaptive, cell)


def _per_block(caption: str, blocks: list[dict], methods: list, cell: Callable[[Any, int], str]) -> list[str]:
    """A Markdown table after a blank line and ``caption``: a row per block of ``blocks`` (its iterations), a
    column per method, ``cell(method, k)`` for block k."""
    lines = ["", caption, "", _row(["Iterations", *(m.label for m in methods)]),
             _row(["---", *("---:" for _ in methods)])]
    for k, block in enumerate(blocks):
        first, last = block["iterations"]
        lines.append(_row([f"{first}-{last}", *(cell(m, k) for m in methods)]))
    return lines


def tables(summary: dict[str, Any]) -> str:
    return "\n\n".join(table(summary, name) for name in summary["settings"]["jpts"]) + "\n"


def write_summary(summary: dict[str, Any], path: Path) -> None:
    text = json.dumps(_finite(summary), indent=2) + "\n"
    atomic_write(path, lambda temporary: temporary.write_text(text))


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
    lines = []
    for row in diagnosed.itertuples(index=False):
        lines.append(json.dumps({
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
        }) + "\n")
    atomic_write(path, lambda temporary: temporary.write_text("".join(lines)))
    return len(diagnosed)


def _pyplot():
    import matplotlib  # lazy: matplotlib only when plots are drawn (--no-plots runs never load it)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: as above, after choosing the Agg backend

    return plt


def plot_curves(curves: dict[str, tuple[Any, Any, list[str] | None]], path: Path, title: str, tau: float,
                frame: str) -> None:
    """pi_i(v) = P(success | do(cause_i = v)), one panel per cause (bars for a symbolic cause); values in
    ``frame``'s coordinates (m), success = z >= ``tau``."""
    plt = _pyplot()
    figure, axes = plt.subplots(1, len(curves), figsize=(3.2 * len(curves), 3.0), squeeze=False)
    for axis, (cause, (values, probability, names)) in zip(axes[0], curves.items(), strict=True):
        if names is not None:
            axis.bar(names, probability.tolist(), color="tab:blue")
        else:
            axis.plot(values.tolist(), probability.tolist(), color="tab:blue")
        axis.set(title=cause, xlabel=f"{cause} ({frame} frame)" + ("" if names is not None else ", m"),
                 ylim=(0, 1.05))
    axes[0][0].set_ylabel(f"P(success | do(cause = v)), tau = {tau} m")
    figure.suptitle(title)
    figure.tight_layout()
    atomic_write(path, lambda temporary: figure.savefig(temporary, dpi=110))
    plt.close(figure)


def plot_plan_map(per_method: dict[str, pd.DataFrame], world: World, path: Path, title: str) -> None:
    """Top-down maps (one panel per method) of the world's boxes and every attempted plan's two approach
    points (circles: counter approach, squares: table approach): passed green, failed red; corrected
    attempts are drawn larger, in a darker shade of their verdict's colour."""
    plt = _pyplot()
    figure, axes = plt.subplots(1, len(per_method), figsize=(6.5 * len(per_method), 6.4), squeeze=False)
    colours = {(True, False): "tab:green", (False, False): "tab:red", (True, True): "darkgreen",
               (False, True): "darkred"}
    for axis, (method, episodes) in zip(axes[0], per_method.items(), strict=True):
        for box in world.boxes:
            corners = box.corners()[[0, 2, 6, 4, 0], :2]
            axis.fill(corners[:, 0], corners[:, 1], color="0.8", edgecolor="0.4", linewidth=0.8)
        passed, corrected = episodes["passed"].to_numpy(), episodes["corrected"].to_numpy()
        for prefix, marker in (("pick", "o"), ("place", "s")):
            x, y = episodes[f"{prefix}_approach_x"].to_numpy(), episodes[f"{prefix}_approach_y"].to_numpy()
            for (ok, fixed), colour in colours.items():
                keep = (passed == ok) & (corrected == fixed)
                axis.scatter(x[keep], y[keep], s=16 if fixed else 6, marker=marker, color=colour,
                             alpha=0.8 if fixed else 0.45, linewidths=0)
        for (ok, fixed), colour in colours.items():
            label = ("passed" if ok else "failed") + (", corrected" if fixed else "")
            axis.scatter([], [], color=colour, s=16 if fixed else 8, label=label)
        axis.scatter([], [], marker="o", color="0.3", s=8, label="counter approach")
        axis.scatter([], [], marker="s", color="0.3", s=8, label="table approach")
        axis.set(title=f"{method}: {len(episodes)} attempts", xlabel="x (m)", ylabel="y (m)", aspect="equal")
        axis.legend(loc="upper left", fontsize=7)
    figure.suptitle(title)
    figure.tight_layout()
    atomic_write(path, lambda temporary: figure.savefig(temporary, dpi=110, bbox_inches="tight"))
    plt.close(figure)


def plot_attempts(per_method: dict[str, pd.DataFrame], path: Path, title: str, max_attempts: int) -> None:
    """Iterations by number of attempts, methods side by side; the last bar is split into iterations that
    passed at the cap's attempt (solid) and those that reached the cap without a pass (hatched)."""
    plt = _pyplot()
    figure, axis = plt.subplots(figsize=(6.5, 3.6))
    width = 0.8 / len(per_method)
    offsets = [(k - (len(per_method) - 1) / 2) * width for k in range(len(per_method))]
    for offset, (method, episodes) in zip(offsets, per_method.items(), strict=True):
        groups = episodes.groupby(["seed", "iteration"])
        attempts, passed = groups.size(), groups["passed"].any()
        counts = attempts[passed].value_counts().reindex(range(1, max_attempts + 1), fill_value=0)
        bars = axis.bar([k + offset for k in counts.index], counts.to_numpy(), width=width, label=method)
        capped = int((~passed).sum())
        axis.bar(max_attempts + offset, capped, width=width, bottom=counts[max_attempts], hatch="///",
                 color=bars.patches[0].get_facecolor(), edgecolor="black", linewidth=0.5)
    axis.bar([], [], hatch="///", color="white", edgecolor="black", label=f"cap reached ({max_attempts}, no pass)")
    axis.set(title=title, xlabel="attempts in the iteration", ylabel="iterations (all seeds)")
    axis.set_xticks(range(1, max_attempts + 1))
    axis.legend(fontsize=8)
    figure.tight_layout()
    atomic_write(path, lambda temporary: figure.savefig(temporary, dpi=110))
    plt.close(figure)


def failure_rates(episodes: pd.DataFrame, window: int, iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """``([K], [K])`` the centre of each block of ``window`` iterations (the last one ends at ``iterations``)
    and its failed attempts per ``window`` iterations, mean over seeds (a shorter block scaled up)."""
    blocks = episodes.assign(block=episodes["iteration"] // window)
    keys = [blocks["seed"], blocks["block"]]
    per_iteration = (~blocks["passed"]).groupby(keys).sum() / blocks["iteration"].groupby(keys).nunique()
    rates = (per_iteration * window).groupby(level=1).mean()
    starts = rates.index.to_numpy() * window
    return (starts + np.minimum(starts + window, iterations)) / 2, rates.to_numpy()


def plot_learning_curves(per_method: dict[str, pd.DataFrame], path: Path, title: str, window: int = 100,
                         points: int = 10) -> None:
    """Failed attempts per ``window`` iterations over the run, per method (mean over seeds), one point per
    block of ``window`` iterations; a run shorter than ``points`` blocks uses blocks of a tenth of its
    iterations (at least 1), and a shorter last block is scaled to the window, so every point is a rate."""
    plt = _pyplot()
    figure, axis = plt.subplots(figsize=(6.5, 3.6))
    iterations = max(int(episodes["iteration"].max()) + 1 for episodes in per_method.values())
    window = max(1, min(window, iterations // points))
    for method, episodes in per_method.items():
        centres, rates = failure_rates(episodes, window, iterations)
        axis.plot(centres, rates, marker="o", markersize=3, label=method)
    axis.set(title=title, xlabel="iteration", ylabel=f"failed attempts per {window} iterations", ylim=(0, None))
    axis.legend(fontsize=8)
    figure.tight_layout()
    atomic_write(path, lambda temporary: figure.savefig(temporary, dpi=110))
    plt.close(figure)


def write_reports(
    store: EpisodeStore, config: ExperimentConfig, summary: dict[str, Any], models: dict[str, dict]
) -> dict[str, Path]:
    """Every output file into ``config.out``; returns their paths by kind."""
    out = Path(config.out)
    paths = {"summary": out / "summary.json", "tables": out / "tables.md"}
    write_summary(summary, paths["summary"])
    text = tables(summary)
    atomic_write(paths["tables"], lambda temporary: temporary.write_text(text))
    world = as_world(config.deploy_world)
    methods = config.selected()
    for name in config.jpts:
        runs = {m.name: store.episodes(f"{name}/{m.name}") for m in methods}
        runs = {
            m: e[(e["iteration"] < config.iterations) & (e["seed"] < config.seeds)] for m, e in runs.items()
        }
        for method in methods:
            if method.diagnoses:
                key = f"{method.name}_report_{name}"
                paths[key] = out / f"{key}.jsonl"
                write_diagnosis_report(runs[method.name], paths[key])
        if not config.plots:
            continue
        curves = getattr(models[name]["diagnoser"], "curves", None)
        if curves is not None:
            paths[f"pi_curves_{name}"] = out / f"pi_curves_{name}.png"
            plot_curves(curves(), paths[f"pi_curves_{name}"], f"{TITLES[name]}: interventional success",
                        config.tau, Path(str(config.train_world)).stem)
        paths[f"plan_map_{name}"] = out / f"plan_map_{name}.png"
        plot_plan_map(
            runs, world, paths[f"plan_map_{name}"], f"{TITLES[name]}: attempted plans in the {world.name}"
        )
        paths[f"attempts_{name}"] = out / f"attempts_{name}.png"
        plot_attempts(
            runs, paths[f"attempts_{name}"], f"{TITLES[name]}: attempts per iteration", config.max_attempts
        )
        paths[f"learning_{name}"] = out / f"learning_{name}.png"
        plot_learning_curves(runs, paths[f"learning_{name}"], f"{TITLES[name]}: failed attempts over the run")
    return paths
