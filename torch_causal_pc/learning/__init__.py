"""Learning circuits from data: Joint Probability Trees (:func:`fit_jpt`)."""

from ..units import Split
from .jpt import DEFAULT_PRECISION, TooFewRowsWarning, fit_jpt
from .structure import JPTLeaf, TreeSummary, jpt_leaves, summarize

__all__ = [
    "fit_jpt",
    "jpt_leaves",
    "summarize",
    "Split",
    "JPTLeaf",
    "TreeSummary",
    "TooFewRowsWarning",
    "DEFAULT_PRECISION",
]
