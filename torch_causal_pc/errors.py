"""Typed exceptions. Each names the variable, unit, file or row at fault."""

from __future__ import annotations


class CircuitError(ValueError):
    """Base class of every error raised by torch_causal_pc."""


class VariableError(CircuitError):
    """An unknown variable, a duplicate name, or a value outside a variable's domain."""


class ShapeError(CircuitError):
    """A tensor of the wrong shape or dtype."""


class InvalidDataError(CircuitError):
    """NaN or infinite values where a finite value is required."""


class InvalidParameterError(CircuitError):
    """Ill-formed unit parameters: non-increasing edges, negative or all-zero weights, ..."""


class StructureError(CircuitError):
    """A circuit that is not smooth or not decomposable."""


class EventError(CircuitError):
    """An ill-formed event: low > high, an empty set, an unknown variable."""


class ZeroProbabilityError(EventError):
    """Conditioning on evidence of probability (or density) zero: the conditional is undefined."""


class IntractableQueryError(CircuitError):
    """A query that has no exact tractable answer on this circuit (e.g. the mode of a non-deterministic sum)."""


class NoLeafTableError(IntractableQueryError):
    """The circuit has no exact leaf-table form: likelihoods, probabilities and conditional probabilities are
    still answered (layer by layer), the queries that need the table are not."""


class ExpansionTooLargeError(NoLeafTableError):
    """The circuit's expansion into a leaf table exceeds ``lowering.compile.MAX_COMPONENTS``."""


class MixedPointMassError(NoLeafTableError):
    """A continuous variable whose factors mix a point mass (``DiracLeaf``) with other factors (another point or
    a density): a table column holds either one point for every component or piecewise-uniform densities."""


class ModelFileError(CircuitError):
    """A corrupt, foreign or incompatible model file."""


class CausalQueryError(CircuitError):
    """An ill-posed causal query: the effect among the causes, an adjustment set containing the cause, ..."""


class OutputPathError(CircuitError):
    """An output path that is not a regular file or a new path (a directory, device node, FIFO or socket):
    writing there would replace or feed something that is not a file, so it is refused
    (:func:`torch_causal_pc.core.files.atomic_write`)."""
