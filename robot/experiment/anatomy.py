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
  mean repair gain the model predicted for it;
* ``own_diagnoses``: per method that diagnoses, the same moves on its own diagnosed rejections as it stored
  them (at most ``MAX_DIAGNOSED``, evenly spaced in plan order), i.e. on the circuit it held then, the updated
  one for an adaptive method: per cause, the best single cause, the primary cause it named (the run's rule),
  the cause each rule names among the causes the verdict implicated (``primary_causes`` on the stored
  scores, ties in pi and rho broken by the stored cause order) and the pass rate of the attempt that
  followed (what the method did instead); the same for the rejections whose verdict vouched for part of the
  plan, where a verified correction keeps that part.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd
import torch
from torch import Tensor

from robot.experiment.planner import implicated_suspects
from robot.experiment.training import CAUSES, plan_variables, training_data
from torch_causal_pc.causal.diagnosis import primary_causes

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
    parsed = [json.loads(text) for text in diagnosed["diagnosis"]]
    values = np.array(predict(from_world(plan_tensor(diagnosed)), _implicated(parsed)), dtype=float)
    return float(np.nanmean(values)) if np.isfinite(values).any() else None


def _implicated(diagnoses: list[dict[str, Any]]) -> Tensor | None:
    """``[N, 5]`` what each stored diagnosis (parsed) says its verdict implicated (its ``implicated`` cause
    names; every cause where a row does not say), or None where no row says."""
    said = [diagnosis.get("implicated") for diagnosis in diagnoses]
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
    causes = found["causes"]
    fixed = moved_fixes(found["moved"], found["valid"], passes, to_world)
    rows = torch.arange(len(rejected))
    out: dict[str, Any] = {"plans": len(rejected), **_fix_shares(fixed, causes)}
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


def moved_fixes(moved: Tensor, valid: Tensor, passes: Callable[[Tensor], Tensor],
                to_world: Callable[[Tensor], Tensor]) -> Tensor:
    """``[B, C]`` bool: whether plan b with cause i moved (``moved [B, C, 5]``, planner frame) passes the judge
    (``passes``, deployment world); False where the move is not ``valid [B, C]`` (untested)."""
    fixed = torch.zeros_like(valid)
    if bool(valid.any()):
        fixed[valid] = passes(to_world(moved[valid]))
    return fixed


def _fix_shares(fixed: Tensor, causes: list[str]) -> dict[str, Any]:
    """Per cause the share of plans its move fixed (``fixed [B, C]``), and the share some single move fixed."""
    return {"fixed_by_cause": {cause: _share(fixed[:, i]) for i, cause in enumerate(causes)},
            "fixed_by_best_cause": _share(fixed.any(1))}


def _share(hits: Tensor) -> float | None:
    """The share of True (or the mean, ignoring NaN, of floats) in ``hits [B]``; None where it is empty."""
    values = hits.double()
    values = values[~torch.isnan(values)]
    return float(values.mean()) if len(values) else None


def stored_moves(diagnoses: pd.Series, plans: Tensor) -> dict[str, Any] | None:
    """What moving one cause alone to the centre of its stored recommended cell does to each plan ``[B, 5]``
    (planner frame) diagnosed as ``diagnoses`` (the diagnoser's JSON, ``Diagnosis.to_dict``): ``moved [B, C,
    5]``, ``valid [B, C]`` (False where cause i had no recommended cell), ``primary [B]`` (index of the named
    cause), ``among_implicated`` (per rule ``[B]``: the cause it names among those the verdict implicated,
    every cause where it implicated none of them or did not say), ``vouched [B]`` (the verdict vouched for
    some of the plan's columns, not all) and ``causes``, the C diagnosed causes; None where the stored
    diagnoses do not carry every cause's cell (another diagnoser)."""
    parsed = [json.loads(text) for text in diagnoses]
    if not parsed or any("causes" not in d for d in parsed):
        return None
    causes = [entry["cause"] for entry in parsed[0]["causes"]]
    arm = plan_variables()[CAUSES.index("arm")]
    moved = plans[:, None].repeat(1, len(causes), 1)
    valid = torch.zeros(len(parsed), len(causes), dtype=torch.bool)
    for b, diagnosis in enumerate(parsed):
        for i, entry in enumerate(diagnosis["causes"]):
            region = entry["recommended_region"]
            if region is None:
                continue
            (cell,) = region.values()
            column = CAUSES.index(entry["cause"])
            moved[b, i, column] = arm.encode(cell[0]) if entry["cause"] == "arm" else (cell[0] + cell[1]) / 2
            valid[b, i] = True
    implicated = _implicated(parsed)  # vouched: some columns implicated, not all (as ``vouched_columns``)
    suspects = implicated_suspects(implicated, [CAUSES.index(cause) for cause in causes])
    scores = {key: torch.tensor([[math.nan if entry[key] is None else entry[key] for entry in d["causes"]]
                                 for d in parsed], dtype=torch.float64)
              for key in ("probability", "rho", "recommended_probability")}
    return {
        "causes": causes,
        "moved": moved,
        "valid": valid,
        "primary": torch.tensor([causes.index(d["primary_cause"]) for d in parsed]),
        "among_implicated": {rule: primary_causes(scores["probability"], scores["rho"],
                                                  scores["recommended_probability"], rule,
                                                  list(range(len(causes))), suspects) for rule in RULES},
        "vouched": (torch.zeros(len(parsed), dtype=torch.bool) if implicated is None
                    else implicated.any(1) & ~implicated.all(1)),
    }


def following_passed(episodes: pd.DataFrame, rows: pd.DataFrame) -> Tensor:
    """``[B]`` float64: 1 where the attempt after each of ``rows`` (episode rows of ``episodes``) passed, 0
    where it failed, NaN where there was none (the iteration's last attempt)."""
    keys = ["seed", "iteration", "attempt"]
    after = rows[keys].assign(attempt=rows["attempt"] + 1)
    found = after.merge(episodes[[*keys, "passed"]], on=keys, how="left")["passed"]
    return torch.tensor(found.astype(float).to_numpy(), dtype=torch.float64)


def own_diagnoses(episodes: pd.DataFrame, passes: Callable[[Tensor], Tensor],
                  from_world: Callable[[Tensor], Tensor], to_world: Callable[[Tensor], Tensor]
                  ) -> dict[str, Any] | None:
    """The single-cause anatomy of a method's own diagnosed rejections (``episodes``: its store rows, plan
    order; ``passes(plans [N, 5]) -> [N]`` the judge in the deployment world), on the cells its diagnoses
    stored; None where it stored none, or not in the diagnoser's format (:func:`stored_moves`)."""
    diagnosed = episodes[episodes["diagnosis"].notna()]
    diagnosed = diagnosed.iloc[evenly_spaced(len(diagnosed), MAX_DIAGNOSED)]
    found = stored_moves(diagnosed["diagnosis"], from_world(plan_tensor(diagnosed)))
    if found is None:
        return None
    causes, primary, vouched = found["causes"], found["primary"], found["vouched"]
    fixed = moved_fixes(found["moved"], found["valid"], passes, to_world)
    rows = torch.arange(len(fixed))
    named = fixed[rows, primary]
    among = {rule: fixed[rows, index] for rule, index in found["among_implicated"].items()}
    followed = following_passed(episodes, diagnosed)
    return {
        "plans": len(diagnosed),
        **_fix_shares(fixed, causes),
        "fixed_by_named_cause": _share(named),
        "fixed_among_implicated": {rule: _share(hits) for rule, hits in among.items()},
        "named": {cause: _share(primary == i) for i, cause in enumerate(causes)},
        "followed_pass_rate": _share(followed),
        "vouched": {"share": _share(vouched), "fixed_by_best_cause": _share(fixed[vouched].any(1)),
                    "fixed_by_named_cause": _share(named[vouched]),
                    "fixed_among_implicated": {rule: _share(hits[vouched]) for rule, hits in among.items()},
                    "followed_pass_rate": _share(followed[vouched])},
    }
