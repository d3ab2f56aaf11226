"""The query interface every circuit offers (units and leaf tables alike)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from .core.data import check_rows
from .core.events import as_event
from .core.variables import Variable
from .queries import conditioning, inference, moments, sampling
from .queries import mode as mode_query
from .queries.conditioning import ConditionalBatch
from .queries.mode import Mode

if TYPE_CHECKING:  # they are circuits: both import this module
    from .lowering.layered import LayeredCircuit
    from .table import LeafTable


class Circuit:
    """Exact, batched queries. Subclasses provide ``variables`` and ``table`` (the compiled leaf table)."""

    variables: tuple[Variable, ...]

    @property
    def table(self) -> LeafTable:
        raise NotImplementedError

    def evaluator(self) -> LeafTable | LayeredCircuit:
        """What answers likelihoods and probabilities: the leaf table, or a layered form where there is none."""
        return self.table

    def log_likelihood(self, x: Tensor, mask: Tensor | None = None) -> Tensor:
        """``[B]`` log density at rows ``x [B, D]`` (columns in ``variables`` order, symbolic values as codes).
        ``mask`` (``[D]`` or ``[B, D]``, True = marginalise) sums variables out per row."""
        evaluator = self.evaluator()
        x, mask = check_rows(self.variables, x, mask)
        return evaluator.log_likelihood_checked(x, mask)

    def likelihood(self, x: Tensor, mask: Tensor | None = None) -> Tensor:
        return self.log_likelihood(x, mask).exp()

    def log_probability(self, event: Any) -> Tensor:
        """``[E]`` log P(event) for a box dict, a :func:`union` of boxes, a list of either, or an Event."""
        return self.evaluator().log_probability_of(as_event(self.variables, event))

    def probability(self, event: Any) -> Tensor:
        """``[E]`` P(event); see :meth:`log_probability`."""
        return self.log_probability(event).exp()

    def conditional_probability(self, event: Any, x: Tensor, observed: Tensor) -> Tensor:
        """``[B]`` P(event | the observed entries of rows ``x [B, D]``); ``observed`` is ``[D]`` or ``[B, D]``
        bool, and the event may restrict only unobserved variables. Rows of zero density give NaN."""
        x, unobserved = check_rows(self.variables, x, ~torch.as_tensor(observed, dtype=torch.bool))
        seen, event = ~unobserved, as_event(self.variables, event)
        joint, evidence = inference.log_joint(self.table, x, seen, event), inference.log_joint(self.table, x, seen)
        return torch.where(torch.isfinite(evidence), (joint - evidence).exp(), torch.nan)

    def marginal(self, variables: Iterable[Variable | str]) -> LeafTable:
        """The circuit over ``variables`` alone (the others summed out)."""
        return conditioning.marginal(self.table, variables)

    def conditional(self, evidence: Any) -> tuple[LeafTable, Tensor]:
        """``(circuit | evidence, p(evidence))``. Evidence is an event (intervals, value sets, unions) and/or
        points ``{x: 0.3}``; a point's density enters ``p(evidence)``."""
        return conditioning.conditional(self.table, evidence)

    def conditional_batch(self, events: Any) -> tuple[ConditionalBatch, Tensor]:
        """One conditional per single-box event of a batch (a sequence of tables, ``None`` where P = 0, each a
        view made on access), and ``[E]`` P(event)."""
        return conditioning.conditional_batch(self.table, events)

    def mode(self) -> Mode:
        """The most probable region and its log density (exact for deterministic circuits)."""
        return mode_query.mode(self.table)

    def sample(self, n: int, generator: torch.Generator | None = None) -> Tensor:
        """``[n, D]`` exact samples; pass a seeded ``torch.Generator`` for reproducibility."""
        return sampling.sample(self.table, n, generator)

    def expectation(self) -> dict[str, float]:
        """Mean of each continuous variable."""
        return moments.moments(self.table)[0]

    def variance(self) -> dict[str, float]:
        """Variance of each continuous variable."""
        return moments.moments(self.table)[1]

    def save(self, path: str | Path) -> None:
        """Writes structure and tensors to one safetensors file (no pickle); read back with ``load``."""
        from .io import save  # lazy: io reads the unit classes, which are circuits (it sits above them)

        save(self, path)
