"""Adapters that rebuild one of our tree-shaped circuits, exactly, in each peer library and answer the bench
queries there.

* probabilistic-model 26.7.0 (``probabilistic_model``, ``random_events``): the circuit is copied node by node.
  SumUnit -> SumUnit (same log weights), ProductUnit -> ProductUnit, CategoricalLeaf -> SymbolicDistribution
  leaf, and an IntervalLeaf -> a SumUnit of UniformDistribution leaves, one per cell of positive mass (the
  form probabilistic-model's own JPT learner, Nyga induction, produces).
* pyjpt 1.3.4 (``jpt``): the tree of SumUnits becomes pyjpt's decision tree (each binary SumUnit whose
  children have disjoint supports on a variable is a DecisionNode on that variable), each ProductUnit a Leaf
  with prior = product of weights on its path, IntervalLeaf -> Numeric (piecewise-linear cdf through the cell
  edges, i.e. the same piecewise-uniform density), CategoricalLeaf -> Multinomial. The tree is handed to
  pyjpt through its own JSON reader, ``JPT.from_json``.

Both conversions are exact (same structure, same numbers); :func:`run.check_agreement` verifies it.
Every adapter takes and returns rows in our column order, symbolic values as integer codes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from torch_causal_pc import CategoricalLeaf, IntervalLeaf, ProductUnit, SumUnit, Symbolic, Unit, Variable


def available() -> dict[str, str | None]:
    """Peer name -> None if importable, else the import error."""
    status: dict[str, str | None] = {}
    for name, module in (("probabilistic-model", "probabilistic_model"), ("pyjpt", "jpt")):
        try:
            __import__(module)
            status[name] = None
        except Exception as exc:  # noqa: BLE001 - any failure means "not available", reported as such
            status[name] = f"{type(exc).__name__}: {exc}"
    return status


# -- support of a sub-circuit, needed to recover the decision tree ------------------------------------------
@dataclass
class _Support:
    """Per variable name: ``(low, high)`` hull (continuous) or the codes of positive mass (symbolic)."""

    parts: dict[str, Any] = field(default_factory=dict)

    def union(self, other: _Support) -> _Support:
        merged = {}
        for name, mine in self.parts.items():
            theirs = other.parts[name]
            merged[name] = (
                mine | theirs
                if isinstance(mine, frozenset)
                else (min(mine[0], theirs[0]), max(mine[1], theirs[1]))
            )
        return _Support(merged)


def _support(unit: Unit, memo: dict[int, _Support]) -> _Support:
    if id(unit) not in memo:
        if isinstance(unit, IntervalLeaf):
            memo[id(unit)] = _Support({unit.variable.name: unit.support_hull()})
        elif isinstance(unit, CategoricalLeaf):
            memo[id(unit)] = _Support(
                {unit.variable.name: frozenset(np.nonzero(unit.probs.numpy() > 0)[0].tolist())}
            )
        elif isinstance(unit, ProductUnit):
            parts: dict[str, Any] = {}
            for child in unit.children_units:
                parts.update(_support(child, memo).parts)
            memo[id(unit)] = _Support(parts)
        elif isinstance(unit, SumUnit):
            children = [_support(c, memo) for c in unit.children_units]
            result = children[0]
            for other in children[1:]:
                result = result.union(other)
            memo[id(unit)] = result
        else:
            raise TypeError(f"cannot convert unit of type {type(unit).__name__}")
    return memo[id(unit)]


def _split_variable(
    first: _Support, second: _Support, variables: tuple[Variable, ...]
) -> tuple[Variable, Any]:
    """The variable on which two children's supports are disjoint, and the split: a threshold (the first
    child lies below it iff ``below``) or the first child's value set."""
    for var in variables:
        a, b = first.parts[var.name], second.parts[var.name]
        if isinstance(var, Symbolic):
            if not a & b:
                return var, a
        elif a[1] <= b[0]:
            return var, ("below", b[0])
        elif b[1] <= a[0]:
            return var, ("above", a[0])
    raise ValueError(
        "a SumUnit's children overlap on every variable: not a JPT (pyjpt needs a decision tree)"
    )


def _codes(var: Symbolic, low: float, high: float) -> range:
    """The codes in the half-open code range ``[low, high)`` (bounds may be infinite)."""
    first = 0 if low == -math.inf else max(0, math.ceil(low))
    end = var.size if high == math.inf else min(var.size, math.ceil(high))
    return range(first, end)


