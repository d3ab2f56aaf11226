"""What the planner learns from: the JPT's variables (the causes and the effect), the rows fitted from episodes,
the effect representation, the two JPT settings and how they are fitted.

Variables, in column order: ``counter_x, counter_y, table_x, table_y`` (m, planner = training-world frame),
``arm`` (symbolic left / right), and the effect, one of (``EFFECTS``):

* ``z``: the delivered height: the object's final height where the plan ran to its end (it passed, or
  failed only at a stage judged on the delivered object, ``Stage.judges_outcome``: ``placed_height``), 0
  where it stopped at a geometric stage (the object was not delivered), so that ``z >= tau`` holds exactly
  for passing plans. The JPT is fitted with an effect threshold at tau (``fit_jpt(effect_events=...)``), so
  that P(z >= tau | leaf) is each leaf's share of passing plans.
* ``success``: the verdict itself, a symbolic column (``failure`` / ``success``).

The episode store keeps what happened (the tester's z and the first failing stage); the effect column is
derived from it when a JPT is fitted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import torch
from torch import Tensor

from robot.experiment.episodes import completed
from torch_causal_pc import Continuous, Symbolic, fit_jpt

CAUSES = ("counter_x", "counter_y", "table_x", "table_y", "arm")
APPROACH = CAUSES[:4]
EFFECTS = ("z", "success")
SUCCESS_VALUES = ("failure", "success")


def plan_variables(effect: str = "z") -> tuple:
    """The JPT's variables: four continuous approach coordinates, the symbolic arm, the effect."""
    if effect not in EFFECTS:
        raise ValueError(f"effect must be one of {EFFECTS}, got {effect!r}")
    last = Continuous("z") if effect == "z" else Symbolic("success", list(SUCCESS_VALUES))
    return (*(Continuous(name) for name in APPROACH), Symbolic("arm", ["left", "right"]), last)


def success_event(circuit, tau: float) -> dict:
    """The success event on ``circuit``'s effect (its last variable): ``z >= tau`` or ``success``."""
    effect = circuit.variables[-1]
    if isinstance(effect, Symbolic):
        return {effect: {SUCCESS_VALUES[1]}}
    return {effect: (tau, float("inf"))}


def training_data(episodes: pd.DataFrame, effect: str = "z") -> Tensor:
    """``[N, 6]`` float64 rows (:func:`plan_variables` order) from episode rows (planner frame)."""
    plans = torch.tensor(
        np.stack(
            [
                episodes["pick_approach_x"],
                episodes["pick_approach_y"],
                episodes["place_approach_x"],
                episodes["place_approach_y"],
                (episodes["pick_arm"] == "RIGHT").astype(float),
            ],
            axis=1,
        ),
        dtype=torch.float64,
    )
    values = effect_column(
        episodes["passed"].to_numpy(dtype=bool),
        completed(episodes["passed"].to_numpy(dtype=bool), episodes["first_failing_stage"].tolist()),
        pd.to_numeric(episodes["milk_end_z"], errors="coerce").to_numpy(dtype=float),
        effect,
    )
    return torch.cat([plans, torch.tensor(values, dtype=torch.float64)[:, None]], dim=1)


UNDELIVERED_Z = 0.0  # the effect z of an attempt that stopped at a geometric stage: the carton never arrived


def effect_column(passed: np.ndarray, ran_to_end: np.ndarray, z: np.ndarray, effect: str) -> np.ndarray:
    """``[N]`` the effect of attempts: ``success`` -> 1.0 / 0.0 (the code of ``success`` / ``failure``);
    ``z`` -> the final height where the attempt ran to its end, else ``UNDELIVERED_Z``."""
    if effect == "success":
        return passed.astype(float)
    return np.where(ran_to_end, np.nan_to_num(z, nan=UNDELIVERED_Z), UNDELIVERED_Z)


@dataclass(frozen=True)
class JptSetting:
    """How one JPT is fitted: leaf precision, minimum leaf size, Gaussian noise (m) on the approach
    coordinates of the training data."""

    precision: float
    min_samples_leaf: int
    noise: float = 0.0


JPT_SETTINGS = {"high": JptSetting(0.005, 25, 0.0), "degraded": JptSetting(0.15, 600, 0.18)}


