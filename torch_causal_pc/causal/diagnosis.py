"""Failure diagnosis of rejected plans, batched over plans.

For plan x_hat and each cause x_i: pi_i(v) = P(E | do(x_i = v), C_-i = x_hat_-i), which by the backdoor
criterion (the other causes block every backdoor path) equals the conditional P(E | x_i = v, x_hat_-i): the
exact ratio ``sum_l a_l f_l(v) h_l / sum_l a_l f_l(v)`` with a_l = w_l prod_{j != i} f_lj(x_hat_j), for any
circuit. Where x_hat_-i has zero density (the rest of the plan is out of support) the curve falls back to
the population-level P(E | do(x_i = v)) (backdoor adjustment over the other causes).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from .atoms import Atoms
from .backdoor import _normalised_exp
from .diagnosis_result import FailureDiagnosisResult
from .profile import Profile

if TYPE_CHECKING:
    from .circuit import CausalCircuit

TIE = 1e-12  # pi values within this are equal when choosing the recommended atom


def leaf_precision(cc: CausalCircuit, atoms: Atoms) -> float:
    """Half the median width of the positive-mass leaf cells of a continuous cause (0 for symbolic ones):
    the default eps of rho, so that [x - eps, x + eps] spans about one leaf cell."""
    if atoms.symbolic:
        return 0.0
    table, slot = cc.table, cc.table.slot[atoms.column]
    widths = table.cells.edges[slot, :, 1:] - table.cells.edges[slot, :, :-1]
    mass = table.cells.cdf[slot, :, 1:] - table.cells.cdf[slot, :, :-1]
    alive = torch.isfinite(table.log_weights).unsqueeze(1)
    return float(widths[(mass > 0) & (widths > 0) & alive].median()) / 2


def _marginal_mass_around(atoms: Atoms, weights: Tensor, x: Tensor, eps: float) -> Tensor:
    """``[B]`` P(x_i in [x - eps, x + eps]) under the cause's population marginal (P(x_i = x) if symbolic)."""
    mass = weights @ atoms.mass  # [J]
    if atoms.symbolic:
        return mass[x.long()]
    cdf = torch.cat([mass.new_zeros(1), mass.cumsum(0)])

    def at(t: Tensor) -> Tensor:
        k = (torch.searchsorted(atoms.edges, t.contiguous(), right=True) - 1).clamp(0, atoms.num_atoms - 1)
        frac = ((t - atoms.edges[k]) / atoms.widths[k]).clamp(0, 1)
        return cdf[k] + frac * (cdf[k + 1] - cdf[k])

    return (at(x + eps) - at(x - eps)).clamp_min(0)


def _best_atom(pi: Tensor, density: Tensor) -> tuple[Tensor, Tensor]:
    """``[B]`` the atom of highest pi (ties broken by the plan density) and whether any atom is defined."""
    score = torch.nan_to_num(pi, nan=-math.inf)
    best = score.amax(1, keepdim=True)
    candidate = score >= best - TIE
    atom = torch.where(candidate, density, -math.inf).argmax(1)
    return atom, torch.isfinite(best.squeeze(1))


def _cell_bounds(cc: CausalCircuit, atoms: Atoms, component: Tensor, atom: Tensor) -> Tensor:
    """``[B, 2]`` the leaf cell of ``component``'s factor on the cause that holds ``atom``."""
    if atoms.symbolic:
        return torch.stack([atom, atom + 1], 1).to(atoms.edges.dtype)
    table, slot = cc.table, cc.table.slot[atoms.column]
    mid = ((atoms.edges[atom] + atoms.edges[atom + 1]) / 2).unsqueeze(1)
    rows = table.cells.edges[slot, component]  # [B, K+1]
    k = (torch.searchsorted(rows.contiguous(), mid.contiguous(), right=True) - 1).clamp(0, rows.shape[1] - 2)
    low, high = rows.gather(1, k), rows.gather(1, k + 1)
    bounds = table.bounds[slot, component]
    return torch.cat([torch.maximum(low, bounds[:, :1]), torch.minimum(high, bounds[:, 1:])], 1)