# -- probabilistic-model ----------------------------------------------------------------------------------
class ProbabilisticModelPeer:
    """Our circuit as a ``probabilistic_model`` rx ProbabilisticCircuit.

    ``flat=True`` (the default) lays a tree of SumUnits out as one root SumUnit over the ProductUnit leaves,
    each weighted by the product of the weights on its path: the same distribution, in the layout
    probabilistic-model's own JPT learner produces. ``flat=False`` copies the tree as is; probabilistic-model
    26.7.0 then answers likelihoods, probabilities and the mode right, but its truncation (``truncated``)
    returns wrong conditionals once SumUnits nest two deep (see benchmarks/results/core.md), so the benchmark
    uses the flat layout.
    """

    name = "probabilistic-model"
    exact = True

    def __init__(self, circuit: Unit, flat: bool = True) -> None:
        from probabilistic_model.probabilistic_circuit.rx.probabilistic_circuit import ProbabilisticCircuit
        from random_events.set import Set
        from random_events.variable import Continuous as PMContinuous
        from random_events.variable import Symbolic as PMSymbolic

        self.variables = circuit.variables
        self.pm_variables = {
            v.name: PMSymbolic(v.name, domain=Set.from_iterable(range(v.size)))
            if isinstance(v, Symbolic)
            else PMContinuous(v.name)
            for v in self.variables
        }
        self.model = ProbabilisticCircuit()
        if flat and isinstance(circuit, SumUnit):
            self._convert_flat(circuit)
        else:
            self._convert(circuit, {})
        order = [v.name for v in self.model.variables]
        self.columns = [[v.name for v in self.variables].index(name) for name in order]

    def _convert_flat(self, root: SumUnit) -> None:
        from probabilistic_model.probabilistic_circuit.rx.probabilistic_circuit import SumUnit as PMSum

        node, memo = PMSum(probabilistic_circuit=self.model), {}
        stack: list[tuple[Unit, float]] = [(root, 0.0)]
        while stack:
            unit, log_w = stack.pop()
            if isinstance(unit, SumUnit):
                stack.extend(
                    (c, log_w + math.log(w))
                    for c, w in zip(unit.children_units, unit.weights.tolist(), strict=True)
                )
            else:
                node.add_subcircuit(self._convert(unit, memo), log_w)

    def _convert(self, unit: Unit, memo: dict[int, Any]) -> Any:
        from probabilistic_model.distributions.distributions import SymbolicDistribution
        from probabilistic_model.distributions.uniform import UniformDistribution
        from probabilistic_model.probabilistic_circuit.rx.probabilistic_circuit import (
            ProductUnit as PMProduct,
        )
        from probabilistic_model.probabilistic_circuit.rx.probabilistic_circuit import SumUnit as PMSum
        from probabilistic_model.probabilistic_circuit.rx.probabilistic_circuit import leaf
        from probabilistic_model.utils import MissingDict
        from random_events.interval import closed_open

        if id(unit) in memo:
            return memo[id(unit)]
        pc = self.model
        if isinstance(unit, SumUnit):
            node = PMSum(probabilistic_circuit=pc)
            for child, w in zip(unit.children_units, unit.weights.tolist(), strict=True):
                node.add_subcircuit(self._convert(child, memo), math.log(w))
        elif isinstance(unit, ProductUnit):
            node = PMProduct(probabilistic_circuit=pc)
            for child in unit.children_units:
                node.add_subcircuit(self._convert(child, memo))
        elif isinstance(unit, IntervalLeaf):
            var = self.pm_variables[unit.variable.name]
            edges, probs = unit.edges.tolist(), unit.probs.tolist()
            cells = [k for k, p in enumerate(probs) if p > 0]
            uniforms = [
                leaf(
                    UniformDistribution(
                        variable=var, interval=closed_open(edges[k], edges[k + 1]).simple_sets[0]
                    ),
                    pc,
                )
                for k in cells
            ]
            if len(uniforms) == 1:
                node = uniforms[0]
            else:
                node = PMSum(probabilistic_circuit=pc)
                for k, uniform in zip(cells, uniforms, strict=True):
                    node.add_subcircuit(uniform, math.log(probs[k]))
        elif isinstance(unit, CategoricalLeaf):
            var = self.pm_variables[unit.variable.name]
            probabilities = MissingDict(
                float, {hash(k): p for k, p in enumerate(unit.probs.tolist()) if p > 0}
            )
            node = leaf(SymbolicDistribution(variable=var, probabilities=probabilities), pc)
        else:
            raise TypeError(f"cannot convert unit of type {type(unit).__name__}")
        memo[id(unit)] = node
        return node

    # queries (rows and boxes in our column order) ---------------------------------------------------------
    def log_likelihood(self, x: np.ndarray) -> np.ndarray:
        return self.model.log_likelihood(np.ascontiguousarray(x[:, self.columns]))

    def event(self, low: np.ndarray, high: np.ndarray) -> Any:
        """One box ``[D]`` as a random_events Event (symbolic columns: half-open code ranges)."""
        from random_events.interval import closed_open
        from random_events.product_algebra import SimpleEvent

        assignment = {}
        for d, var in enumerate(self.variables):
            pm_var = self.pm_variables[var.name]
            if isinstance(var, Symbolic):
                codes = _codes(var, low[d], high[d])
                assignment[pm_var] = pm_var.make_value(list(codes))
            else:
                assignment[pm_var] = closed_open(float(low[d]), float(high[d]))
        return SimpleEvent.from_data(assignment).as_composite_set()

    def probability(self, low: np.ndarray, high: np.ndarray) -> float:
        return float(self.model.probability(self.event(low, high)))

    def conditional(self, low: np.ndarray, high: np.ndarray) -> tuple[Any, float]:
        return self.model.truncated(self.event(low, high))

    def mode_log_density(self) -> float:
        return float(self.model.log_mode()[1])

    def sample(self, n: int) -> np.ndarray:
        samples = self.model.sample(n)
        out = np.empty_like(samples)
        out[:, self.columns] = samples
        return out


