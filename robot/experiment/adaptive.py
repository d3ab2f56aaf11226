"""A planner that learns from the deployment's verdicts (the ``adaptive-*`` methods).

It starts from the JPT fitted in the training world. Every verdict of its own attempts updates the success
statistics of the JPT leaf that holds the tested plan, Beta-style: with ``n_l`` rows of which ``s_l``
successes (the leaf's fitted P(success | leaf) times its rows, pseudo-rows included) as the prior, and
``m_l`` deployment attempts of which ``k_l`` passed, the leaf's success probability becomes
``(s_l + k_l) / (n_l + m_l)``; its effect factor is rescaled to it (the two sides of the success event keep
their shapes; a leaf whose rows lie on one side only, as every leaf of a JPT fitted on successes alone,
gets the other side as one uniform cell over the effect's range there: ``_with_new_sides``). The update
works on the compiled table (the leaf is the table's component, its effect factor a row of the table's cells
or symbolic probabilities), so no recompilation is needed. The planning
distribution p(C | success) and, for the causal variant, the diagnosis are rebuilt on the updated table
after every batch of verdicts (one tester call of the loop), and the support-determinism certificate is
re-verified: the updated table's cause factors are checked bit-identical to the certified ones, which makes
the certificate's check carry over (``CausalCircuit.reverify``; anything else runs the full check). A failed
certificate stops the run. Every ``refit_every`` iterations (at chunk boundaries) the JPT is refitted with the
same settings on the training rows (with the same noise as the first fit, where the setting adds some) plus
the deployment attempts so far, mapped back into the training world's frame and taken as tested, and
certified in full. The refit is a function the pipeline passes in; by default it chooses its splits for the
effect alone (``ExperimentConfig.refit_targets``): the deployment attempts are the planner's own samples, so
the joint criterion of all six variables splits where they are dense, and its leaves keep passing and
failing plans together, which no reweighting of leaves can then separate.

The prior weight ``a0`` (``prior_weight``; a power prior, Ibrahim & Chen, Statistical Science 2000) says how
much a training row counts as evidence about the deployment world. Of a leaf's ``n_l`` rows, ``t_l`` come
from the training log and ``d_l`` from the deployment attempts the last refit saw (``d_l = 0`` before the
first refit; shares of the leaf's rows, by routing them); ``p^d_l`` of the latter passed, which leaves
``p^t_l`` for the training rows (``n_l p_l = t_l p^t_l + d_l p^d_l``, ``p_l = s_l / n_l``; ``p^t_l = p_l``
before the first refit; kept in [0, 1]). The prior holds ``a0 t_l + d_l`` rows of which ``a0 t_l p^t_l +
d_l p^d_l`` successes: a training row counts ``a0`` times, a deployment row the refit saw fully, in the
rows and in the successes. ``a0 = 1``, the default, is the count prior above. ``"auto"`` chooses ``a0`` after every
batch of verdicts by empirical Bayes: the value of ``PRIOR_WEIGHT_GRID`` under which the verdicts since the
last refit are most likely (the product over leaves of their Beta-Bernoulli marginal likelihoods, which is
also the product of each verdict's prediction from the verdicts before it), the largest one on ties. The
training world then counts as far as the deployment's verdicts confirm it.

Which verdicts a leaf learns from (``learn_from``): ``"all"``, the default, every attempt's; ``"draws"`` only
those of the planner's own draws (first attempts and unconstrained retries), in the updates and in the refits.
A leaf's P(success | leaf) is the pass rate of the planner's draws in it, and a JPT's leaf draws its causes
independently; a corrected attempt is no such draw: it keeps what a verdict vouched for, or takes the cause
the diagnosis named from its recommended region, so within a leaf it passes more often than a draw would
and its verdict raises the leaf above what the planner's draws there get. Measured, leaving those verdicts
out costs the planner more than their bias does (``docs/experiment.md``, "Learning from the planner's draws
alone"), hence the default.

The state after a chunk depends only on the attempts before it (the counts add, and a refit sees all of
them), so a resumed run rebuilds it exactly from the stored episodes (:meth:`AdaptiveJpt.replay`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from robot.errors import ExperimentError
from robot.experiment.training import (
    UNDELIVERED_Z,
    completed,
    effect_column,
    leaf_of,
    passed_rows,
    success_shares,
)
from robot.experiment.verdicts import Verdicts
from torch_causal_pc import Symbolic
from torch_causal_pc.compiled.cells import CellTable

Build = Callable[[Any], tuple[Any, Any]]  # circuit -> (planner, diagnoser)
Refit = Callable[[Tensor], Any]  # deployment rows [M, 6] -> a circuit fitted on the training rows plus them


class AdaptiveJpt:
    """The adaptive planner (see the module docstring); it is both the loop's planner and its diagnoser.

    Args:
        circuit: the JPT fitted on ``training`` (never changed).
        training: ``[N, 6]`` the rows it was fitted on (planner frame, effect last).
        tau: the success threshold of a continuous effect.
        build: makes the planner and the diagnoser of a circuit (the diagnoser has ``verify`` and
            ``reverify(certified_diagnoser, certificate)``).
        refit: fits a new JPT with the run's settings on the training rows plus the deployment rows it is
            given (``[M, 6]``, planner frame, as tested).
        prior_weight: ``a0`` in (0, 1], the weight of a training row in the leaves' prior, or ``"auto"``
            (empirical Bayes; see the module docstring).
        learn_from: ``"all"`` (every verdict) or ``"draws"`` (only those of the planner's own draws; see the
            module docstring).

    Raises:
        ValueError: a ``prior_weight`` that is neither ``"auto"`` nor in (0, 1], or a ``learn_from`` not in
            ``LEARN_FROM``.
    """

    def __init__(self, circuit: Any, training: Tensor, tau: float, build: Build, refit: Refit,
                 prior_weight: float | str = 1.0, learn_from: str = "all"):
        check_prior_weight(prior_weight)
        if learn_from not in LEARN_FROM:
            raise ValueError(f"learn_from must be one of {LEARN_FROM}, got {learn_from!r}")
        self.training, self.tau, self.build, self._refit = training, tau, build, refit
        self.prior_weight, self.learn_from = prior_weight, learn_from
        self.deployed: list[Tensor] = []
        self.refits = 0
        self._reset(circuit, training[:0])

    def _reset(self, circuit: Any, deployed: Tensor) -> None:
        """Start from ``circuit`` (fitted on the training rows plus ``deployed [M, 6]``), certified in full."""
        self.table = circuit.table
        self.planner, self.diagnoser = self.build(self.table)
        self.certified, self.certificate = self.diagnoser, self.diagnoser.verify()
        self._check(self.certificate)
        self.effect = self.table.variables[-1]
        self.slot = self.table.slot[len(self.table.variables) - 1]
        self.prior_rows = self.table.log_weights.exp() * (len(self.training) + len(deployed))
        self.prior_share = success_shares(self.table, self.tau)
        self.prior_training_share, self.prior_excess = self._split_prior(deployed)
        self.rows = torch.zeros_like(self.prior_rows)
        self.successes = torch.zeros_like(self.prior_rows)
        self.weight = 1.0

    def _split_prior(self, deployed: Tensor) -> tuple[Tensor, Tensor]:
        """``([L], [L])`` per leaf: the share of its data rows that come from the training log (1 where there
        are no deployed rows, or the leaf holds no row), and how many more successes its training rows hold
        than its share gives them, ``t_l (p^t_l - p_l) = d_l (p_l - p^d_l)`` (see the module docstring),
        kept to what ``t_l`` rows can hold (0 where the leaf holds no deployed row)."""
        if not len(deployed):
            return torch.ones_like(self.prior_rows), torch.zeros_like(self.prior_rows)
        size = self.table.num_components
        training = torch.bincount(leaf_of(self.table, self.training), minlength=size).to(torch.float64)
        leaf = leaf_of(self.table, deployed)
        recorded = torch.bincount(leaf, minlength=size).to(torch.float64)
        passed = torch.bincount(leaf, weights=passed_rows(self.effect, deployed[:, -1], self.tau).to(torch.float64),
                                minlength=size)
        held = training + recorded
        training_share = torch.where(held > 0, training / held.clamp_min(1.0), 1.0)
        deployed_share = torch.where(recorded > 0, passed / recorded.clamp_min(1.0), self.prior_share)
        training_rows = self.prior_rows * training_share
        excess = (self.prior_rows - training_rows) * (self.prior_share - deployed_share)
        limits = -training_rows * self.prior_share, training_rows * (1 - self.prior_share)
        return training_share, torch.minimum(torch.maximum(excess, limits[0]), limits[1])

    @staticmethod
    def _check(certificate: Any) -> None:
        if not certificate.passed:
            raise ExperimentError(f"the adapted JPT fails the support-determinism certificate:\n{certificate}")

    # -- learning ----------------------------------------------------------------------------------------
    def observe(self, rows: Tensor, drawn: Tensor | None = None) -> None:
        """Learn from tested plans ``rows [B, 6]`` (planner frame, the effect as the planner's
        ``effect_column`` gives it): count them in their leaves and rebuild the planner and the diagnoser.
        ``drawn [B]`` (bool; None: all) marks the plans the planner drew itself; with ``learn_from="draws"``
        only those count."""
        if self.learn_from == "draws" and drawn is not None:
            rows = rows[drawn]
        if not len(rows):
            return
        self.deployed.append(rows.clone())
        leaf = leaf_of(self.table, rows)
        passed = passed_rows(self.effect, rows[:, -1], self.tau)
        size = self.table.num_components
        self.rows += torch.bincount(leaf, minlength=size).to(torch.float64)
        self.successes += torch.bincount(leaf, weights=passed.to(torch.float64), minlength=size)
        training = self.prior_rows * self.prior_training_share
        recorded = self.prior_rows - training
        if self.prior_weight == "auto":
            self.weight = empirical_bayes_weight(self.prior_share, training, recorded, self.rows, self.successes,
                                                 self.prior_excess)
        else:
            self.weight = float(self.prior_weight)
        seen = torch.nonzero(self.rows > 0)[:, 0]  # a new weight moves every leaf that has verdicts
        share = posterior_shares(self.prior_share, training, recorded, self.rows, self.successes, self.weight,
                                 self.prior_excess)[seen]
        updated = _with_success_shares(self.table, self.slot, self.effect, seen, share, self.tau)
        widened = updated.cells.edges.shape != self.table.cells.edges.shape
        self.table = updated
        self.planner, self.diagnoser = self.build(self.table)
        self.certificate = self.diagnoser.reverify(self.certified, self.certificate)
        self._check(self.certificate)
        if widened:  # the cells were padded, so reverify ran the full check; later updates compare with it
            self.certified = self.diagnoser

    def observe_verdicts(self, plans: Tensor, verdicts: Verdicts, drawn: Tensor | None = None) -> None:
        """Learn from tested plans ``[B, 5]`` (planner frame) and their verdicts; ``drawn [B]`` as for
        :meth:`observe`."""
        passed = verdicts.passed.numpy()
        effect = "success" if isinstance(self.effect, Symbolic) else "z"
        values = effect_column(passed, completed(passed, verdicts.stage), verdicts.z.numpy(), effect)
        self.observe(torch.cat([plans, torch.as_tensor(values, dtype=torch.float64)[:, None]], 1), drawn)

    def refit(self) -> None:
        """Refit on the training rows and every deployment attempt so far."""
        self.refits += 1
        deployed = torch.cat(self.deployed) if self.deployed else self.training[:0]
        self._reset(self._refit(deployed), deployed)

    def replay(self, chunks: list[Tensor], refit_at: list[bool], drawn: list[Tensor] | None = None) -> None:
        """Rebuild the state of a run from its stored chunks, in order: ``chunks[c]`` the rows of chunk c's
        attempts; ``refit_at[c]``: the run refitted before chunk c; ``drawn[c]`` which of chunk c's plans the
        planner drew itself (None: all)."""
        drawn = [None] * len(chunks) if drawn is None else drawn
        for rows, refit, drawn_here in zip(chunks, refit_at, drawn, strict=True):
            if refit:
                self.refit()
            self.observe(rows, drawn_here)

    # -- the loop's planner and diagnoser ---------------------------------------------------------------
    def sample(self, n: int, generator: torch.Generator) -> Tensor:
        return self.planner.sample(n, generator)

    def diagnose(self, plans: Tensor, implicated: Tensor | None = None) -> list:
        return self.diagnoser.diagnose(plans, implicated)

    def correct(self, diagnosis: Any, generator: torch.Generator) -> Tensor | None:
        return self.diagnoser.correct(diagnosis, generator)

    def verify(self) -> Any:
        return self.diagnoser.verify()


LEARN_FROM = ("all", "draws")
PRIOR_WEIGHT_GRID = torch.logspace(0.0, -3.0, 31, dtype=torch.float64)  # a0 from 1 down to 1e-3, 10 per decade
TIE = 1e-9  # relative: log-likelihoods this close are tied


def check_prior_weight(prior_weight: float | str) -> None:
    """Raise ValueError unless ``prior_weight`` is ``"auto"`` or a number in (0, 1]."""
    if prior_weight == "auto":
        return
    try:
        valid = not isinstance(prior_weight, (str, bool)) and 0.0 < float(prior_weight) <= 1.0
    except (TypeError, ValueError):
        valid = False
    if not valid:
        raise ValueError(f"prior_weight must be 'auto' or a number in (0, 1], got {prior_weight!r}")


def parse_prior_weight(text: str) -> float | str:
    """The prior weight ``text`` names: ``"auto"`` or a number in (0, 1].

    Raises:
        ValueError: anything else (the message names ``text``).
    """
    try:
        value: float | str = text if text == "auto" else float(text)
        check_prior_weight(value)
    except ValueError:
        raise ValueError(f"must be auto or a number in (0, 1], got {text!r}") from None
    return value


def posterior_shares(share: Tensor, training: Tensor, recorded: Tensor, rows: Tensor, successes: Tensor,
                     a0: float, excess: Tensor | None = None) -> Tensor:
    """``[L]`` each leaf's P(success) after its verdicts under prior weight ``a0``: ``(a0 t p^t + d p^d + k) /
    (a0 t + d + m)`` (see the module docstring; with ``a0 = 1``, ``(s + k) / (n + m)``).

    Args:
        share, training, recorded, rows, successes: ``[L]`` per leaf, as for :func:`empirical_bayes_weight`.
        a0: the weight of a training row.
        excess: ``[L]`` how many more successes the training rows hold than ``share`` gives them (None: 0,
            as before any recorded row).
    """
    prior_successes, prior = power_prior(share, training, recorded, a0, excess)
    return (prior_successes + successes) / (prior + rows)


def power_prior(share: Tensor, training: Tensor, recorded: Tensor, a0: float | Tensor,
                excess: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """``(successes, rows)`` of each leaf's prior under prior weight ``a0``: ``a0 t + d`` rows of which
    ``a0 t p^t + d p^d = share (a0 t + d) - (1 - a0) excess`` successes (see the module docstring; with ``a0
    = 1``, ``s`` of ``n``). Arguments as for :func:`posterior_shares`; ``a0`` may be ``[G, 1]``, a grid of
    weights, which gives ``[G, L]``."""
    rows = a0 * training + recorded
    return share * rows - (1.0 - a0) * (0.0 if excess is None else excess), rows


def empirical_bayes_weight(share: Tensor, training: Tensor, recorded: Tensor, rows: Tensor,
                           successes: Tensor, excess: Tensor | None = None) -> float:
    """The power prior's ``a0`` in ``PRIOR_WEIGHT_GRID`` under which the verdicts are most likely.

    Leaf ``l`` has the prior Beta(``alpha_l``, ``n_l - alpha_l``) with ``n_l = a0 training_l + recorded_l``
    rows and ``alpha_l = share_l n_l - (1 - a0) excess_l`` successes (the successes of ``a0`` times its
    training rows and of its recorded rows; see the module docstring), and ``successes_l`` of its
    ``rows_l`` verdicts passed; their likelihood is ``B(alpha_l + successes_l, n_l - alpha_l + rows_l -
    successes_l) / B(alpha_l, n_l - alpha_l)``. Leaves whose prior puts all its mass on one side (``share``
    0 or 1) or holds no row, and leaves without verdicts, do not depend on ``a0`` and are left out. Ties
    (no leaf with two verdicts and no recorded rows, say) go to the largest ``a0``.

    Args:
        share, training, recorded, rows, successes: ``[L]`` per leaf: the prior's P(success), its rows
            from the training log and from recorded deployment attempts, the verdicts since then and how
            many passed.
        excess: ``[L]`` how many more successes the training rows hold than ``share`` gives them (None: 0,
            as before any recorded row).
    """
    informative = (rows > 0) & (share > 0) & (share < 1) & (training + recorded > 0)
    if not bool(informative.any()):
        return float(PRIOR_WEIGHT_GRID[0])
    p, t, d = share[informative], training[informative], recorded[informative]
    m, k = rows[informative], successes[informative]
    e = None if excess is None else excess[informative]
    a0 = PRIOR_WEIGHT_GRID[:, None]
    alpha, n = power_prior(p, t, d, a0, e)  # [G, L']
    beta = (1.0 - p) * n + (1.0 - a0) * (0.0 if e is None else e)
    log_likelihood = (_log_beta(alpha + k, beta + m - k) - _log_beta(alpha, beta)).sum(1)  # [G]
    best = log_likelihood.max()
    ties = log_likelihood >= best - TIE * max(1.0, abs(float(best)))  # rounding of lgamma is not a preference
    return float(PRIOR_WEIGHT_GRID[int(torch.nonzero(ties)[0, 0])])


def _log_beta(a: Tensor, b: Tensor) -> Tensor:
    return torch.lgamma(a) + torch.lgamma(b) - torch.lgamma(a + b)


def _with_success_shares(table: Any, slot: int, effect: Any, components: Tensor, share: Tensor, tau: float):
    """A copy of leaf table ``table`` whose effect factors (``slot``) of ``components [K]`` give P(success) =
    ``share [K]``, each side of the success event keeping its shape (the cells of a continuous effect have an
    edge at ``tau``). A continuous factor without the side its share now asks for (its rows all passed, or
    all failed) gets it as one uniform cell over the effect's range on that side (:func:`_with_new_sides`)."""
    if isinstance(effect, Symbolic):
        probs = table.probs.clone()
        probs[slot, components, 0], probs[slot, components, 1] = 1.0 - share, share
        return dataclasses.replace(table, probs=probs)
    edges, cdf = table.cells.edges, table.cells.cdf.clone()
    rows_edges, rows_cdf = edges[slot, components], cdf[slot, components]  # [K, W]
    failure = table.cells.cdf_at(torch.full_like(components, slot), components,
                                 torch.full((len(components),), tau, dtype=edges.dtype))
    success = 1.0 - failure  # the old P(z < tau) (the cdf at tau) and P(z >= tau)
    below = rows_cdf * ((1.0 - share) / failure.clamp_min(1e-300)).unsqueeze(1)  # cdf at the edges <= tau
    scale = (share / success.clamp_min(1e-300)).unsqueeze(1)
    above = (1.0 - share).unsqueeze(1) + (rows_cdf - failure.unsqueeze(1)) * scale
    new = torch.where(rows_edges > tau, above, below)
    one_sided = (success <= 0) | (success >= 1)  # a component without one side: nothing to rescale
    cdf[slot, components] = torch.where(one_sided.unsqueeze(1), rows_cdf, new)
    table = dataclasses.replace(table, cells=CellTable(edges, cdf))
    grows = ((failure <= 0) & (share < 1)) | ((success <= 0) & (share > 0))  # a side it does not have
    if not bool(grows.any()):
        return table
    return _with_new_sides(table, slot, effect, components[grows], share[grows], failure[grows], tau)


