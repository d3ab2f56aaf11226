"""A planner that learns from the deployment's verdicts (the ``adaptive-*`` methods).

It starts from the JPT fitted in the training world. Every verdict of its own attempts updates the success
statistics of the JPT leaf that holds the tested plan, Beta-style: with ``n_l`` training rows of which
``s_l`` successes (the leaf's fitted P(success | leaf) times its rows, pseudo-rows included) as the prior,
and ``m_l`` deployment attempts of which ``k_l`` passed, the leaf's success probability becomes
``(s_l + k_l) / (n_l + m_l)``; its effect factor is rescaled to it (the two sides of the success event keep
their shapes). The update works on the compiled table (the leaf is the table's component, its effect factor
a row of the table's cells or symbolic probabilities), so no recompilation is needed. The planning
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
from robot.experiment.training import completed, effect_column, leaf_of, passed_rows, success_shares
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
    """

    def __init__(self, circuit: Any, training: Tensor, tau: float, build: Build, refit: Refit):
        self.training, self.tau, self.build, self._refit = training, tau, build, refit
        self.deployed: list[Tensor] = []
        self.refits = 0
        self._reset(circuit, len(training))

    def _reset(self, circuit: Any, rows: int) -> None:
        """Start from ``circuit`` (fitted on ``rows`` rows), certified in full."""
        self.table = circuit.table
        self.planner, self.diagnoser = self.build(self.table)
        self.certified, self.certificate = self.diagnoser, self.diagnoser.verify()
        self._check(self.certificate)
        self.effect = self.table.variables[-1]
        self.slot = self.table.slot[len(self.table.variables) - 1]
        self.prior_rows = self.table.log_weights.exp() * rows
        self.prior_successes = success_shares(self.table, self.tau) * self.prior_rows
        self.rows = torch.zeros_like(self.prior_rows)
        self.successes = torch.zeros_like(self.prior_rows)

    @staticmethod
    def _check(certificate: Any) -> None:
        if not certificate.passed:
            raise ExperimentError(f"the adapted JPT fails the support-determinism certificate:\n{certificate}")

    # -- learning ----------------------------------------------------------------------------------------
    def observe(self, rows: Tensor) -> None:
        """Learn from tested plans ``rows [B, 6]`` (planner frame, the effect as the planner's
        ``effect_column`` gives it): count them in their leaves and rebuild the planner and the diagnoser."""
        if not len(rows):
            return
        self.deployed.append(rows.clone())
        leaf = leaf_of(self.table, rows)
        passed = passed_rows(self.effect, rows[:, -1], self.tau)
        size = self.table.num_components
        self.rows += torch.bincount(leaf, minlength=size).to(torch.float64)
        self.successes += torch.bincount(leaf, weights=passed.to(torch.float64), minlength=size)
        touched = torch.unique(leaf)
        successes, rows_seen = self.prior_successes + self.successes, self.prior_rows + self.rows
        share = successes[touched] / rows_seen[touched]
        self.table = _with_success_shares(self.table, self.slot, self.effect, touched, share, self.tau)
        self.planner, self.diagnoser = self.build(self.table)
        self.certificate = self.diagnoser.reverify(self.certified, self.certificate)
        self._check(self.certificate)

    def observe_verdicts(self, plans: Tensor, verdicts: Verdicts) -> None:
        """Learn from tested plans ``[B, 5]`` (planner frame) and their verdicts (see :meth:`observe`)."""
        passed = verdicts.passed.numpy()
        effect = "success" if isinstance(self.effect, Symbolic) else "z"
        values = effect_column(passed, completed(passed, verdicts.stage), verdicts.z.numpy(), effect)
        self.observe(torch.cat([plans, torch.as_tensor(values, dtype=torch.float64)[:, None]], 1))

    def refit(self) -> None:
        """Refit on the training rows and every deployment attempt so far."""
        self.refits += 1
        deployed = torch.cat(self.deployed) if self.deployed else self.training[:0]
        self._reset(self._refit(deployed), len(self.training) + len(deployed))

    def replay(self, chunks: list[Tensor], refit_at: list[bool]) -> None:
        """Rebuild the state of a run from its stored chunks, in order: ``chunks[c]`` the rows of chunk c's
        attempts; ``refit_at[c]``: the run refitted before chunk c."""
        for rows, refit in zip(chunks, refit_at, strict=True):
            if refit:
                self.refit()
            self.observe(rows)

    # -- the loop's planner and diagnoser ---------------------------------------------------------------
    def sample(self, n: int, generator: torch.Generator) -> Tensor:
        return self.planner.sample(n, generator)

    def diagnose(self, plans: Tensor, implicated: Tensor | None = None) -> list:
        return self.diagnoser.diagnose(plans, implicated)

    def correct(self, diagnosis: Any, generator: torch.Generator) -> Tensor | None:
        return self.diagnoser.correct(diagnosis, generator)

    def verify(self) -> Any:
        return self.diagnoser.verify()


def _with_success_shares(table: Any, slot: int, effect: Any, components: Tensor, share: Tensor, tau: float):
    """A copy of leaf table ``table`` whose effect factors (``slot``) of ``components [K]`` give P(success) =
    ``share [K]``, each side of the success event keeping its shape (the cells of a continuous effect have an
    edge at ``tau``)."""
    if isinstance(effect, Symbolic):
        probs = table.probs.clone()
        probs[slot, components, 0], probs[slot, components, 1] = 1.0 - share, share
        return dataclasses.replace(table, probs=probs)
    edges, cdf = table.cells.edges, table.cells.cdf.clone()
    rows_edges, rows_cdf = edges[slot, components], cdf[slot, components]  # [K, W]
    failure = _interpolated(rows_edges, rows_cdf, tau)  # [K] the old P(z < tau), the cdf at tau
    success = 1.0 - failure
    below = rows_cdf * ((1.0 - share) / failure.clamp_min(1e-300)).unsqueeze(1)  # cdf at the edges <= tau
    scale = (share / success.clamp_min(1e-300)).unsqueeze(1)
    above = (1.0 - share).unsqueeze(1) + (rows_cdf - failure.unsqueeze(1)) * scale
    new = torch.where(rows_edges > tau, above, below)
    one_sided = (success <= 0) | (success >= 1)  # a component without one side: nothing to rescale
    cdf[slot, components] = torch.where(one_sided.unsqueeze(1), rows_cdf, new)
    return dataclasses.replace(table, cells=CellTable(edges, cdf))


def _interpolated(edges: Tensor, cdf: Tensor, t: float) -> Tensor:
    """``[K]`` the piecewise-linear cdfs ``(edges, cdf) [K, W]`` at ``t`` (``t`` is an edge of every row it
    lies inside)."""
    k = (edges <= t).sum(1).clamp(1, edges.shape[1] - 1)
    e0, e1 = edges.gather(1, (k - 1)[:, None])[:, 0], edges.gather(1, k[:, None])[:, 0]
    c0, c1 = cdf.gather(1, (k - 1)[:, None])[:, 0], cdf.gather(1, k[:, None])[:, 0]
    width = e1 - e0
    frac = torch.where(width > 0, ((t - e0) / torch.where(width > 0, width, 1.0)).clamp(0, 1), 1.0)
    return c0 + frac * (c1 - c0)
