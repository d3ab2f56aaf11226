"""Command line: ``python -m robot experiment ...`` (the paper's experiment) and ``python -m robot test-plans
FILE.csv --world WORLD --out verdicts.csv`` (test logged plans; WORLD: a bundled world's name or a world
file's path).

Exit codes: 0 done, 1 the run failed (certificate, tester setup, a store another run holds, an output that
cannot be written), 2 bad usage or a bad input (plans CSV, world file, store URL, an output path that is a
directory or device); one line on stderr.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path

from robot.errors import EpisodeStoreError, ExperimentError, StoreInUseError, WorldFileError
from robot.experiment.adaptive import LEARN_FROM, parse_prior_weight
from robot.experiment.config import (
    CHUNK_SIZE,
    DEFAULT_ITERATIONS,
    DEFAULT_SEEDS,
    DEPLOYMENT_WORLD,
    PAPER_SUCCESSES,
    PROTOCOLS,
    REFIT_TARGETS,
    RULES,
    TRAINING_WORLD,
    TYPICALITIES,
    ExperimentConfig,
    Protocol,
)
from robot.experiment.loop import CORRECT_AFTER
from robot.experiment.methods import METHODS
from robot.experiment.pipeline import experiment
from robot.experiment.plan_file import check_plan_file
from robot.experiment.planner import CORRECT_WHEN, CORRECTIONS
from robot.experiment.report import tables
from robot.experiment.training import EFFECTS
from robot.experiment.workers import available_cores
from robot.worlds.loader import available_worlds
from torch_causal_pc import OutputPathError
from torch_causal_pc.core.console import warnings_as_lines

EXIT_FAILED, EXIT_USAGE = 1, 2


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _refit_interval(text: str) -> int:
    """A positive multiple of the chunk size (adaptive methods refit between chunks)."""
    value = _positive(text)
    if value % CHUNK_SIZE:
        raise argparse.ArgumentTypeError(f"must be a multiple of the chunk size ({CHUNK_SIZE}), got {value}")
    return value


def prior_weight_argument(text: str) -> float | str:
    """``auto`` or a number in (0, 1] (the adaptive methods' prior weight), as an argparse type (the run
    studies in ``benchmarks/`` take it too)."""
    try:
        return parse_prior_weight(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _world(text: str) -> str:
    """A bundled world's name (one of ``available_worlds()``) or the path of an existing world file."""
    if text in available_worlds() or (text.lower().endswith(".json") and Path(text).is_file()):
        return text
    raise argparse.ArgumentTypeError(
        f"invalid choice: {text!r} (choose from {', '.join(available_worlds())}, or the path of a world file "
        "WORLD.json)"
    )


def _methods(text: str) -> tuple[str, ...]:
    """A comma-separated list of registered method names."""
    names = tuple(name.strip() for name in text.split(",") if name.strip())
    unknown = [name for name in names if name not in METHODS.names()]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"unknown methods {unknown} (choose from {', '.join(METHODS.names())})")
    return names


def _finite(text: str) -> float:
    value = float(text)
    if value != value or value in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
    return value


