"""Failure diagnosis of rejected plans, batched over plans.

For plan x_hat and each cause x_i: pi_i(v) = P(E | do(x_i = v), C_-i = x_hat_-i), which by the backdoor
criterion (the other causes block every backdoor path) equals the conditional P(E | x_i = v, x_hat_-i): the
exact ratio ``sum_l a_l f_l(v) h_l / sum_l a_l f_l(v)`` with a_l = w_l prod_{j != i} f_lj(x_hat_j), for any
circuit. Where x_hat_-i has zero density (the rest of the plan is out of support) the curve falls back to
the population-level P(E | do(x_i = v)) (backdoor adjustment over the other causes).

The recommended cell of x_i is the leaf cell with the highest pi_i, ties broken by the plan density. On a
circuit that is marginal-deterministic on the causes, the components active given x_hat_-i have disjoint
x_i supports, so pi_i is the effect probability h_l of one component per cell and the search costs O(B L);
otherwise every atom is scored. The repair gain of x_i is pi_i(best cell) - pi_i(x_hat_i).

The best cell is often narrow (a tail cell the fit leaves at a split threshold), while pi_i keeps its best
value well beyond it: the best-pi span of x_i is the widest interval around the best cell's densest atom at
the best value on which pi_i keeps that value (within ``tie``) and the plan density is positive, exact like
pi_i itself (on a deterministic circuit it holds the whole cell)
(``FailureDiagnosisResult.best_pi_bounds``, computed on first use by ``Profile.best_span``). It says where
else the model expects the same success; the correction still centres on the best cell (docs/experiment.md
measures both).

rho_i, how typical x_hat_i is, is one of (``TYPICALITY``):

* ``"density"`` (default): P(p(X_i) <= p(x_hat_i)), the population mass of the values at most as dense as the
  observed one (for a symbolic cause, of the values at most as probable). It depends on the distribution
  only, not on its units or on how finely the leaves cut it, so it compares across causes: a rescaled cause
  keeps its rho, and two causes with the same distribution have the same rho.
* ``"window"`` (the paper's): P(x_i in [x_hat_i - eps_i, x_hat_i + eps_i]), eps_i half the median width of
  the cause's leaf cells (or given), P(x_i = x_hat_i) for a symbolic cause. It grows with eps_i, so causes
  with finer cells look less typical.

Either is 0 exactly where x_hat_i lies outside the support of its population marginal.

The primary cause (``RULES``) is, by the paper's rule ``"paper"``, the cause of lowest pi_i(x_hat_i)
(undefined counts lowest), ties broken by the lowest rho_i, then by md-vtree order; by ``"gain"``, the cause
of largest repair gain (undefined pi at x_hat_i counts as 0), ties broken by the paper's order. Where
``suspects`` restricts it (e.g. to the causes a tester's verdict implicates: the checks that depend on the
others passed), the rule chooses among a plan's suspects only; every cause is still scored.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from ..core.variables import Variable
from ..errors import CausalQueryError, InvalidParameterError
from .atoms import Atoms
from .backdoor import _normalised_exp
from .diagnosis_result import FailureDiagnosisResult
from .inputs import check_suspects
from .profile import Profile, ratio_profile, tie
from .support import group_ratio

if TYPE_CHECKING:
    from .circuit import CausalCircuit

CHUNK = 256  # plans scored at once on the atom-by-atom path
SAME_DENSITY = 1e-9  # relative: densities this close are the same level (the same density cut into cells)
RULES = ("paper", "gain")
TYPICALITY = ("density", "window")


def leaf_precision(cc: CausalCircuit, atoms: Atoms) -> float:
    """Half the median width of the positive-mass leaf cells of a continuous cause (0 for symbolic ones):
    the default eps of rho, so that [x - eps, x + eps] spans about one leaf cell."""
    if atoms.symbolic:
        return 0.0
    density, bounds = cc.leaf_cells(atoms.column)
    widths = bounds[..., 1] - bounds[..., 0]
    alive = torch.isfinite(cc.table.log_weights).unsqueeze(1)
    return float(widths[(density > 0) & alive].median()) / 2


def _marginal_mass_around(atoms: Atoms, cdf: Tensor, x: Tensor, eps: float) -> Tensor:
    """``[B]`` P(x_i in [x - eps, x + eps]) under the cause's population marginal, whose cdf at the atom edges
    is ``cdf [J+1]`` (P(x_i = x) for a symbolic cause)."""
    if atoms.symbolic:
        return cdf[x.long() + 1] - cdf[x.long()]

    t = torch.stack([x - eps, x + eps])
    k = (torch.searchsorted(atoms.edges, t, right=True) - 1).clamp(0, atoms.num_atoms - 1)
    frac = ((t - atoms.edges[k]) / atoms.widths[k]).clamp(0, 1)
    at = cdf[k] + frac * (cdf[k + 1] - cdf[k])
    return (at[1] - at[0]).clamp_min(0)


def _density_levels(atoms: Atoms, marginal: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """For the cause's population marginal ``marginal [J]`` (mass per atom): each atom's density ``[J]``,
    the distinct densities sorted ``[K]``, and the cumulative mass of the atoms at or below each ``[K]``."""
    density = marginal / atoms.widths
    levels, order = density.sort()
    cumulative = marginal[order].cumsum(0)
    return density, levels, cumulative


def _density_typicality(atoms: Atoms, levels: tuple[Tensor, Tensor, Tensor], x: Tensor) -> Tensor:
    """``[B]`` P(p(X) <= p(x)) under the population marginal (0 outside its support)."""
    density, sorted_density, cumulative = levels
    atom = atoms.locate(x)
    at = torch.where(atom >= 0, density[atom.clamp_min(0)], 0.0)
    count = torch.searchsorted(sorted_density, (at * (1 + SAME_DENSITY)).contiguous(), right=True)
    mass = torch.where(count > 0, cumulative[(count - 1).clamp_min(0)], 0.0)
    return torch.where(at > 0, mass.clamp(0, 1), 0.0)


def _best_by_atoms(
    cc: CausalCircuit, atoms: Atoms, pi: Tensor, density: Tensor, weights: Tensor
) -> tuple[Tensor, Tensor]:
    """``([B, 2], [B])`` the leaf cell holding the atom of highest pi (ties: highest density), and its pi.
    ``weights [B, L]`` pick the component whose cell it is (the heaviest at that atom)."""
    score = torch.nan_to_num(pi, nan=-math.inf)
    best = score.amax(1, keepdim=True)
    atom = torch.where(score >= best - tie(score.dtype), density, -math.inf).argmax(1)
    component = (weights * atoms.density[:, atom].T).argmax(1)
    cell_density, cell_bounds = cc.leaf_cells(atoms.column)
    if atoms.symbolic:
        cell = atom
    else:
        inside = (cell_bounds[component, :, 0] <= atoms.edges[atom].unsqueeze(1)) & (
            atoms.edges[atom + 1].unsqueeze(1) <= cell_bounds[component, :, 1]
        )
        cell = (inside & (cell_density[component] > 0)).to(torch.int8).argmax(1)
    bounds = cell_bounds[component, cell]
    defined = torch.isfinite(best.squeeze(1))
    value = pi.gather(1, atom.unsqueeze(1)).squeeze(1)
    return torch.where(defined.unsqueeze(1), bounds, math.nan), torch.where(defined, value, math.nan)


def _top_cells(cc: CausalCircuit, atoms: list[Atoms]) -> tuple[Tensor, Tensor]:
    """``([C, L], [C, L, 2])`` each component's densest cell on each cause: its density and bounds."""
    densities, bounds = [], []
    for a in atoms:
        cell_density, cell_bounds = cc.leaf_cells(a.column)
        top_density, top_cell = cell_density.max(1)
        densities.append(top_density)
        bounds.append(cell_bounds[torch.arange(top_cell.numel()), top_cell])
    return torch.stack(densities), torch.stack(bounds)