# -- pyjpt ------------------------------------------------------------------------------------------------
_OPEN, _CLOSED = 2, 1  # pyjpt's interval border flags (EXC, INC)


def _interval(lower: float, upper: float, left: int, right: int) -> dict[str, Any]:
    return {"type": "ContinuousSet", "lower": lower, "upper": upper, "left": left, "right": right}


def _numeric_json(leaf: IntervalLeaf) -> dict[str, Any]:
    """The piecewise-linear cdf of an IntervalLeaf, as pyjpt's Numeric distribution JSON."""
    edges, probs = leaf.edges.tolist(), leaf.probs.tolist()
    cdf = np.concatenate([[0.0], np.cumsum(probs)])
    cdf[-1] = 1.0
    intervals = [_interval(-math.inf, edges[0], _OPEN, _OPEN)]
    functions: list[dict[str, Any]] = [{"type": "constant", "value": 0.0}]
    previous_end = 0.0
    for k, p in enumerate(probs):
        slope = p / (edges[k + 1] - edges[k])
        intercept = float(cdf[k]) - slope * edges[k]
        # pyjpt stores a piece as slope * x + intercept and, on loading, replaces a piece that starts more
        # than 1e-12 below the previous piece's end by a constant (QuantileDistribution._assert_consistency);
        # with steep pieces the rounding of slope * x + intercept exceeds that: lift the piece to meet
        while slope * edges[k] + intercept < previous_end:
            intercept = np.nextafter(intercept, math.inf) + (previous_end - (slope * edges[k] + intercept))
        previous_end = slope * edges[k + 1] + intercept
        intervals.append(_interval(edges[k], edges[k + 1], _CLOSED, _OPEN))
        functions.append({"type": "linear", "slope": slope, "intercept": float(intercept)})
    intervals.append(_interval(edges[-1], math.inf, _CLOSED, _OPEN))
    functions.append({"type": "constant", "value": 1.0})
    return {
        "class": "Numeric",
        "settings": {"precision": 0.01},
        "quantile": {
            "epsilon": 0.01,
            "min_samples_mars": 5,
            "cdf": {"intervals": intervals, "functions": functions},
        },
    }


