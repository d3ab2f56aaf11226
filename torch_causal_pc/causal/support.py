"""Joint supports of leaf-table components on a set of columns: groups of identical factors, sums over
those groups, and the marginal-determinism check that makes backdoor adjustment exact."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from ..errors import IntractableQueryError
from ..table import LeafTable
from .atoms import Atoms


def factor_groups(table: LeafTable, columns: Sequence[int]) -> Tensor:
    """``[L]`` group id of each component: components share a group iff their factors on ``columns`` are
    identical (same cells, masses and truncation), so they differ only elsewhere."""
    if not columns:
        return torch.zeros(table.num_components, dtype=torch.long)
    rows = []
    for d in columns:
        slot = table.slot[d]
        if d in table.symbolic_columns:
            rows.append(table.probs[slot])
        else:
            rows.extend([table.cells.edges[slot], table.cells.cdf[slot], table.bounds[slot]])
    signature = torch.cat(rows, dim=1)
    return torch.unique(signature, dim=0, return_inverse=True)[1]


def group_sums(values: Tensor, groups: Tensor) -> Tensor:
    """``[..., G]`` the sum of ``values [..., L]`` over each group's components (``groups [L]``, ids 0..G-1)."""
    out = torch.zeros(*values.shape[:-1], int(groups.max()) + 1, dtype=values.dtype)
    return out.index_add_(-1, groups, values)


def group_ratio(numerator: Tensor, denominator: Tensor, groups: Tensor) -> Tensor:
    """``[..., G]`` per group, the sum of ``numerator [..., L]`` over the sum of ``denominator [..., L]`` (a
    weighted mean where ``numerator`` is weights times values); 0 for a group whose denominator sums to 0."""
    num, den = group_sums(numerator, groups), group_sums(denominator, groups)
    return torch.where(den > 0, num / torch.where(den > 0, den, 1.0), 0.0)


def joint_overlap(atoms: Sequence[Atoms]) -> Tensor:
    """``[L, L]`` bool: the supports of two components intersect jointly on all the atoms' columns."""
    overlap = None
    for a in atoms:
        s = a.support.to(a.mass.dtype)
        pair = (s @ s.T) > 0
        overlap = pair if overlap is None else overlap & pair
    return overlap


def require_group_determinism(table: LeafTable, atoms: Sequence[Atoms], groups: Tensor) -> None:
    """Raises :class:`IntractableQueryError` unless components of different groups have disjoint joint
    supports on the atoms' columns (marginal determinism on those columns)."""
    if not atoms:
        return
    alive = torch.isfinite(table.log_weights)
    clash = joint_overlap(atoms) & (groups.unsqueeze(0) != groups.unsqueeze(1))
    clash &= alive.unsqueeze(0) & alive.unsqueeze(1)
    if clash.any():
        i, j = (int(k) for k in torch.nonzero(clash)[0])
        names = [a.variable.name for a in atoms]
        raise IntractableQueryError(
            f"components {i} and {j} of the circuit overlap jointly on {names}: the circuit is not marginal-"
            f"deterministic on {names}, so the backdoor adjustment is not exact (verify() names the SumUnit)"
        )
