"""CausalCircuit: a core circuit with declared causes and effect, and its exact causal queries."""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Hashable, Mapping, Sequence
from typing import Any

import torch
from torch import Tensor

from ..circuit import Circuit
from ..core.variables import Variable, resolve
from ..errors import CausalQueryError, IntractableQueryError
from ..table import LeafTable
from ..units import SumUnit, Unit
from .atoms import Atoms, atoms_of, leaf_cells
from .backdoor import BackdoorAdjustment
from .diagnosis import diagnose, plan_success
from .diagnosis_result import FailureDiagnosisResult
from .expectation import check_replacements, expected_success, group_success, support_runs
from .inputs import as_plans, as_suspects, as_values, effect_masses
from .interventional import interventional_circuit
from .ranking import ate_norm
from .support import factor_groups, joint_overlap, require_group_determinism
from .verification import SupportDeterminismVerificationResult, fingerprint, verify_table, verify_units
from .vtree import MdVtree


class CausalCircuit:
    """Causal queries on ``circuit`` (any core circuit: units or a leaf table).

    Args:
        circuit: the joint distribution over causes, effect and possibly other variables.
        causes: the cause variables (or names); continuous or symbolic.
        effect: the effect variable (or name).
        effect_event: the default effect event of :meth:`rank_causes`, :meth:`diagnose` and the default
            md-vtree, e.g. ``{effect: (tau, math.inf)}``.

    The default adjustment set of cause X is the other causes: valid (backdoor criterion) when no cause is
    a descendant of another and the causes together block every backdoor path, as for plan parameters
    drawn jointly by a planner. Pass ``adjustment`` explicitly otherwise (e.g. ``[]`` for a randomised X).

    Raises:
        CausalQueryError: no cause, a cause listed twice, the effect among the causes, or ``circuit`` not a
            circuit.
        VariableError: an unknown cause or effect name.
    """

    def __init__(
        self,
        circuit: Circuit,
        causes: Sequence[Variable | str],
        effect: Variable | str,
        effect_event: Any = None,
    ) -> None:
        if not isinstance(circuit, Circuit):
            raise CausalQueryError(f"CausalCircuit wraps a circuit, got {type(circuit).__name__}")
        causes = list(causes) if not isinstance(causes, (str, Variable)) else [causes]
        if not causes:
            raise CausalQueryError("a CausalCircuit needs at least one cause")
        self.circuit = circuit
        self.variables: tuple[Variable, ...] = tuple(circuit.variables)
        variables = self.variables
        self._cause_columns = tuple(resolve(variables, causes))
        if len(set(self._cause_columns)) != len(self._cause_columns):
            raise CausalQueryError(
                f"a cause is listed twice: {[variables[d].name for d in self._cause_columns]}"
            )
        (self._effect_column,) = resolve(variables, [effect])
        if self._effect_column in self._cause_columns:
            raise CausalQueryError(f"the effect {variables[self._effect_column].name!r} is among the causes")
        self.causes: tuple[Variable, ...] = tuple(variables[d] for d in self._cause_columns)
        self.effect: Variable = variables[self._effect_column]
        self._table: LeafTable | None = None
        self.effect_event = effect_event
        if effect_event is not None:
            self.effect_masses(effect_event)
        self._vtree: MdVtree | None = None

    # -- compiled state (rebuilt if the circuit's parameters change) -----------------------------------
    @property
    def table(self) -> LeafTable:
        """The compiled leaf table the queries use (re-read from the circuit at every public query)."""
        return self._table if self._table is not None else self._refresh()

    def _refresh(self) -> LeafTable:
        table = self.circuit.table
        if table is not self._table:
            self._table, self._atoms, self._backdoors, self._cache = table, {}, {}, {}
        return table

    def column(self, variable: Variable | str) -> int:
        """The column of ``variable`` (a Variable or its name) in ``variables``; VariableError if unknown."""
        return resolve(self.variables, [variable])[0]

    def atoms(self, column: int) -> Atoms:
        """The :class:`~torch_causal_pc.causal.atoms.Atoms` of column ``column``: the coarsest cells on which
        every component's factor is constant (computed once per compiled table)."""
        table = self.table
        if column not in self._atoms:
            self._atoms[column] = atoms_of(table, column)
        return self._atoms[column]

    @property
    def cause_groups(self) -> Tensor | None:
        """``[L]`` groups of components with identical cause factors if the circuit is marginal-deterministic
        on the causes (groups pairwise disjoint jointly on them), else None."""
        table = self.table
        if "groups" not in self._cache:
            groups = factor_groups(table, self._cause_columns)
            try:
                require_group_determinism(table, [self.atoms(d) for d in self._cause_columns], groups)
            except IntractableQueryError as error:
                groups, self._cache["groups_error"] = None, str(error)
            self._cache["groups"] = groups
        return self._cache["groups"]

    def cached(self, key: Hashable, compute: Callable[[], Any]) -> Any:
        """``compute()``, memoised for the current compiled table."""
        self.table  # noqa: B018 - make sure the caches belong to the table
        if key not in self._cache:
            self._cache[key] = compute()
        return self._cache[key]

    def leaf_cells(self, column: int) -> tuple[Tensor, Tensor]:
        """``([L, K], [L, K, 2])`` density and bounds [low, high) of every component's cells on ``column``
        (truncation applied; density 0 for empty cells); a symbolic column's cells are its values."""
        return self.cached(("cells", column), lambda: leaf_cells(self.table, column))

    def effect_masses(self, effect_event: Any = None) -> Tensor:
        """``[L]`` P(effect event) under each component of the circuit."""
        event = self.effect_event if effect_event is None else effect_event
        if event is None:
            raise CausalQueryError("give an effect event, e.g. {effect: (tau, math.inf)}")
        key = _exact_key(event)
        if key is None:
            return effect_masses(self.table, self._effect_column, event)
        return self.cached(("effect", key), lambda: effect_masses(self.table, self._effect_column, event))

    def adjustment_columns(
        self, cause: Variable | str, adjustment: Sequence[Variable | str] | None
    ) -> tuple[int, ...]:
        """The validated adjustment set of ``cause`` (default: the other causes) as columns."""
        x = self._cause(cause)
        if adjustment is None:
            return tuple(d for d in self._cause_columns if d != x)
        if isinstance(adjustment, (str, Variable)):
            adjustment = [adjustment]
        columns = tuple(resolve(self.variables, adjustment))
        names = self.variables
        if x in columns:
            raise CausalQueryError(f"the adjustment set contains the cause {names[x].name!r} itself")
        if self._effect_column in columns:
            raise CausalQueryError(f"the adjustment set contains the effect {self.effect.name!r}")
        if len(set(columns)) != len(columns):
            raise CausalQueryError(
                f"the adjustment set lists a variable twice: {[names[d].name for d in columns]}"
            )
        return columns

    def backdoor(
        self,
        cause: Variable | str,
        adjustment: Sequence[Variable | str] | None = None,
        given: Sequence[int] = (),
    ) -> BackdoorAdjustment:
        """The (cached) backdoor adjustment of ``cause`` with evidence on the ``given`` adjustment columns."""
        x, z = self._cause(cause), self.adjustment_columns(cause, adjustment)
        key = (x, z, tuple(sorted(given)))
        if key not in self._backdoors:
            latent = [d for d in z if d not in set(given)]
            groups = None
            if latent and {x, *z} == set(self._cause_columns):
                groups = self.cause_groups
                if groups is None:
                    raise IntractableQueryError(self._cache["groups_error"])
            self._backdoors[key] = BackdoorAdjustment(
                self.table, self.atoms(x), [self.atoms(d) for d in z], latent, groups
            )
        return self._backdoors[key]

    def _cause(self, cause: Variable | str) -> int:
        (x,) = resolve(self.variables, [cause])
        if x not in self._cause_columns:
            raise CausalQueryError(
                f"{self.variables[x].name!r} is not a cause; the causes are {[c.name for c in self.causes]}"
            )
        return x

    # -- queries ---------------------------------------------------------------------------------------
    def interventional_probability(
        self,
        effect_event: Any,
        do: Mapping[Variable | str, Any],
        adjustment: Sequence[Variable | str] | None = None,
        given: Mapping[Variable | str, Any] | None = None,
    ) -> Tensor:
        """``[N]`` P(effect_event | do(cause = v)[, given]) for N values v at once (exact).

        Args:
            do: ``{cause: value or values}`` (one cause; symbolic values as names or codes).
            adjustment: the adjustment set Z (default: the other causes).
            given: observed values ``{z: value or [N] values}`` of variables of Z (the c-specific effect
                P(E | do(x), z)); the rest of Z is adjusted for.

        Returns:
            ``[N]`` probabilities; NaN where the value lies outside the cause's support.

        Raises:
            CausalQueryError: ``do`` names no cause or several, or the adjustment set holds the cause or the
                effect.
            IntractableQueryError: the circuit is not marginal-deterministic on the groups the adjustment
                needs (names the overlapping components).
            VariableError: an unknown variable or symbolic value.
        """
        self._refresh()
        if not isinstance(do, Mapping) or len(do) != 1:
            raise CausalQueryError("do= takes exactly one cause: {cause: value or values}")
        ((cause, values),) = do.items()
        x = self._cause(cause)
        values = as_values(self.variables[x], values, what="do value")
        z = self.adjustment_columns(cause, adjustment)
        given_values = self._given(given or {}, z, values.numel())
        backdoor = self.backdoor(cause, adjustment, tuple(given_values))
        return backdoor.probability(self.effect_masses(effect_event), values, given_values)

    def _given(self, given: Mapping[Variable | str, Any], z: tuple[int, ...], n: int) -> dict[int, Tensor]:
        out = {}
        for key, value in given.items():
            (d,) = resolve(self.variables, [key])
            if d not in z:
                raise CausalQueryError(
                    f"given {self.variables[d].name!r} is not in the adjustment set "
                    f"{[self.variables[c].name for c in z]}"
                )
            tensor = as_values(self.variables[d], value, what="given value")
            if tensor.numel() not in (1, n):
                raise CausalQueryError(
                    f"given {self.variables[d].name!r} has {tensor.numel()} values for {n} do values"
                )
            out[d] = tensor
        return out

    def interventional(
        self, cause: Variable | str, adjustment: Sequence[Variable | str] | None = None
    ) -> SumUnit:
        """The circuit over (cause, effect) of p(cause) p(effect | do(cause)): a SumUnit over the cause's
        cells R_k, each a ProductUnit of p(cause | R_k) and p(effect | do(cause in R_k))."""
        self._refresh()
        return interventional_circuit(self.table, self.backdoor(cause, adjustment), self._effect_column)

    def positivity(
        self, cause: Variable | str, values: Any, adjustment: Sequence[Variable | str] | None = None
    ) -> Tensor:
        """``[N]`` the probability of the adjustment values at which P(effect | do(cause = v), z) is defined;
        1 means positivity holds at v and the answer is exact (see docs/causal.md)."""
        self._refresh()
        x = self._cause(cause)
        values = as_values(self.variables[x], values, what="value")
        return self.backdoor(cause, adjustment).coverage(values)

    def rank_causes(self, effect_event: Any = None) -> list[tuple[Variable, float]]:
        """``[(cause, ATE_norm)]``, highest first (see :mod:`torch_causal_pc.causal.ranking`)."""
        self._refresh()
        h = self.effect_masses(effect_event)
        weights = self.table.log_weights.exp()
        scores = []
        for cause in self.causes:
            profile, _ = self.backdoor(cause).atom_profile(h)
            scores.append((cause, ate_norm(profile, weights @ self.atoms(self.column(cause)).mass)))
        order = sorted(range(len(scores)), key=lambda i: -scores[i][1])
        return [scores[i] for i in order]

    @property
    def mdvtree(self) -> MdVtree:
        """The md-vtree over the causes: by default ordered by :meth:`rank_causes` on ``effect_event``
        (the declared cause order when there is no effect event, or when the circuit is not deterministic
        enough to rank). Assign an :meth:`MdVtree.from_order` to change it."""
        if self._vtree is None:
            order = self.causes
            if self.effect_event is not None:
                with contextlib.suppress(IntractableQueryError):
                    order = [c for c, _ in self.rank_causes()]
            self._vtree = MdVtree.from_order(order)
        return self._vtree

    @mdvtree.setter
    def mdvtree(self, vtree: MdVtree) -> None:
        if set(vtree.variables) != {c.name for c in self.causes}:
            raise CausalQueryError(
                f"the md-vtree covers {list(vtree.variables)}, the causes are {[c.name for c in self.causes]}"
            )
        self._vtree = vtree

    def verify(self) -> SupportDeterminismVerificationResult:
        """Checks marginal determinism on the causes (see :mod:`.verification`); never raises on failure.

        Returns:
            The certificate (``passed``, the violations found, the circuit's fingerprint); ``to_json()``.

        Raises:
            IntractableQueryError: the circuit's expansion is too large to check.
        """
        self._refresh()
        if isinstance(self.circuit, Unit):
            return verify_units(self.circuit, self.causes, self.effect, lambda: self.mdvtree, self.table)
        overlap = joint_overlap([self.atoms(d) for d in self._cause_columns]).numpy()
        return verify_table(self.table, self.causes, self.effect, overlap)

    def reverify(
        self, certified: CausalCircuit, certificate: SupportDeterminismVerificationResult
    ) -> SupportDeterminismVerificationResult:
        """The certificate of this circuit from that of ``certified``, where only non-cause factors changed
        (e.g. an effect distribution learned anew): if both compiled tables have the same components, the
        same live components and bit-identical factors on every cause, their joint supports on the causes
        are the same, so the check's outcome is; the certificate is re-issued with this circuit's
        fingerprint (and the causes' atoms, which depend on their factors alone, are taken over). Otherwise
        the full :meth:`verify` runs.

        Raises:
            IntractableQueryError: as :meth:`verify`, where it runs.
        """
        mine, theirs = self._refresh(), certified.table
        if certificate.causes != tuple(c.name for c in self.causes) or not _same_cause_factors(
            mine, theirs, self._cause_columns
        ):
            return self.verify()
        certified._refresh()
        self._atoms.update({d: a for d, a in certified._atoms.items() if d in self._cause_columns})
        return dataclasses.replace(certificate, circuit_fingerprint=fingerprint(mine))

    def success_probability(self, plans: Any, effect_event: Any = None) -> Tensor:
        """What the circuit predicts for whole plans: ``[B]`` P(effect_event | plan), NaN where a plan has
        zero density. ``plans`` as for :meth:`diagnose`.

        Raises:
            CausalQueryError: no effect event.
            VariableError: a plan missing a cause, or a symbolic value outside its domain (names the plan).
        """
        self._refresh()
        rows = as_plans(self.causes, plans, self._cause_columns, len(self.variables))
        return plan_success(self, rows, self.effect_masses(effect_event))

    def expected_success(self, distribution: Circuit, effect_event: Any = None,
                         replace: Mapping[Variable | str, Any] | None = None) -> float:
        """What the circuit predicts for plans drawn from ``distribution``, exactly: E_{x ~ distribution}[P(
        effect_event | x)], the mean of :meth:`success_probability` (a zero-density plan counting 0) without
        sampling (:mod:`.expectation`).

        Args:
            distribution: any circuit over this circuit's variables (compiled to its leaf table), e.g. the
                planning distribution p(C | E), a conditional of it, or another model's plans.
            effect_event: the success event (default: the one given at construction).
            replace: causes (or names) whose factor is replaced in every component of ``distribution``: by a
                point (a number; for a symbolic cause a value's name or code) or by the uniform distribution
                on an interval ``(low, high)`` (how a correction draws its primary cause).

        Raises:
            IntractableQueryError: the circuit is not marginal-deterministic on the causes (names the overlap).
            CausalQueryError: no effect event, ``distribution`` is over other variables, or ``replace`` names
                a variable that is not a cause.
            InvalidParameterError: a replacement is not a finite point or interval (names the variable).
        """
        table = self._refresh()
        other = getattr(distribution, "table", None)
        if not isinstance(other, LeafTable) or tuple(other.variables) != tuple(self.variables):
            raise CausalQueryError(
                f"expected_success needs a distribution over this circuit's variables "
                f"{[v.name for v in self.variables]}, got {type(distribution).__name__}"
                + ("" if not isinstance(other, LeafTable) else f" over {[v.name for v in other.variables]}"))
        groups = self.cause_groups
        if groups is None:
            raise IntractableQueryError(
                f"expected_success is exact only on a circuit marginal-deterministic on its causes: "
                f"{self._cache['groups_error']}"
            )
        replace = {resolve(self.variables, [v])[0]: value for v, value in (replace or {}).items()}
        check_replacements(self.variables, self._cause_columns, replace)
        runs = self.cached("support runs", lambda: support_runs([self.atoms(d) for d in self._cause_columns], groups))
        share = group_success(table, groups, self.effect_masses(effect_event))
        return expected_success(other, runs, share, replace)

    def diagnose(
        self,
        plans: Any,
        effect_event: Any = None,
        eps: Mapping[str | Variable, float] | None = None,
        rule: str = "paper",
        typicality: str = "density",
        suspects: Any = None,
    ) -> FailureDiagnosisResult:
        """Diagnosis of rejected plans: per cause, interventional success probabilities, the primary cause,
        its corrective region, and whether the plan lies outside the training support.

        Args:
            plans: one plan (a dict ``{cause: value}``) or a batch: a list of dicts, a DataFrame, a ``[B, C]``
                tensor in ``causes`` order, or ``[B, D]`` rows of all the circuit's variables (e.g. samples).
            effect_event: the success event (default: the one given at construction).
            eps: the window typicality's half-width per continuous cause (name or variable): a positive
                finite number (default: half the cause's median cell width).
            rule: ``"paper"`` (lowest pi at the observed value) or ``"gain"`` (largest repair gain) picks the
                primary cause; see :mod:`.diagnosis`.
            typicality: what rho is: ``"density"`` (P(p(X) <= p(x)), scale-free) or ``"window"`` (the
                paper's mass within eps).
            suspects: the causes the primary cause is chosen among (None: every cause): a collection of causes
                (names or variables) for every plan, or a ``[B, C]`` bool mask in ``causes`` order, at least
                one per plan (e.g. the causes a tester's verdict implicates). Every cause is still scored.

        Returns:
            A :class:`FailureDiagnosisResult` over the ``B`` plans. A plan whose causes have density zero is
            flagged ``out_of_support`` (its P(success | plan) is undefined, NaN); its primary cause is one whose
            value the circuit does not support (among the suspects, where they allow one), with a recommended
            region inside the support.

        Raises:
            VariableError: a plan missing a cause (names the plan), or a suspect that is not a cause.
            CausalQueryError: no effect event, an unknown rule / typicality,
                ``eps`` naming a variable that is not a continuous cause, or ``suspects`` that leave a plan
                without a suspect (names the plan) or a mask of another shape.
            InvalidParameterError: an ``eps`` that is NaN, infinite, zero or negative (names the cause).
            InvalidDataError, ShapeError, VariableError: a malformed plan (names the cause and row).
        """
        self._refresh()
        rows = as_plans(self.causes, plans, self._cause_columns, len(self.variables))
        event = self.effect_event if effect_event is None else effect_event
        among = as_suspects(self.causes, suspects, rows.shape[0])
        return diagnose(self, rows, self.effect_masses(event), _describe(event), eps, rule, typicality, among)

    def __repr__(self) -> str:
        return f"CausalCircuit(causes={[c.name for c in self.causes]}, effect={self.effect.name!r})"


