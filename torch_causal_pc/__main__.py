"""Command line.

* ``python -m torch_causal_pc fit data.csv --min-samples-leaf 25 [--smoothing cv] --out model``: fit a JPT to
  a CSV file, save it, print its summary.
* ``python -m torch_causal_pc diagnose model plans.csv --causes a,b --effect z --success 0.7 [--out r.jsonl]``:
  certify the model's support determinism on the causes, then print the causal report of every plan of the
  CSV (and write them as JSON lines).

Exit status (as ``python -m robot``): 0 on success, 1 when the work cannot go on (the model cannot be
written; a model that fails the certificate, whose interventional answers would not be exact), 2 on bad
usage (argparse) or bad input: a CSV or model file that cannot be read, data or settings the fit or the
diagnosis rejects, an ``--out`` that is a directory, device node, FIFO or socket (checked before any work).
Messages go to stderr, one line each. Files are written atomically (a temporary file in the target
directory, renamed onto ``--out``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from .causal import CausalCircuit
from .core.console import warnings_as_lines
from .core.files import atomic_write, check_output_path
from .core.variables import Symbolic
from .errors import CircuitError, OutputPathError
from .io import load
from .learning import fit_jpt, summarize


def _samples(text: str) -> int | float | str:
    """``--min-samples-leaf``: a whole number of rows, a fraction in (0, 1), or ``cv``."""
    if text == "cv":
        return text
    try:
        value = float(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from err
    return int(value) if math.isfinite(value) and value >= 1 and value == int(value) else value


def _smoothing(text: str) -> float | str:
    """``--smoothing``: a weight in [0, 1] (checked by the fit), or ``cv``."""
    if text == "cv":
        return text
    try:
        return float(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"not a number or cv: {text!r}") from err


def _threshold(text: str) -> tuple[str, float]:
    """``--effect-event NAME=T``."""
    name, sep, value = text.rpartition("=")
    try:
        threshold = float(value)
    except ValueError:
        threshold = math.nan
    if not sep or not name.strip() or not math.isfinite(threshold):
        raise argparse.ArgumentTypeError(f"expected NAME=T with a finite threshold T, got {text!r}")
    return name.strip(), threshold


def _names(text: str) -> list[str]:
    names = [name.strip() for name in text.split(",") if name.strip()]
    if not names:
        raise argparse.ArgumentTypeError("expected comma-separated column names")
    return names


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m torch_causal_pc", description="torch-causal-pc tools")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    fit = commands.add_parser(
        "fit",
        help="fit a Joint Probability Tree to a CSV file and save it",
        description="Fit a Joint Probability Tree to a CSV file (numeric columns are continuous, text "
        "columns "
        "symbolic), save it as a safetensors model file and print a summary.",
    )
    fit.add_argument("data", help="CSV file with a header row")
    fit.add_argument("--out", required=True, help="path of the model file to write")
    fit.add_argument(
        "--min-samples-leaf",
        type=_samples,
        default=1,
        metavar="N",
        help="least rows per leaf, a fraction of the rows when < 1, or cv: chosen by cross-validation "
        "(default 1)",
    )
    fit.add_argument(
        "--smoothing",
        type=_smoothing,
        default=None,
        metavar="S",
        help="shrinkage of leaf densities toward their parent's, a weight in [0, 1] or cv (default: none)",
    )
    fit.add_argument(
        "--min-impurity-improvement",
        type=float,
        default=0.0,
        metavar="F",
        help="least mean relative impurity reduction of a split (default 0)",
    )
    fit.add_argument(
        "--max-depth", type=int, default=None, metavar="D", help="most splits on a path (default: none)"
    )
    fit.add_argument(
        "--precision",
        type=float,
        default=None,
        metavar="P",
        help="finest leaf cell mass fraction in (0, 1] (default 0.01)",
    )
    fit.add_argument(
        "--features",
        type=_names,
        default=None,
        metavar="A,B",
        help="columns the tree may split on (default: all)",
    )
    fit.add_argument(
        "--targets",
        type=_names,
        default=None,
        metavar="A,B",
        help="columns whose impurity the splits reduce (default: all)",
    )
    fit.add_argument(
        "--effect-event",
        type=_threshold,
        action="append",
        default=None,
        metavar="NAME=T",
        help="keep the event NAME >= T exact in every leaf (a cell edge at T), for a continuous effect that "
        "a causal diagnosis will ask about; repeatable",
    )
    fit.add_argument("--dropna", action="store_true", help="drop rows with missing values instead of failing")
    diagnose = commands.add_parser(
        "diagnose",
        help="certify a model on its causes and print the causal report of every plan of a CSV file",
        description="Load a model file, check its support determinism on the causes (a failed certificate "
        "stops: its interventional answers would not be exact), then diagnose every plan of the CSV file: per "
        "cause P(success | do(cause = v), rest of the plan), the primary cause, its recommended region (the "
        "densest cell at the best success probability) and the wider span on which that probability holds, "
        "and whether the plan lies outside the training support.",
    )
    diagnose.add_argument("model", help="model file (saved by fit or torch_causal_pc.save)")
    diagnose.add_argument("plans", help="CSV file with a header row and a column per cause (others ignored)")
    diagnose.add_argument("--causes", type=_names, required=True, metavar="A,B", help="the cause columns")
    diagnose.add_argument("--effect", required=True, metavar="Y", help="the effect variable")
    diagnose.add_argument(
        "--success",
        type=_names,
        required=True,
        metavar="T|V,W",
        help="the success event: a threshold T (success is effect >= T) for a continuous effect, the "
        "succeeding values for a symbolic one",
    )
    diagnose.add_argument("--rule", choices=("paper", "gain"), default="paper",
                          help="primary-cause rule: lowest pi at the observed value (paper) or largest repair "
                          "gain (gain); default paper")
    diagnose.add_argument("--typicality", choices=("density", "window"), default="density",
                          help="what rho measures (default density)")
    diagnose.add_argument("--out", default=None, metavar="REPORT.jsonl",
                          help="also write one JSON line per plan: its CSV row, its plan and its diagnosis")
    return parser


EXIT_FAILED, EXIT_USAGE = 1, 2


class _BadInput(Exception):
    """The CSV or the data is rejected (exit status 2)."""


def fit_command(args: argparse.Namespace) -> None:
    try:
        check_output_path(args.out)  # before the fit: a bad --out should not cost one
    except OutputPathError as err:
        raise _BadInput(err) from err
    frame = _read_csv(args.data)
    start = time.perf_counter()
    try:
        model = fit_jpt(
            frame,
            features=args.features,
            targets=args.targets,
            min_samples_leaf=args.min_samples_leaf,
            min_impurity_improvement=args.min_impurity_improvement,
            max_depth=args.max_depth,
            precision=args.precision,
            smoothing=args.smoothing,
            effect_events=None if args.effect_event is None else dict(args.effect_event),
            dropna=args.dropna,
        )
    except CircuitError as err:
        raise _BadInput(err) from err
    seconds = time.perf_counter() - start
    model.save(args.out)
    used = len(frame[[v.name for v in model.variables]].dropna()) if args.dropna else len(frame)
    dropped = f" ({len(frame) - used} with a missing value dropped)" if used < len(frame) else ""
    print(f"fitted {args.data}: {used} rows{dropped} x {len(model.variables)} variables in {seconds:.3f} s")
    print(summarize(model))
    print(f"saved to {args.out}")


class _Stopped(Exception):
    """The input is sound but the work cannot go on (exit status 1)."""


def diagnose_command(args: argparse.Namespace) -> None:
    try:
        if args.out is not None:
            check_output_path(args.out)
        model = load(args.model)
        causal = CausalCircuit(model, args.causes, args.effect)
        success = _success_event(causal, args.success)
    except (OutputPathError, CircuitError) as err:
        raise _BadInput(err) from err
    certificate = causal.verify()
    if not certificate.passed:
        raise _Stopped(f"{args.model} fails the support-determinism certificate on {args.causes}, so its "
                       f"interventional answers would not be exact:\n{certificate}")
    symbolic = {c.name: c for c in causal.causes if isinstance(c, Symbolic)}
    frame = _read_csv(args.plans, text_columns=list(symbolic))
    for name, variable in symbolic.items():
        if name in frame.columns:
            frame[name] = [_symbolic_cell(variable, cell) for cell in frame[name]]
    missing = [name for name in args.causes if name not in frame.columns]
    if missing:
        raise _BadInput(f"{args.plans}: no column for the causes {missing} (columns: {list(frame.columns)})")
    if frame.empty:
        raise _BadInput(f"{args.plans}: no plans (a header row only)")
    plans = frame[args.causes]
    try:
        result = causal.diagnose(plans, success, rule=args.rule, typicality=args.typicality)
    except CircuitError as err:
        raise _BadInput(f"{args.plans} (plan k on line k + 2): {err}") from err
    print(f"{args.model}: support determinism on {args.causes} PASSED; {len(frame)} plans from {args.plans}")
    for b in range(len(result)):
        print(f"\nplan {b} (line {b + 2} of {args.plans})")
        print(result[b])
    if args.out is not None:
        lines = [json.dumps({"row": b, "plan": {name: _jsonable(plans.iloc[b][name]) for name in args.causes},
                             "diagnosis": result.plan_dict(b)}) for b in range(len(result))]
        atomic_write(args.out, lambda path: Path(path).write_text("\n".join(lines) + "\n"))
        print(f"\nreports written to {args.out}")


def _success_event(causal: CausalCircuit, success: list[str]) -> dict[str, Any]:
    """``--success`` as an event on the effect: ``[T, inf)`` for a continuous effect, a value set for a symbolic
    one (checked against its values)."""
    effect = causal.effect
    if isinstance(effect, Symbolic):
        unknown = [value for value in success if value not in effect.values]
        if unknown:
            raise _BadInput(f"--success: {unknown} are not values of {effect.name!r}; its values are "
                            f"{list(effect.values)}")
        return {effect.name: set(success)}
    try:
        (threshold,) = (float(value) for value in success)
    except ValueError as err:
        raise _BadInput(f"--success: {effect.name!r} is continuous, so the success event is one threshold T "
                        f"(effect >= T), got {','.join(success)!r}") from err
    if not math.isfinite(threshold):
        raise _BadInput(f"--success: the threshold of {effect.name!r} must be finite, got {threshold}")
    return {effect.name: (threshold, math.inf)}


def _read_csv(path: str, text_columns: Sequence[str] = ()) -> pd.DataFrame:
    """The CSV at ``path``; ``text_columns`` are read as text (a symbolic value ``1`` stays the name ``"1"``)."""
    try:
        frame = pd.read_csv(path, dtype={name: str for name in text_columns})
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
        raise _BadInput(f"cannot read {path}: {err}") from err
    if not isinstance(frame.index, pd.RangeIndex):  # pandas took the surplus fields of every row as an index
        raise _BadInput(f"cannot read {path}: its rows have more fields than its header ({len(frame.columns)} "
                        f"columns: {list(frame.columns)})")
    if len(frame.columns) == 1 and any(mark in str(frame.columns[0]) for mark in ";\t|"):
        raise _BadInput(f"cannot read {path}: its header {frame.columns[0]!r} is one column; the file is read as "
                        "comma-separated (save it with commas)")
    return frame


def _symbolic_cell(variable: Symbolic, cell: Any) -> Any:
    """A plans-CSV cell of a symbolic cause: its value name where it is one (so a value named "1" is that
    value, not code 1), else an integer code, else the text (refused by name downstream)."""
    if not isinstance(cell, str) or cell in variable.values:
        return cell
    return int(cell) if cell.strip().isdigit() else cell


def _jsonable(value: Any) -> Any:
    return value.item() if hasattr(value, "item") else value


COMMANDS = {"fit": fit_command, "diagnose": diagnose_command}


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    with warnings_as_lines():
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    try:
        COMMANDS[args.command](args)
    except _Stopped as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_FAILED
    except _BadInput as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except (OSError, CircuitError) as err:  # writing the model
        print(f"error: {err}", file=sys.stderr)
        return EXIT_FAILED
    return 0


if __name__ == "__main__":
    sys.exit(main())
