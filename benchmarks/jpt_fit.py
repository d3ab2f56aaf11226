"""JPT fitting: torch_causal_pc.fit_jpt side by side with pyjpt 1.3.4 and probabilistic-model 26.7.0.

Data sets (synthetic, generated here with fixed seeds):
* ``robot``: a stand-in for the small real robot data set: ~1,700 logged pick-and-place executions x 6 columns
  (pick/place approach positions, arm, milk_end_z). Plans are uniform over their design ranges; successes
  (milk ends on the target table) concentrate in arm-dependent sub-regions; failures drop the milk.
* ``speed``: the fit-speed data of issue 15, 2,000 x 5: ``robot`` at 2,000 rows without
  ``place_approach_y``.
* ``large``: 100,000 x 10 rows: a 4-component mixture of correlated Gaussians in 9 columns plus a symbolic
  column that correlates with the component.

And one logged with our own robot stack:
* ``tester``: 1,700 pick-and-place executions in the open world, tested by the PR2 tester (``robot``): plans
  uniform over the collection ranges, ``milk_end_z`` the delivered height where the plan ran to its end and
  0 where it stopped at a geometric stage, as the experiment's planner is trained (``robot.experiment.planner``).

Models: ours (default settings and with ``smoothing="cv"``), pyjpt, probabilistic-model, all with the same
``min_samples_leaf`` and precision. Metrics on a held-out set drawn from the same generator: fit time (median
of ``--repeats``, and the fastest), the mean held-out log density with each row floored at ``log 1e-6`` (so
rows of zero likelihood count), the mean over rows every model gives positive likelihood (so the models are
compared on the same rows), each model's own mean over its positive rows, and the zero-likelihood rate.

Run: ``PYTHONPATH=. python benchmarks/jpt_fit.py [--skip-large-peers]``; writes results/jpt_fit.json.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import statistics
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from torch_causal_pc.learning import fit_jpt, summarize
from torch_causal_pc.learning.frames import training_matrix

RESULTS = Path(__file__).resolve().parent / "results"
FLOOR = math.log(1e-6)  # held-out log densities are floored here for the mean over all rows
SPEED_COLUMNS = ["pick_approach_x", "pick_approach_y", "place_approach_x", "arm", "milk_end_z"]


# -- data --------------------------------------------------------------------------------------------------
def robot_like(n: int, seed: int) -> pd.DataFrame:
    """Synthetic pick-and-place log: plan parameters and the milk's final height."""
    rng = np.random.default_rng(seed)
    pick_x, pick_y = rng.uniform(1.2, 1.8, n), rng.uniform(-0.4, 0.4, n)
    place_x, place_y = rng.uniform(3.2, 3.8, n), rng.uniform(-0.4, 0.4, n)
    arm = rng.choice(["LEFT", "RIGHT"], n)
    side = np.where(arm == "LEFT", 1.0, -1.0)
    reach = (side * pick_y > -0.2) & (np.abs(pick_x - 1.45) < 0.25)  # the arm reaches the milk
    placeable = (side * place_y > -0.3) & (place_x < 3.7)  # and can put it down
    success = reach & placeable & (rng.uniform(0, 1, n) < 0.95)
    on_table = 0.78 + 0.02 * (place_x - 3.2) + rng.normal(0, 0.004, n)
    on_floor = rng.uniform(0.02, 0.12, n)
    return pd.DataFrame(
        {
            "pick_approach_x": pick_x,
            "pick_approach_y": pick_y,
            "place_approach_x": place_x,
            "place_approach_y": place_y,
            "arm": arm,
            "milk_end_z": np.where(success, on_table, on_floor),
        }
    )


def tester_log(n: int, seed: int) -> pd.DataFrame:
    """``n`` uniform open-world plans tested by the PR2 tester, in the paper's columns (see the module doc)."""
    from robot.experiment.episodes import ARM_NAMES
    from robot.experiment.loop import generator
    from robot.experiment.pipeline import uniform_plans
    from robot.experiment.tester_judge import TesterJudge
    from robot.experiment.training import training_data

    plans = uniform_plans(n, generator(seed, 0, 0))
    verdicts = TesterJudge("open", 0.7).test(plans)
    columns = ["pick_approach_x", "pick_approach_y", "place_approach_x", "place_approach_y"]
    episodes = pd.DataFrame(plans[:, :4].numpy(), columns=columns)
    episodes["pick_arm"] = [ARM_NAMES[int(code)] for code in plans[:, 4].tolist()]
    episodes["first_failing_stage"] = verdicts.stage
    episodes["milk_end_z"] = verdicts.z.numpy()
    rows = training_data(episodes).numpy()  # the effect as the planner sees it
    frame = pd.DataFrame(rows[:, :4], columns=columns)
    frame["arm"] = [ARM_NAMES[int(code)] for code in rows[:, 4]]
    frame["milk_end_z"] = rows[:, 5]
    return frame


