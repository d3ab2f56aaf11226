"""Learning circuits from data: Joint Probability Trees (:func:`fit_jpt`)."""

from .jpt import DEFAULT_PRECISION, TooFewRowsWarning, fit_jpt
from .structure import JPTLeaf, Split, TreeSummary, jpt_leaves, summarize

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
