"""The exact mean success of a plan distribution: E_{x ~ q}[P(E | x)] under a causal circuit, without sampling.

``q`` is any mixture of fully factorised components over the circuit's variables (a leaf table: a
conditional of the circuit, the planning distribution p(C | E), a correction's sampling distribution, another
model), optionally with the factor of some causes replaced by a point or a uniform interval in every
component (how a correction draws its primary cause).

On a circuit that is marginal-deterministic on its causes, the components fall into groups g with identical
cause factors whose joint supports on the causes are pairwise disjoint. At every x of group g's support,
P(E | x) = P_g(E) = sum_{l in g} w_l h_l / sum_{l in g} w_l (their common density cancels); outside every
group's support the plan has density zero and counts as a failure (as in ``predicted_success``). Group g's
support is a product over the causes d of sets of atoms (the cells on which every factor is constant), so
for a component k of q

    P_k(x in supp g) = prod_d q_kd(supp_d g),    E_q[P(E | x)] = sum_k pi_k sum_g P_g(E) prod_d q_kd(supp_d g),

with q_kd(supp_d g) q's mass on the atoms of cause d where group g has support. Consecutive atoms where the
same groups have support are merged into runs first, and runs by their pattern of groups (a tree's leaves cut
each cause only at its split values, so there are few of either): the cost is O(K (R + G P)) per cause for K
components of q, R runs, G groups and P patterns.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from ..core.variables import Variable
from ..errors import CausalQueryError, InvalidParameterError, VariableError
from ..table import LeafTable
from .atoms import Atoms, factor_masses
from .support import group_ratio

Replacement = float | str | tuple[float, float]  # a point (a symbolic value's name or code) or a uniform [low, high]


@dataclass(frozen=True)
class SupportRuns:
    """Where the groups have support on one cause: consecutive atoms on which the same groups have support
    are merged into runs (a symbolic cause keeps one run per value).

    Attributes:
        atoms: the cause's atoms.
        edges: ``[R+1]`` run boundaries (codes 0..V for a symbolic cause).
        patterns: ``[P, G]`` the distinct 0/1 rows saying which groups have support on a run.
        inverse: ``[R]`` the pattern of each run.
    """

    atoms: Atoms
    edges: Tensor
    patterns: Tensor
    inverse: Tensor

    @property
    def column(self) -> int:
        return self.atoms.column

    def locate(self, value: float) -> int:
        """The run holding ``value`` (a code for a symbolic cause), -1 outside every run."""
        run = int(torch.searchsorted(self.edges, torch.tensor([value], dtype=self.edges.dtype), right=True)[0]) - 1
        return run if 0 <= run < self.edges.numel() - 1 else -1


def support_runs(atoms: Sequence[Atoms], groups: Tensor) -> list[SupportRuns]:
    """The :class:`SupportRuns` of each cause, for components in ``groups [L]`` (as in ``factor_groups``)."""
    count = int(groups.max()) + 1
    components = torch.arange(groups.numel())
    first = torch.full((count,), groups.numel(), dtype=torch.long).scatter_reduce(0, groups, components, "amin")
    out = []
    for a in atoms:
        support = a.support[first].T  # [J, G]
        if a.symbolic:
            starts = torch.arange(a.num_atoms)
        else:
            change = torch.ones(a.num_atoms, dtype=torch.bool)
            change[1:] = (support[1:] != support[:-1]).any(1)
            starts = torch.nonzero(change).squeeze(1)
        edges = torch.cat([a.edges[starts], a.edges[-1:]])
        patterns, inverse = torch.unique(support[starts], dim=0, return_inverse=True)
        out.append(SupportRuns(a, edges.to(torch.float64), patterns.to(torch.float64), inverse))
    return out


def group_success(table: LeafTable, groups: Tensor, h: Tensor) -> Tensor:
    """``[G]`` P_g(E) = sum_{l in g} w_l h_l / sum_{l in g} w_l for effect masses ``h [L]`` (0 for a group
    without weight)."""
    weights = table.log_weights.exp().to(torch.float64)
    return group_ratio(weights * h.to(torch.float64), weights, groups)


def distribution_masses(distribution: LeafTable, runs: SupportRuns, live: Tensor) -> Tensor:
    """``[K, R]`` the mass of each live component of ``distribution`` (``live [K']`` bool) on each run of a
    cause; mass outside every run is dropped (it has density zero under the circuit)."""
    slot = distribution.slot[runs.column]
    if runs.atoms.symbolic:
        return distribution.probs[slot, :, : runs.edges.numel() - 1][live].to(torch.float64)
    if bool(distribution.point[slot]):
        return point_masses(runs, float(distribution.point_value[slot])).expand(int(live.sum()), -1)
    return factor_masses(distribution, slot, runs.edges.to(distribution.dtype))[live].to(torch.float64)


def point_masses(runs: SupportRuns, value: float) -> Tensor:
    """``[R]`` a point mass at ``value`` (a code for a symbolic cause) on the runs."""
    masses = torch.zeros(runs.edges.numel() - 1, dtype=torch.float64)
    run = runs.locate(value)
    if run >= 0:
        masses[run] = 1.0
    return masses


def uniform_masses(runs: SupportRuns, low: float, high: float) -> Tensor:
    """``[R]`` the uniform distribution on ``[low, high]`` (low < high) on the runs of a continuous cause."""
    edges = runs.edges
    overlap = edges[1:].clamp(max=high) - edges[:-1].clamp(min=low)
    return overlap.clamp_min(0.0) / (high - low)


def replacement_masses(runs: SupportRuns, replacement: Replacement) -> Tensor:
    """``[R]`` the masses of a replaced factor (see :data:`Replacement`) on the runs of a cause.

    Raises:
        InvalidParameterError: not a finite point or interval with low < high, an interval for a symbolic
            cause, or an unknown symbolic value (names the variable).
    """
    variable = runs.atoms.variable
    if isinstance(replacement, tuple):
        low, high = (float(v) for v in replacement)
        if runs.atoms.symbolic or not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise InvalidParameterError(
                f"replace {variable.name!r}: an interval (low, high) needs a continuous cause and finite "
                f"low < high, got {replacement!r}")
        return uniform_masses(runs, low, high)
    if runs.atoms.symbolic:
        try:
            code = variable.encode(replacement)
        except VariableError as error:
            raise InvalidParameterError(
                f"replace {variable.name!r}: {replacement!r} is none of {list(variable.values)} (or their codes)"
            ) from error
        return point_masses(runs, float(code))
    value = float(replacement)
    if not math.isfinite(value):
        raise InvalidParameterError(f"replace {variable.name!r}: the point {value} is not finite")
    return point_masses(runs, value)


def expected_success(distribution: LeafTable, runs: Sequence[SupportRuns], share: Tensor,
                     replace: Mapping[int, Replacement] | None = None) -> float:
    """E_{x ~ distribution}[P(E | x)] (see the module docstring) for the causes' :func:`support_runs` and the
    groups' success ``share [G]`` (:func:`group_success`); ``replace`` maps a cause's column to the point or
    interval that replaces its factor in every component."""
    replace = dict(replace or {})
    weights = distribution.log_weights.exp().to(torch.float64)
    live = weights > 0
    reach = torch.ones(int(live.sum()), share.numel(), dtype=torch.float64)  # [K, G] P_k(x in supp g)
    for cause in runs:
        if cause.column in replace:
            masses = replacement_masses(cause, replace[cause.column]).unsqueeze(0)
        else:
            masses = distribution_masses(distribution, cause, live)
        merged = torch.zeros(masses.shape[0], cause.patterns.shape[0], dtype=torch.float64)
        reach = reach * (merged.index_add_(1, cause.inverse, masses) @ cause.patterns)
    return float(weights[live] @ (reach @ share))


def check_replacements(variables: Sequence[Variable], cause_columns: Sequence[int],
                       replace: Mapping[int, Replacement]) -> None:
    """Raises :class:`CausalQueryError` where ``replace`` names a column that is not a cause."""
    for column in replace:
        if column not in cause_columns:
            raise CausalQueryError(f"replace: {variables[column].name!r} is not a cause; only causes' factors "
                                   "decide P(E | plan)")

