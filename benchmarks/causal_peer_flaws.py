"""Where probabilistic-model 26.7.0's CausalCircuit is wrong, shown on hand-built models with closed-form
answers, side by side with torch_causal_pc. Run: ``PYTHONPATH=. python benchmarks/causal_peer_flaws.py``
(needs the ``peers`` extra). Each check asserts the flaw and prints the figures; exit code 0 = all shown."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
try:
    from pm_bridge import to_pm
    from probabilistic_model.probabilistic_circuit.causal.causal_circuit import (
        CausalCircuit as PmCausalCircuit,
    )
    from probabilistic_model.probabilistic_circuit.causal.causal_circuit import MarginalDeterminismTreeNode
    from probabilistic_model.probabilistic_circuit.causal.exceptions import (
        SupportDeterminismVerificationResult as PmResult,
    )
    from random_events.interval import closed_open
    from random_events.product_algebra import SimpleEvent
except ModuleNotFoundError as missing:  # the peer is an optional extra
    sys.exit(f"{Path(__file__).name} needs the peers extra (pip install -e '.[peers]', or make bench): {missing}")

from torch_causal_pc import Continuous, IntervalLeaf, ProductUnit, SumUnit, UniformLeaf  # noqa: E402
from torch_causal_pc.causal import CausalCircuit  # noqa: E402

X, Z, Y = Continuous("x"), Continuous("z"), Continuous("y")
SUCCESS = {Y: (1.0, math.inf)}


def grid(joint: np.ndarray, success: np.ndarray) -> SumUnit:
    """x, z on unit cells; P(y >= 1 | cell) = success[x, z]."""
    parts, weights = [], []
    for xi in range(joint.shape[0]):
        for zi in range(joint.shape[1]):
            y = IntervalLeaf(Y, [0.0, 1.0, 2.0], [1 - success[xi, zi], success[xi, zi]])
            parts.append(ProductUnit([UniformLeaf(X, xi, xi + 1), UniformLeaf(Z, zi, zi + 1), y]))
            weights.append(joint[xi, zi])
    return SumUnit(parts, weights)


def pm_causal(circuit) -> tuple[PmCausalCircuit, dict]:
    pc, v = to_pm(circuit.table)
    causes = [v["x"], v["z"]]
    tree = MarginalDeterminismTreeNode.from_causal_graph(causes, [v["y"]])
    return PmCausalCircuit.from_probabilistic_circuit(pc, tree, causes, [v["y"]]), v


def pm_passes(pm: PmCausalCircuit) -> bool:
    try:
        return pm.verify_support_determinism().passed
    except PmResult:
        return False


JOINT = np.array([[0.24, 0.14], [0.06, 0.56]])  # [x, z]: z confounds x and y
SUCCESS_TABLE = np.array([[0.9, 0.6], [0.4, 0.1]])


def flaw_1_same_value_for_different_interventions() -> dict:
    """Its cause regions come from the merged support (adjacent cells fuse into one interval) and its
    weights P(z) P(x in R | z) reproduce the observational joint: both interventions get one value."""
    circuit = grid(JOINT, SUCCESS_TABLE)
    truth = [float((JOINT.sum(0) * SUCCESS_TABLE[i]).sum()) for i in range(2)]
    ours = CausalCircuit(circuit, [X, Z], Y).interventional_probability(SUCCESS, do={X: [0.5, 1.5]}).tolist()
    pm, v = pm_causal(circuit)
    interventional = pm.backdoor_adjustment(v["x"], v["y"], [v["z"]])
    theirs = []
    for lo in (0, 1):

        def p(y_low, lo=lo):
            event = SimpleEvent.from_data({v["x"]: closed_open(lo, lo + 1), v["y"]: closed_open(y_low, 2)})
            return interventional.probability(event.as_composite_set())

        theirs.append(float(p(1.0) / p(0.0)))
    assert max(abs(a - b) for a, b in zip(ours, truth, strict=False)) < 1e-12
    assert abs(theirs[0] - theirs[1]) < 1e-9 and abs(theirs[0] - truth[0]) > 0.2
    return {"truth": truth, "torch_causal_pc": ours, "probabilistic_model": theirs}


def flaw_2_determinism_checked_per_variable() -> dict:
    """(a) the jointly deterministic grid above fails its per-variable check; (b) a SumUnit that splits
    only on the effect (children identical on the causes: not deterministic) passes it."""
    jointly_deterministic = grid(JOINT, SUCCESS_TABLE)
    pm_a, _ = pm_causal(jointly_deterministic)
    ours_a = CausalCircuit(jointly_deterministic, [X, Z], Y).verify()
    split_on_effect = SumUnit(
        [
            ProductUnit([UniformLeaf(X, 0, 2), UniformLeaf(Z, 0, 2), UniformLeaf(Y, 0, 1)]),
            ProductUnit([UniformLeaf(X, 0, 2), UniformLeaf(Z, 0, 2), UniformLeaf(Y, 1, 2)]),
        ],
        [0.5, 0.5],
    )
    pm_b, _ = pm_causal(split_on_effect)
    ours_b = CausalCircuit(split_on_effect, [X, Z], Y).verify()
    assert ours_a.passed and not pm_passes(pm_a)
    assert not ours_b.passed and pm_passes(pm_b)
    return {
        "deterministic grid": {"torch_causal_pc": ours_a.passed, "probabilistic_model": pm_passes(pm_a)},
        "split on the effect": {
            "torch_causal_pc": ours_b.passed,
            "probabilistic_model": pm_passes(pm_b),
            "our violation": str(ours_b.violations[0]),
        },
    }


def flaw_3_diagnosis_ignores_the_effect() -> dict:
    """diagnose_failure scores P(cause near its value) in the interventional circuit: the effect's
    distribution (and any success threshold) never enters, so opposite success tables diagnose alike."""
    plan = {"x": 0.25, "z": 1.5}
    out = {}
    for name, table in (("x harmful", SUCCESS_TABLE), ("x helpful", SUCCESS_TABLE[::-1].copy())):
        circuit = grid(JOINT, table)
        pm, v = pm_causal(circuit)
        theirs = pm.diagnose_failure(
            {v["x"]: plan["x"], v["z"]: plan["z"]}, v["y"], adjustment_variables=[v["z"]]
        )
        ours = CausalCircuit(circuit, [X, Z], Y, effect_event=SUCCESS).diagnose(plan)
        out[name] = {
            "probabilistic_model": {
                k.name: r["interventional_probability"] for k, r in theirs.all_variable_results.items()
            },
            "torch_causal_pc": {c.name: float(ours.probabilities[0, i]) for i, c in enumerate(ours.causes)},
        }
    assert out["x harmful"]["probabilistic_model"] == out["x helpful"]["probabilistic_model"]
    assert out["x harmful"]["torch_causal_pc"] != out["x helpful"]["torch_causal_pc"]
    return out


def main() -> None:
    argparse.ArgumentParser(description=__doc__).parse_args()
    for check in (
        flaw_1_same_value_for_different_interventions,
        flaw_2_determinism_checked_per_variable,
        flaw_3_diagnosis_ignores_the_effect,
    ):
        print(f"{check.__name__}: SHOWN\n  {check()}")


if __name__ == "__main__":
    main()
