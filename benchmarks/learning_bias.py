"""What a leaf learns from a corrected attempt: its verdict against the planner's own draws in the same leaf.

An adaptive planner's leaf estimates P(success | leaf), the pass rate of the plans the planner draws in it
(``robot.experiment.adaptive``). For a finished ``python -m robot experiment`` run, this study takes each
adaptive method's attempts of the first refit block, in the first fit's leaves (the table the planner keeps
until its first refit), and compares, leaf by leaf, the pass rate of the unconstrained retries and of the
corrected attempts with that of the first attempts in the same leaf: per kind, the attempts in leaves that
also hold first attempts, how many of them passed, and how many would have passed at their leaves' first
attempts' pass rates (the sum over leaves of the kind's attempts times that rate), seeds pooled, no tester
call. The first attempts are the planner's draws; where the corrected attempts pass more often than the
first attempts of their leaves, their verdicts raise the leaf above what the planner's draws get (which
``--learn-from draws`` leaves out). Run after an experiment::

    PYTHONPATH=. python benchmarks/learning_bias.py RUN_FOLDER [--db URL]

Writes ``benchmarks/results/learning_bias_data_seed_<N>.{json,md}`` (N the run's data seed; ``--results`` to
put them elsewhere).
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch

from benchmarks.run_study import adaptive_methods, finished_run, first_block, study_parser, write_results
from robot.errors import ExperimentError
from robot.experiment.anatomy import attempt_kinds
from robot.experiment.config import ExperimentConfig

KINDS = ("retry", "corrected")


def study(config: ExperimentConfig, jpt: str, method: str) -> dict:
    """The study of ``method`` on ``jpt`` in the run of ``config`` (see the module docstring), JSON-ready."""
    first = first_block(config, jpt, method)
    size = first.table.num_components
    masks = {kind: torch.tensor(mask.to_numpy(dtype=bool)) for kind, mask in attempt_kinds(first.episodes).items()}

    def per_leaf(mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        leaf = first.leaf[mask]
        return (torch.bincount(leaf, minlength=size).double(),
                torch.bincount(leaf, weights=first.passed[mask], minlength=size))

    drawn, drawn_passed = per_leaf(masks["first"])
    out: dict = {"jpt": jpt, "method": method, "block": first.block, "leaves": size,
                 "first": {"attempts": int(drawn.sum()), "passed": int(drawn_passed.sum())}}
    shared = drawn > 0  # the leaves with first attempts
    for kind in KINDS:
        attempts, passed = per_leaf(masks[kind])
        out[kind] = {
            "attempts": int(attempts.sum()),
            "in_leaves_with_first_attempts": int(attempts[shared].sum()),
            "passed": int(passed[shared].sum()),
            "expected_at_first_attempts_rate": float((attempts[shared] * drawn_passed[shared] / drawn[shared]).sum()),
        }
    return out


def _rate(count: float, total: int) -> str:
    return "n/a" if not total else f"{100 * count / total:.1f}%"


def markdown(results: list[dict], folder: Path) -> str:
    lines = [f"# What a leaf learns from a corrected attempt (run `{folder}`)", "",
             "Attempts of the first refit block in the first fit's leaves, seeds pooled: per kind, those in "
             "leaves that also hold first attempts, their pass rate, and the pass rate the first attempts of "
             "their leaves would have given them.", "",
             "| JPT | method | iterations | first attempts (pass rate) | kind | attempts | pass rate | "
             "at their leaves' first-attempt rate |",
             "|---|---|---:|---:|---|---:|---:|---:|"]
    for r in results:
        head = (f"| {r['jpt']} | {r['method']} | 0-{r['block'] - 1} | {r['first']['attempts']} "
                f"({_rate(r['first']['passed'], r['first']['attempts'])})")
        for kind, label in zip(KINDS, ("unconstrained retries", "corrected"), strict=True):
            own = r[kind]
            n = own["in_leaves_with_first_attempts"]
            lines.append(f"{head} | {label} | {n} | {_rate(own['passed'], n)} | "
                         f"{_rate(own['expected_at_first_attempts_rate'], n)} |")
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = study_parser(__doc__.split("\n\n")[0]).parse_args(argv)
    try:
        config, jpts = finished_run(args)
        methods = adaptive_methods(config)
    except ExperimentError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    results = [study(config, jpt, method) for jpt in jpts for method in methods]
    write_results(args, "learning_bias", config, {"learn_from": config.learn_from, "results": results},
                  markdown(results, args.run))
    return 0


if __name__ == "__main__":
    sys.exit(main())
