"""The adaptive methods' prior weight: how well each weight predicts the deployment's verdicts.

Before its first refit an adaptive planner's leaves hold the first fit's training rows as their prior
(``robot.experiment.adaptive``). For a finished ``python -m robot experiment`` run with an adaptive method,
this study takes that method's attempts of the first refit block (iterations below ``refit_every``), and at
every chunk boundary c of it updates the first fit's leaves with the verdicts of the iterations before c,
with a prior weight a0 (a training row counts a0 times: P(success | leaf) = (a0 n p + k) / (a0 n + m), the
update of ``AdaptiveJpt``), and scores the prediction of the block's later attempts: their mean log loss
(natural log; each attempt's predicted P(success | its leaf) against its verdict, predictions kept inside
[1e-4, 1 - 1e-4]). It does so for fixed weights and for the weight empirical Bayes chooses from the same
verdicts (``--prior-weight auto``), pooled over the run's seeds, without a tester call. The attempts were drawn
by the run's own planner (its own prior weight): a weight is scored on where that planner went. Run after an
experiment::

    PYTHONPATH=. python benchmarks/prior_weight.py RUN_FOLDER [--method adaptive-baseline] [--db URL]

Writes ``benchmarks/results/prior_weight_data_seed_<N>.{json,md}`` (N the run's data seed; ``--results`` to
put them elsewhere).
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch
from torch import Tensor

from benchmarks.run_study import adaptive_methods, finished_run, first_block, study_parser, write_results
from robot.errors import ExperimentError
from robot.experiment.adaptive import empirical_bayes_weight, posterior_shares
from robot.experiment.config import ExperimentConfig
from robot.experiment.training import success_shares

WEIGHTS = (1.0, 0.3, 0.1, 0.03, 0.01, 0.001)
CLAMP = 1e-4


def log_loss(predicted: Tensor, passed: Tensor) -> float:
    """The mean log loss of predictions ``predicted [N]`` (kept inside [CLAMP, 1 - CLAMP]) of ``passed [N]``."""
    p = predicted.clamp(CLAMP, 1 - CLAMP)
    return float(-(passed * p.log() + (1 - passed) * (1 - p).log()).mean())


def study(config: ExperimentConfig, jpt: str, method: str) -> dict:
    """The study of ``method`` on ``jpt`` in the run of ``config`` (see the module docstring), JSON-ready."""
    first = first_block(config, jpt, method)
    table, block, episodes, leaf, passed = first.table, first.block, first.episodes, first.leaf, first.passed
    rows_per_leaf = table.log_weights.exp() * first.training_rows
    share = success_shares(table, config.tau)
    iteration = torch.tensor(episodes["iteration"].to_numpy())
    seed = torch.tensor(episodes["seed"].to_numpy())
    size, none = table.num_components, torch.zeros_like(rows_per_leaf)
    splits = []
    for boundary in range(config.chunk_size, block, config.chunk_size):
        predicted = {name: [] for name in (*map(str, WEIGHTS), "auto")}
        outcomes, chosen = [], []
        for s in range(config.seeds):
            seen, later = (seed == s) & (iteration < boundary), (seed == s) & (iteration >= boundary)
            m = torch.bincount(leaf[seen], minlength=size).double()
            k = torch.bincount(leaf[seen], weights=passed[seen], minlength=size)
            auto = empirical_bayes_weight(share, rows_per_leaf, none, m, k)
            chosen.append(auto)
            for name, a0 in (*((str(w), w) for w in WEIGHTS), ("auto", auto)):
                predicted[name].append(posterior_shares(share, rows_per_leaf, none, m, k, a0)[leaf[later]])
            outcomes.append(passed[later])
        verdicts = torch.cat(outcomes)
        splits.append({
            "boundary": boundary, "scored": len(verdicts), "pass_rate": float(verdicts.mean()),
            "log_loss": {name: log_loss(torch.cat(p), verdicts) for name, p in predicted.items()},
            "auto_weights": chosen,
        })
    return {"jpt": jpt, "method": method, "block": block, "leaves": size,
            "median_prior_rows": float(rows_per_leaf.median()), "run_prior_weight": config.prior_weight,
            "splits": splits}


def markdown(results: list[dict], folder: Path) -> str:
    lines = [f"# The adaptive methods' prior weight (run `{folder}`)", ""]
    for r in results:
        lines += [f"## {r['jpt']} JPT, {r['method']} (ran with prior weight {r['run_prior_weight']}): "
                  f"{r['leaves']} leaves, median {r['median_prior_rows']:.0f} training rows each", "",
                  f"Mean log loss of the predicted P(success) of the attempts after each boundary, up to "
                  f"iteration {r['block']}:", ""]
        names = list(r["splits"][0]["log_loss"]) if r["splits"] else []
        lines += ["| verdicts before | attempts scored | pass rate | " + " | ".join(
            f"a0 = {n}" if n != "auto" else "auto" for n in names) + " | auto's a0 per seed |",
            "|---|---|---|" + "---|" * (len(names) + 1)]
        for split in r["splits"]:
            losses = split["log_loss"]
            best = min(losses.values())
            cells = [f"**{v:.4f}**" if v == best else f"{v:.4f}" for v in losses.values()]
            weights = ", ".join(f"{w:.3g}" for w in split["auto_weights"])
            lines.append(f"| iteration {split['boundary']} | {split['scored']} | {split['pass_rate']:.3f} | "
                         + " | ".join(cells) + f" | {weights} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = study_parser(__doc__.split("\n\n")[0])
    parser.add_argument("--method", default=None, help="the adaptive method studied (default: the run's first)")
    args = parser.parse_args(argv)
    try:
        config, jpts = finished_run(args)
        method = adaptive_methods(config, args.method)[0]
    except ExperimentError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    results = [study(config, jpt, method) for jpt in jpts]
    write_results(args, "prior_weight", config, {"results": results}, markdown(results, args.run))
    return 0


if __name__ == "__main__":
    sys.exit(main())