def fit_planner_jpt(data: Tensor, setting: JptSetting, generator: torch.Generator, effect: str = "z",
                    tau: float = 0.7, causes: tuple[str, ...] = CAUSES, recorded: Tensor | None = None,
                    targets: tuple[str, ...] | None = None):
    """A JPT over :func:`plan_variables` that splits on the diagnosed ``causes`` only (so it is
    marginal-deterministic on them). ``data [N, 6]`` is the training log: ``setting.noise`` is added to its
    approach coordinates first (drawn from ``generator``, so the same generator gives the same noisy log).
    ``recorded [M, 6]`` (optional) are rows the experiment recorded itself (the adaptive methods' deployment
    attempts, exactly as tested): they are fitted as they are, since the noise models the quality of the
    training log, not of the loop's own records (noised again at every refit, rows drawn from a noisy model
    would spread the support by ``setting.noise`` per refit). With the ``z`` effect, events ``z >= tau``
    stay exact per leaf (an effect threshold at ``tau``). ``targets`` names the variables whose impurity the
    splits reduce (default: all six, the JPT's joint criterion; the adaptive methods' refits name the effect
    alone, see :mod:`robot.experiment.adaptive`). The rows it was fitted on (after the noise) are kept as the
    circuit's ``fitted_rows``."""
    data = data.clone()
    if setting.noise > 0:
        data[:, :4] += setting.noise * torch.randn(len(data), 4, generator=generator, dtype=torch.float64)
    if recorded is not None:
        data = torch.cat([data, recorded.to(data.dtype)])
    circuit = fit_jpt(
        data,
        plan_variables(effect),
        features=list(causes),
        targets=targets,
        min_samples_leaf=setting.min_samples_leaf,
        precision=setting.precision,
        effect_events={"z": tau} if effect == "z" else None,
    )
    circuit.set_plain("fitted_rows", data)
    return circuit


def leaf_of(table, rows: Tensor) -> Tensor:
    """``[N]`` the JPT leaf (its table component) holding each of ``rows [N, 6]``; a JPT of one leaf has no
    routing tree: every row is in leaf 0."""
    if table.routing is None:
        return torch.zeros(len(rows), dtype=torch.long)
    return table.routing.lookup(rows)


def passed_rows(effect, values: Tensor, tau: float) -> Tensor:
    """``[N]`` bool: effect column ``values [N]`` meet the success event of ``effect`` (the code of
    ``success``, or ``z >= tau``)."""
    return values == 1 if isinstance(effect, Symbolic) else values >= tau


def success_shares(table, tau: float) -> Tensor:
    """``[L]`` P(success | component) of a planner JPT's leaf table (effect last; a continuous effect's
    success is ``z >= tau``)."""
    effect, slot = table.variables[-1], table.slot[len(table.variables) - 1]
    if isinstance(effect, Symbolic):
        return table.probs[slot, :, SUCCESS_VALUES.index("success")].clone()
    components = torch.arange(table.num_components)
    below = table.cells.cdf_at(torch.full_like(components, slot), components,
                               torch.full((table.num_components,), tau, dtype=table.dtype))
    return 1.0 - below


def leaf_success(circuit, data: Tensor, tau: float) -> dict[str, float | int]:
    """How each leaf of a planner JPT sees success, against the rows it was fitted on (its ``fitted_rows``
    where :func:`fit_planner_jpt` kept them, i.e. after a setting's noise; else ``data [N, 6]``): the number
    of leaves, the largest difference between a leaf's P(success | leaf) and its rows' share of successes (0
    up to rounding when the effect keeps success exact, besides the pseudo-row a leaf without one side gets),
    and the range and number of distinct values of P(success | leaf)."""
    data = getattr(circuit, "fitted_rows", data)
    shares = success_shares(circuit.table, tau)
    leaf = leaf_of(circuit.table, data)
    rows = torch.bincount(leaf, minlength=len(shares)).to(torch.float64)
    successes = torch.bincount(leaf, weights=passed_rows(circuit.variables[-1], data[:, -1], tau).to(
        torch.float64), minlength=len(shares))
    mixed = (successes > 0) & (successes < rows)  # both sides seen: no pseudo-row
    gaps = (shares - successes / rows.clamp_min(1.0))[mixed].abs()
    return {
        "leaves": len(shares),
        "max_gap_to_success_share": float(gaps.max()) if len(gaps) else 0.0,
        "success_min": float(shares.min()),
        "success_max": float(shares.max()),
        "distinct_success": len({round(float(s), 9) for s in shares}),
    }
