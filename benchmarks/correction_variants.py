"""Recommended cell or best-pi span: what each would give the correction, tested with the tester.

For the rejected unconstrained plans of a finished ``python -m robot experiment`` run (the same pool as the
run's single-cause anatomy: its reference method's failed attempts that no correction drew, within the
run's size; at most ``--plans`` of them, evenly spaced), the run's own JPTs (refitted from its store with
its settings) diagnose every plan with the run's rule and typicality, and each sampler below draws
``--draws`` plans per diagnosis, every sampler from the same per-plan generator seed (common random
numbers); the run's tester judges them in the deployment world:

* ``cell``: the cell correction (``CausalSamplingCorrection`` on the planning distribution, as the
  experiment's ``--correction cell`` draws it, here for every diagnosis: ``--correct-when`` is not
  applied): the primary cause uniform on [v* - delta, v* + delta] around the recommended cell (v* its
  centre, delta its width), the other causes from p(C_-i | x_i = v*, success);
* ``cell, inside``: the same with the primary cause uniform on the cell itself (what the window's reach
  past the cell costs);
* ``span``: the same correction built on the best-pi span instead of the cell;
* ``span, conditional``: the planning distribution given the primary cause in its span,
  p(C | x_i in span, success);
* ``fresh``: a fresh sample of the planning distribution (what a blind retry draws).

Beside each pass rate, the model's own prediction: the circuit's exact mean P(success | plan) over the
sampler's distribution, averaged over the plans (what the model promised, what the tester granted). Pass
rates are split by the primary cause's cell width (continuous primary causes: narrower than 5 mm or
not; a symbolic primary cause is in neither column). It also reports the widths of cells and spans, and what
moving the primary (and the best single) cause alone to the centre of its cell or of its span would have
fixed. Run after an experiment::

    PYTHONPATH=. python benchmarks/correction_variants.py RUN_FOLDER [--jpts high,degraded] [--db URL]

Writes ``benchmarks/results/correction_variants_data_seed_<N>.{json,md}`` (N the run's data seed;
``--results`` to put them elsewhere).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import torch
from torch import Tensor

from benchmarks.run_study import finished_run, study_parser, write_results
from robot.errors import ExperimentError
from robot.experiment.anatomy import evenly_spaced, plan_tensor
from robot.experiment.config import ExperimentConfig
from robot.experiment.episodes import EpisodeStore
from robot.experiment.pipeline import (
    COLLECT_RUN,
    anatomy_reference,
    default_components,
    fit_generator,
    run_episodes,
    unconstrained_rejections,
)
from robot.experiment.training import training_data
from torch_causal_pc.causal.correction import CausalSamplingCorrection
from torch_causal_pc.core.variables import Symbolic
from torch_causal_pc.errors import CircuitError, ZeroProbabilityError

RUN_KEYS = ("jpts", "methods", "iterations", "seeds", "successes", "data_seed", "max_attempts", "tau", "train_log",
            "train_world", "deploy_world", "effect", "rule", "typicality", "correct_when", "correction",
            "collect_batch", "max_collect_attempts")  # the settings the results file records
NARROW = 0.005  # m: a cell narrower than this counts as narrow
SEED = 10_000  # plan b's draws use generator seed SEED + b, in every sampler


def _generator(b: int) -> torch.Generator:
    return torch.Generator().manual_seed(SEED + b)


def _draws(make, diagnosis, planning, circuit, causal, b: int, draws: int) -> tuple[Tensor, float]:  # noqa: ANN001
    """``([draws, D] plans, predicted success)`` of the sampler ``make(diagnosis, base)`` with ``base`` the
    planning distribution (the circuit where the planning distribution has no mass there), plan ``b``'s
    generator; the prediction is the circuit's exact mean P(success | plan) over the sampler's distribution."""
    try:
        sampler = make(diagnosis, planning)
    except (CircuitError, ZeroProbabilityError):
        sampler = make(diagnosis, circuit)
    return sampler.sample(draws, generator=_generator(b)), sampler.expected_success(causal)


def _inside(diagnosis, base) -> CausalSamplingCorrection:  # noqa: ANN001 - a single-plan diagnosis, circuit
    """The cell correction with the primary cause uniform on its cell, not on twice its width."""
    sampler = CausalSamplingCorrection(diagnosis, base)
    low, high = (float(t) for t in diagnosis.recommended_bounds[0, diagnosis.primary_index[0]])
    if high > low and not isinstance(diagnosis.primary_cause, Symbolic):
        sampler.window = (low, high)
    return sampler


class _SpanConditional:
    """``base`` given the primary cause of ``diagnosis`` in its best-pi span (its value if symbolic)."""

    def __init__(self, diagnosis, base):  # noqa: ANN001 - a single-plan diagnosis, a circuit
        cause = diagnosis.primary_cause
        low, high = (float(t) for t in diagnosis.best_pi_bounds[0, diagnosis.primary_index[0]])
        event = {cause: {cause.values[int(low)]}} if isinstance(cause, Symbolic) else {cause: (low, high)}
        self.conditional, _ = base.conditional(event)

    def sample(self, n: int, generator: torch.Generator) -> Tensor:
        return self.conditional.sample(n, generator)

    def expected_success(self, causal) -> float:  # noqa: ANN001 - a CausalCircuit
        return causal.expected_success(self.conditional)


class _Fresh:
    """A fresh sample of the planning distribution, whatever the diagnosis."""

    def __init__(self, diagnosis, base):  # noqa: ANN001 - unused diagnosis, a circuit
        self.base = base

    def sample(self, n: int, generator: torch.Generator) -> Tensor:
        return self.base.sample(n, generator)

    def expected_success(self, causal) -> float:  # noqa: ANN001 - a CausalCircuit
        return causal.expected_success(self.base)


SAMPLERS = {"cell": CausalSamplingCorrection, "cell, inside": _inside, "span": CausalSamplingCorrection,
            "span, conditional": _SpanConditional, "fresh": _Fresh}


def _rate(passed: Tensor) -> float | None:
    return float(passed.mean()) if passed.numel() else None


def study(config: ExperimentConfig, jpt: str, plans_wanted: int, draws: int) -> dict:
    """The study of ``jpt`` in the run of ``config`` (see the module docstring), JSON-ready."""
    parts = default_components(config)
    store = EpisodeStore(config.url)
    try:
        collected = store.episodes(COLLECT_RUN)
        rejected = unconstrained_rejections(run_episodes(store, config, jpt, anatomy_reference(config)))
    finally:
        store.close()
    out: dict = {"jpt": jpt, "plans": 0, "draws": draws, "widths_mm": {}, "moves": {}, "corrections": {},
                 "narrow_primary_share": None}
    chosen = evenly_spaced(len(rejected), plans_wanted)
    if not len(chosen):
        return out
    if config.protocol.successes_only:
        collected = collected[collected["passed"]]
    circuit = parts.fit(training_data(collected, config.effect), jpt, fit_generator(config, jpt))
    diagnoser = parts.diagnoser(circuit, config.tau)
    judge = parts.judge(config.deploy_world, config.tau)
    to_world = parts.transfer(config.train_world, config.deploy_world)
    plans = parts.transfer(config.deploy_world, config.train_world)(plan_tensor(rejected))[chosen]
    result = diagnoser.causal.diagnose(plans[:, diagnoser.diagnosed], rule=config.rule,
                                       typicality=config.typicality)
    n, columns, primary, rows = len(plans), diagnoser.columns, result.primary_index, torch.arange(len(plans))
    out["plans"] = n

    def passes(candidates: Tensor) -> Tensor:
        return judge.test(to_world(candidates)).passed

    cell_width = result.recommended_bounds[..., 1] - result.recommended_bounds[..., 0]
    span_width = result.best_pi_bounds[..., 1] - result.best_pi_bounds[..., 0]
    continuous = [not isinstance(cause, Symbolic) for cause in result.causes]
    for i, cause in enumerate(result.causes):
        defined = ~torch.isnan(cell_width[:, i])
        if continuous[i] and bool(defined.any()):
            cell, span = cell_width[defined, i], span_width[defined, i]
            out["widths_mm"][cause.name] = {
                "cell_median": 1000 * float(cell.median()), "cell_narrow_share": _rate((cell < NARROW).double()),
                "span_median": 1000 * float(span.median()), "span_narrow_share": _rate((span < NARROW).double()),
            }
    for name, bounds in (("cell centre", result.recommended_bounds), ("span centre", result.best_pi_bounds)):
        fixed = torch.zeros(n, len(result.causes), dtype=torch.bool)
        for i, column in enumerate(diagnoser.diagnosed):
            moved = plans.clone()
            low, high = bounds[:, i, 0], bounds[:, i, 1]
            moved[:, column] = (low + high) / 2 if continuous[i] else low
            valid = ~torch.isnan(low)
            if bool(valid.any()):
                fixed[valid, i] = passes(moved[valid])
        out["moves"][name] = {"fixed_by_primary": _rate(fixed[rows, primary].double()),
                              "fixed_by_best_single": _rate(fixed.any(1).double())}
    primary_continuous = torch.tensor([continuous[int(i)] for i in primary])
    primary_width = cell_width[rows, primary]
    narrow = primary_continuous & (primary_width < NARROW)
    wider = primary_continuous & (primary_width >= NARROW)
    spans = dataclasses.replace(result, recommended_bounds=result.best_pi_bounds)
    for name, make in SAMPLERS.items():
        source = spans if name == "span" else result
        drawn, predicted = zip(*(_draws(make, source[b], diagnoser.planning, circuit, diagnoser.causal, b, draws)
                                 for b in range(n)), strict=True)
        passed = passes(torch.cat(drawn)[:, columns]).reshape(n, draws).double()
        predicted = torch.tensor(predicted, dtype=torch.float64)
        out["corrections"][name] = {
            "pass_rate": float(passed.mean()),
            "predicted": float(predicted.nanmean()) if bool((~predicted.isnan()).any()) else None,
            "stderr": float(passed.mean(1).std() / math.sqrt(n)) if n > 1 else None,
            "narrow_cell": _rate(passed[narrow]), "wider_cell": _rate(passed[wider]),
        }
    out["narrow_primary_share"] = float(narrow.double().mean())
    return out


def markdown(results: list[dict], folder: Path) -> str:
    lines = [f"# Recommended cell or best-pi span (run `{folder}`)", ""]
    for r in results:
        lines += [f"## {r['jpt']} JPT: {r['plans']} rejected plans x {r['draws']} draws", ""]
        if not r["plans"]:
            lines += ["No rejected unconstrained plan to study.", ""]
            continue
        lines += ["| sampler | pass rate (+- s.e.) | narrow cell (< 5 mm) | wider cell | the model predicted |",
                  "|---|---|---|---|---|"]
        for name, c in r["corrections"].items():
            stderr = "" if c["stderr"] is None else f" +- {c['stderr']:.3f}"
            split = [f"{c[k]:.3f}" if c[k] is not None else "" for k in ("narrow_cell", "wider_cell", "predicted")]
            lines.append(f"| {name} | {c['pass_rate']:.3f}{stderr} | {split[0]} | {split[1]} | {split[2]} |")
        lines += ["", f"Continuous primary causes with a narrow cell: {r['narrow_primary_share']:.0%} of the plans.",
                  "", "| cause | cell median (mm) | cells < 5 mm | span median (mm) | spans < 5 mm |",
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
    parser = study_parser(__doc__.split("\n\n")[0])
    parser.add_argument("--plans", type=int, default=600, help="rejected plans studied per JPT (default 600)")
    parser.add_argument("--draws", type=int, default=3, help="plans drawn per diagnosis and sampler (default 3)")
    args = parser.parse_args(argv)
    if args.plans < 1 or args.draws < 1:
        print("error: --plans and --draws must be >= 1", file=sys.stderr)
        return 2
    try:
        config, jpts = finished_run(args)
    except ExperimentError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    results = [study(config, jpt, args.plans, args.draws) for jpt in jpts]
    write_results(args, "correction_variants", config,
                  {"settings": {k: getattr(config, k) for k in RUN_KEYS}, "results": results},
                  markdown(results, args.run))
    return 0


if __name__ == "__main__":
    sys.exit(main())