def _best_deterministic(
    rest: Tensor, h: Tensor, groups: Tensor, top_density: Tensor, top_bounds: Tensor
) -> tuple[Tensor, Tensor]:
    """As :func:`_best_by_atoms` for all C causes at once on a circuit marginal-deterministic on the causes,
    in O(C B L): given the rest of a plan, each active component's x_i support is its own, with pi = its
    effect probability. ``rest [C, B, L]``; returns ``[C, B, 2]`` cells and ``[C, B]`` pi."""
    if int(groups.max()) + 1 == groups.numel():
        pi = h.expand_as(rest)
    else:  # components with identical cause factors share one pi: their weighted effect probability
        pi = group_ratio(rest * h, rest, groups)[..., groups]
    score = torch.where(rest > 0, pi, -math.inf)
    best = score.amax(-1, keepdim=True)
    component = torch.where(score >= best - tie(score.dtype), rest * top_density.unsqueeze(1),
                            -math.inf).argmax(-1)
    defined = torch.isfinite(best.squeeze(-1))
    bounds = top_bounds.gather(1, component.unsqueeze(-1).expand(*component.shape, 2))
    value = pi.gather(-1, component.unsqueeze(-1)).squeeze(-1)
    return torch.where(defined.unsqueeze(-1), bounds, math.nan), torch.where(defined, value, math.nan)


