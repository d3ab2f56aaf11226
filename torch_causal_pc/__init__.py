"""torch-causal-pc: tensorized probabilistic circuits with exact causal queries."""

from .causal import (
    CausalCircuit,
    CausalSamplingCorrection,
    DeterminismViolation,
    FailureDiagnosisResult,
    MdVtree,
    PartialResampling,
    Profile,
    SupportDeterminismVerificationResult,
)
from .circuit import Circuit
from .core.events import Event, union
from .core.variables import Continuous, Symbolic, Variable
from .errors import (
    CausalQueryError,
    CircuitError,
    EventError,
    ExpansionTooLargeError,
    IntractableQueryError,
    InvalidDataError,
    InvalidParameterError,
    MixedPointMassError,
    ModelFileError,
    NoLeafTableError,
    OutputPathError,
    ShapeError,
    StructureError,
    VariableError,
    ZeroProbabilityError,
)
from .io import load, save
from .learning import TooFewRowsWarning, fit_jpt, jpt_leaves, summarize
from .queries.mode import Mode
from .table import LeafTable
from .units import (
    CategoricalLeaf,
    DiracLeaf,
    IntervalLeaf,
    Leaf,
    ProductUnit,
    SumUnit,
    UniformLeaf,
    Unit,
    leaf_kinds,
    register_leaf,
)

__all__ = [
    "CausalCircuit",
    "CausalSamplingCorrection",
    "PartialResampling",
    "FailureDiagnosisResult",
    "Profile",
    "MdVtree",
    "SupportDeterminismVerificationResult",
    "DeterminismViolation",
    "Circuit",
    "LeafTable",
    "Unit",
    "Leaf",
    "IntervalLeaf",
    "UniformLeaf",
    "CategoricalLeaf",
    "DiracLeaf",
    "SumUnit",
    "ProductUnit",
    "register_leaf",
    "leaf_kinds",
    "Variable",
    "Continuous",
    "Symbolic",
    "Event",
    "union",
    "Mode",
    "save",
    "load",
    "fit_jpt",
    "jpt_leaves",
    "summarize",
    "TooFewRowsWarning",
    "CircuitError",
    "VariableError",
    "ShapeError",
    "InvalidDataError",
    "InvalidParameterError",
    "StructureError",
    "EventError",
    "ExpansionTooLargeError",
    "MixedPointMassError",
    "NoLeafTableError",
    "IntractableQueryError",
    "ModelFileError",
    "CausalQueryError",
    "OutputPathError",
    "ZeroProbabilityError",
]
__version__ = "0.1.0"
