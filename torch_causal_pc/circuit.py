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
from .errors import EventError, ShapeError
from .queries import conditioning, moments, sampling
from .queries import mode as mode_query
from .queries.conditioning import ConditionalBatch
from .queries.mode import Mode

if TYPE_CHECKING:  # they are circuits: both import this module
    from .lowering.layered import LayeredCircuit
    from .table import LeafTable


class Circuit:
    """Exact, batched queries. Subclasses provide ``variables`` and ``table`` (the compiled leaf table).

    Shapes: ``D`` variables (columns in ``variables`` order, symbolic values as integer codes), ``B`` rows,
    ``E`` events. Every query raises a subclass of :class:`~torch_causal_pc.errors.CircuitError` that names
    the variable, row or event at fault.
    """

    variables: tuple[Variable, ...]

    @property
    def table(self) -> LeafTable:
        """The compiled leaf table."""
        raise NotImplementedError

    def evaluator(self) -> LeafTable | LayeredCircuit:
        """What answers likelihoods and probabilities: the leaf table, or a layered form where there is none."""
        return self.table

    def log_likelihood(self, x: Tensor, mask: Tensor | None = None) -> Tensor:
        """Log density at rows of data, with variables summed out per row where ``mask`` says so.

        Args:
            x: ``[B, D]`` rows (any real dtype; symbolic columns hold codes).
            mask: ``[D]`` or ``[B, D]`` bool, True = marginalise that entry (its value is ignored).

        Returns:
            ``[B]`` float64 log densities (``-inf`` outside the support).

        Raises:
            ShapeError: ``x`` or ``mask`` has the wrong shape.
            InvalidDataError: a NaN or infinite entry that is not masked (names the row and variable).
            VariableError: a symbolic code outside the variable's values.
        """
        evaluator = self.evaluator()
        x, mask = check_rows(self.variables, x, mask)
        return evaluator.log_likelihood_checked(x, mask)

    def likelihood(self, x: Tensor, mask: Tensor | None = None) -> Tensor:
        """``[B]`` density at rows ``x [B, D]``; see :meth:`log_likelihood`."""
        return self.log_likelihood(x, mask).exp()

    def log_probability(self, event: Any) -> Tensor:
        """Log probability of events.

        Args:
            event: a box ``{variable: (low, high) | {values}}`` (half-open intervals), a :func:`union` of
                boxes, a list of either (one result each), or an :class:`~torch_causal_pc.Event`.

        Returns:
            ``[E]`` log P(event).

        Raises:
            EventError: an ill-formed event (empty interval, unknown value, NaN bound), naming the variable.
            VariableError: an unknown variable.
        """
        return self.evaluator().log_probability_of(as_event(self.variables, event))

    def probability(self, event: Any) -> Tensor:
        """``[E]`` P(event); see :meth:`log_probability`."""
        return self.log_probability(event).exp()

    def conditional_probability(self, event: Any, x: Tensor, observed: Tensor) -> Tensor:
        """P(event | the observed entries of each row).

        Args:
            event: as for :meth:`log_probability` (one event, or one per row); it may restrict only unobserved
                variables.
            x: ``[B, D]`` rows; only the observed entries are read.
            observed: ``[D]`` or ``[B, D]`` bool, the entries that are evidence.

        Returns:
            ``[B]`` probabilities; NaN for rows whose evidence has density zero.

        Raises:
            EventError: the event restricts an observed variable, or is ill-formed.
            ShapeError, InvalidDataError: as for :meth:`log_likelihood`.
        """
        try:
            observed = torch.as_tensor(observed, dtype=torch.bool)
        except (TypeError, ValueError, RuntimeError) as err:
            raise ShapeError(f"observed must be a bool tensor [D] or [B, D], got {observed!r}") from err
        x, unobserved = check_rows(self.variables, x, ~observed)
        seen, event = ~unobserved, as_event(self.variables, event)
        if event.num_events not in (1, x.shape[0]):
            raise ShapeError(f"{event.num_events} events for {x.shape[0]} rows")
        clash = [self.variables[d].name for d in event.restricted if bool(seen[:, d].any())]
        if clash:
            raise EventError(f"variables {clash} are both observed and restricted by the event")
        evaluator = self.evaluator()
        joint, evidence = evaluator.log_joint_checked(x, seen, event), evaluator.log_joint_checked(x, seen)
        return torch.where(torch.isfinite(evidence), (joint - evidence).exp(), torch.nan)

    def marginal(self, variables: Iterable[Variable | str]) -> LeafTable:
        """The circuit over ``variables`` alone (the others summed out), in this circuit's column order.

        Raises:
            VariableError: an unknown variable. EventError: no variable given.
        """
        return conditioning.marginal(self.table, variables)

    def conditional(self, evidence: Any) -> tuple[LeafTable, Tensor]:
        """The circuit given evidence.

        Args:
            evidence: an event (intervals, value sets, unions) and/or points ``{x: 0.3}``; a point's density
                enters the returned ``p(evidence)``, and the variable becomes a point mass.

        Returns:
            ``(circuit | evidence, p(evidence))``, the second a 0-d tensor.

        Raises:
            ZeroProbabilityError: the evidence has probability (or density) zero.
            EventError: ill-formed evidence, naming the variable.
        """
        return conditioning.conditional(self.table, evidence)

    def conditional_batch(self, events: Any) -> tuple[ConditionalBatch, Tensor]:
        """One conditional per single-box event of a batch, computed together.

        Returns:
            ``(tables, p)``: a sequence of ``E`` leaf tables (``None`` where P = 0), each a view made on access,
            and ``[E]`` P(event).

        Raises:
            EventError: an event that is a union of several boxes, or ill-formed.
        """
        return conditioning.conditional_batch(self.table, events)

    def mode(self) -> Mode:
        """The most probable region and its log density.

        Raises:
            IntractableQueryError: the circuit is not deterministic (components with overlapping supports).
        """
        return mode_query.mode(self.table)

    def sample(self, n: int, generator: torch.Generator | None = None) -> Tensor:
        """``[n, D]`` exact samples (symbolic columns as codes); pass a seeded ``torch.Generator`` for
        reproducibility.

        Raises:
            InvalidParameterError: ``n`` is not a non-negative int (names it).
        """
        return sampling.sample(self.table, n, generator)

    def expectation(self) -> dict[str, float]:
        """Mean of each continuous variable, by name."""
        return moments.moments(self.table)[0]

    def variance(self) -> dict[str, float]:
        """Variance of each continuous variable, by name."""
        return moments.moments(self.table)[1]

    def save(self, path: str | Path) -> None:
        """Writes structure and tensors to one safetensors file (no pickle); read back with ``load``.

        Raises:
            ModelFileError: the file cannot be written (names it).
        """
        from .io import save  # lazy: io reads the unit classes, which are circuits (it sits above them)

        save(self, path)