def _exact_key(event: Any) -> str | None:
    """A cache key that identifies ``event`` exactly (plain dicts, unions and lists of Python numbers, strings
    and variables, whose repr round-trips), or None (tensors, Event objects: not cached)."""

    def plain(item: Any) -> bool:
        if isinstance(item, Mapping):
            return all(plain(k) and plain(v) for k, v in item.items())
        if isinstance(item, (list, tuple, set, frozenset)):
            return all(plain(i) for i in item)
        return isinstance(item, (int, float, str, Variable)) and not isinstance(item, bool)

    return f"{type(event).__name__}:{event!r}" if plain(event) else None


def _describe(event: Any) -> str:
    """An effect event as reports print it: ``z in [0.7, inf)`` (intervals are half-open), ``ok in {'yes'}``."""
    if isinstance(event, Mapping):
        return ", ".join(f"{k.name if isinstance(k, Variable) else k} in {_region(v)}" for k, v in event.items())
    return repr(event)


def _region(value: Any) -> str:
    if isinstance(value, tuple) and len(value) == 2:
        low, high = value
        return f"[{low}, {high})"
    if isinstance(value, (set, frozenset)):
        return "{" + ", ".join(repr(v) for v in sorted(value, key=str)) + "}"
    return str(value)


def _same_cause_factors(a: LeafTable, b: LeafTable, causes: Sequence[int]) -> bool:
    """Both tables have the same variables, components and live components, and bit-identical factors
    (cells, truncation bounds, point columns, symbolic probabilities) on the cause columns."""
    if a.variables != b.variables or a.num_components != b.num_components:
        return False
    if not torch.equal(torch.isfinite(a.log_weights), torch.isfinite(b.log_weights)):
        return False
    for column in causes:
        slot = a.slot[column]
        if column in a.symbolic_columns:
            same = torch.equal(a.probs[slot], b.probs[slot])
        else:
            same = (torch.equal(a.cells.edges[slot], b.cells.edges[slot])
                    and torch.equal(a.cells.cdf[slot], b.cells.cdf[slot])
                    and torch.equal(a.bounds[slot], b.bounds[slot])
                    and bool(a.point[slot] == b.point[slot]) and bool(a.point_value[slot] == b.point_value[slot]))
        if not same:
            return False
    return True
