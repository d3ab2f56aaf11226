"""Why each number is what it is: the anatomy of a run, per JPT.

* ``stages``: per method, the failed attempts by first failing stage (mean per seed);
* ``kinds``: per method, the failed attempts by kind of attempt (first attempts, unconstrained retries,
  corrected attempts; mean per seed): a correction acts on the later attempts only, so their failures bound
  what it can save, and a method whose planner learns from its own attempts may also change its first ones;
* ``pass_rates``: per method, the pass rate of first attempts, of unconstrained retries (later attempts not
  drawn from a correction) and of corrected attempts, over all seeds (None where there are none);
* ``blocks``: per method, the same per block of iterations (the adaptive methods' refit interval):
  failed attempts per seed and the pass rates above, so that what learning changes, and what a correction
  adds at each stage of it, can be read block by block;
* ``predicted_correction_success``: per method that corrects with the training JPT, the model's mean
  predicted success of its corrections as they are sampled (with what each verdict implicated, as stored in
  the diagnosis), over at most ``MAX_PREDICTED`` of them (evenly spaced), to set against the corrected
  attempts' pass rate: what the model promised, what the tester granted;
* ``single_cause``: for rejected unconstrained plans (the baseline's rejections, which every method shares
  through the common random numbers; at most ``MAX_DIAGNOSED`` of them, evenly spaced, seeds pooled), what
  moving one diagnosed cause alone (the others kept) to the centre of its recommended cell does, tested with
  the judge: per cause the share of plans it would have fixed, the share the best single cause would have
  fixed, and per primary-cause rule (``paper``, ``gain``) the share its named cause would have fixed and the
  mean repair gain the model predicted for it.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd
import torch
from torch import Tensor

from robot.experiment.training import CAUSES, training_data

MAX_DIAGNOSED = 400
MAX_PREDICTED = 200
RULES = ("paper", "gain")


def stage_failures(episodes: pd.DataFrame, seeds: int) -> dict[str, float]:
    """Failed attempts by first failing stage, mean per seed (most frequent first)."""
    failed = episodes[~episodes["passed"]]
    counts = failed["first_failing_stage"].fillna("unknown").value_counts()
    return {str(stage): float(count) / seeds for stage, count in counts.items()}


def attempt_kinds(episodes: pd.DataFrame) -> dict[str, pd.Series]:
    """Masks of the episode rows by kind: first attempts, unconstrained retries (later attempts the planner
    drew itself) and corrected attempts."""
    first = episodes["attempt"] == 1
    return {"first": first, "retry": ~first & ~episodes["corrected"], "corrected": episodes["corrected"]}


def kind_failures(episodes: pd.DataFrame, seeds: int) -> dict[str, float]:
    """Failed attempts by kind of attempt (:func:`attempt_kinds`), mean per seed: what a correction can
    change is the later attempts' share; the first attempts' failures are the planner's."""
    failed = ~episodes["passed"]
    return {kind: float((failed & mask).sum()) / seeds for kind, mask in attempt_kinds(episodes).items()}


def pass_rates(episodes: pd.DataFrame) -> dict[str, dict[str, float | int | None]]:
    """Pass rate and count of first attempts, unconstrained retries and corrected attempts."""
    out: dict[str, dict[str, float | int | None]] = {}
    for kind, mask in attempt_kinds(episodes).items():
        n = int(mask.sum())
        out[kind] = {"attempts": n, "pass_rate": float(episodes.loc[mask, "passed"].mean()) if n else None}
    return out


def blocks(episodes: pd.DataFrame, seeds: int, iterations: int, size: int) -> list[dict[str, Any]]:
    """Per block of ``size`` iterations (the last one may be shorter): its first and last iteration, failed
    attempts per seed and :func:`pass_rates`."""
    out = []
    for start in range(0, iterations, size):
        end = min(start + size, iterations)
        block = episodes[(episodes["iteration"] >= start) & (episodes["iteration"] < end)]
        out.append({"iterations": [start, end - 1], "failed_per_seed": float((~block["passed"]).sum()) / seeds,
                    "pass_rates": pass_rates(block)})
    return out


def predicted_correction_success(diagnoser: Any, episodes: pd.DataFrame,
                                 from_world: Callable[[Tensor], Tensor]) -> float | None:
    """The mean predicted success of the corrections a method drew (its diagnosed rejections), or None."""
    predict = getattr(diagnoser, "predicted_success", None)
    diagnosed = episodes[episodes["diagnosis"].notna()]
    if predict is None or not len(diagnosed):
        return None
    diagnosed = diagnosed.iloc[evenly_spaced(len(diagnosed), MAX_PREDICTED)]
    values = np.array(predict(from_world(plan_tensor(diagnosed)), _implicated(diagnosed["diagnosis"])), dtype=float)
    return float(np.nanmean(values)) if np.isfinite(values).any() else None


def _implicated(diagnoses: pd.Series) -> Tensor | None:
    """``[N, 5]`` what each stored diagnosis' verdict implicated (its ``implicated`` cause names; every cause
    where a row does not say), or None where no row says."""
    said = [json.loads(text).get("implicated") for text in diagnoses]
    if all(names is None for names in said):
        return None
    return torch.tensor([[names is None or cause in names for cause in CAUSES] for names in said])


def evenly_spaced(n: int, most: int) -> np.ndarray:
    """At most ``most`` of ``n`` row positions, evenly spaced (all of them if there are fewer)."""
    return np.unique(np.linspace(0, n - 1, min(n, most)).round().astype(int)) if n else np.zeros(0, dtype=int)


def plan_tensor(episodes: pd.DataFrame) -> Tensor:
    """``[N, 5]`` the plans of episode rows (world frame; arm as its code)."""
    return training_data(episodes)[:, :5]


def single_cause(diagnoser: Any, passes: Callable[[Tensor], Tensor], rejected: Tensor,
                 to_world: Callable[[Tensor], Tensor]) -> dict[str, Any] | None:
    """The single-cause anatomy of rejected plans ``[B, 5]`` (planner frame), ``passes(plans [N, 5]) -> [N]``
    the judge's verdicts in the deployment world; None where the diagnoser cannot say what moving one cause
    does (it has no ``single_cause_moves``) or there is nothing to diagnose."""
    moves = getattr(diagnoser, "single_cause_moves", None)
    if moves is None or not len(rejected):
        return None
    rejected = rejected[evenly_spaced(len(rejected), MAX_DIAGNOSED)]
    found = moves(rejected)
    valid, causes = found["valid"], found["causes"]
    fixed = torch.zeros_like(valid)
    fixed[valid] = passes(to_world(found["moved"][valid]))
    rows = torch.arange(len(rejected))
    out: dict[str, Any] = {
        "plans": len(rejected),
        "fixed_by_cause": {cause: float(fixed[:, i].double().mean()) for i, cause in enumerate(causes)},
        "fixed_by_best_cause": float(fixed.any(1).double().mean()),
    }
    gains = found["gains"]
    for rule in RULES:
        primary = found[f"primary_{rule}"]
        named_gain = gains[rows, primary]
        defined = ~torch.isnan(named_gain)
        out[rule] = {
            "fixed_by_named_cause": float(fixed[rows, primary].double().mean()),
            "mean_repair_gain": float(named_gain[defined].mean()) if bool(defined.any()) else None,
            "named": {cause: float((primary == i).double().mean()) for i, cause in enumerate(causes)},
        }
    return out
