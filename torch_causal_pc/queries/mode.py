"""The mode: the most probable region of a deterministic circuit, exactly."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from ..core.events import Event
from ..errors import IntractableQueryError

if TYPE_CHECKING:  # annotations only: the table module sits above this one
    from ..table import LeafTable

MAX_MODE_BOXES = 10_000
ATOM_BLOCK = 4096  # atoms compared at once by the exact support check


@dataclass(frozen=True)
class Mode:
    """The set where the density attains its maximum, as a union of boxes, and that maximum (log)."""

    event: Event
    log_density: float

    def boxes(self) -> list[dict]:
        """The region as readable boxes ``{name: (low, high) | {values}}``."""
        return self.event.to_dicts()[0]


def mode(table: LeafTable) -> Mode:
    """Exact for deterministic tables (components with disjoint supports, as in every JPT); raises
    :class:`IntractableQueryError` otherwise, since a mixture's mode is NP-hard in general."""
    _require_determinism(table)
    scores, best_cells = [], []
    for d in range(len(table.variables)):
        score, cells = _best_cells(table, d)
        scores.append(score)
        best_cells.append(cells)
    alive = torch.isfinite(table.log_weights)  # a conditional's components without mass have no mode
    total = torch.where(alive, table.log_weights + torch.stack(scores).sum(0), -math.inf)
    top = total.max()
    if not torch.isfinite(top):
        raise IntractableQueryError("the circuit has no positive density anywhere")
    boxes = []
    for component in torch.nonzero(total >= top - 1e-12 * abs(float(top))).flatten().tolist():
        per_column = [cells(component) for cells in best_cells]
        if math.prod(len(c) for c in per_column) + len(boxes) > MAX_MODE_BOXES:
            raise IntractableQueryError(f"the mode is a union of more than {MAX_MODE_BOXES} boxes")
        boxes.extend(dict(zip(table.variables, combo)) for combo in itertools.product(*per_column))
    return Mode(Event.from_boxes(table.variables, [boxes]), float(top))


def _best_cells(table: LeafTable, d: int):
    """``[L]`` best log density of column d per component, and a function listing its argmax sets."""
    slot = table.slot[d]
    if d in table.symbolic_columns:
        log_p = table.probs[slot].log()
        best = log_p.max(-1).values
        return best, lambda l: [{int(v) for v in torch.nonzero(log_p[l] >= best[l]).flatten()}]
    if bool(table.point[slot]):
        value = float(table.point_value[slot])
        return torch.zeros(table.num_components, dtype=table.dtype), lambda l: [
            (value, math.nextafter(value, math.inf))
        ]
    edges = table.cells.edges[slot]
    lo, hi = table.bounds[slot, :, 0:1], table.bounds[slot, :, 1:2]
    norm = table.log_norm[slot].unsqueeze(1)
    overlaps = (edges[:, :-1] < hi) & (edges[:, 1:] > lo) & (norm > -math.inf)  # a factor without mass: none
    log_d = torch.where(overlaps, table.cells.log_cell_density[slot] - norm, -math.inf)
    best = log_d.max(-1).values

    def cells(l: int) -> list[tuple[float, float]]:
        row, top = log_d[l].tolist(), float(best[l])
        row_edges, low, high = edges[l].tolist(), float(lo[l]), float(hi[l])
        tied = [k for k, value in enumerate(row) if value >= top - 1e-12 * abs(top)]
        return _merge([(max(row_edges[k], low), min(row_edges[k + 1], high)) for k in tied])

    return best, cells


def _merge(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    merged: list[tuple[float, float]] = []
    for a, b in sorted(intervals):
        if merged and a <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(b, merged[-1][1]))
        else:
            merged.append((a, b))
    return merged


def _require_determinism(table: LeafTable) -> None:
    """Raises :class:`IntractableQueryError` unless the live components' supports are pairwise disjoint. The
    hulls of the continuous factors rule most pairs out at once; the pairs whose hulls meet on every column
    are then compared exactly, cell by cell (:func:`_supports_meet`), so interleaved supports pass."""
    alive = torch.nonzero(torch.isfinite(table.log_weights)).flatten()
    if alive.numel() <= 1 or table.routing is not None:
        return
    overlap = torch.ones(alive.numel(), alive.numel(), dtype=torch.bool)
    for slot in range(len(table.symbolic_columns)):
        support = table.probs[slot, alive] > 0
        overlap &= (support.unsqueeze(1) & support.unsqueeze(0)).any(-1)
    free = [slot for slot in range(len(table.continuous_columns)) if not bool(table.point[slot])]
    if free:
        hulls = table.cells.hulls()[:, alive]
        lo = torch.maximum(hulls[..., 0], table.bounds[:, alive, 0])
        hi = torch.minimum(hulls[..., 1], table.bounds[:, alive, 1])
        overlap &= ((lo.unsqueeze(2) < hi.unsqueeze(1)) & (lo.unsqueeze(1) < hi.unsqueeze(2)))[free].all(0)
    overlap.fill_diagonal_(False)
    if overlap.any() and free:
        suspects = torch.nonzero(overlap.any(1)).flatten()
        exact = torch.ones(suspects.numel(), suspects.numel(), dtype=torch.bool)
        for slot in free:
            exact &= _supports_meet(table, slot, alive[suspects])
        overlap[suspects.unsqueeze(1), suspects] &= exact
    if overlap.any():
        i, j = (int(alive[k]) for k in torch.nonzero(overlap)[0])
        raise IntractableQueryError(
            f"mode() is exact only for deterministic circuits; components {i} and {j} have overlapping supports"
        )


def _supports_meet(table: LeafTable, slot: int, components: Tensor) -> Tensor:
    """``[C, C]`` bool: the supports of continuous factor ``slot`` of two ``components [C]`` (their cells of
    positive mass inside their truncation bounds) share an interval. Compared on the atoms between all their
    edges and bounds, a block of atoms at a time (memory ``C x ATOM_BLOCK``)."""
    edges = table.cells.edges[slot, components]  # [C, K+1]
    mass = table.cells.cdf[slot, components].diff(dim=-1)  # [C, K]
    bounds = table.bounds[slot, components]  # [C, 2]
    cuts = torch.unique(torch.cat([edges.flatten(), bounds.flatten()]))
    cuts = cuts[torch.isfinite(cuts)]
    middles = (cuts[:-1] + cuts[1:]) / 2  # one point inside each atom of positive width
    meets = torch.zeros(components.numel(), components.numel(), dtype=table.dtype)
    for start in range(0, middles.numel(), ATOM_BLOCK):
        at = middles[start : start + ATOM_BLOCK].expand(components.numel(), -1).contiguous()
        cell = torch.searchsorted(edges.contiguous(), at, right=True) - 1
        inside = (cell >= 0) & (cell < mass.shape[1]) & (bounds[:, :1] <= at) & (at < bounds[:, 1:])
        positive = inside & (mass.gather(1, cell.clamp(0, mass.shape[1] - 1)) > 0)
        meets += positive.to(table.dtype) @ positive.to(table.dtype).T
    return meets > 0
