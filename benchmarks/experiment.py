"""Wall time of the experiment pipeline's stages, to size ``make demo``.

Two modes:
- ``--tester robot`` (default): the real pipeline (PR2 tester, JPTs, causal diagnosis) at the given size;
- ``--tester stub``: the same pipeline with a stub judge (a fixed rule on the plan coordinates, ~0 s per
  plan), which measures everything but the tester: fitting, certificates, sampling, diagnosis,
  corrections, the store and the reports. Total time = this + tester calls x the tester's time per plan.

Prints a table and writes ``benchmarks/results/experiment_<tester>.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import torch

import robot.experiment.pipeline as pipeline
from robot.experiment.config import ExperimentConfig
from robot.experiment.methods import METHODS
from robot.experiment.pipeline import default_components
from robot.experiment.report import write_reports
from robot.experiment.verdicts import Verdicts

RESULTS = Path(__file__).resolve().parent / "results"


class StubJudge:
    """Passes plans with counter x > 1.35 and table y < 0.1 (planner frame; apartment shifted back)."""

    def __init__(self, world: str, tau: float):
        self.shift = torch.tensor([0.0, 2.5, 0.9, 4.0, 0.0], dtype=torch.float64) * (world == "apartment")

    def test(self, plans: torch.Tensor) -> Verdicts:
        local = plans - self.shift
        passed = (local[:, 0] > 1.35) & (local[:, 3] < 0.1)
        n = len(plans)
        return Verdicts(
            passed,
            [None if p else "path" for p in passed.tolist()],
            torch.where(passed, 0.9, 0.1).to(torch.float64),
            torch.full((n, 2), math.nan, dtype=torch.float64),
            torch.ones(n, dtype=torch.float64),
            ["stub"] * n,
        )


def timed_pipeline(config: ExperimentConfig, parts) -> dict[str, float]:
    stages, start = {}, time.perf_counter()
    store = pipeline.open_store(config)
    collection = pipeline.collect(store, config, parts)
    stages["collect_s"], start = time.perf_counter() - start, time.perf_counter()
    models = pipeline.fit_and_certify(store, config, parts)
    stages["fit_and_verify_s"], start = time.perf_counter() - start, time.perf_counter()
    pipeline.run_experiment(store, config, parts, models)
    stages["run_s"], start = time.perf_counter() - start, time.perf_counter()
    summary = pipeline.summarize_runs(store, config, collection, models)
    write_reports(store, config, summary, models)
    stages["report_s"] = time.perf_counter() - start
    stages["total_s"] = sum(stages.values())
    stages["collect_attempts"] = collection["attempts"]
    stages["experiment_tester_calls"] = sum(
        sum(summary[name][method]["tester_calls"]["per_seed"])
        for name in config.jpts
        for method in METHODS.names()
    )
    store.close()
    return stages


def main() -> None:
    cli = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    cli.add_argument("--tester", choices=("robot", "stub"), default="robot")
    cli.add_argument("--iterations", type=int, nargs="+", default=[100])
    cli.add_argument("--seeds", type=int, default=5)
    cli.add_argument("--successes", type=int, default=1742)
    args = cli.parse_args()
    parts = default_components()
    if args.tester == "stub":
        parts.judge = StubJudge
    rows = []
    for iterations in args.iterations:
        with tempfile.TemporaryDirectory() as out:
            config = ExperimentConfig(
                out=out, iterations=iterations, seeds=args.seeds, successes=args.successes, progress=False
            )
            rows.append(
                {
                    "iterations": iterations,
                    "seeds": args.seeds,
                    "successes": args.successes,
                    **timed_pipeline(config, parts),
                }
            )
    keys = list(rows[0])
    print(" | ".join(keys))
    for row in rows:
        print(" | ".join(f"{row[k]:.1f}" if isinstance(row[k], float) else str(row[k]) for k in keys))
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"experiment_{args.tester}.json").write_text(
        json.dumps({"tester": args.tester, "rows": rows}, indent=2)
    )


if __name__ == "__main__":
    main()
