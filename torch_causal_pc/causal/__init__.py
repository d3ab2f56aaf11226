"""Causal queries on circuits: md-vtree, support-determinism certificate, exact backdoor adjustment,
failure diagnosis and causal sampling correction."""

from .circuit import CausalCircuit
from .correction import CausalSamplingCorrection, PartialResampling
from .diagnosis_result import FailureDiagnosisResult
from .profile import Profile
from .verification import DeterminismViolation, SupportDeterminismVerificationResult
from .vtree import MdVtree

__all__ = [
    "CausalCircuit",
    "CausalSamplingCorrection",
    "PartialResampling",
    "FailureDiagnosisResult",
    "Profile",
    "MdVtree",
    "SupportDeterminismVerificationResult",
    "DeterminismViolation",
]
