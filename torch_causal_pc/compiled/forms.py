"""What a leaf lowers to: the three univariate forms a leaf table can hold.

Every leaf kind, whatever its parametrisation, must say which of these it is exactly (``Leaf.lowered()``):

* :class:`Cells`: a piecewise-uniform density, mass ``probs[k]`` spread evenly on ``[edges[k], edges[k+1])``;
* :class:`Categorical`: probabilities ``probs[v]`` over a symbolic variable's codes;
* :class:`Point`: all mass at one value (its "density" taken against the counting measure).

These forms are what the compiled table, the layered evaluator, the support-determinism check and the JPT
reader work with; none of them needs to know the leaf's class. A form holds the leaf's tensors (no copy).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor


@dataclass(frozen=True)
class Cells:
    """A piecewise-uniform density: ``edges [K+1]`` strictly increasing, ``probs [K]`` non-negative, sum 1."""

    edges: Tensor
    probs: Tensor

    def hull(self) -> tuple[float, float]:
        """Smallest ``[low, high)`` holding the positive mass."""
        positive = np.flatnonzero(self.probs.detach().cpu().numpy() > 0)  # numpy: ~10x faster on one leaf
        edges = self.edges.detach().cpu().numpy()
        return float(edges[positive[0]]), float(edges[positive[-1] + 1])

    def positive_runs(self) -> np.ndarray:
        """``[P, 2]`` the maximal disjoint intervals ``[low, high)`` of positive mass, in increasing order."""
        edges, positive = self.edges.detach().cpu().numpy(), self.probs.detach().cpu().numpy() > 0
        flags = np.concatenate([[False], positive, [False]])
        starts = np.flatnonzero(~flags[:-1] & flags[1:])
        ends = np.flatnonzero(flags[:-1] & ~flags[1:])
        return np.stack([edges[starts], edges[ends]], -1).astype(np.float64)


@dataclass(frozen=True)
class Categorical:
    """Probabilities ``probs [V]`` over the codes ``0 .. V-1`` of a symbolic variable (sum 1)."""

    probs: Tensor

    def positive(self) -> np.ndarray:
        """``[V]`` bool: the codes of positive probability."""
        return self.probs.detach().cpu().numpy() > 0

    def hull(self) -> tuple[float, float]:
        """Smallest code range ``[low, high)`` holding the positive mass."""
        positive = np.flatnonzero(self.positive())
        return float(positive[0]), float(positive[-1] + 1)


@dataclass(frozen=True)
class Point:
    """A point mass at ``value`` (a 0-d tensor)."""

    value: Tensor

    def hull(self) -> tuple[float, float]:
        """``[value, next float)``: the one-point support as a half-open interval."""
        v = float(self.value)
        return v, math.nextafter(v, math.inf)

    def positive_runs(self) -> np.ndarray:
        """``[1, 2]`` the support as one half-open interval (see :meth:`hull`)."""
        return np.array([self.hull()], dtype=np.float64)


LeafForm = Cells | Categorical | Point


_TOLERANCES: dict[torch.dtype, float] = {}


def mass_tolerance(dtype: torch.dtype) -> float:
    """How far from 1 a normalised distribution of ``dtype`` may sum (4 sqrt(eps): rounding of a
    normalisation, never a real change of mass); 0 for integer dtypes."""
    if dtype not in _TOLERANCES:
        _TOLERANCES[dtype] = 4 * math.sqrt(torch.finfo(dtype).eps) if dtype.is_floating_point else 0.0
    return _TOLERANCES[dtype]


def first_invalid_form(forms: Sequence[LeafForm]) -> tuple[int, str] | None:
    """``(position, reason)`` of the first form that is not what its class promises (``Cells``: 1-D edges
    ``[K+1]`` finite and strictly increasing, probs ``[K]`` finite, non-negative, summing to 1;
    ``Categorical``: 1-D probs, finite, non-negative, summing to 1; ``Point``: one finite value), or None.

    Checked all at once (one concatenation per kind), so the check costs a few tensor passes however many
    forms there are: compilation calls it on every leaf of a circuit whenever a parameter changed.
    """
    bad: list[int] = [i for i, f in enumerate(forms) if not isinstance(f, (Cells, Categorical, Point))]
    cells = [i for i, f in enumerate(forms) if isinstance(f, Cells)]
    if cells:
        edges, probs = [forms[i].edges for i in cells], [forms[i].probs for i in cells]
        shaped = _concatenated(edges, probs)
        if shaped is None:  # some form is not 1-D or has edges of the wrong length: find them one by one
            bad += [i for i in cells if _reason(forms[i]).startswith("edges ")]
        else:
            flat, lengths = shaped
            bad += [cells[k] for k in invalid_distributions(probs).tolist()]
            steps_ok = (flat[1:] - flat[:-1]) > 0
            steps_ok[(lengths.cumsum(0) - 1)[:-1]] = True  # from one form's last edge to the next one's first
            wrong = ~torch.isfinite(flat)
            wrong[:-1] |= ~steps_ok
            if bool(wrong.any()):
                owner = torch.repeat_interleave(torch.arange(len(cells)), lengths)
                bad += [cells[k] for k in torch.unique(owner[wrong]).tolist()]
    categorical = [i for i, f in enumerate(forms) if isinstance(f, Categorical)]
    if categorical:
        probs = [forms[i].probs for i in categorical]
        shaped = [k for k, p in enumerate(probs) if p.dim() == 1 and p.numel() >= 1]
        bad += [categorical[k] for k in set(range(len(probs))) - set(shaped)]
        if shaped:
            bad += [categorical[shaped[k]] for k in invalid_distributions([probs[k] for k in shaped]).tolist()]
    for i, f in enumerate(forms):
        if isinstance(f, Point) and (f.value.numel() != 1 or not math.isfinite(float(f.value))):
            bad.append(i)
    if not bad:
        return None
    first = min(bad)
    return first, _reason(forms[first])


def _concatenated(edges: list[Tensor], probs: list[Tensor]) -> tuple[Tensor, Tensor] | None:
    """``(all edges as one float64 tensor, [F] edges per form)`` if every form has 1-D edges ``[K+1]`` and
    probs ``[K]``, K >= 1; None otherwise."""
    try:
        edge_counts, prob_counts = [len(e) for e in edges], [len(p) for p in probs]  # TypeError: 0-d
        flat = torch.cat(edges).to(torch.float64)
    except (TypeError, RuntimeError):
        return None
    lengths = torch.tensor(edge_counts)
    if flat.dim() != 1 or flat.numel() != int(lengths.sum()) or any(p.dim() != 1 for p in probs) \
            or not bool((lengths == torch.tensor(prob_counts) + 1).all()) or min(prob_counts) < 1:
        return None
    return flat, lengths


def invalid_distributions(rows: list[Tensor]) -> Tensor:
    """Positions of the 1-D ``rows`` (any lengths) that hold a non-finite or negative entry or do not sum to 1
    (within :func:`mass_tolerance`), checked in one pass over their concatenation."""
    lengths = torch.tensor([len(r) for r in rows])
    flat = torch.cat(rows).to(torch.float64)
    owner = torch.repeat_interleave(torch.arange(len(rows)), lengths)
    entry_bad = torch.zeros(len(rows), dtype=torch.bool)
    broken = ~(torch.isfinite(flat) & (flat >= 0))
    if bool(broken.any()):
        entry_bad[owner[broken]] = True
    total = torch.zeros(len(rows), dtype=torch.float64).index_add_(0, owner, torch.nan_to_num(flat))
    dtypes = {r.dtype for r in rows}
    tolerance = (mass_tolerance(dtypes.pop()) if len(dtypes) == 1
                 else torch.tensor([mass_tolerance(r.dtype) for r in rows], dtype=torch.float64))
    return torch.nonzero(entry_bad | ~((total - 1).abs() <= tolerance)).flatten()


def _reason(form: LeafForm) -> str:
    """What is wrong with one invalid form, for the error message."""
    if isinstance(form, Point):
        return f"its point value {form.value.tolist()} is not one finite number"
    if not isinstance(form, (Cells, Categorical)):
        return f"it lowers to {type(form).__name__}, which is not a leaf form"
    probs = form.probs
    if isinstance(form, Cells):
        edges = form.edges
        if edges.dim() != 1 or probs.dim() != 1 or edges.numel() != probs.numel() + 1 or probs.numel() < 1:
            return (f"edges {tuple(edges.shape)} and probs {tuple(probs.shape)} do not have the shapes [K+1] "
                    "and [K], K >= 1")
        if not bool(torch.isfinite(edges).all()):
            return f"its edges are not all finite: {edges.tolist()}"
        steps = edges[1:] - edges[:-1]
        if not bool((steps > 0).all()):
            k = int(torch.nonzero(~(steps > 0))[0])
            return (f"its edges do not increase strictly: edges[{k}]={float(edges[k])} >= "
                    f"edges[{k + 1}]={float(edges[k + 1])}")
    if probs.dim() != 1 or probs.numel() < 1:
        return f"its probs (shape {tuple(probs.shape)}) are not a 1-D tensor of at least one entry"
    return f"its probs {distribution_problem(probs)}"


def distribution_problem(values: Tensor) -> str:
    """What keeps the 1-D ``values`` from being a distribution (for messages): "are not all finite: [...]",
    "have negative entries: [...]" or "sum to s, not 1"."""
    if not bool(torch.isfinite(values).all()):
        return f"are not all finite: {values.tolist()}"
    if bool((values < 0).any()):
        return f"have negative entries: {values.tolist()}"
    return f"sum to {float(values.double().sum())}, not 1"
