"""Speed of the causal queries on a 50-100-leaf JPT with 5 causes (4 continuous, 1 symbolic), side by side
with probabilistic-model 26.7.0 (``peers`` extra) on the same model. Prints a table and writes
benchmarks/results/causal.json. Run: ``PYTHONPATH=. python benchmarks/causal.py [--skip-peer]``."""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from torch_causal_pc.causal import CausalCircuit
from torch_causal_pc.learning import fit_jpt

CAUSES = ["pick_approach_x", "pick_approach_y", "place_approach_x", "place_approach_y", "arm"]
EFFECT, TAU = "milk_end_z", 0.5
EVENT = {EFFECT: (TAU, math.inf)}
RESULTS = Path(__file__).resolve().parent / "results"
PEER_TIMEOUT_S = 120.0


def robot_like_data(n: int, seed: int = 0) -> pd.DataFrame:
    """Plan parameters drawn jointly by a planner (correlated), and an outcome that depends on them."""
    rng = np.random.default_rng(seed)
    arm = rng.integers(0, 2, n)
    pick_x = rng.normal(0.0, 1.0, n) + 0.3 * arm
    pick_y = 0.5 * pick_x + rng.normal(0.0, 1.0, n)
    place_x, place_y = rng.normal(0.0, 1.0, n), rng.normal(0.0, 1.0, n) - 0.4 * arm
    z = 0.5 * pick_x - 0.3 * pick_y + 0.8 * arm + 0.2 * place_x * place_y + rng.normal(0.0, 0.5, n)
    return pd.DataFrame(
        {
            "pick_approach_x": pick_x,
            "pick_approach_y": pick_y,
            "place_approach_x": place_x,
            "place_approach_y": place_y,
            "arm": np.where(arm == 1, "RIGHT", "LEFT"),
            EFFECT: z,
        }
    )


def timed(fn, repeats: int) -> dict[str, float]:
    """min and median wall time in ms over ``repeats`` calls (after one warm-up call)."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(1000 * (time.perf_counter() - start))
    return {"min_ms": min(times), "median_ms": statistics.median(times)}


def cold(fn) -> float:
    start = time.perf_counter()
    fn()
    return 1000 * (time.perf_counter() - start)


def ours(circuit, plans: torch.Tensor) -> dict[str, dict[str, float]]:
    values = torch.linspace(-3, 3, 10_000, dtype=torch.float64)

    def fresh() -> CausalCircuit:
        return CausalCircuit(circuit, CAUSES, EFFECT, effect_event=EVENT)

    cc = fresh()
    out = {
        "verify (first call on a fresh CausalCircuit)": {"ms": cold(cc.verify)},
        "verify": timed(cc.verify, 10),
        "interventional_probability, 10,000 values (first call)": {
            "ms": cold(lambda: fresh().interventional_probability(EVENT, do={CAUSES[0]: values}))
        },
        "interventional_probability, 10,000 values": timed(
            lambda: cc.interventional_probability(EVENT, do={CAUSES[0]: values}), 20
        ),
        "diagnose, 1 plan": timed(lambda: cc.diagnose(plans[:1]), 30),
        "diagnose, 1,000 plans": timed(lambda: cc.diagnose(plans), 10),
        "diagnose, 1 plan, + its 5 profiles": timed(
            lambda: [p.values for p in cc.diagnose(plans[:1]).profile.values()], 30
        ),
        "rank_causes": timed(cc.rank_causes, 5),
        "interventional(circuit) for one cause": timed(lambda: cc.interventional(CAUSES[0]), 3),
    }
    return out


def _peer_worker(circuit_table, queue) -> None:  # noqa: ANN001 - runs in a child process
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from pm_bridge import to_pm
    from probabilistic_model.probabilistic_circuit.causal.causal_circuit import (
        CausalCircuit as PmCausalCircuit,
    )
    from probabilistic_model.probabilistic_circuit.causal.causal_circuit import MarginalDeterminismTreeNode
    from probabilistic_model.probabilistic_circuit.causal.exceptions import (
        SupportDeterminismVerificationResult,
    )

    pc, v = to_pm(circuit_table)
    causes = [v[n] for n in CAUSES]
    pm = PmCausalCircuit.from_probabilistic_circuit(
        pc, MarginalDeterminismTreeNode.from_causal_graph(causes, [v[EFFECT]]), causes, [v[EFFECT]]
    )

    def verify():
        try:
            return pm.verify_support_determinism().passed
        except SupportDeterminismVerificationResult:
            return False

    start = time.perf_counter()
    passed = verify()
    queue.put(("verify_support_determinism", 1000 * (time.perf_counter() - start), f"passed={passed}"))
    start = time.perf_counter()
    pm.backdoor_adjustment(causes[0], v[EFFECT], [])
    queue.put(("backdoor_adjustment, no adjustment set", 1000 * (time.perf_counter() - start), ""))
    plan = {causes[0]: 0.1, causes[1]: 0.2, causes[2]: -0.3, causes[3]: 0.4}
    start = time.perf_counter()
    pm.diagnose_failure(plan, v[EFFECT])
    queue.put(("diagnose_failure, 1 plan, no adjustment set", 1000 * (time.perf_counter() - start), ""))
    start = time.perf_counter()
    pm.backdoor_adjustment(causes[0], v[EFFECT], causes[1:4])
    queue.put(
        (
            "backdoor_adjustment, adjusting for the other continuous causes",
            1000 * (time.perf_counter() - start),
            "",
        )
    )


def peer(table) -> dict[str, dict]:
    """probabilistic-model's timings, each step stopped after PEER_TIMEOUT_S."""
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    process = ctx.Process(target=_peer_worker, args=(table, queue))
    process.start()
    out: dict[str, dict] = {}
    names = [
        "verify_support_determinism",
        "backdoor_adjustment, no adjustment set",
        "diagnose_failure, 1 plan, no adjustment set",
        "backdoor_adjustment, adjusting for the other continuous causes",
    ]
    for name in names:
        try:
            got, ms, note = queue.get(timeout=PEER_TIMEOUT_S)
            out[got] = {"ms": ms, **({"note": note} if note else {})}
        except Exception:  # noqa: BLE001 - queue.Empty: the step ran past the limit
            out[name] = {"ms": None, "note": f"stopped after {PEER_TIMEOUT_S:.0f} s"}
            break
    process.kill()
    process.join()
    return out