def _recommend(cc: CausalCircuit, atoms: list[Atoms], rest: Tensor, h: Tensor) -> tuple[Tensor, Tensor]:
    """``([C, B, 2], [C, B])`` the recommended cell of every cause and its pi, given ``rest [C, B, L]``."""
    groups = cc.cause_groups
    if groups is not None:
        top_density, top_bounds = cc.cached("top cells", lambda: _top_cells(cc, atoms))
        return _best_deterministic(rest, h, groups, top_density, top_bounds)
    cells, values = [], []
    for a, weights in zip(atoms, rest, strict=True):
        parts = []
        for start in range(0, max(weights.shape[0], 1), CHUNK):  # one empty chunk for no plans
            chunk = weights[start : start + CHUNK]
            pi, den = ratio_profile(chunk, a, h)
            parts.append(_best_by_atoms(cc, a, pi, den, chunk))
        cells.append(torch.cat([p[0] for p in parts]))
        values.append(torch.cat([p[1] for p in parts]))
    return torch.stack(cells), torch.stack(values)


def _success_given(log_joint: Tensor, h: Tensor) -> Tensor:
    """``[B]`` P(E | plan) from each plan's log weight-times-density per component ``log_joint [B, L]``
    (NaN where the plan has zero density)."""
    full = _normalised_exp(log_joint)
    total = full.sum(1)
    return torch.where(total > 0, (full @ h) / torch.where(total > 0, total, 1.0), math.nan)


def plan_success(cc: CausalCircuit, plans: Tensor, h: Tensor) -> Tensor:
    """``[B]`` P(E | plan) of ``plans [B, C]`` (causes in ``cc.causes`` order) for effect masses ``h [L]``:
    what the circuit predicts for each plan as a whole (NaN where the plan has zero density)."""
    atoms = [cc.atoms(cc.column(c)) for c in cc.causes]
    log_f = sum(a.log_density_at(plans[:, i]) for i, a in enumerate(atoms))
    return _success_given(cc.table.log_weights + log_f, h)


def _leave_one_out(log_f: Tensor) -> Tensor:
    """``[C, B, L]``: entry i is the sum over j != i of ``log_f [C, B, L]`` (entries may be -inf)."""
    infinite = torch.isinf(log_f)
    finite = torch.where(infinite, 0.0, log_f)
    others_infinite = infinite.sum(0) - infinite.to(torch.long)
    return torch.where(others_infinite > 0, -math.inf, finite.sum(0) - finite)


