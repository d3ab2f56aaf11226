"""verify(): marginal determinism of a circuit on its causes, and the certificate that records it.

A SumUnit passes when its children's supports, projected *jointly* onto the causes in its scope (the query
set of its md-vtree node), are pairwise disjoint. Supports are exact: a leaf's support is the union of its
cells of positive mass, a sub-circuit's support the union over its product components of the boxes of its
leaves' supports. Two children overlap jointly iff some component of one and some component of the other
intersect on every query variable.

The check is bounded: the expansion is counted first (:func:`~torch_causal_pc.lowering.compile.check_expansion`),
and the pair test of a sum runs over its children's *distinct* components on the query set (a shared child's
copies are tested once), in blocks, refused past ``MAX_PAIR_TESTS`` pairs with an ``IntractableQueryError``.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..compiled.forms import Categorical
from ..core.files import atomic_write
from ..core.variables import Symbolic, Variable
from ..errors import IntractableQueryError
from ..lowering.compile import check_expansion
from ..lowering.nodes import first_paths, render_path, run_recursion
from ..table import LeafTable
from ..units import Leaf, ProductUnit, SumUnit, Unit
from .vtree import MdVtree

PROMISE = (
    "Every SumUnit of the circuit is marginal-deterministic on the causes in its scope, so for every cause "
    "X, P(effect | do(X), adjustment = the other causes) computed by CausalCircuit is exact for the "
    "distribution the circuit represents. It does not promise that this distribution matches the world, "
    "that the causes satisfy the backdoor criterion (no unobserved confounder, no cause a descendant of "
    "another), or that positivity holds."
)


@dataclass(frozen=True)
class DeterminismViolation:
    """A SumUnit whose children overlap jointly on its query set."""

    unit_path: str
    unit_index_path: tuple[int, ...]
    overlapping_children: tuple[tuple[int, int], ...]
    overlap_variables: tuple[str, ...]
    separated_on: tuple[str, ...]
    witness: dict[str, Any]

    def __str__(self) -> str:
        pairs = ", ".join(f"{a}&{b}" for a, b in self.overlapping_children)
        sep = f"; they differ only on {list(self.separated_on)}" if self.separated_on else ""
        return (
            f"{self.unit_path}: children {pairs} overlap jointly on {list(self.overlap_variables)} "
            f"(e.g. {self.witness}){sep}"
        )


@dataclass(frozen=True)
class SupportDeterminismVerificationResult:
    """Outcome of :meth:`CausalCircuit.verify`; ``to_json()`` is the certificate."""

    passed: bool
    causes: tuple[str, ...]
    effect: str
    query_sets: tuple[tuple[str, ...], ...]
    sum_units_checked: int
    violations: tuple[DeterminismViolation, ...]
    circuit_fingerprint: str
    vtree: str | None
    promise: str = field(default=PROMISE)

    def __bool__(self) -> bool:
        return self.passed

    def __str__(self) -> str:
        head = "PASSED" if self.passed else f"FAILED ({len(self.violations)} violation(s))"
        lines = [
            f"support determinism on {list(self.causes)}: {head}",
            f"query sets checked: {[list(q) for q in self.query_sets]}; sum units checked: "
            f"{self.sum_units_checked}",
        ]
        lines.extend(f"  {v}" for v in self.violations)
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["certificate"] = "support-determinism/v1"
        out["violations"] = [
            {**asdict(v), "witness": {k: _jsonable(x) for k, x in v.witness.items()}} for v in self.violations
        ]
        return out

    def to_json(self, path: str | Path | None = None) -> str:
        """The certificate as JSON text (written to ``path`` too when given, atomically: see
        :func:`~torch_causal_pc.core.files.atomic_write`, whose errors it raises)."""
        text = json.dumps(self.to_dict(), indent=2, sort_keys=True)
        if path is not None:
            atomic_write(path, lambda temporary: temporary.write_text(text))
        return text

    @staticmethod
    def from_dict(data: dict[str, Any]) -> SupportDeterminismVerificationResult:
        violations = tuple(
            DeterminismViolation(
                v["unit_path"],
                tuple(v["unit_index_path"]),
                tuple(tuple(p) for p in v["overlapping_children"]),
                tuple(v["overlap_variables"]),
                tuple(v["separated_on"]),
                dict(v["witness"]),
            )
            for v in data["violations"]
        )
        return SupportDeterminismVerificationResult(
            bool(data["passed"]),
            tuple(data["causes"]),
            data["effect"],
            tuple(tuple(q) for q in data["query_sets"]),
            int(data["sum_units_checked"]),
            violations,
            data["circuit_fingerprint"],
            data["vtree"],
            data["promise"],
        )


def _jsonable(value: Any) -> Any:
    return (
        sorted(value)
        if isinstance(value, (set, frozenset))
        else list(value)
        if isinstance(value, tuple)
        else value
    )


def fingerprint(table: LeafTable) -> str:
    """sha256 of the circuit's variables and compiled parameters: binds a certificate to one model."""
    digest = hashlib.sha256(repr(table.variables).encode())
    for tensor in (table.log_weights, table.cells.edges, table.cells.cdf, table.bounds, table.probs):
        digest.update(tensor.detach().contiguous().numpy().tobytes())
    return digest.hexdigest()


