"""The experiment's metrics, defined once and computed the same way for both methods, with 95% confidence
intervals over seeds (Student t on the per-seed values).

Per seed, from the episodes of one run (one row per attempt, with ``iteration``, ``attempt``, ``passed``,
``corrected``, ``out_of_support``, ``time_s``, ``prep_time_s``):

- ``successful_plans``: iterations that ended with a passing plan;
- ``failed_iterations``: iterations that reached the attempt cap without a pass;
- ``total_failed_attempts``: rejected attempts;
- ``recovery_attempts``: attempts after the first rejection of an iteration;
- ``corrected_attempts``: attempts drawn from a causal correction;
- ``avg_attempts_per_recovery``: recovery attempts per iteration whose first attempt failed;
- ``avg_time_per_recovery_s``: over those iterations, seconds from the first rejection to the pass (or the
  cap): tester, sampling, diagnosis, correction and learning time of every later attempt, diagnosis of the
  first rejection included;
- ``learning_time_s``: seconds an adaptive planner spent learning from the verdicts (updates, refits,
  re-certification), over all attempts (0 for the other methods);
- ``max_attempts``: most attempts in one iteration;
- ``tester_calls``: plans submitted to the tester (= attempts);
- ``out_of_support``: rejected attempts whose plan lies outside the planner's support (every cause has
  zero interventional mass around its value).

``retry_reduction_pct`` = 100 (1 - method / reference total failed attempts), per seed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

METRICS = (
    "successful_plans",
    "failed_iterations",
    "total_failed_attempts",
    "recovery_attempts",
    "corrected_attempts",
    "avg_attempts_per_recovery",
    "avg_time_per_recovery_s",
    "learning_time_s",
    "max_attempts",
    "tester_calls",
    "out_of_support",
)
CONFIDENCE = 0.95


def seed_metrics(episodes: pd.DataFrame) -> dict[str, float]:
    """The metrics of one seed's episodes (one run). Averages over no recoveries are NaN."""
    if episodes.empty:
        raise ValueError("no episodes to compute metrics from")
    ordered = episodes.sort_values(["iteration", "attempt"])
    groups = ordered.groupby("iteration", sort=True)
    attempts = groups.size()
    passed = groups["passed"].any()
    first_failed = ~groups["passed"].first()
    later = ordered[ordered["attempt"] > 1]
    learning = ordered["learn_time_s"] if "learn_time_s" in ordered else pd.Series(0.0, index=ordered.index)
    recovery_time = (later["time_s"] + later["prep_time_s"] + learning[later.index]).groupby(later["iteration"]).sum()
    recovering = first_failed[first_failed].index
    n_recovering = len(recovering)
    recovery_attempts = float((attempts[recovering] - 1).sum())
    return {
        "successful_plans": float(passed.sum()),
        "failed_iterations": float((~passed).sum()),
        "total_failed_attempts": float((~ordered["passed"]).sum()),
        "recovery_attempts": recovery_attempts,
        "corrected_attempts": float(ordered["corrected"].sum()),
        "avg_attempts_per_recovery": recovery_attempts / n_recovering if n_recovering else math.nan,
        "avg_time_per_recovery_s": (
            float(recovery_time.reindex(recovering, fill_value=0.0).sum()) / n_recovering
            if n_recovering
            else math.nan
        ),
        "learning_time_s": float(learning.sum()),
        "max_attempts": float(attempts.max()),
        "tester_calls": float(len(ordered)),
        "out_of_support": float((ordered["out_of_support"] & ~ordered["passed"]).sum()),
    }


def retry_reduction_pct(reference_failed: float, method_failed: float) -> float:
    """100 (1 - method / reference) failed attempts; NaN when the reference has none."""
    return 100.0 * (1.0 - method_failed / reference_failed) if reference_failed > 0 else math.nan


