"""Settings of a JPT chosen from its training data by k-fold cross-validated log-likelihood.

The rows are dealt into ``FOLDS`` folds by a fixed-seed permutation (fits stay deterministic). For each
candidate ``min_samples_leaf`` and each fold, a tree is grown on the other folds and its leaf densities are
fitted there (:mod:`.densities`); every held-out row then has, per variable ``d``, the density of its leaf
``a_d`` and the coarse density ``b_d`` (the parent's, cut to the leaf's cell), and the log weight of its
leaf. The held-out log-likelihood of a row is ``log w + sum_d log((1 - lam_d) a_d + lam_d b_d)``.

* Smoothing weights: for a fixed tree the log-likelihood is a sum over variables, so each variable's
  ``lam_d`` is chosen on its own, the grid value of ``LAMBDAS`` (0, 0.05, ..., 1) of highest held-out
  log-likelihood (the first on ties, so no smoothing unless it helps). Rows outside the training range of
  their fold have zero density whatever ``lam`` is and are left out.
* ``min_samples_leaf``: the candidate of highest held-out log-likelihood (each with its own best ``lam_d``).
  A candidate is a row count for the whole data; the folds, with ``(k - 1) / k`` of the rows, grow with that
  share of it, so that both trees have about as many leaves. Candidates are ``LEAF_SIZES`` up to half the
  rows, and a single leaf.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import Tensor

from ..errors import InvalidParameterError
from .densities import ColumnDensities
from .splits import Tree

FOLDS = 5
LAMBDAS = torch.linspace(0, 1, 21, dtype=torch.float64)
LEAF_SIZES = (10, 25, 50, 100, 250, 500, 1000)
SEED = 0

Fit = Callable[[Tensor, int, bool], tuple[Tree, list[ColumnDensities]]]


def leaf_size_candidates(n: int) -> list[int]:
    """The ``min_samples_leaf`` values tried on ``n`` rows: ``LEAF_SIZES`` up to ``n / 2``, then ``n`` (one
    leaf)."""
    return [c for c in LEAF_SIZES if 2 * c <= n] + [n]


def choose(x: Tensor, fit: Fit, leaf_sizes: list[int], lam: Tensor | None) -> tuple[int, Tensor]:
    """``(min_samples_leaf, lam [D])`` of highest cross-validated log-likelihood on rows ``x [N, D]``.

    Args:
        fit: ``fit(rows, min_samples_leaf, coarse)`` grows a tree on ``rows`` and fits its densities (with the
            coarse ones when ``coarse``).
        leaf_sizes: the candidate ``min_samples_leaf`` (row counts for all N rows).
        lam: ``[D]`` fixed smoothing weights, or None to choose them.

    Raises:
        InvalidParameterError: fewer than ``2 * FOLDS`` rows.
    """
    n = x.shape[0]
    if n < 2 * FOLDS:
        raise InvalidParameterError(f"cross-validation needs at least {2 * FOLDS} rows, got {n}")
    fold = torch.randperm(n, generator=torch.Generator().manual_seed(SEED)) % FOLDS
    best: tuple[float, int, Tensor] | None = None
    for size in leaf_sizes:
        log_weight, fine, coarse = _held_out(x, fold, fit, size, lam is None or bool((lam > 0).any()))
        chosen = _best_lambdas(fine, coarse) if lam is None else lam
        mixed = (1 - chosen) * fine + chosen * coarse  # [N, D]
        covered = (mixed > 0).all(1)
        score = float((log_weight[covered] + mixed[covered].log().sum(1)).sum())
        if best is None or score > best[0]:
            best = (score, size, chosen)
    assert best is not None, "no candidate min_samples_leaf"
    return best[1], best[2]


def _held_out(x: Tensor, fold: Tensor, fit: Fit, size: int, coarse: bool) -> tuple[Tensor, Tensor, Tensor]:
    """``(log_weight [N], fine [N, D], coarse [N, D])`` of every row under the fit on the other folds."""
    n, d = x.shape
    log_weight = torch.empty(n, dtype=torch.float64)
    fine, smooth = torch.empty(n, d, dtype=torch.float64), torch.empty(n, d, dtype=torch.float64)
    for f in range(FOLDS):
        test = fold == f
        train_rows = x[~test]
        share = max(1, math.floor(size * train_rows.shape[0] / n + 0.5))
        tree, columns = fit(train_rows, share, coarse)
        held = x[test]
        leaf = tree.route(held)
        rows = torch.bincount(tree.leaf_of_row, minlength=len(tree.leaf_node)).to(torch.float64)
        log_weight[test] = (rows / train_rows.shape[0]).log().index_select(0, leaf)
        for column, densities in enumerate(columns):
            a, b = densities.at(leaf, held[:, column])
            fine[test, column], smooth[test, column] = a, b
    return log_weight, fine, smooth


def _best_lambdas(fine: Tensor, coarse: Tensor) -> Tensor:
    """``[D]`` per column the grid weight of highest summed log density over the rows either density covers."""
    grid = LAMBDAS.view(-1, 1, 1)
    mixed = (1 - grid) * fine + grid * coarse  # [G, N, D]
    covered = (fine > 0) | (coarse > 0)
    scores = torch.where(covered, mixed.clamp_min(1e-300).log(), 0.0).sum(1)  # [G, D]
    return LAMBDAS[scores.argmax(0)]  # first maximum: the smallest weight on ties