MAX_PAIR_TESTS = 1 << 30  # component pairs one sum's check may test
BLOCK = 1 << 22  # pair tests held in memory at once


class _LeafSupports:
    """Exact supports of the leaves over one variable: merged positive intervals or value masks."""

    def __init__(self, variable: Variable) -> None:
        self.variable = variable
        self.leaves: list[Leaf] = []
        self.index: dict[int, int] = {}

    def add(self, leaf: Leaf) -> int:
        if id(leaf) not in self.index:
            self.index[id(leaf)] = len(self.leaves)
            self.leaves.append(leaf)
        return self.index[id(leaf)]

    def support(self, i: int) -> np.ndarray:
        """Symbolic: ``[V]`` bool; continuous: ``[P, 2]`` disjoint positive intervals."""
        form = self.leaves[i].lowered()
        return form.positive() if isinstance(form, Categorical) else form.positive_runs()

    def overlap(self) -> np.ndarray:
        """``[n, n]`` bool: the supports of two leaves intersect."""
        n = len(self.leaves)
        if isinstance(self.variable, Symbolic):
            masks = np.stack([self.support(i) for i in range(n)]).astype(np.float64)
            return (masks @ masks.T) > 0
        runs = [self.support(i) for i in range(n)]
        width = max(r.shape[0] for r in runs)
        padded = np.tile(np.array([math.inf, -math.inf]), (n, width, 1))
        for i, r in enumerate(runs):
            padded[i, : r.shape[0]] = r
        lo, hi = padded[..., 0], padded[..., 1]
        pair = (lo[:, None, :, None] < hi[None, :, None, :]) & (lo[None, :, None, :] < hi[:, None, :, None])
        return pair.any(axis=(2, 3))

    def intersection(self, i: int, j: int) -> Any:
        a, b = self.support(i), self.support(j)
        if isinstance(self.variable, Symbolic):
            return {self.variable.values[k] for k in np.nonzero(a & b)[0]}
        for lo_a, hi_a in a:
            for lo_b, hi_b in b:
                if max(lo_a, lo_b) < min(hi_a, hi_b):
                    return (float(max(lo_a, lo_b)), float(min(hi_a, hi_b)))
        return None