def large_mixture(n: int, seed: int) -> pd.DataFrame:
    """4 correlated Gaussian components in 9 columns plus a symbolic column tied to the component."""
    rng = np.random.default_rng(seed)
    structure = np.random.default_rng(1234)  # the same components for every seed
    means = structure.uniform(-5, 5, (4, 9))
    factors = structure.normal(0, 0.6, (4, 9, 9))
    component = rng.integers(0, 4, n)
    noise = rng.normal(0, 1, (n, 9))
    values = means[component] + np.einsum("nij,nj->ni", factors[component], noise)
    frame = pd.DataFrame(values, columns=[f"v{i}" for i in range(9)])
    label = np.where(rng.uniform(0, 1, n) < 0.9, component, rng.integers(0, 4, n))
    frame["kind"] = np.array(["a", "b", "c", "d"])[label]
    return frame


# -- models ------------------------------------------------------------------------------------------------
def fit_ours(train: pd.DataFrame, min_samples_leaf: int | str, precision: float, **options):
    """Our fit (``options``: further :func:`fit_jpt` arguments, e.g. ``smoothing``)."""
    start = time.perf_counter()
    model = fit_jpt(train, min_samples_leaf=min_samples_leaf, precision=precision, **options)
    seconds = time.perf_counter() - start

    def log_likelihood(test: pd.DataFrame) -> np.ndarray:
        _, rows = training_matrix(test, model.variables)
        return model.log_likelihood(rows).numpy()

    return seconds, log_likelihood, f"{summarize(model).leaves} leaves"


def fit_pyjpt(train: pd.DataFrame, min_samples_leaf: int, precision: float):
    from jpt.trees import JPT
    from jpt.variables import infer_from_dataframe

    train = _object_strings(train)  # pyjpt does not know pandas 3's string dtype
    variables = infer_from_dataframe(train, scale_numeric_types=False, precision=precision)
    start = time.perf_counter()
    model = JPT(variables, min_samples_leaf=min_samples_leaf).fit(train, multicore=1)
    seconds = time.perf_counter() - start

    def log_likelihood(test: pd.DataFrame) -> np.ndarray:
        test = _object_strings(test)
        with np.errstate(divide="ignore"):
            return np.log(model.likelihood(test, multicore=1)) + np.log(_pyjpt_priors(model, test))

    return seconds, log_likelihood, f"{len(model.leaves)} leaves"


def fit_probabilistic_model(train: pd.DataFrame, min_samples_leaf: int, precision: float):
    from probabilistic_model.learning.jpt.jpt import JointProbabilityTree
    from probabilistic_model.learning.jpt.variables import infer_variables_from_dataframe

    train = _object_strings(train)
    variables = infer_variables_from_dataframe(train)
    for variable in variables:  # without this probabilistic-model never splits numeric data
        variable.standard_deviation = 0
    start = time.perf_counter()
    tree = JointProbabilityTree(variables, min_samples_per_leaf=min_samples_leaf)
    circuit = tree.fit(train)
    seconds = time.perf_counter() - start

    def log_likelihood(test: pd.DataFrame) -> np.ndarray:
        from random_events.variable import Symbolic

        codes = tree.preprocess_data(_object_strings(test)[[v.name for v in tree.variables]])
        events = codes.astype(object)  # its symbolic leaves compare hashes of the domain elements
        for i, variable in enumerate(circuit.variables):
            if isinstance(variable, Symbolic):
                elements = variable.domain.simple_sets
                events[:, i] = [hash(elements[int(c)]) for c in codes[:, i]]
        return np.asarray(circuit.log_likelihood(events), dtype=float)

    return seconds, log_likelihood, f"{len(tree.root.subcircuits)} leaves"


def _pyjpt_priors(model, test: pd.DataFrame) -> np.ndarray:
    """pyjpt's ``likelihood`` is the density *inside* the leaf a row falls in (without the leaf's prior), so
    it does not integrate to 1; the joint density is the leaf prior times it (0 where no leaf applies)."""
    from jpt.learning.preprocessing import preprocess_data
    from jpt.variables import ValueAssignment

    priors = np.zeros(len(test))
    for i, row in enumerate(preprocess_data(model, test, multicore=1).itertuples(index=False)):
        values = ValueAssignment(
            [(v, v.assignment2set(x)) for v, x in zip(model.variables, row, strict=True)], model.variables
        )
        for leaf in model.apply(values):
            priors[i] = leaf.prior
    return priors


