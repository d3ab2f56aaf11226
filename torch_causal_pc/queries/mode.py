"""The mode: the most probable region of a deterministic circuit, exactly."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch

from ..core.events import Event
from ..errors import IntractableQueryError

if TYPE_CHECKING:  # annotations only: the table module sits above this one
    from ..table import LeafTable

MAX_MODE_BOXES = 10_000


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
    alive = torch.nonzero(torch.isfinite(table.log_weights)).flatten()
    if alive.numel() <= 1 or table.routing is not None:
        return
    overlap = torch.ones(alive.numel(), alive.numel(), dtype=torch.bool)
    if table.continuous_columns:
        hulls = table.cells.hulls()[:, alive]
        lo = torch.maximum(hulls[..., 0], table.bounds[:, alive, 0])
        hi = torch.minimum(hulls[..., 1], table.bounds[:, alive, 1])
        free = ~table.point.unsqueeze(1)
        pair = (lo.unsqueeze(2) < hi.unsqueeze(1)) & (lo.unsqueeze(1) < hi.unsqueeze(2))
        overlap &= (pair | ~free.unsqueeze(2)).all(0)
    for slot in range(len(table.symbolic_columns)):
        support = table.probs[slot, alive] > 0
        overlap &= (support.unsqueeze(1) & support.unsqueeze(0)).any(-1)
    overlap.fill_diagonal_(False)
    if overlap.any():
        i, j = (int(alive[k]) for k in torch.nonzero(overlap)[0])
        raise IntractableQueryError(
            f"mode() is exact only for deterministic circuits; components {i} and {j} have overlapping supports"
        )