class _Checker:
    def __init__(self, root: Unit, causes: Sequence[Variable], vtree: Callable[[], MdVtree]) -> None:
        self.variables = root.variables
        self.column = {v.name: d for d, v in enumerate(self.variables)}
        self.cause_columns = [self.column[c.name] for c in causes]
        self.vtree_provider = vtree
        self.vtree: MdVtree | None = None
        self.all_causes = {c.name for c in causes}
        self.supports = [_LeafSupports(v) for v in self.variables]
        check_expansion(root)
        self.paths = first_paths(root)
        self.memo: dict[int, np.ndarray] = {}
        self.sums: list[tuple[SumUnit, list[np.ndarray]]] = []
        run_recursion(self.expand(root))
        self.overlaps = {d: self.supports[d].overlap() for d in self.cause_columns if self.supports[d].leaves}

    def expand(self, unit: Unit):  # noqa: ANN201 - a recursive walk (see run_recursion)
        """``[n, D]`` leaf ids (per column, -1 outside the scope) of the unit's product components; a
        recursive walk, run with :func:`~torch_causal_pc.lowering.nodes.run_recursion`."""
        if id(unit) in self.memo:
            return self.memo[id(unit)]
        if isinstance(unit, Leaf):
            d = self.column[unit.variable.name]
            ids = np.full((1, len(self.variables)), -1, dtype=np.int64)
            ids[0, d] = self.supports[d].add(unit)
        elif isinstance(unit, SumUnit):
            parts = []
            for c, w in zip(unit.children_units, unit.weights.tolist(), strict=False):
                if w > 0:
                    parts.append((yield self.expand(c)))
            self.sums.append((unit, parts))
            ids = np.concatenate(parts)
        elif isinstance(unit, ProductUnit):
            ids = yield self.expand(unit.children_units[0])
            for child in unit.children_units[1:]:
                other = yield self.expand(child)
                ids = np.maximum(ids[:, None], other[None, :]).reshape(-1, ids.shape[1])
        else:
            raise IntractableQueryError(f"verify() cannot read units of type {type(unit).__name__}")
        self.memo[id(unit)] = ids
        return ids

    def check(self) -> tuple[list[DeterminismViolation], list[tuple[str, ...]], int]:
        violations, query_sets, checked = [], [], 0
        for unit, parts in self.sums:
            scope = parts[0][0] >= 0 if parts else None
            query = [d for d in self.cause_columns if scope is not None and scope[d]]
            if len(parts) < 2 or not query:
                continue
            names = {self.variables[d].name for d in query}
            if names != self.all_causes:  # only sub-scopes need the vtree; the root governs all causes
                self.vtree = self.vtree or self.vtree_provider()
                node = self.vtree.governing(names)
                query = [d for d in query if self.variables[d].name in node.query_set]
            checked += 1
            names = tuple(self.variables[d].name for d in query)
            if names not in query_sets:
                query_sets.append(names)
            violation = self._check_sum(unit, parts, query)
            if violation is not None:
                violations.append(violation)
        return violations, query_sets, checked

    def _check_sum(
        self, unit: SumUnit, parts: list[np.ndarray], query: list[int]
    ) -> DeterminismViolation | None:
        ids = np.concatenate(parts)
        child = np.concatenate([np.full(p.shape[0], k) for k, p in enumerate(parts)])
        # a component that repeats an earlier one (same child, same leaves on the query set) overlaps exactly
        # what that one overlaps: test each distinct one once, in order of first appearance, so the first
        # overlapping pair (the witness) is the one the full test would find first
        keys = np.concatenate([child[:, None], ids[:, query]], 1)
        _, first_seen = np.unique(keys, axis=0, return_index=True)
        rows = np.sort(first_seen)
        if rows.size * (rows.size - 1) // 2 > MAX_PAIR_TESTS:
            raise IntractableQueryError(
                f"verify(): {render_path(self.paths[id(unit)])} has {rows.size} distinct components on the "
                f"causes; checking their pairs exceeds {MAX_PAIR_TESTS} tests"
            )
        hits: list[tuple[np.ndarray, np.ndarray]] = []
        step = max(1, BLOCK // rows.size)
        for start in range(0, rows.size, step):
            block = rows[start : start + step]
            overlap = child[block][:, None] < child[rows][None, :]
            for d in query:
                overlap &= self.overlaps[d][ids[block, d]][:, ids[rows, d]]
            a, b = np.nonzero(overlap)
            if a.size:
                hits.append((block[a], rows[b]))
        if not hits:
            return None
        a, b = np.concatenate([h[0] for h in hits]), np.concatenate([h[1] for h in hits])
        pairs = sorted((int(p), int(q)) for p, q in np.unique(np.stack([child[a], child[b]], 1), axis=0))
        first, second = ids[a[0]], ids[b[0]]
        witness = {self.variables[d].name: self.supports[d].intersection(first[d], second[d]) for d in query}
        scope = [d for d in range(len(self.variables)) if first[d] >= 0]
        separated = tuple(
            self.variables[d].name
            for d in scope
            if d not in query and self.supports[d].intersection(first[d], second[d]) in (None, set())
        )
        index_path = self.paths[id(unit)]
        return DeterminismViolation(
            render_path(index_path),
            index_path,
            tuple(pairs),
            tuple(self.variables[d].name for d in query),
            separated,
            witness,
        )


def verify_units(
    root: Unit, causes: Sequence[Variable], effect: Variable, vtree: Callable[[], MdVtree], table: LeafTable
) -> SupportDeterminismVerificationResult:
    """Checks every SumUnit of ``root`` (a unit DAG); ``vtree()`` is called only if some SumUnit's scope holds
    only part of the causes (the root's query set is all causes whatever the order), and the certificate's
    ``vtree`` is None otherwise."""
    checker = _Checker(root, causes, vtree)
    violations, query_sets, checked = checker.check()
    return SupportDeterminismVerificationResult(
        not violations,
        tuple(c.name for c in causes),
        effect.name,
        tuple(query_sets),
        checked,
        tuple(violations),
        fingerprint(table),
        None if checker.vtree is None else str(checker.vtree),
    )


def verify_table(
    table: LeafTable, causes: Sequence[Variable], effect: Variable, overlap: np.ndarray
) -> SupportDeterminismVerificationResult:
    """A leaf table (no units): its components must be pairwise disjoint jointly on the causes.
    ``overlap [L, L]`` is their joint-overlap matrix (see :func:`support.joint_overlap`)."""
    alive = np.isfinite(table.log_weights.numpy())
    bad = np.triu(overlap & alive[:, None] & alive[None, :], 1)
    pairs = tuple((int(i), int(j)) for i, j in zip(*np.nonzero(bad), strict=False))
    names = tuple(c.name for c in causes)
    violations = (
        ()
        if not pairs
        else (DeterminismViolation("table", (), pairs, names, (), {"components": list(pairs[0])}),)
    )
    return SupportDeterminismVerificationResult(
        not pairs, names, effect.name, (names,), 1, violations, fingerprint(table), None
    )