def _with_new_sides(table: Any, slot: int, effect: Any, components: Tensor, share: Tensor, failure: Tensor,
                    tau: float):
    """A copy of ``table`` whose one-sided effect factors (``slot``) of ``components [K]`` (their P(z < tau)
    ``failure [K]``, 0 or 1) give P(success) = ``share [K]`` with the side they lack: a failure side (where
    ``failure`` is 0) as one uniform cell on [min(``UNDELIVERED_Z``, the effect's lowest edge), tau), a
    success side on [tau, the effect's highest edge), over every component. The side they have keeps its
    shape. Only P(z >= tau) enters the planner and the diagnosis; the new side's shape matters only to
    queries on z itself. Where a factor needs more cells than the table's width, every factor is padded (a
    repeated last edge: no mass), which changes nothing else.

    Raises:
        ExperimentError: the effect's range has no room on the side a factor needs (every edge on one
            side of tau).
    """
    edges, cdf = table.cells.edges, table.cells.cdf
    lacks_failure = failure <= 0
    low = min(UNDELIVERED_Z, float(edges[slot].min()))
    high = float(edges[slot].max())
    for lacking, empty, side in ((lacks_failure, low >= tau, f"below tau = {tau:g}"),
                                 (~lacks_failure, high <= tau, f"at or above tau = {tau:g}")):
        if empty and bool(lacking.any()):
            raise ExperimentError(f"the effect {effect.name!r} has no range {side} for a leaf "
                                  f"that now needs one (leaves {components[lacking].tolist()})")
    rows_edges = edges[slot, components]  # [K, W]
    low_, tau_, high_ = (torch.tensor(value, dtype=edges.dtype) for value in (low, tau, high))
    cell = torch.stack([torch.where(lacks_failure, low_, tau_), torch.where(lacks_failure, tau_, high_)], 1)
    points = torch.sort(torch.cat([rows_edges, cell], 1), dim=1).values  # [K, W + 2]
    old = table.cells.cdf_at(torch.full_like(points, slot, dtype=torch.long).flatten(),
                             components.repeat_interleave(points.shape[1]), points.flatten()).reshape(points.shape)
    failure = failure.unsqueeze(1)
    uniform = ((points - cell[:, :1]) / (cell[:, 1:] - cell[:, :1])).clamp(0.0, 1.0)
    kept_failure = torch.minimum(old, failure) / failure.clamp_min(1e-300)  # the side a factor has, as a cdf
    kept_success = (old - failure).clamp_min(0.0) / (1.0 - failure).clamp_min(1e-300)
    side = lacks_failure.unsqueeze(1)
    new = ((1.0 - share).unsqueeze(1) * torch.where(side, uniform, kept_failure)
           + share.unsqueeze(1) * torch.where(side, kept_success, uniform))
    new_edges, new_cdf = _without_empty_cells(points, new.clamp(0.0, 1.0))
    width = max(edges.shape[-1], new_edges.shape[-1])
    edges, cdf = _padded(edges, width), _padded(cdf, width)
    edges[slot, components], cdf[slot, components] = _padded(new_edges, width), _padded(new_cdf, width)
    return dataclasses.replace(table, cells=CellTable(edges, cdf))


def _without_empty_cells(edges: Tensor, cdf: Tensor) -> tuple[Tensor, Tensor]:
    """Rows ``[K, P]`` of sorted edges and their cdf without the points that repeat the one before (a cell of
    no width and no mass), kept in order at the front and padded with each row's last point, as narrow as the
    widest row allows."""
    repeat = torch.zeros_like(edges, dtype=torch.bool)
    repeat[:, 1:] = (edges[:, 1:] == edges[:, :-1]) & (cdf[:, 1:] == cdf[:, :-1])
    order = torch.sort(repeat.to(torch.int8), dim=1, stable=True).indices  # the kept points first, in order
    kept = (~repeat).sum(1)
    take = torch.minimum(torch.arange(int(kept.max()))[None], (kept - 1)[:, None])
    index = order.gather(1, take)
    return edges.gather(1, index), cdf.gather(1, index)


def _padded(values: Tensor, width: int) -> Tensor:
    """``values [..., W]`` widened to ``width`` by repeating the last column (a copy)."""
    extra = width - values.shape[-1]
    return torch.cat([values, values[..., -1:].expand(*values.shape[:-1], extra)], -1) if extra else values.clone()

