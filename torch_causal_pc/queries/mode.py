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
PAIR_BLOCK = 1 << 22  # cell comparisons at once in the exact support check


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
    symbolic supports and the hulls of the continuous factors rule most pairs out at once; the pairs left are
    compared exactly, cell by cell (:func:`_first_meeting_pair`), so interleaved supports pass."""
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
    pairs = alive[torch.nonzero(torch.triu(overlap, diagonal=1))]  # [P, 2] component ids
    meeting = _first_meeting_pair(table, free, pairs)
    if meeting is not None:
        raise IntractableQueryError(
            f"mode() is exact only for deterministic circuits; components {meeting[0]} and {meeting[1]} have "
            "overlapping supports"
        )


def _first_meeting_pair(table: LeafTable, free: list[int], pairs: Tensor) -> tuple[int, int] | None:
    """The first of ``pairs [P, 2]`` (component ids whose symbolic supports meet) whose supports also meet on
    every continuous factor ``free`` (their cells of positive mass, cut to their truncation bounds, share an
    interval), or None. Compared a block of pairs at a time (``PAIR_BLOCK`` cell comparisons), so a mixture
    that is refused is refused at its first overlapping block."""
    if not free or not len(pairs):
        return (int(pairs[0, 0]), int(pairs[0, 1])) if len(pairs) else None
    edges = table.cells.edges  # [C, L, K+1]
    lo = torch.maximum(edges[..., :-1], table.bounds[..., :1])
    hi = torch.minimum(edges[..., 1:], table.bounds[..., 1:])
    positive = (table.cells.cdf.diff(dim=-1) > 0) & (lo < hi)  # [C, L, K]
    cells = edges.shape[-1] - 1
    step = max(1, PAIR_BLOCK // (cells * cells))
    for start in range(0, len(pairs), step):
        i, j = pairs[start : start + step].T
        meet = torch.ones(i.numel(), dtype=torch.bool)
        for slot in free:
            a = positive[slot, i].unsqueeze(2) & positive[slot, j].unsqueeze(1)
            a &= lo[slot, i].unsqueeze(2) < hi[slot, j].unsqueeze(1)
            a &= lo[slot, j].unsqueeze(1) < hi[slot, i].unsqueeze(2)
            meet &= a.flatten(1).any(1)
        if meet.any():
            k = int(torch.nonzero(meet)[0])
            return int(i[k]), int(j[k])
    return None