def diagnose(
    cc: CausalCircuit,
    plans: Tensor,
    h: Tensor,
    event: str,
    eps: Mapping[str | Variable, float] | None = None,
    rule: str = "paper",
    typicality: str = "density",
    suspects: Tensor | None = None,
) -> FailureDiagnosisResult:
    """Diagnosis of ``plans [B, C]`` (causes in ``cc.causes`` order) for effect masses ``h [L]``; ``rule`` and
    ``typicality`` as in the module docstring (``eps`` applies to the ``"window"`` typicality); ``suspects
    [B, C]`` bool (None: every cause), the causes each plan's primary cause is chosen among, at least one
    per plan (:func:`primary_causes`)."""
    if rule not in RULES:
        raise CausalQueryError(f"rule must be one of {RULES}, got {rule!r}")
    if typicality not in TYPICALITY:
        raise CausalQueryError(f"typicality must be one of {TYPICALITY}, got {typicality!r}")
    b, causes = plans.shape[0], cc.causes
    atoms = [cc.atoms(cc.column(c)) for c in causes]
    log_weights = cc.table.log_weights
    weights = log_weights.exp()
    log_f = torch.stack([a.log_density_at(plans[:, i]) for i, a in enumerate(atoms)])  # [C, B, L]
    plan_probability = _success_given(log_weights + log_f.sum(0), h)
    given = checked_eps(causes, eps)
    eps_values = [
        given[c.name] if c.name in given else cc.cached(("eps", a.column), lambda a=a: leaf_precision(cc, a))
        for c, a in zip(causes, atoms, strict=True)
    ]
    rest = _normalised_exp(log_weights + _leave_one_out(log_f))  # [C, B, L]
    in_support = rest.sum(-1) > 0  # [C, B]
    cells, values = _recommend(cc, atoms, rest, h)
    observed = plan_probability.expand(len(causes), b).clone()
    rho = torch.empty(len(causes), b, dtype=h.dtype)
    profiles: dict[str, Profile] = {}
    for i, (cause, a) in enumerate(zip(causes, atoms, strict=True)):
        population = population_density = None
        if not bool(in_support[i].all()):
            population, _ = cc.backdoor(cause).atom_profile(h)
            population_density = weights @ a.density
            pop_cell, pop_value = _best_by_atoms(
                cc, a, population.unsqueeze(0), population_density.unsqueeze(0), weights.unsqueeze(0)
            )
            cells[i] = torch.where(in_support[i].unsqueeze(1), cells[i], pop_cell)
            values[i] = torch.where(in_support[i], values[i], pop_value)
            atom = a.locate(plans[:, i])
            at_observed = torch.where(atom >= 0, population[atom.clamp_min(0)], math.nan)
            observed[i] = torch.where(in_support[i], plan_probability, at_observed)
        marginal = cc.cached(("marginal", a.column), lambda a=a: weights @ a.mass)
        if typicality == "density":
            levels = cc.cached(("density levels", a.column), lambda a=a, m=marginal: _density_levels(a, m))
            rho[i] = _density_typicality(a, levels, plans[:, i])
        else:
            cdf = cc.cached(("cdf", a.column), lambda m=marginal: torch.cat([m.new_zeros(1), m.cumsum(0)]))
            rho[i] = _marginal_mass_around(a, cdf, plans[:, i], eps_values[i])
        profiles[cause.name] = Profile(a, rest[i], h, population, ~in_support[i], population_density)
    observed, rho, rest_ok, bounds, best_pi = observed.T, rho.T, in_support.T, cells.transpose(0, 1), values.T

    order = [cc.mdvtree.order.index(c.name) for c in causes]
    primary = primary_causes(observed, rho, best_pi, rule, order, suspects)
    return FailureDiagnosisResult(
        causes=causes,
        effect_event=event,
        plans=plans,
        primary_index=primary,
        probabilities=observed,
        rho=rho,
        eps=torch.tensor(eps_values, dtype=h.dtype),
        rest_in_support=rest_ok,
        recommended_bounds=bounds,
        recommended_probabilities=best_pi,
        plan_probability=plan_probability,
        profile=profiles,
        rule=rule,
        typicality=typicality,
        suspects=suspects,
    )