class PyJPTPeer:
    """Our circuit as a ``jpt.trees.JPT`` (decision tree of our SumUnits, one pyjpt leaf per ProductUnit)."""

    name = "pyjpt"
    exact = True

    def __init__(self, circuit: Unit, multicore: int = 1) -> None:
        from jpt.distributions.univariate.multinomial import SymbolicType
        from jpt.trees import JPT
        from jpt.variables import NumericVariable, SymbolicVariable

        self.variables = circuit.variables
        self.multicore = multicore  # worker processes of pyjpt.s likelihood pool (its 0 divides by zero)
        self.jpt_variables = [
            SymbolicVariable(v.name, SymbolicType(f"{v.name}_type", list(v.values)))
            if isinstance(v, Symbolic)
            else NumericVariable(v.name)
            for v in self.variables
        ]
        self._inner: list[dict[str, Any]] = []
        self._leaves: list[dict[str, Any]] = []
        self._supports: dict[int, _Support] = {}
        self._visit(circuit, parent=None, child_idx=None, prior=1.0)
        names = [v.name for v in self.variables]
        data = {
            "targets": names,
            "features": names,
            "min_samples_leaf": 1,
            "min_impurity_improvement": 0,
            "max_leaves": None,
            "max_depth": math.inf,
            "minimal_distances": {},
            "dependencies": {},
            "innernodes": self._inner,
            "leaves": self._leaves,
            "priors": {},
            "root": 0,
        }
        self.model = JPT.from_json(data, variables=self.jpt_variables)

    def _visit(self, unit: Unit, parent: int | None, child_idx: int | None, prior: float) -> None:
        idx = len(self._inner) + len(self._leaves)
        if isinstance(unit, ProductUnit):
            dists = {}
            for child in unit.children_units:
                if isinstance(child, IntervalLeaf):
                    dists[child.variable.name] = _numeric_json(child)
                elif isinstance(child, CategoricalLeaf):
                    dists[child.variable.name] = {
                        "class": f"{child.variable.name}_type",
                        "params": child.probs.tolist(),
                        "settings": {},
                    }
                else:
                    raise TypeError(
                        f"a pyjpt leaf takes IntervalLeaf/CategoricalLeaf factors, got {type(child).__name__}"
                    )
            self._leaves.append(
                {
                    "idx": idx,
                    "distributions": dists,
                    "prior": prior,
                    "samples": 1,
                    "parent": parent,
                    "child_idx": child_idx if child_idx is not None else -1,
                }
            )
            return
        if not isinstance(unit, SumUnit) or len(unit.children_units) != 2:
            raise TypeError("pyjpt needs a binary tree of SumUnits over ProductUnit leaves")
        first, second = (_support(c, self._supports) for c in unit.children_units)
        var, split = _split_variable(first, second, self.variables)
        if isinstance(var, Symbolic):
            splits = [sorted(split), sorted(set(range(var.size)) - split)]
        else:
            side, threshold = split
            below = _interval(-math.inf, threshold, _OPEN, _OPEN)
            above = _interval(threshold, math.inf, _CLOSED, _OPEN)
            splits = [below, above] if side == "below" else [above, below]
        self._inner.append(
            {
                "idx": idx,
                "parent": parent,
                "splits": splits,
                "variable": var.name,
                "samples": 1,
                "child_idx": child_idx,
            }
        )
        for k, (child, w) in enumerate(zip(unit.children_units, unit.weights.tolist(), strict=True)):
            self._visit(child, idx, k, prior * w)

    # queries ----------------------------------------------------------------------------------------------
    def _query(self, low: np.ndarray, high: np.ndarray) -> dict[str, Any]:
        from jpt.base.intervals import EXC, INC, ContinuousSet

        query: dict[str, Any] = {}
        for d, var in enumerate(self.variables):
            if isinstance(var, Symbolic):
                codes = _codes(var, low[d], high[d])
                if len(codes) < var.size:
                    query[var.name] = {var.values[c] for c in codes}
            elif np.isfinite(low[d]) or np.isfinite(high[d]):
                query[var.name] = ContinuousSet(float(low[d]), float(high[d]), INC, EXC)
        return query

    def log_likelihood(self, x: np.ndarray) -> np.ndarray:
        """pyjpt's batched ``JPT.likelihood``. NB: it returns the density *within the row's leaf*, without the
        leaf's prior (see ``jpt.inference.likelihood.single_likelihood``); add :meth:`leaf_log_prior` for the
        joint density. (``JPT.pdf``, which has the prior, fails on symbolic variables: it looks codes up as
        labels.)"""
        import multiprocessing.shared_memory  # noqa: F401 - pyjpt uses mp.shared_memory without importing it

        import pandas as pd

        frame = pd.DataFrame(
            {
                v.name: (x[:, d].astype(int) if isinstance(v, Symbolic) else x[:, d])
                for d, v in enumerate(self.variables)
            }
        )
        with np.errstate(divide="ignore"):
            return np.log(self.model.likelihood(frame, preprocess=False, multicore=self.multicore))

    def leaf_log_prior(self, x: np.ndarray) -> np.ndarray:
        """``[N]`` log prior of the leaf each row falls in (what :meth:`log_likelihood` leaves out)."""
        from jpt.variables import ValueAssignment

        out = np.empty(len(x))
        for i, row in enumerate(x):
            values = ValueAssignment(
                [
                    (v, v.assignment2set(int(r) if isinstance(s, Symbolic) else float(r)))
                    for v, s, r in zip(self.jpt_variables, self.variables, row, strict=True)
                ],
                self.jpt_variables,
            )
            out[i] = math.log(sum(leaf.prior for leaf in self.model.apply(values)))
        return out

    def probability(self, low: np.ndarray, high: np.ndarray) -> float:
        return float(self.model.infer(self._query(low, high)))

    def conditional(self, low: np.ndarray, high: np.ndarray) -> Any:
        return self.model.conditional_jpt(self.model.bind(self._query(low, high)))

    def mode_log_density(self) -> float:
        return float(np.log(self.model.mpe()[1]))

    def sample(self, n: int) -> np.ndarray:
        return self.model.sample(n)