def _non_negative(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


SWITCHES = {  # Protocol field -> (flag, help)
    "successes_only": ("--successes-only", "fit the JPTs on the collected successes only"),
    "clamp": ("--clamp", "clamp plans into the published feasible boxes before testing"),
    "snap": ("--snap", "move colliding approach points to the nearest free point"),
    "midpoint": ("--midpoint", "correct to the recommended region's midpoint, the rest an unconditioned sample"),
    "diagnose_arm": ("--diagnose-arm", "diagnose the arm too (the published code never does)"),
}


def parser() -> argparse.ArgumentParser:
    main = argparse.ArgumentParser(
        prog="python -m robot",
        description="PR2 pick-and-place: the causal hypothesize-test-debug experiment and the plan tester.",
    )
    commands = main.add_subparsers(dest="command", required=True, metavar="COMMAND")
    run = commands.add_parser(
        "experiment",
        help="collect, fit, verify, transfer, run every method, report",
        description="Run the whole pipeline and write summary.json, tables.md, the "
        "causal reports and plots into --out.",
    )
    run.add_argument(
        "--iterations",
        type=_positive,
        default=DEFAULT_ITERATIONS,
        help=f"iterations per method, JPT and seed (default {DEFAULT_ITERATIONS}; the paper: 5000)",
    )
    run.add_argument(
        "--seeds", type=_positive, default=DEFAULT_SEEDS, help=f"seeds (default {DEFAULT_SEEDS})"
    )
    run.add_argument("--jpt", choices=("high", "degraded", "both"), default="both", help="which JPT(s)")
    run.add_argument("--out", type=Path, required=True, help="output folder (episode store and reports)")
    run.add_argument(
        "--successes",
        type=_positive,
        default=PAPER_SUCCESSES,
        help=f"successes to collect in the training world (default {PAPER_SUCCESSES}; unused with --train-log)",
    )
    run.add_argument(
        "--train-log",
        default=None,
        metavar="LOG.csv",
        help="train on this log of executed plans instead of collecting (paper column format: plan_id, "
        "pick_arm, arm_encoded, pick/place_approach_x/y, milk_end_x/y/z; approaches in --train-world's frame); "
        "a plan succeeded where milk_end_z >= --tau",
    )
    run.add_argument("--tau", type=_finite, default=0.7, help="success threshold on the final height z (m)")
    run.add_argument("--methods", type=_methods, default=METHODS.names(), metavar="A,B,...",
                     help=f"methods to run (default all: {','.join(METHODS.names())})")
    worlds = "{" + ",".join(available_worlds()) + "}|WORLD.json"
    run.add_argument("--train-world", type=_world, default=TRAINING_WORLD, metavar=worlds,
                     help=f"world of the data collection and the JPTs' frame (default {TRAINING_WORLD})")
    run.add_argument("--deploy-world", type=_world, default=DEPLOYMENT_WORLD, metavar=worlds,
                     help=f"world the methods run in (default {DEPLOYMENT_WORLD})")
    run.add_argument("--protocol", choices=tuple(PROTOCOLS), default="paper-text",
                     help="paper-text: the paper's text; paper-code: every choice of its published code "
                     "(each also a switch below, which overrides the protocol)")
    for field, (flag, text) in SWITCHES.items():
        run.add_argument(flag, dest=field, action=argparse.BooleanOptionalAction, default=None, help=text)
    run.add_argument("--effect", choices=EFFECTS, default="z", help="the planner's effect variable")
    run.add_argument("--rule", choices=RULES, default="paper", help="primary-cause rule of the diagnosis")
    run.add_argument("--typicality", choices=TYPICALITIES, default="density", help="what rho is")
    run.add_argument("--correct-when", choices=CORRECT_WHEN, default="always",
                     help="issue a diagnosis' correction always (the paper's loop) or only where the JPT "
                     "predicts it passes more often than a fresh sample")
    run.add_argument("--correction", choices=CORRECTIONS, default="cell",
                     help="how a correction is drawn: cell (the paper's: the primary cause around its "
                     "recommended cell), verified (keep the plan parameters that the tester's passing "
                     "stages vouch for, redraw the others from the JPT given them), named (name the primary "
                     "cause among the parameters the tester implicates and move it alone into its "
                     "recommended cell) or predicted (whichever of verified and named the JPT predicts to "
                     "pass more often)")
    run.add_argument("--correct-after", choices=CORRECT_AFTER, default="drawn",
                     help="which rejections a correcting method acts on: drawn (the paper's: only those of "
                     "attempts it drew itself, so a correction is one-shot) or any (a corrected attempt's "
                     "rejection is corrected again)")
    run.add_argument("--refit-every", type=_refit_interval, default=1024,
                     help="adaptive methods refit their JPT every this many iterations, a multiple of the chunk "
                     f"size {CHUNK_SIZE} (default 1024)")
    run.add_argument("--refit-targets", choices=REFIT_TARGETS, default="effect",
                     help="what an adaptive refit's splits separate: the effect (default: where plans pass "
                     "and fail) or all variables (the first fit's joint criterion)")
    run.add_argument("--prior-weight", type=prior_weight_argument, default=1.0, metavar="auto|A0",
                     help="weight of a training row in the adaptive methods' leaf priors: a number in (0, 1] "
                     "(default 1: the training counts as they are) or auto (chosen from the deployment's "
                     "verdicts by empirical Bayes)")
    run.add_argument("--learn-from", choices=LEARN_FROM, default="all",
                     help="which verdicts the adaptive methods learn from: all (default) or draws (only the "
                     "planner's own draws: first attempts and unconstrained retries, not corrected attempts)")
    run.add_argument("--max-attempts", type=_positive, default=10, help="attempt cap per iteration")
    run.add_argument("--data-seed", type=_non_negative, default=0, help="seed of the data collection")
    run.add_argument(
        "--max-collect-attempts",
        type=_positive,
        default=200_000,
        help="give up collecting after this many attempts (default 200000)",
    )
    run.add_argument(
        "--db",
        default=None,
        help="SQLAlchemy URL of the episode store "
        "(default: sqlite:///OUT/episodes.sqlite; postgresql+pg8000://... works too)",
    )
    run.add_argument(
        "--workers",
        type=_positive,
        default=available_cores(),
        help=f"worker processes (default: the cores available, here {available_cores()}); results do not "
        "depend on it",
    )
    run.add_argument("--resume", action="store_true", help="continue the run stored in --out / --db")
    run.add_argument("--no-progress", action="store_true", help="no progress bars")
    run.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    plans = commands.add_parser(
        "test-plans",
        help="test the plans of a CSV file (paper column format)",
        description="Test logged plans in batches; print the pass rate and the "
        "failing stages, write one verdict per plan.",
    )
    plans.add_argument(
        "file", type=Path, help="CSV with plan_id, pick_arm, arm_encoded, pick_approach_x, ..."
    )
    plans.add_argument("--world", type=_world, required=True, metavar=worlds, help="the world to test in")
    plans.add_argument(
        "--coordinates",
        type=_world,
        metavar=worlds,
        help="the world whose frame the file's approaches are in (default: --world); e.g. open-world logs "
        "tested in the apartment: --world apartment --coordinates open",
    )
    plans.add_argument("--out", type=Path, required=True, help="verdicts CSV to write")
    plans.add_argument("--tau", type=_finite, default=0.7, help="success threshold on z (m)")
    plans.add_argument("--batch", type=_positive, default=256, help="plans per tester call")
    plans.add_argument("--no-progress", action="store_true")
    return main


def protocol(args: argparse.Namespace) -> Protocol:
    """The protocol named by ``--protocol`` with the switches given on the command line."""
    chosen = {field: getattr(args, field) for field in SWITCHES if getattr(args, field) is not None}
    return dataclasses.replace(PROTOCOLS[args.protocol], **chosen)


def run_experiment(args: argparse.Namespace) -> int:
    config = ExperimentConfig(
        out=args.out,
        iterations=args.iterations,
        seeds=args.seeds,
        jpts=("high", "degraded") if args.jpt == "both" else (args.jpt,),
        methods=args.methods,
        train_world=args.train_world,
        deploy_world=args.deploy_world,
        protocol=protocol(args),
        effect=args.effect,
        rule=args.rule,
        typicality=args.typicality,
        correct_when=args.correct_when,
        correction=args.correction,
        correct_after=args.correct_after,
        refit_every=args.refit_every,
        refit_targets=args.refit_targets,
        prior_weight=args.prior_weight,
        learn_from=args.learn_from,
        successes=args.successes,
        train_log=args.train_log,
        tau=args.tau,
        max_attempts=args.max_attempts,
        data_seed=args.data_seed,
        max_collect_attempts=args.max_collect_attempts,
        db_url=args.db,
        resume=args.resume,
        workers=args.workers,
        progress=not args.no_progress,
        plots=not args.no_plots,
    )
    summary = experiment(config)
    collection = summary["collection"]
    source = (f"uniform sampling in the {config.train_world} world" if config.train_log is None
              else f"training log {config.train_log} ({config.train_world} frame)")
    print(f"{source}: {collection['successes']} successes in {collection['attempts']} attempts "
          f"({collection['success_rate']:.1%})")
    print(tables(summary))
    asked = (args.iterations, args.seeds, set(args.methods))
    if args.resume and asked != (config.iterations, config.seeds, set(config.methods)):
        print(f"resumed to the stored run's size ({config.iterations} iterations, {config.seeds} seeds, methods "
              f"{','.join(config.methods)}): a resumed run never reports less than the stored one")
    print(f"reports in {args.out}")
    return 0


def test_plans(args: argparse.Namespace) -> int:
    counts = check_plan_file(
        args.file,
        args.world,
        args.out,
        tau=args.tau,
        batch=args.batch,
        progress=not args.no_progress,
        coordinates=args.coordinates,
    )
    total = sum(counts.values())
    passed = counts.pop(None, 0)
    print(f"{args.file}: {passed}/{total} plans pass in world {args.world!r} ({passed / total:.1%})")
    for stage, count in collections.Counter(counts).most_common():
        print(f"  failed at {stage}: {count}")
    print(f"verdicts in {args.out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    with warnings_as_lines():
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    try:
        return run_experiment(args) if args.command == "experiment" else test_plans(args)
    except StoreInUseError as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_FAILED
    except (EpisodeStoreError, WorldFileError, OutputPathError) as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except (ExperimentError, OSError) as error:  # the run cannot go on, or an output cannot be written
        print(f"error: {error}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print(
            "interrupted: the episode store holds every finished chunk; rerun with --resume", file=sys.stderr
        )
        return 130


if __name__ == "__main__":
    sys.exit(main())