def t_quantile(probability: float, dof: int) -> float:
    """The ``probability`` quantile of Student's t with ``dof`` degrees of freedom (bisection on the CDF,
    the CDF by Simpson integration of the density; accurate to ~1e-9)."""
    if dof < 1 or not 0.5 <= probability < 1:
        raise ValueError(f"t_quantile needs dof >= 1 and 0.5 <= probability < 1, got {dof}, {probability}")
    log_norm = math.lgamma((dof + 1) / 2) - math.lgamma(dof / 2) - 0.5 * math.log(dof * math.pi)

    def tail_above_zero(t: float) -> float:  # integral of the density over [0, t], by u = atan(x / sqrt(dof))
        u = np.linspace(0.0, math.atan(t / math.sqrt(dof)), 4001)
        x = math.sqrt(dof) * np.tan(u)
        integrand = np.exp(log_norm - (dof + 1) / 2 * np.log1p(x * x / dof)) * math.sqrt(dof) / np.cos(u) ** 2
        h = u[1] - u[0]
        return float(
            h / 3 * (integrand[0] + integrand[-1] + 4 * integrand[1:-1:2].sum() + 2 * integrand[2:-1:2].sum())
        )

    low, high = 0.0, 1.0
    while tail_above_zero(high) < probability - 0.5:
        high *= 2.0
    for _ in range(80):
        mid = (low + high) / 2
        low, high = (mid, high) if tail_above_zero(mid) < probability - 0.5 else (low, mid)
    return (low + high) / 2


def metric_ranges(iterations: int, max_attempts: int) -> dict[str, tuple[float, float]]:
    """The possible range of each metric of a run of ``iterations`` per seed with at most ``max_attempts``
    attempts per iteration (a confidence interval is cut to it)."""
    attempts = float(iterations * max_attempts)
    return {
        "successful_plans": (0.0, float(iterations)),
        "failed_iterations": (0.0, float(iterations)),
        "total_failed_attempts": (0.0, attempts),
        "recovery_attempts": (0.0, attempts),
        "corrected_attempts": (0.0, attempts),
        "avg_attempts_per_recovery": (1.0, float(max(max_attempts - 1, 1))),
        "avg_time_per_recovery_s": (0.0, math.inf),
        "learning_time_s": (0.0, math.inf),
        "max_attempts": (1.0, float(max_attempts)),
        "tester_calls": (float(iterations), attempts),
        "out_of_support": (0.0, attempts),
    }


REDUCTION_RANGE = (-math.inf, 100.0)  # a retry reduction in percent: at most 100 (no failed attempt left)


def summarize(values: Sequence[float], bounds: tuple[float, float] = (-math.inf, math.inf)) -> dict[str, object]:
    """Mean and 95% t confidence interval of per-seed ``values`` (NaN seeds left out; the interval is None
    with fewer than two finite values), the interval cut to the metric's possible range ``bounds``."""
    per_seed = [float(v) for v in values]
    finite = np.array([v for v in per_seed if math.isfinite(v)], dtype=np.float64)
    result: dict[str, object] = {
        "mean": None,
        "ci95": None,
        "n_seeds": len(finite),
        "per_seed": [v if math.isfinite(v) else None for v in per_seed],
    }
    if len(finite):
        result["mean"] = float(finite.mean())
    if len(finite) >= 2:
        half = (
            t_quantile(0.5 + CONFIDENCE / 2, len(finite) - 1)
            * float(finite.std(ddof=1))
            / math.sqrt(len(finite))
        )
        low, high = bounds
        result["ci95"] = [max(float(finite.mean()) - half, low), min(float(finite.mean()) + half, high)]
    return result


def run_summary(per_seed: Sequence[dict[str, float]],
                ranges: dict[str, tuple[float, float]] | None = None) -> dict[str, dict[str, object]]:
    """``{metric: summarize(...)}`` over the per-seed metric dicts of one run, intervals cut to ``ranges``."""
    ranges = ranges or {}
    return {name: summarize([seed[name] for seed in per_seed], ranges.get(name, (-math.inf, math.inf)))
            for name in METRICS}
