"""Control: does an adaptive planner that learns from fewer of its own draws fail more first attempts?

The correcting adaptive methods test fewer of their planner's draws than adaptive-baseline (a corrected
attempt takes a retry's place), and under ``--prior-weight auto`` their first attempts fail more often
(``docs/experiment.md``, "Learning from the planner's draws alone"). This control runs adaptive-baseline
in the experiment's pipeline with a learner that learns from a random share ``--keep`` of its attempts, all
of them draws (each with probability ``keep``, in the updates and in the refits; the attempts are run and
counted as always). If the number of draws is what costs the first attempts, the control's first attempts
fail about as often as those of a correcting method that learns from as many draws. The masks come from one
generator per planner, seeded by ``--mask-seed``, so a control run is not resumable. Run::

    PYTHONPATH=. python benchmarks/learning_control.py OUT --keep 0.835 [--iterations 5000 --seeds 5
        --jpt high --data-seed 0 --prior-weight auto --workers 2]

Writes the run to ``OUT`` (summary.json, tables.md, the store; its anatomy has the failed attempts by kind)
and prints them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from robot.__main__ import prior_weight_argument
from robot.errors import ExperimentError
from robot.experiment.adaptive import AdaptiveJpt
from robot.experiment.config import ExperimentConfig
from robot.experiment.pipeline import default_components, experiment
from robot.experiment.workers import available_cores

METHOD = "adaptive-baseline"


class SubsampledLearning(AdaptiveJpt):
    """An adaptive planner that learns from each tested plan with probability ``keep`` (otherwise as
    :class:`AdaptiveJpt`; a replay draws the masks anew, so it rebuilds no run).

    Args:
        *args, **kwargs: as for :class:`AdaptiveJpt`.
        keep: the share of the attempts learned from, in (0, 1].
        mask_seed: seeds the masks' generator.
    """

    def __init__(self, *args: Any, keep: float, mask_seed: int, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.keep, self.masks = keep, torch.Generator().manual_seed(mask_seed)

    def observe(self, rows: Tensor, drawn: Tensor | None = None) -> None:
        kept = torch.rand(len(rows), generator=self.masks, dtype=torch.float64) < self.keep
        super().observe(rows[kept], None if drawn is None else drawn[kept])


def _share(text: str) -> float:
    value = float(text)
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {text}")
    return value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path, help="a new folder for the control run")
    parser.add_argument("--keep", type=_share, required=True, help="share of the attempts learned from")
    parser.add_argument("--iterations", type=int, default=5000)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--jpt", choices=("high", "degraded"), default="high")
    parser.add_argument("--data-seed", type=int, default=0)
    parser.add_argument("--prior-weight", type=prior_weight_argument, default="auto")
    parser.add_argument("--mask-seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=available_cores())
    args = parser.parse_args(argv)
    try:
        config = ExperimentConfig(out=args.out, iterations=args.iterations, seeds=args.seeds, jpts=(args.jpt,),
                                  methods=(METHOD,), data_seed=args.data_seed, prior_weight=args.prior_weight,
                                  progress=False, plots=False, workers=args.workers)
        parts = default_components(config)
        parts.learner = lambda circuit, training, build, refit: SubsampledLearning(
            circuit, training, config.tau, build, refit, config.prior_weight, keep=args.keep,
            mask_seed=args.mask_seed)
        summary = experiment(config, parts)
    except ExperimentError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    kinds = summary[args.jpt]["anatomy"]["kinds"][METHOD]
    total = summary[args.jpt][METHOD]["total_failed_attempts"]
    interval = "" if total["ci95"] is None else f" [{total['ci95'][0]:.1f}, {total['ci95'][1]:.1f}]"
    print(f"{METHOD} learning from {args.keep:.3g} of its attempts ({args.jpt} JPT, data seed {args.data_seed}, "
          f"prior weight {args.prior_weight}): failed attempts per seed {total['mean']:.1f}{interval}; "
          f"first attempts {kinds['first']:.1f}, retries {kinds['retry']:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