def _object_strings(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.astype({c: object for c in frame.columns if not pd.api.types.is_numeric_dtype(frame[c])})


MODELS = {
    "torch_causal_pc": fit_ours,
    "torch_causal_pc, smoothing=cv": lambda train, msl, precision: fit_ours(train, msl, precision, smoothing="cv"),
    "pyjpt 1.3.4": fit_pyjpt,
    "probabilistic-model 26.7.0": fit_probabilistic_model,
}


# -- runner ------------------------------------------------------------------------------------------------
def run(
    name: str,
    train: pd.DataFrame,
    test: pd.DataFrame,
    models: list[str],
    min_samples_leaf: int,
    precision: float,
    repeats: int,
) -> dict:
    rows = {}
    lls = {}
    for label in models:
        times, evaluate, size = [], None, ""
        for _ in range(repeats):
            gc.collect()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                seconds, evaluate, size = MODELS[label](train, min_samples_leaf, precision)
            times.append(seconds)
        start = time.perf_counter()
        ll = evaluate(test)
        lls[label] = ll
        rows[label] = {
            "fit_s": statistics.median(times),
            "fit_s_best": min(times),
            "fit_s_all": times,
            "eval_s": time.perf_counter() - start,
            "size": size,
            "zero_rate": float(np.mean(~np.isfinite(ll))),
            "mean_ll_floored": float(np.mean(np.maximum(np.nan_to_num(ll, nan=-np.inf), FLOOR))),
            "mean_ll_own_finite": float(np.mean(ll[np.isfinite(ll)])) if np.isfinite(ll).any() else None,
        }
    common = np.logical_and.reduce([np.isfinite(ll) for ll in lls.values()])
    for label, ll in lls.items():
        rows[label]["mean_ll_common"] = float(np.mean(ll[common])) if common.any() else None
    return {
        "dataset": name,
        "train_rows": len(train),
        "test_rows": len(test),
        "columns": train.shape[1],
        "min_samples_leaf": min_samples_leaf,
        "precision": precision,
        "common_rows": int(common.sum()),
        "models": rows,
    }


def print_table(result: dict) -> None:
    print(
        f"\n{result['dataset']}: {result['train_rows']} x {result['columns']} train, "
        f"{result['test_rows']} test, "
        f"min_samples_leaf={result['min_samples_leaf']}, precision={result['precision']}, "
        f"{result['common_rows']} rows finite for all"
    )
    print(f"{'model':32s} {'fit s':>9s} {'LL floored':>10s} {'LL common':>10s} {'LL own':>9s} {'zero %':>7s}  size")
    for label, row in result["models"].items():
        common = row["mean_ll_common"]
        own = row["mean_ll_own_finite"]
        print(
            f"{label:32s} {row['fit_s']:9.4f} {row['mean_ll_floored']:10.3f} "
            f"{common if common is not None else float('nan'):10.3f} "
            f"{own if own is not None else float('nan'):9.3f} {100 * row['zero_rate']:7.2f}  {row['size']}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--repeats", type=int, default=15, help="fits per model on the small data (median reported)"
    )
    parser.add_argument("--skip-large-peers", action="store_true", help="fit only ours on the 100k data")
    parser.add_argument("--precision", type=float, default=0.01, help="leaf precision (pyjpt's default 0.01)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    peers = list(MODELS)
    results = [
        run("speed", robot_like(2000, 0)[SPEED_COLUMNS], robot_like(3000, 1)[SPEED_COLUMNS], peers, 25,
            args.precision, args.repeats),
        run("robot", robot_like(1700, 0), robot_like(3000, 1), peers, 25, args.precision, args.repeats),
        run("tester", tester_log(1700, 0), tester_log(3000, 1), peers, 25, args.precision, args.repeats),
        run(
            "large",
            large_mixture(100_000, 0),
            large_mixture(20_000, 1),
            peers[:1] if args.skip_large_peers else peers,
            25,
            args.precision,
            1,
        ),
    ]
    for result in results:
        print_table(result)
    RESULTS.mkdir(exist_ok=True)
    meta = {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "machine": platform.machine(),
        "threads": torch.get_num_threads(),
        "load_average_end": os.getloadavg(),
        "fit_s": "median of the repeats (fit_s_best: the fastest)",
    }
    (RESULTS / "jpt_fit.json").write_text(json.dumps({"meta": meta, "results": results}, indent=2))


if __name__ == "__main__":
    main()
