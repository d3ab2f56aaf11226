"""Command line: ``python -m torch_causal_pc fit data.csv --min-samples-leaf 25 [--smoothing cv] --out model``.

Exit status (as ``python -m robot``): 0 on success, 1 when the model cannot be written, 2 on bad usage
(argparse) or bad input: a CSV that cannot be read, data or settings the fit rejects, an ``--out`` that is a
directory, device node, FIFO or socket (checked before fitting). Messages go to stderr, one line each. The
model is written atomically (a temporary file in the target directory, renamed onto ``--out``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence

import pandas as pd

from .core.files import check_output_path
from .errors import CircuitError, OutputPathError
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
    fit.add_argument("--dropna", action="store_true", help="drop rows with missing values instead of failing")
    return parser


EXIT_FAILED, EXIT_USAGE = 1, 2


class _BadInput(Exception):
    """The CSV or the data is rejected (exit status 2)."""


def fit_command(args: argparse.Namespace) -> None:
    try:
        check_output_path(args.out)  # before the fit: a bad --out should not cost one
    except OutputPathError as err:
        raise _BadInput(err) from err
    try:
        frame = pd.read_csv(args.data)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
        raise _BadInput(f"cannot read {args.data}: {err}") from err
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
            dropna=args.dropna,
        )
    except CircuitError as err:
        raise _BadInput(err) from err
    seconds = time.perf_counter() - start
    model.save(args.out)
    print(f"fitted {args.data}: {len(frame)} rows x {len(model.variables)} variables in {seconds:.3f} s")
    print(summarize(model))
    print(f"saved to {args.out}")


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        fit_command(args)
    except _BadInput as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except (OSError, CircuitError) as err:  # writing the model
        print(f"error: {err}", file=sys.stderr)
        return EXIT_FAILED
    return 0


if __name__ == "__main__":
    sys.exit(main())