def diagnose(cc: CausalCircuit, plans: Tensor, h: Tensor, event: str,
             eps: Mapping[str, float] | None = None) -> FailureDiagnosisResult:
    """Diagnosis of ``plans [B, C]`` (causes in ``cc.causes`` order) for effect masses ``h [L]``."""
    b, causes = plans.shape[0], cc.causes
    atoms = [cc.atoms(cc.column(c)) for c in causes]
    weights = cc.table.log_weights.exp()
    log_f = [a.density_at(plans[:, i]).log() for i, a in enumerate(atoms)]  # each [B, L]
    log_all = cc.table.log_weights + torch.stack(log_f).sum(0)
    full = _normalised_exp(log_all)
    total = full.sum(1)
    plan_probability = torch.where(total > 0, (full @ h) / torch.where(total > 0, total, 1.0), math.nan)
    eps_values = [(eps or {}).get(c.name, leaf_precision(cc, a)) for c, a in zip(causes, atoms)]

    observed, rho, rest_ok = (torch.empty(b, len(causes), dtype=h.dtype) for _ in range(3))
    bounds = torch.empty(b, len(causes), 2, dtype=h.dtype)
    best_pi = torch.empty(b, len(causes), dtype=h.dtype)
    profiles: dict[str, Profile] = {}
    for i, (cause, a) in enumerate(zip(causes, atoms)):
        rest = _normalised_exp(cc.table.log_weights + sum(f for j, f in enumerate(log_f) if j != i))
        in_support = rest.sum(1) > 0
        num, den = rest @ (a.density * h.unsqueeze(1)), rest @ a.density  # [B, J]
        pi = torch.where(den > 0, num / torch.where(den > 0, den, 1.0), math.nan)
        component_weight = rest
        if not bool(in_support.all()):
            population, _ = cc.backdoor(cause).atom_profile(h)
            pi = torch.where(in_support.unsqueeze(1), pi, population)
            den = torch.where(in_support.unsqueeze(1), den, weights @ a.density)
            component_weight = torch.where(in_support.unsqueeze(1), rest, weights)
        at_observed = a.locate(plans[:, i])
        population_observed = pi.gather(1, at_observed.clamp_min(0).unsqueeze(1)).squeeze(1)
        population_observed = torch.where(at_observed >= 0, population_observed, math.nan)
        observed[:, i] = torch.where(in_support, plan_probability, population_observed)
        atom, defined = _best_atom(pi, den)
        component = (component_weight * a.density[:, atom].T).argmax(1)
        cell = _cell_bounds(cc, a, component, atom)
        bounds[:, i] = torch.where(defined.unsqueeze(1), cell, math.nan)
        best_pi[:, i] = torch.where(defined, pi.gather(1, atom.unsqueeze(1)).squeeze(1), math.nan)
        rho[:, i] = _marginal_mass_around(a, weights, plans[:, i], eps_values[i])
        rest_ok[:, i] = in_support.to(h.dtype)
        profiles[cause.name] = Profile(cause, a.edges, pi, ~in_support)

    primary = _primary(observed, rho, [cc.mdvtree.order.index(c.name) for c in causes])
    return FailureDiagnosisResult(
        causes=causes, effect_event=event, plans=plans, primary_index=primary, probabilities=observed, rho=rho,
        eps=torch.tensor(eps_values, dtype=h.dtype), rest_in_support=rest_ok.bool(), recommended_bounds=bounds,
        recommended_probabilities=best_pi, plan_probability=plan_probability, profile=profiles,
    )


def _primary(observed: Tensor, rho: Tensor, rank: list[int]) -> Tensor:
    """``[B]`` the cause of lowest pi at its observed value (undefined counts lowest), ties broken by the
    lowest rho, then by md-vtree order."""
    order = torch.tensor(rank).expand_as(observed).argsort(dim=1, stable=True)
    for key in (rho, torch.nan_to_num(observed, nan=-1.0)):
        order = order.gather(1, key.gather(1, order).argsort(dim=1, stable=True))
    return order[:, 0]
