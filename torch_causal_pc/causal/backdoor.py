"""Exact backdoor adjustment on a leaf table.

For a cause X, an adjustment set Z and optional evidence W = w on part of Z (Z = W + Z'),

    P(E | do(X = v), W = w) = integral over z' of P(E | X = v, w, z') p(z' | w).

The table is a mixture of fully factorised components l with weights w_l, cause factor f_l, adjustment factors
g_l and effect mass h_l = P_l(E). Two cases are exact:

* Z' empty (no adjustment, or evidence on all of Z): the ratio
  ``sum_l w_l f_l(v) g_l(w) h_l / sum_l w_l f_l(v) g_l(w)``, for any circuit.
* otherwise the circuit must be marginal-deterministic on {X} + Z: components of different groups (see
  :func:`factor_groups`) have disjoint joint supports there, so P(E | v, z) is the effect mass h_g of the one
  group that covers (v, z), and the integral becomes ``sum_l 1[f_l(v) > 0] 1[g_l(w) > 0] (w_l / W_g)
  P(Z' in S_l | w) h_l`` with S_l the support of component l on Z'. The sum of the same terms without h_l is
  the *coverage*: the probability of the z' at which P(E | v, w, z') is defined (positivity). Where it is
  below one the answer is renormalised over the covered z' (see docs/causal.md).

All quantities are step functions over the cause's atoms (:mod:`.atoms`), so a batch of values costs one
``searchsorted`` and a gather.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from functools import cached_property

import torch
from torch import Tensor

from ..table import LeafTable
from .atoms import Atoms
from .support import factor_groups, group_sums, require_group_determinism


def _normalised_exp(log_terms: Tensor) -> Tensor:
    """``exp(log_terms)`` scaled so each row's largest entry is 1 (rows of -inf stay zero)."""
    top = log_terms.amax(-1, keepdim=True)
    return torch.where(
        torch.isfinite(top), (log_terms - torch.where(torch.isfinite(top), top, 0.0)).exp(), 0.0
    )


def _ratio(coefficients: Tensor, h: Tensor) -> tuple[Tensor, Tensor]:
    """``(sum c h / sum c, sum c)`` over the last axis; NaN where ``sum c = 0``."""
    total = coefficients.sum(-1)
    value = (coefficients @ h) / torch.where(total > 0, total, 1.0)
    return torch.where(total > 0, value, math.nan), total


class BackdoorAdjustment:
    """P(effect event | do(cause), given) for one cause and one adjustment set of a leaf table.

    Args:
        table: the circuit's leaf table (L components).
        cause: atoms of the cause column.
        adjustment: atoms of the adjustment columns (empty: no adjustment, the observational conditional).
        latent: the adjustment columns that are *not* observed (Z'); the others are given as evidence.
        groups: the components' groups on {cause} + adjustment, already checked to be deterministic (computed
            and checked here when None and needed).
    """

    def __init__(
        self,
        table: LeafTable,
        cause: Atoms,
        adjustment: Sequence[Atoms],
        latent: Sequence[int],
        groups: Tensor | None = None,
    ) -> None:
        self.table = table
        self.cause = cause
        self.adjustment = tuple(adjustment)
        self.latent = tuple(a for a in self.adjustment if a.column in set(latent))
        self.observed = tuple(a for a in self.adjustment if a.column not in set(latent))
        self.log_weights = table.log_weights
        if self.latent and groups is None:
            groups = factor_groups(table, [cause.column, *(a.column for a in self.adjustment)])
            require_group_determinism(table, [cause, *self.adjustment], groups)
        self.groups = groups

    @cached_property
    def _share(self) -> Tensor:
        """``[L]`` w_l / W_g: a component's share of its group's weight (0 in a group without weight, e.g. the
        components a conditional has emptied)."""
        w = self.log_weights.exp()
        totals = group_sums(w, self.groups)[self.groups]
        return torch.where(totals > 0, w / torch.where(totals > 0, totals, 1.0), 0.0)

    @cached_property
    def _latent_mass(self) -> Tensor:
        """``[L(m), L(l)]`` P_m(Z' in S_l): mass of component m's latent factors on component l's support."""
        out = torch.ones(self.table.num_components, self.table.num_components, dtype=self.table.dtype)
        for a in self.latent:
            out = out * (a.mass @ a.support.to(a.mass.dtype).T)
        return out

    def _log_evidence(self, given: Mapping[int, Tensor], n: int) -> Tensor:
        """``[N, L]`` log prod over observed adjustment columns of g_l(w_n)."""
        total = torch.zeros(n, self.table.num_components, dtype=self.table.dtype)
        for a in self.observed:
            total = total + a.log_density_at(given[a.column].expand(n))
        return total

    def coefficients(self, values: Tensor, given: Mapping[int, Tensor] | None = None) -> Tensor:
        """``[N, L]`` non-negative c such that the answer is ``sum c h / sum c`` (scaled per row in the ratio
        form; in the deterministic form ``sum c`` is the coverage)."""
        n = values.numel()
        log_evidence = self._log_evidence(given or {}, n)
        if not self.latent:
            return _normalised_exp(self.log_weights + self.cause.log_density_at(values) + log_evidence)
        u = _normalised_exp(self.log_weights + log_evidence)  # [N, L] posterior-proportional weights of m
        total = u.sum(-1, keepdim=True)
        covered = (u @ self._latent_mass) / torch.where(total > 0, total, 1.0)
        covered = covered * torch.isfinite(log_evidence) * self._share
        return covered * self.cause.density_at(values).gt(0)

    @cached_property
    def atom_coefficients(self) -> Tensor:
        """``[J, L]`` the coefficients of every cause atom without evidence (the population level)."""
        if not self.latent:
            return self.log_weights.exp() * self.cause.density.T
        covered = (self.log_weights.exp() @ self._latent_mass) * self._share  # [L]
        return self.cause.support.T * covered

    def atom_profile(self, h: Tensor) -> tuple[Tensor, Tensor]:
        """``([J], [J])`` P(E | do(X in atom j)) (NaN where undefined) and the coverage of each atom."""
        value, total = _ratio(self.atom_coefficients, h)
        if not self.latent:
            total = (total > 0).to(total.dtype)
        return value, total

    def probability(self, h: Tensor, values: Tensor, given: Mapping[int, Tensor] | None = None) -> Tensor:
        """``[N]`` P(E | do(X = values)[, given]) for effect masses ``h [L]``; NaN where undefined."""
        if given:
            return _ratio(self.coefficients(values, given), h)[0]
        profile, _ = self.atom_profile(h)
        atom = self.cause.locate(values)
        return torch.where(atom >= 0, profile[atom.clamp_min(0)], math.nan)

    def coverage(self, values: Tensor, given: Mapping[int, Tensor] | None = None) -> Tensor:
        """``[N]`` probability of the adjustment values at which P(E | do(X = v), z) is defined (1 = full
        positivity; always 0 or 1 in the ratio form)."""
        total = self.coefficients(values, given).sum(-1)
        return total if self.latent else (total > 0).to(total.dtype)