MD_ROWS = [
    ("`diagnose`, 1 plan", "<= 2 ms", "diagnose, 1 plan"),
    ("`diagnose`, 1,000 plans batched", "<= 100 ms", "diagnose, 1,000 plans"),
    ("`diagnose`, 1 plan + its 5 profile curves", "", "diagnose, 1 plan, + its 5 profiles"),
    ("`verify()`", "<= 50 ms", "verify"),
    ("`verify()`, first call on a fresh CausalCircuit", "", "verify (first call on a fresh CausalCircuit)"),
    ("`interventional_probability`, 10,000 values", "<= 5 ms", "interventional_probability, 10,000 values"),
    ("`interventional_probability`, first call", "", "interventional_probability, 10,000 values (first call)"),
    ("`rank_causes`", "", "rank_causes"),
    ("`interventional(cause)` (builds a circuit of units)", "", "interventional(circuit) for one cause"),
]
PEER_NOTES = {
    "verify_support_determinism": "rejects this valid JPT (its check is per variable)",
    "diagnose_failure, 1 plan, no adjustment set": "skips the symbolic `arm`; ignores the effect and threshold",
}


def markdown(report: dict) -> str:
    """The Markdown summary of a report (benchmarks/results/causal.md)."""
    coarse, fine = (report["models"][f"JPT min_samples_leaf=25 precision={p}"] for p in (0.1, 0.01))

    def cell(entry: dict, name: str) -> str:
        t = entry["torch_causal_pc"][name]
        return f"{t['min_ms']:.2f} / {t['median_ms']:.2f} ms" if "min_ms" in t else f"{t['ms']:.1f} ms"

    def atom_range(entry: dict) -> str:
        counts = [n for c, n in entry["atoms_per_cause"].items() if c != "arm"]
        return f"{min(counts)}-{max(counts)}"

    machine = report["machine"]
    lines = [
        "# Causal queries: speed (benchmarks/causal.py)",
        "",
        "Model: a JPT fitted with `fit_jpt(features=causes, min_samples_leaf=25)` to 1,700 rows of a robot-like",
        "planner log (causes `pick_approach_x/y`, `place_approach_x/y` continuous, `arm` LEFT/RIGHT; effect",
        f"`milk_end_z`, success iff z >= {TAU}): **{coarse['leaves']} leaves, 5 causes**; the certificate passes.",
        f"Leaf precision 0.1 ({atom_range(coarse)} atoms per continuous cause) and 0.01 ({atom_range(fine)}).",
        f"Machine: {machine['cpus']} cores, torch {machine['torch']}, {machine['torch_threads']} torch thread(s),",
        f"shared with other jobs (load average {machine['load_average_at_start']:.1f} at the start: medians are noisy,",
        "so the min of repeated calls comes first). probabilistic-model 26.7.0 ran on the same model (rebuilt",
        "through `benchmarks/pm_bridge.py`), one call each, in the same run.",
        "",
        "| query | target | precision 0.1 (min / median) | precision 0.01 (min / median) |",
        "|---|---|---|---|",
        *(f"| {label} | {target} | {cell(coarse, name)} | {cell(fine, name)} |" for label, target, name in MD_ROWS),
        "",
        '"First call" includes building the cause atoms and backdoor tables, cached afterwards for the model.',
    ]
    peer_times = coarse.get("probabilistic_model_26.7.0")
    if peer_times:
        lines += [
            "",
            "probabilistic-model 26.7.0 on the same model (precision 0.1):",
            "",
            "| query | time | note |",
            "|---|---|---|",
        ]
        for name, t in peer_times.items():
            shown = f"{t['ms']:,.0f} ms" if t["ms"] is not None else t["note"]
            lines.append(f"| `{name}` | {shown} | {PEER_NOTES.get(name, '')} |")
        theirs = peer_times.get("diagnose_failure, 1 plan, no adjustment set", {}).get("ms")
        ours = coarse["torch_causal_pc"]["diagnose, 1 plan"]["min_ms"]
        batch = coarse["torch_causal_pc"]["diagnose, 1,000 plans"]["min_ms"]
        if theirs:
            lines += [
                "",
                f"One diagnosis: {theirs:,.0f} ms there, {ours:.2f} ms here (about {theirs / ours:,.0f}x); "
                f"1,000 plans take {batch:.0f} ms here",
                f"(the peer has no batch: 1,000 calls would take about {theirs * 1000 / 3.6e6:.1f} hours).",
            ]
    lines += [
        "",
        "Correctness, shown against closed forms by `benchmarks/causal_peer_flaws.py` (which asserts each): on a",
        "confounded model with P(y >= 1 | do(x)) = 0.69 / 0.19 for the two x cells, probabilistic-model's",
        "`backdoor_adjustment` returns 0.38 for both (ours: 0.69 / 0.19 to 1e-12); its determinism check rejects a",
        "jointly deterministic grid and accepts a SumUnit split only on the effect; its `diagnose_failure` gives",
        "the same numbers for opposite success tables.",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--skip-peer", action="store_true")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--markdown-only", action="store_true", help="rewrite causal.md from causal.json")
    args = parser.parse_args()
    if args.markdown_only:
        (RESULTS / "causal.md").write_text(markdown(json.loads((RESULTS / "causal.json").read_text())))
        return
    torch.set_num_threads(args.threads)
    data = robot_like_data(1700)
    report = {
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "torch_threads": args.threads,
            "load_average_at_start": os.getloadavg()[0],
            "torch": torch.__version__,
        },
        "models": {},
    }
    for precision in (0.1, 0.01):
        circuit = fit_jpt(data, features=CAUSES, min_samples_leaf=25, precision=precision)
        cc = CausalCircuit(circuit, CAUSES, EFFECT, effect_event=EVENT)
        names = [v.name for v in circuit.variables]
        plans = circuit.sample(1000, torch.Generator().manual_seed(1))[:, [names.index(c) for c in CAUSES]]
        atoms = {c: cc.atoms(cc.column(c)).num_atoms for c in CAUSES}
        entry = {
            "leaves": circuit.table.num_components,
            "atoms_per_cause": atoms,
            "certificate_passed": cc.verify().passed,
            "torch_causal_pc": ours(circuit, plans),
        }
        if not args.skip_peer and precision == 0.1:
            entry["probabilistic_model_26.7.0"] = peer(circuit.table)
        report["models"][f"JPT min_samples_leaf=25 precision={precision}"] = entry
        print(
            f"\nJPT precision={precision}: {entry['leaves']} leaves, atoms per cause {atoms}, "
            f"certificate passed: {entry['certificate_passed']}"
        )
        for lib in ("torch_causal_pc", "probabilistic_model_26.7.0"):
            for name, t in entry.get(lib, {}).items():
                shown = (
                    f"min {t['min_ms']:8.2f} ms  median {t['median_ms']:8.2f} ms"
                    if "min_ms" in t
                    else (f"{t['ms']:8.2f} ms" if t["ms"] is not None else t["note"])
                )
                print(f"  {lib:<28}{name:<62}{shown}  {t.get('note', '') if t.get('ms') else ''}")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "causal.json").write_text(json.dumps(report, indent=2))
    (RESULTS / "causal.md").write_text(markdown(report))


if __name__ == "__main__":
    main()