def checked_eps(causes: tuple[Variable, ...], eps: Mapping[str | Variable, float] | None) -> dict[str, float]:
    """``eps`` by cause name, after checking it names continuous causes and gives each a positive finite
    half-width (rho of a symbolic cause is P(x_i = value): no width enters it).

    Raises:
        CausalQueryError: ``eps`` is not a mapping, or names a variable that is not a continuous cause.
        InvalidParameterError: a half-width that is not a positive finite number, naming the cause.
    """
    if eps is None:
        return {}
    if not isinstance(eps, Mapping):
        raise CausalQueryError(f"eps must be a dict {{cause: half-width}}, got {type(eps).__name__}")
    by_name = {c.name: c for c in causes}
    out = {}
    for key, value in eps.items():
        name = key.name if isinstance(key, Variable) else key
        if name not in by_name:
            raise CausalQueryError(f"eps names {name!r}, which is not a cause; the causes are {list(by_name)}")
        if by_name[name].is_symbolic:
            raise CausalQueryError(f"eps of {name!r}: a symbolic cause has no half-width (its rho is P({name} = "
                                   "the plan's value))")
        number = value.item() if isinstance(value, Tensor) and value.numel() == 1 else value
        if isinstance(number, bool) or not isinstance(number, (int, float)) or not (0 < number < math.inf):
            raise InvalidParameterError(f"eps of {name!r} must be a positive finite number, got {value!r}")
        out[name] = float(number)
    return out


def primary_causes(probabilities: Tensor, rho: Tensor, recommended_probabilities: Tensor, rule: str,
                   order: list[int], suspects: Tensor | None = None) -> Tensor:
    """``[B]`` each plan's primary cause by ``rule`` (``RULES``, see the module docstring) from its diagnosis'
    ``probabilities``, ``rho`` and ``recommended_probabilities`` (``[B, C]``, as in
    :class:`FailureDiagnosisResult`), ``order`` the causes' md-vtree ranks ``[C]`` (the last tie-break), and
    ``suspects [B, C]`` bool (None: every cause): the causes it may be, the rule's best among them.

    Raises:
        CausalQueryError: an unknown rule, ``suspects`` not ``[B, C]`` bool, or a plan without a suspect
            (names the first such plan).
    """
    if rule not in RULES:
        raise CausalQueryError(f"rule must be one of {RULES}, got {rule!r}")
    if suspects is not None:
        check_suspects(suspects, tuple(probabilities.shape))
    ranked = _paper_order(probabilities, rho, order)
    if rule == "gain":
        gain = repair_gain(probabilities, recommended_probabilities)
        key = -(torch.nan_to_num(gain, nan=-2.0) / tie(gain.dtype)).round().gather(1, ranked)  # within tie(): ties
        ranked = ranked.gather(1, key.argsort(dim=1, stable=True))
    if suspects is not None:  # the best-ranked suspect: the suspects first, each group in rank order
        ranked = ranked.gather(1, (~suspects).gather(1, ranked).to(torch.int8).argsort(dim=1, stable=True))
    return ranked[:, 0]


def _paper_order(observed: Tensor, rho: Tensor, rank: list[int]) -> Tensor:
    """``[B, C]`` the causes of each plan by the paper's rule: lowest pi at the observed value first
    (undefined counts lowest), ties broken by the lowest rho, then by md-vtree order."""
    order = torch.tensor(rank).expand_as(observed).argsort(dim=1, stable=True)
    for key in (rho, torch.nan_to_num(observed, nan=-1.0)):
        order = order.gather(1, key.gather(1, order).argsort(dim=1, stable=True))
    return order


def repair_gain(observed: Tensor, best: Tensor) -> Tensor:
    """``[B, C]`` pi at the best cell minus pi at the observed value (an undefined observed pi counts as 0;
    NaN where the best is undefined)."""
    return best - torch.nan_to_num(observed, nan=0.0)
