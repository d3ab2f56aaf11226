"""A planner that learns from the deployment's verdicts (the ``adaptive-*`` methods).

It starts from the JPT fitted in the training world. Every verdict of its own attempts updates the success
statistics of the JPT leaf that holds the tested plan, Beta-style: with ``n_l`` training rows of which
``s_l`` successes (the leaf's fitted P(success | leaf) times its rows, pseudo-rows included) as the prior,
and ``m_l`` deployment attempts of which ``k_l`` passed, the leaf's success probability becomes
``(s_l + k_l) / (n_l + m_l)``; its effect distribution is rescaled to it (the two sides of the success
event keep their shapes). The planning distribution p(C | success) and, for the causal variant, the
diagnosis are rebuilt on the updated circuit after every batch of verdicts (one tester call of the loop),
and the support-determinism certificate is re-verified (a failed one stops the run). Every ``refit_every``
iterations (at chunk boundaries) the JPT is refitted with the same settings on the training rows plus the
deployment attempts so far, mapped back into the training world's frame.

The state after a chunk depends only on the attempts before it (the counts add, and a refit sees all of
them), so a resumed run rebuilds it exactly from the stored episodes (:meth:`AdaptiveJpt.replay`).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from robot.errors import ExperimentError
from robot.experiment.planner import completed, effect_column, success_event
from robot.experiment.verdicts import Verdicts
from torch_causal_pc import Symbolic, jpt_leaves

Build = Callable[[Any], tuple[Any, Any]]  # circuit -> (planner, diagnoser)
Refit = Callable[[Tensor, int], Any]  # (training rows [N, 6], refit number) -> circuit


class AdaptiveJpt:
    """The adaptive planner (see the module docstring); it is both the loop's planner and its diagnoser.

    Args:
        circuit: the JPT fitted on ``training`` (it is copied, never changed).
        training: ``[N, 6]`` the rows it was fitted on (planner frame, effect last).
        tau: the success threshold of a continuous effect.
        build: makes the planner and the diagnoser of a circuit.
        refit: fits a new JPT on rows, with the run's settings.
    """

    def __init__(self, circuit: Any, training: Tensor, tau: float, build: Build, refit: Refit):
        self.training, self.tau, self.build, self._refit = training, tau, build, refit
        self.deployed: list[Tensor] = []
        self.refits = 0
        self._reset(copy.deepcopy(circuit), len(training))

    def _reset(self, circuit: Any, rows: int) -> None:
        self.circuit = circuit
        leaves = jpt_leaves(circuit)
        effect = circuit.variables[-1].name
        self.effect_leaves = [next(u for u in leaf.unit.children_units if u.variable.name == effect) for leaf in leaves]
        self.prior_rows = torch.tensor([leaf.weight for leaf in leaves], dtype=torch.float64) * rows
        share = torch.tensor([self._success_share(u) for u in self.effect_leaves], dtype=torch.float64)
        self.prior_successes = share * self.prior_rows
        self.rows = torch.zeros_like(self.prior_rows)
        self.successes = torch.zeros_like(self.prior_rows)
        self._rebuild()

    def _success_share(self, leaf: Any) -> float:
        if isinstance(leaf.variable, Symbolic):
            return float(leaf.probs[1])
        return float(leaf.probs[leaf.edges[:-1] >= self.tau].sum())

    def _rebuild(self) -> None:
        self.planner, self.diagnoser = self.build(self.circuit)
        certificate = self.diagnoser.verify()
        if not certificate.passed:
            raise ExperimentError(f"the adapted JPT fails the support-determinism certificate:\n{certificate}")

    # -- learning ----------------------------------------------------------------------------------------
    def observe(self, rows: Tensor) -> None:
        """Learn from tested plans ``rows [B, 6]`` (planner frame, the effect as :func:`effect_column` gives
        it): count them in their leaves and rebuild the planner and the diagnoser."""
        if not len(rows):
            return
        self.deployed.append(rows.clone())
        leaf = self.circuit.table.routing.lookup(rows)
        passed = self._passed(rows[:, -1])
        size = len(self.effect_leaves)
        self.rows += torch.bincount(leaf, minlength=size).to(torch.float64)
        self.successes += torch.bincount(leaf, weights=passed.to(torch.float64), minlength=size)
        for l in torch.unique(leaf).tolist():
            share = float((self.prior_successes[l] + self.successes[l]) / (self.prior_rows[l] + self.rows[l]))
            _set_success_share(self.effect_leaves[l], share, self.tau)
        self._rebuild()

    def observe_verdicts(self, plans: Tensor, verdicts: Verdicts) -> None:
        """Learn from tested plans ``[B, 5]`` (planner frame) and their verdicts (see :meth:`observe`)."""
        passed = verdicts.passed.numpy()
        effect = "success" if isinstance(self.circuit.variables[-1], Symbolic) else "z"
        values = effect_column(passed, completed(passed, verdicts.stage), verdicts.z.numpy(), effect)
        self.observe(torch.cat([plans, torch.as_tensor(values, dtype=torch.float64)[:, None]], 1))

    def refit(self) -> None:
        """Refit on the training rows and every deployment attempt so far."""
        self.refits += 1
        data = torch.cat([self.training, *self.deployed]) if self.deployed else self.training
        self._reset(self._refit(data, self.refits), len(data))

    def replay(self, chunks: list[Tensor], refit_at: list[bool]) -> None:
        """Rebuild the state of a run from its stored chunks, in order: ``chunks[c]`` the rows of chunk c's
        attempts; ``refit_at[c]``: the run refitted before chunk c."""
        for rows, refit in zip(chunks, refit_at, strict=True):
            if refit:
                self.refit()
            self.observe(rows)

    def _passed(self, effect: Tensor) -> Tensor:
        if isinstance(self.circuit.variables[-1], Symbolic):
            return effect == 1
        return effect >= self.tau

    # -- the loop's planner and diagnoser ---------------------------------------------------------------
    def sample(self, n: int, generator: torch.Generator) -> Tensor:
        return self.planner.sample(n, generator)

    def diagnose(self, plans: Tensor) -> list:
        return self.diagnoser.diagnose(plans)

    def correct(self, diagnosis: Any, generator: torch.Generator) -> Tensor:
        return self.diagnoser.correct(diagnosis, generator)

    def verify(self) -> Any:
        return self.diagnoser.verify()

    @property
    def success_event(self) -> dict:
        return success_event(self.circuit, self.tau)


def _set_success_share(leaf: Any, share: float, tau: float) -> None:
    """Rescales ``leaf``'s effect distribution so that P(success) = ``share``, each side keeping its shape."""
    if isinstance(leaf.variable, Symbolic):
        leaf.probs.copy_(torch.tensor([1.0 - share, share], dtype=leaf.probs.dtype))
        return
    upper = leaf.edges[:-1] >= tau
    above, below = float(leaf.probs[upper].sum()), float(leaf.probs[~upper].sum())
    if above <= 0 or below <= 0:  # the leaf has one side only: nothing to rescale
        return
    scale = torch.where(upper, share / above, (1.0 - share) / below).to(leaf.probs.dtype)
    leaf.probs.mul_(scale)
