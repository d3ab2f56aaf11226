"""Recommended cell or best-pi span: what each would give the correction, tested with the tester.

For the rejected unconstrained plans of a finished ``python -m robot experiment`` run (its reference
method's, as the run's single-cause anatomy takes them; at most ``--plans``, evenly spaced), the run's
own JPTs (refitted from its store with its settings) diagnose every plan, and each correction below draws
``--draws`` plans per diagnosis from the same generator seed (common random numbers), which the run's
tester then judges in the deployment world:

* ``cell``: the experiment's correction (``CausalSamplingCorrection`` on the planning distribution): the
  primary cause uniform on [v* - delta, v* + delta] around the recommended cell (v* its centre, delta its
  width), the other causes from p(C_-i | x_i = v*, success);
* ``cell, inside``: the same with the primary cause uniform on the cell itself (what the window's reach
  past the cell costs);
* ``span``: the same correction built on the best-pi span instead of the cell;
* ``span, conditional``: the planning distribution given the primary cause in its span,
  p(C | x_i in span, success);
* ``fresh``: a fresh sample of the planning distribution (what a blind retry draws).

It also reports the widths of cells and spans, and what moving the primary (and the best single) cause
alone to the centre of its cell or of its span would have fixed. Run after an experiment::

    PYTHONPATH=. python benchmarks/correction_variants.py RUN_FOLDER [--jpts high,degraded]

Writes ``benchmarks/results/correction_variants_data_seed_<N>.{json,md}`` (N the run's data seed; ``--results``
to put them elsewhere).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import torch
from torch import Tensor

from robot.experiment.anatomy import evenly_spaced, plan_tensor
from robot.experiment.config import ExperimentConfig, Protocol
from robot.experiment.episodes import EpisodeStore
from robot.experiment.pipeline import COLLECT_RUN, default_components, fit_generator
from robot.experiment.training import training_data
from torch_causal_pc.causal.correction import CausalSamplingCorrection
from torch_causal_pc.core.variables import Symbolic
from torch_causal_pc.errors import CircuitError, ZeroProbabilityError

RESULTS = Path(__file__).resolve().parent / "results"
RUN_KEYS = ("jpts", "methods", "iterations", "seeds", "successes", "data_seed", "max_attempts", "tau", "train_log",
            "train_world", "deploy_world", "effect", "rule", "typicality", "correct_when", "correction",
            "collect_batch", "max_collect_attempts")
NARROW = 0.005  # m: a cell narrower than this counts as narrow


def run_config(folder: Path) -> ExperimentConfig:
    """The settings of the run in ``folder`` (its ``summary.json``)."""
    settings = json.loads((folder / "summary.json").read_text())["settings"]
    return ExperimentConfig(out=folder, protocol=Protocol(**settings["protocol"]),
                            **{key: tuple(v) if isinstance(v, list) else v
                               for key, v in ((key, settings[key]) for key in RUN_KEYS)})


def _draws(make, diagnosis, planning, circuit, b: int, draws: int) -> Tensor:
    """``[draws, D]`` plans of the sampler ``make(diagnosis, base)`` (the circuit's own where the planning
    distribution has no mass there), generator seeded by plan index ``b``."""
    try:
        sampler = make(diagnosis, planning)
    except (CircuitError, ZeroProbabilityError):
        sampler = make(diagnosis, circuit)
    return sampler.sample(draws, generator=torch.Generator().manual_seed(10_000 + b))


class _SpanConditional:
    """``base`` given the primary cause of ``diagnosis`` in its best-pi span (its value if symbolic)."""

    def __init__(self, diagnosis, base):  # noqa: ANN001 - a single-plan diagnosis, a circuit
        cause = diagnosis.primary_cause
        low, high = (float(t) for t in diagnosis.best_pi_bounds[0, diagnosis.primary_index[0]])
        event = {cause: {cause.values[int(low)]}} if isinstance(cause, Symbolic) else {cause: (low, high)}
        self.conditional, _ = base.conditional(event)

    def sample(self, n: int, generator: torch.Generator) -> Tensor:
        return self.conditional.sample(n, generator)


def study(config: ExperimentConfig, jpt: str, plans_wanted: int, draws: int) -> dict:
    parts = default_components(config)
    store = EpisodeStore(config.url)
    try:
        collected = store.episodes(COLLECT_RUN)
        reference = "baseline" if "baseline" in config.methods else config.selected()[0].name
        episodes = store.episodes(f"{jpt}/{reference}")
    finally:
        store.close()
    if config.protocol.successes_only:
        collected = collected[collected["passed"]]
    circuit = parts.fit(training_data(collected, config.effect), jpt, fit_generator(config, jpt))
    diagnoser = parts.diagnoser(circuit, config.tau)
    judge = parts.judge(config.deploy_world, config.tau)
    to_world = parts.transfer(config.train_world, config.deploy_world)
    from_world = parts.transfer(config.deploy_world, config.train_world)
    episodes = episodes.sort_values(["seed", "iteration", "attempt"], kind="stable", ignore_index=True)
    rejected = episodes[~episodes["passed"] & ~episodes["corrected"]]
    plans = from_world(plan_tensor(rejected))[evenly_spaced(len(rejected), plans_wanted)]
    result = diagnoser.causal.diagnose(plans[:, diagnoser.diagnosed], rule=config.rule,
                                       typicality=config.typicality)
    n, columns = len(plans), diagnoser.columns

    def passes(candidates: Tensor) -> Tensor:
        return judge.test(to_world(candidates)).passed

    primary = result.primary_index
    rows = torch.arange(n)
    spans = dataclasses.replace(result, recommended_bounds=result.best_pi_bounds)
    out: dict = {"jpt": jpt, "plans": n, "draws": draws, "widths_mm": {}, "moves": {}, "corrections": {}}
    cell_width = result.recommended_bounds[..., 1] - result.recommended_bounds[..., 0]
    span_width = result.best_pi_bounds[..., 1] - result.best_pi_bounds[..., 0]
    for i, cause in enumerate(result.causes):
        if isinstance(cause, Symbolic):
            continue
        defined = ~torch.isnan(cell_width[:, i])
        cell, span = cell_width[defined, i], span_width[defined, i]
        out["widths_mm"][cause.name] = {
            "cell_median": 1000 * float(cell.median()), "cell_narrow_share": float((cell < NARROW).double().mean()),
            "span_median": 1000 * float(span.median()), "span_narrow_share": float((span < NARROW).double().mean()),
        }
    for name, bounds in (("cell centre", result.recommended_bounds), ("span centre", result.best_pi_bounds)):
        fixed = torch.zeros(n, len(result.causes), dtype=torch.bool)
        for i, column in enumerate(diagnoser.diagnosed):
            moved = plans.clone()
            low, high = bounds[:, i, 0], bounds[:, i, 1]
            moved[:, column] = low if isinstance(result.causes[i], Symbolic) else (low + high) / 2
            valid = ~torch.isnan(low)
            fixed[valid, i] = passes(moved[valid])
        out["moves"][name] = {"fixed_by_primary": float(fixed[rows, primary].double().mean()),
                              "fixed_by_best_single": float(fixed.any(1).double().mean())}

    def inside(diagnosis, base):  # noqa: ANN001 - the cell correction, primary cause uniform on its cell
        sampler = CausalSamplingCorrection(diagnosis, base)
        low, high = (float(t) for t in diagnosis.recommended_bounds[0, diagnosis.primary_index[0]])
        if high > low and not isinstance(diagnosis.primary_cause, Symbolic):
            sampler.window = (low, high)
        return sampler

    variants = {
        "cell": lambda b: _draws(CausalSamplingCorrection, result[b], diagnoser.planning, circuit, b, draws),
        "cell, inside": lambda b: _draws(inside, result[b], diagnoser.planning, circuit, b, draws),
        "span": lambda b: _draws(CausalSamplingCorrection, spans[b], diagnoser.planning, circuit, b, draws),
        "span, conditional": lambda b: _draws(_SpanConditional, result[b], diagnoser.planning, circuit, b, draws),
    }
    narrow = cell_width[rows, primary] < NARROW  # NaN (symbolic primary) is not narrow
    for name, draw in variants.items():
        passed = passes(torch.cat([draw(b)[:, columns] for b in range(n)])).reshape(n, draws).double()
        out["corrections"][name] = {
            "pass_rate": float(passed.mean()), "stderr": float(passed.mean(1).std() / math.sqrt(n)),
            "narrow_cell": float(passed[narrow].mean()) if bool(narrow.any()) else None,
            "wider_cell": float(passed[~narrow].mean()) if bool((~narrow).any()) else None,
        }
    fresh = diagnoser.planning.sample(n * draws, generator=torch.Generator().manual_seed(7))[:, columns]
    out["corrections"]["fresh"] = {"pass_rate": float(passes(fresh).double().mean()), "stderr": None,
                                   "narrow_cell": None, "wider_cell": None}
    out["narrow_primary_share"] = float(narrow.double().mean())
    return out


def markdown(results: list[dict], folder: Path) -> str:
    lines = [f"# Recommended cell or best-pi span (run `{folder}`)", ""]
    for r in results:
        lines += [f"## {r['jpt']} JPT: {r['plans']} rejected plans x {r['draws']} draws", "",
                  "| correction | pass rate (+- s.e.) | narrow cell (< 5 mm) | wider cell |", "|---|---|---|---|"]
        for name, c in r["corrections"].items():
            stderr = "" if c["stderr"] is None else f" +- {c['stderr']:.3f}"
            cells = [f"{c[k]:.3f}" if c[k] is not None else "" for k in ("narrow_cell", "wider_cell")]
            lines.append(f"| {name} | {c['pass_rate']:.3f}{stderr} | {cells[0]} | {cells[1]} |")
        lines += ["", f"Primary causes with a narrow cell: {r['narrow_primary_share']:.0%}.", "",
                  "| cause | cell median (mm) | cells < 5 mm | span median (mm) | spans < 5 mm |",
                  "|---|---|---|---|---|"]
        for cause, w in r["widths_mm"].items():
            lines.append(f"| {cause} | {w['cell_median']:.1f} | {w['cell_narrow_share']:.0%} | "
                         f"{w['span_median']:.1f} | {w['span_narrow_share']:.0%} |")
        lines += ["", "| one cause moved alone to | fixed by the primary cause | by the best single cause |",
                  "|---|---|---|"]
        for name, m in r["moves"].items():
            lines.append(f"| {name} | {m['fixed_by_primary']:.3f} | {m['fixed_by_best_single']:.3f} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a finished experiment's output folder (summary.json, store)")
    parser.add_argument("--jpts", default=None, help="comma-separated JPTs (default: the run's)")
    parser.add_argument("--plans", type=int, default=600, help="rejected plans studied per JPT (default 600)")
    parser.add_argument("--draws", type=int, default=3, help="corrected plans per diagnosis (default 3)")
    parser.add_argument("--results", type=Path, default=RESULTS, help="where the json and md go")
    args = parser.parse_args(argv)
    if not (args.run / "summary.json").is_file():
        print(f"error: {args.run}: no summary.json (run `python -m robot experiment --out {args.run}` first)",
              file=sys.stderr)
        return 2
    config = run_config(args.run)
    jpts = args.jpts.split(",") if args.jpts else list(json.loads((args.run / "summary.json").read_text())
                                                       ["settings"]["jpts"])
    results = [study(config, jpt, args.plans, args.draws) for jpt in jpts]
    args.results.mkdir(parents=True, exist_ok=True)
    stem = args.results / f"correction_variants_data_seed_{config.data_seed}"
    stem.with_suffix(".json").write_text(json.dumps(
        {"run": str(args.run), "settings": {k: getattr(config, k) for k in RUN_KEYS}, "results": results},
        indent=1, default=str))
    text = markdown(results, args.run)
    stem.with_suffix(".md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
