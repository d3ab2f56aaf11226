"""Held-out log-likelihood of JPTs by 5-fold cross-validation: our fits (default, smoothed, leaf size chosen)
side by side with pyjpt 1.3.4 and probabilistic-model 26.7.0, on the same folds in the same run.

Data sets:
* the JPT benchmark's (``benchmarks/jpt_fit.py``): ``robot`` (synthetic robot-like log, 1,700 x 6),
  ``tester`` (1,700 plans tested by our PR2 tester, 1,700 x 6; built once and cached under ``build/``), and
  ``large`` (the 10-column Gaussian mixture, on 20,000 rows: its 100,000-row fit takes the peers minutes per
  fold);
* public tabular data shipped with scikit-learn (no download): ``iris`` (150 x 5), ``wine`` (178 x 14),
  ``breast_cancer`` (569 x 31), ``diabetes`` (442 x 11); the class columns are symbolic.

Every row is held out once (folds from a fixed-seed permutation). Per model: the mean held-out log density
with each row's log density floored at ``log 1e-6`` (so that rows of zero likelihood count), its standard
error over the folds, the mean on the rows every model covers (positive likelihood), and the zero-likelihood
rate. All models get ``min_samples_leaf=25`` and precision 0.01, except ours with ``min_samples_leaf="cv"``.

Run: ``PYTHONPATH=. python benchmarks/jpt_heldout.py [--sets robot,iris]``; writes
``results/jpt_heldout.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from benchmarks.jpt_fit import MODELS, fit_ours, large_mixture, robot_like, tester_log

RESULTS = Path(__file__).resolve().parent / "results"
CACHE = Path(__file__).resolve().parents[1] / "build" / "benchmarks"
FOLDS = 5
FLOOR = math.log(1e-6)
MIN_SAMPLES_LEAF = 25
PRECISION = 0.01


def _sklearn(name: str) -> pd.DataFrame:
    import sklearn.datasets

    bunch = getattr(sklearn.datasets, f"load_{name}")(as_frame=True)
    frame = bunch.frame.copy()
    if name != "diabetes":  # a class label: symbolic
        frame["target"] = np.asarray(bunch.target_names)[bunch.target.to_numpy()]
    return frame


def _tester() -> pd.DataFrame:
    path = CACHE / "tester_1700_0.csv"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        tester_log(1700, 0).to_csv(path, index=False)
    return pd.read_csv(path)


DATA: dict[str, Callable[[], pd.DataFrame]] = {
    "robot": lambda: robot_like(1700, 0),
    "tester": _tester,
    "large": lambda: large_mixture(20_000, 0),
    "iris": lambda: _sklearn("iris"),
    "wine": lambda: _sklearn("wine"),
    "breast_cancer": lambda: _sklearn("breast_cancer"),
    "diabetes": lambda: _sklearn("diabetes"),
}

OURS = {
    "ours": {},
    "ours, smoothing=cv": {"smoothing": "cv"},
    "ours, smoothing=cv, min_samples_leaf=cv": {"smoothing": "cv", "min_samples_leaf": "cv"},
}
PEERS = ["pyjpt 1.3.4", "probabilistic-model 26.7.0"]


def _fit(label: str, train: pd.DataFrame):
    if label in OURS:
        options = dict(OURS[label])
        return fit_ours(train, options.pop("min_samples_leaf", MIN_SAMPLES_LEAF), PRECISION, **options)
    return MODELS[label](train, MIN_SAMPLES_LEAF, PRECISION)


def cross_validate(name: str, frame: pd.DataFrame, models: list[str]) -> dict:
    """Every model's held-out log densities of every row, fold by fold, and the summary figures."""
    fold = np.random.default_rng(0).permutation(len(frame)) % FOLDS
    ll = {label: np.empty(len(frame)) for label in models}
    fit_s = {label: [] for label in models}
    for f in range(FOLDS):
        train, test = frame[fold != f].reset_index(drop=True), frame[fold == f].reset_index(drop=True)
        for label in models:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                seconds, evaluate, _ = _fit(label, train)
                ll[label][fold == f] = evaluate(test)
            fit_s[label].append(seconds)
    common = np.logical_and.reduce([np.isfinite(v) for v in ll.values()])
    rows = {}
    for label, values in ll.items():
        floored = np.maximum(np.where(np.isnan(values), -np.inf, values), FLOOR)
        per_fold = [floored[fold == f].mean() for f in range(FOLDS)]
        rows[label] = {
            "floored": float(floored.mean()),
            "floored_se": float(np.std(per_fold, ddof=1) / math.sqrt(FOLDS)),
            "common": float(values[common].mean()) if common.any() else None,
            "zero_rate": float(np.mean(~np.isfinite(values))),
            "fit_s_median": float(np.median(fit_s[label])),
        }
    return {"dataset": name, "rows": len(frame), "columns": frame.shape[1], "common_rows": int(common.sum()),
            "models": rows}


def print_table(result: dict) -> None:
    print(f"\n{result['dataset']} ({result['rows']} x {result['columns']}, {result['common_rows']} rows every "
          "model covers)")
    print("| model | floored LL | LL on common rows | zero rate | fit s |")
    print("|---|---:|---:|---:|---:|")
    for label, row in result["models"].items():
        common = "-" if row["common"] is None else f"{row['common']:.3f}"
        print(f"| {label} | {row['floored']:.3f} +- {row['floored_se']:.3f} | {common} | "
              f"{100 * row['zero_rate']:.2f} % | {row['fit_s_median']:.3f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", default=",".join(DATA), help="comma-separated data sets")
    parser.add_argument("--no-peers", action="store_true", help="our fits only")
    args = parser.parse_args()
    torch.set_num_threads(1)
    models = list(OURS) + ([] if args.no_peers else PEERS)
    started = time.perf_counter()
    results = []
    for name in args.sets.split(","):
        results.append(cross_validate(name, DATA[name](), models))
        print_table(results[-1])
    meta = {"python": platform.python_version(), "torch": torch.__version__, "machine": platform.machine(),
            "load_average": os.getloadavg(), "folds": FOLDS, "floor": "log 1e-6",
            "min_samples_leaf": MIN_SAMPLES_LEAF, "precision": PRECISION,
            "seconds": time.perf_counter() - started}
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "jpt_heldout.json").write_text(json.dumps({"meta": meta, "results": results}, indent=2))


if __name__ == "__main__":
    main()
