"""Core query benchmark: our engine on JPT-shaped circuits, side by side with probabilistic-model and pyjpt.

For each model size it builds the circuit (benchmarks/models.py), draws the query data once from the model
(seeded), times every query of our engine on 1 and on 2 torch threads (warm-up, then the median of repeats),
rebuilds the same model in each installed peer (benchmarks/peers.py), checks that the answers agree, times the
same queries on the same data there and prints ratios (peer time / our time).

    python benchmarks/run.py            # full run, writes benchmarks/results/core.json
    python benchmarks/run.py --quick    # small, fast run (same code paths)

Peers answer one event at a time (they have no batched form); where a peer would take minutes for the whole
batch, it is timed on a prefix of the batch and the total is extrapolated linearly (``measured`` in the JSON
says on how many).
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from anywhere without installing

from benchmarks.models import ModelSpec, jpt_circuit, random_boxes  # noqa: E402
from benchmarks.peers import ProbabilisticModelPeer, PyJPTPeer, available  # noqa: E402
from torch_causal_pc import Event  # noqa: E402

TARGETS_MS = {
    "log_likelihood": 2.0,
    "conditional": 0.3,
    "conditional_batch": 20.0,
    "probability": 5.0,
    "mode": 1.0,
    "sample": 5.0,
}


@dataclass(frozen=True)
class Sizes:
    """Query sizes (the targets are stated for these)."""

    rows: int = 10_000
    conditionals: int = 1_000
    events: int = 10_000
    samples: int = 10_000


@dataclass(frozen=True)
class Plan:
    models: tuple[ModelSpec, ...]
    sizes: Sizes
    repeats: int
    budget_s: float  # a query slower than this per call is repeated less (down to one timed call)
    peer_leaves: tuple[int, ...]  # model sizes on which the peers run
    peer_prefix: dict[int, dict[str, int]]  # per model size, per query: items a peer is timed on (at most)
    our_prefix: dict[int, dict[str, int]]  # per model size, per query: items we are timed on (default: all)


FULL = Plan(
    (ModelSpec(80), ModelSpec(1_000), ModelSpec(10_000)),
    Sizes(),
    7,
    3.0,
    (80, 1_000),
    {80: {"conditional_batch": 20, "probability": 200}, 1_000: {"conditional_batch": 5, "probability": 50}},
    {10_000: {"probability": 1_000}},
)
QUICK = Plan(
    (ModelSpec(80), ModelSpec(1_000)),
    Sizes(2_000, 200, 2_000, 2_000),
    3,
    1.0,
    (80,),
    {80: {"conditional_batch": 5, "probability": 50}},
    {},
)


WARMUPS = 3  # e.g. the point index is built on the second 10k-row call of a log-likelihood


def median_ms(fn: Callable[[], object], repeats: int, budget_s: float = math.inf) -> dict[str, object]:
    """Median wall and process-CPU time of ``fn`` in ms after ``WARMUPS`` warm-up calls (fewer once they
    took ``budget_s``); a query whose last warm-up call was slower than ``budget_s / repeats`` is repeated
    fewer times, at least once, so that it does not take minutes. On a loaded machine the CPU time (of one
    thread) is the steadier figure. As in ``timeit``, the cyclic garbage collector is off during the timed
    calls (it runs once before them): with the peers' large object graphs in the process, a collection
    inside a millisecond query times the collector and leaves the caches cold."""
    spent = 0.0
    for _ in range(WARMUPS):  # one-time costs (kernels loaded, accelerators built after some use) land here
        start = time.perf_counter()
        fn()
        warm = time.perf_counter() - start
        spent += warm
        if spent > budget_s:
            break  # a slow query: no further warm-up
    if math.isfinite(budget_s):
        repeats = max(1, min(repeats, int(budget_s / max(warm, 1e-9))))
    wall, cpu = [], []
    gc.collect()
    gc.disable()
    try:
        for _ in range(repeats):
            start, start_cpu = time.perf_counter(), time.process_time()
            fn()
            cpu.append((time.process_time() - start_cpu) * 1e3)
            wall.append((time.perf_counter() - start) * 1e3)
    finally:
        gc.enable()
    return {"wall_ms": statistics.median(wall), "cpu_ms": statistics.median(cpu), "times_ms": wall}


# -- our engine ---------------------------------------------------------------------------------------------
def our_queries(
    circuit, x: torch.Tensor, low: torch.Tensor, high: torch.Tensor, sizes: Sizes, prefix: dict[str, int]
) -> dict[str, tuple[Callable, int, int]]:
    """name -> (call, items it answers, items the full query has). Events are built from bound tensors
    inside the call (part of the query's cost); the single conditional takes a dict, as a user writes it."""
    variables = circuit.variables
    k_cond = min(prefix.get("conditional_batch", sizes.conditionals), sizes.conditionals)
    k_prob = min(prefix.get("probability", sizes.events), sizes.events)
    gen = torch.Generator().manual_seed(1)
    single = single_box(variables)
    return {
        "log_likelihood": (lambda: circuit.log_likelihood(x), len(x), len(x)),
        "conditional": (lambda: [circuit.conditional(single) for _ in range(SINGLE_LOOP)], SINGLE_LOOP, 1),
        "conditional_batch": (
            lambda: circuit.conditional_batch(Event.from_bounds(variables, low[:k_cond], high[:k_cond])),
            k_cond,
            sizes.conditionals,
        ),
        "probability": (
            lambda: circuit.probability(Event.from_bounds(variables, low[:k_prob], high[:k_prob])),
            k_prob,
            sizes.events,
        ),
        "mode": (lambda: circuit.mode(), 1, 1),
        "sample": (lambda: circuit.sample(sizes.samples, generator=gen), sizes.samples, sizes.samples),
    }


SINGLE_BOX = (25.0, 75.0)  # the single conditional's interval on the first variable, {x0: (25, 75)}
SINGLE_LOOP = 100  # single conditionals per timed call (ours): the per-call figure is the loop's time / 100


def single_box(variables) -> dict:
    """The single conditional's event ``{x0: (25, 75)}``."""
    return {variables[0]: SINGLE_BOX}


def single_bounds(variables) -> tuple[np.ndarray, np.ndarray]:
    """The same event as bounds ``[D]`` for the peers (symbolic columns: their whole code range)."""
    low = np.array([0.0 if v.is_symbolic else -np.inf for v in variables])
    high = np.array([float(v.size) if v.is_symbolic else np.inf for v in variables])
    low[0], high[0] = SINGLE_BOX
    return low, high


def time_ours(circuit, x, low, high, plan: Plan, threads: int, prefix: dict[str, int]) -> dict[str, dict]:
    torch.set_num_threads(threads)
    results = {}
    for name, (fn, measured, total) in our_queries(circuit, x, low, high, plan.sizes, prefix).items():
        results[name] = _scaled(median_ms(fn, plan.repeats, plan.budget_s), measured, total)
    return results


# -- peers --------------------------------------------------------------------------------------------------
def peer_queries(
    peer, x: np.ndarray, low: np.ndarray, high: np.ndarray, sizes: Sizes, prefix: dict[str, int]
) -> dict[str, tuple[Callable, int, int]]:
    """name -> (call, items it answers, items the full query has)."""
    k_cond = min(prefix["conditional_batch"], sizes.conditionals)
    k_prob = min(prefix["probability"], sizes.events)
    single_low, single_high = single_bounds(peer.variables)
    return {
        "log_likelihood": (lambda: peer.log_likelihood(x), len(x), len(x)),
        "conditional": (lambda: peer.conditional(single_low, single_high), 1, 1),
        "conditional_batch": (
            lambda: [peer.conditional(low[i], high[i]) for i in range(k_cond)],
            k_cond,
            sizes.conditionals,
        ),
        "probability": (
            lambda: [peer.probability(low[i], high[i]) for i in range(k_prob)],
            k_prob,
            sizes.events,
        ),
        "mode": (lambda: peer.mode_log_density(), 1, 1),
        "sample": (lambda: peer.sample(sizes.samples), sizes.samples, sizes.samples),
    }


def time_peer(peer, x, low, high, plan: Plan, leaves: int) -> dict[str, dict]:
    """Times each query; a query the peer fails on is recorded with its error (and left out of the table)."""
    results = {}
    prefix = plan.peer_prefix[leaves]
    for name, (fn, measured, total) in peer_queries(peer, x, low, high, plan.sizes, prefix).items():
        try:
            results[name] = _scaled(median_ms(fn, 3, plan.budget_s), measured, total)
        except Exception as exc:  # noqa: BLE001 - a peer's own failure is a result to report, not a crash
            results[name] = {"failed": f"{type(exc).__name__}: {exc}"}
            print(f"   {peer.name} failed on {name}: {results[name]['failed']}", flush=True)
    return results


def _scaled(timing: dict, measured: int, total: int) -> dict:
    """A timing of ``measured`` items, extrapolated to ``total``: ``ms`` (wall) and ``cpu_ms``."""
    factor = total / measured
    return {
        "ms": timing["wall_ms"] * factor,
        "cpu_ms": timing["cpu_ms"] * factor,
        "measured": measured,
        "of": total,
        "times_ms": timing["times_ms"],
    }


def check_agreement(circuit, peer, x: np.ndarray, low: np.ndarray, high: np.ndarray) -> dict[str, float]:
    """Max absolute differences between our answers and the peer's on the same model (both exact)."""
    variables = circuit.variables
    rows = x[:200]
    ours_ll = circuit.log_likelihood(torch.from_numpy(rows)).numpy()
    theirs_ll = peer.log_likelihood(rows)
    if isinstance(peer, PyJPTPeer):  # pyjpt's likelihood() leaves out the leaf prior; add it back
        theirs_ll = theirs_ll + peer.leaf_log_prior(rows)
    n_ev = 100
    ours_p = circuit.probability(
        Event.from_bounds(variables, torch.from_numpy(low[:n_ev]), torch.from_numpy(high[:n_ev]))
    ).numpy()
    theirs_p = np.array([peer.probability(low[i], high[i]) for i in range(n_ev)])
    cond_diffs = []
    for i in range(5):  # P(box j | box i): our conditional table vs the peer's conditional model
        j = n_ev + i
        table, _ = circuit.conditional(
            Event.from_bounds(variables, torch.from_numpy(low[i : i + 1]), torch.from_numpy(high[i : i + 1]))
        )
        ours_c = float(
            table.probability(
                Event.from_bounds(
                    variables, torch.from_numpy(low[j : j + 1]), torch.from_numpy(high[j : j + 1])
                )
            )
        )
        cond_diffs.append(abs(ours_c - _peer_conditional_probability(peer, low[i], high[i], low[j], high[j])))
    return {
        "log_likelihood_rows": len(rows),
        "log_likelihood_max_abs_diff": float(np.max(np.abs(ours_ll - theirs_ll))),
        "probability_events": n_ev,
        "probability_max_abs_diff": float(np.max(np.abs(ours_p - theirs_p))),
        "conditional_probability_max_abs_diff": float(max(cond_diffs)),
        "mode_log_density_abs_diff": abs(circuit.mode().log_density - peer.mode_log_density()),
    }


def _peer_conditional_probability(peer, lo_i, hi_i, lo_j, hi_j) -> float:
    if isinstance(peer, ProbabilisticModelPeer):
        model, _ = peer.conditional(lo_i, hi_i)
        return float(model.probability(peer.event(lo_j, hi_j)))
    conditional = peer.conditional(lo_i, hi_i)
    return float(conditional.infer(peer._query(lo_j, hi_j)))


# -- driver -------------------------------------------------------------------------------------------------
def machine_info() -> dict[str, object]:
    cpu = (
        next(
            (
                line.split(":", 1)[1].strip()
                for line in Path("/proc/cpuinfo").read_text().splitlines()
                if line.startswith("model name")
            ),
            platform.processor(),
        )
        if Path("/proc/cpuinfo").exists()
        else ""
    )
    info: dict[str, object] = {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "load_average_start": os.getloadavg(),
    }
    try:
        info["commit"] = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).resolve().parent,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        info["commit"] = "unknown"
    try:
        import importlib.metadata as md

        info["peers"] = {p: md.version(p) for p in ("probabilistic-model", "pyjpt", "random-events")}
    except Exception as exc:  # noqa: BLE001
        info["peers"] = f"unavailable: {exc}"
    return info


def bench_model(
    spec: ModelSpec, plan: Plan, peers_ok: dict[str, str | None], threads: tuple[int, ...]
) -> dict:
    start = time.perf_counter()
    circuit = jpt_circuit(spec)
    built = time.perf_counter()
    table = circuit.table
    compiled = time.perf_counter()
    print(
        f"\n== {spec.name}: {table.num_components} components over {len(circuit.variables)} variables "
        f"(build {built - start:.2f} s, compile {compiled - built:.2f} s, routing tree "
        f"{'yes' if table.routing is not None else 'NO'})",
        flush=True,
    )
    x = circuit.sample(plan.sizes.rows, generator=torch.Generator().manual_seed(spec.seed + 1))
    low_np, high_np = random_boxes(spec, plan.sizes.events, seed=spec.seed + 2)
    low, high = torch.from_numpy(low_np), torch.from_numpy(high_np)
    result: dict = {
        "leaves": spec.num_leaves,
        "components": table.num_components,
        "build_s": built - start,
        "compile_s": compiled - built,
        "routing_tree": table.routing is not None,
        "ours": {},
        "peers": {},
    }
    for t in threads:
        result["ours"][f"{t}_threads"] = time_ours(
            circuit, x, low, high, plan, t, plan.our_prefix.get(spec.num_leaves, {})
        )
    torch.set_num_threads(1)
    if spec.num_leaves in plan.peer_leaves:
        for cls in (ProbabilisticModelPeer, PyJPTPeer):
            if peers_ok.get(cls.name) is not None:
                result["peers"][cls.name] = {"skipped": peers_ok[cls.name]}
                continue
            t0 = time.perf_counter()
            peer = cls(circuit)
            entry = {"convert_s": time.perf_counter() - t0, "exact_conversion": cls.exact}
            try:
                entry["agreement"] = check_agreement(circuit, peer, x.numpy(), low_np, high_np)
            except Exception as exc:  # noqa: BLE001 - reported, not hidden
                entry["agreement"] = {"failed": f"{type(exc).__name__}: {exc}"}
            entry["queries"] = time_peer(peer, x.numpy(), low_np, high_np, plan, spec.num_leaves)
            result["peers"][cls.name] = entry
            print(
                f"   {cls.name}: converted in {entry['convert_s']:.2f} s; agreement {entry['agreement']}",
                flush=True,
            )
    print_model_table(result, threads, with_targets=plan.sizes == Sizes())
    return result


def print_model_table(result: dict, threads: tuple[int, ...], with_targets: bool) -> None:
    """Markdown table: our wall time per thread count (and CPU time on the first), the peers' wall times and
    the ratios peer / ours (wall, first thread count)."""
    peers = [p for p, e in result["peers"].items() if "queries" in e]
    first = f"{threads[0]}_threads"
    head = ["query", "target"] + [f"ours {t}T" for t in threads] + [f"ours {threads[0]}T cpu"]
    head += list(peers) + [f"{p} / ours" for p in peers]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for name, target in TARGETS_MS.items():
        ours = [result["ours"][f"{t}_threads"][name] for t in threads]
        shown = f"{target:g} ms" if with_targets and result["leaves"] <= 100 else "-"
        cells = [name, shown] + [_cell(q) for q in ours] + [_cell(result["ours"][first][name], "cpu_ms")]
        cells += [_cell(result["peers"][p]["queries"][name]) for p in peers]
        cells += [_ratio(result["peers"][p]["queries"][name], ours[0]) for p in peers]
        print("| " + " | ".join(cells) + " |")


def _cell(query: dict, key: str = "ms") -> str:
    """A time; ``*`` marks a total extrapolated from a prefix of the batch."""
    if "failed" in query:
        return "failed"
    ms = query[key]
    text = f"{ms:.3g} ms" if ms < 1e4 else f"{ms / 1e3:.3g} s"
    return text if query["measured"] == query["of"] else f"{text}*"


def _ratio(peer: dict, ours: dict) -> str:
    if "failed" in peer:
        return "-"
    value = peer["ms"] / ours["ms"]
    return f"{value:.2g}x" if value < 10 else f"{value:,.0f}x"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, few repeats")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "core.json")
    parser.add_argument("--no-peers", action="store_true", help="time our engine only")
    parser.add_argument("--threads", default="1,2", help="comma-separated torch thread counts")
    parser.add_argument("--tables-from", type=Path, help="print the tables of a results JSON and exit")
    args = parser.parse_args(argv)
    if args.tables_from:
        report = json.loads(args.tables_from.read_text())
        threads = tuple(int(k.split("_")[0]) for k in report["models"][0]["ours"])
        full = report["plan"]["sizes"] == Sizes().__dict__
        for result in report["models"]:
            print(f"\n{result['leaves']} leaves:\n")
            print_model_table(result, threads, with_targets=full)
        return 0
    plan = QUICK if args.quick else FULL
    threads = tuple(int(t) for t in args.threads.split(","))
    peers_ok = (
        {name: "--no-peers" for name in ("probabilistic-model", "pyjpt")} if args.no_peers else available()
    )
    report = {
        "machine": machine_info(),
        "plan": {
            "quick": args.quick,
            "sizes": plan.sizes.__dict__,
            "repeats": plan.repeats,
            "peer_prefix": {str(k): v for k, v in plan.peer_prefix.items()},
        },
        "targets_ms": TARGETS_MS,
        "models": [],
    }
    for spec in plan.models:
        report["models"].append(bench_model(spec, plan, peers_ok, threads))
        _write(args.out, report)  # after every model, so that a long run leaves its results behind
    print(f"\nwrote {args.out}")
    return 0


def _write(path: Path, report: dict) -> None:
    report["machine"]["load_average_end"] = os.getloadavg()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=1, default=str))


if __name__ == "__main__":
    raise SystemExit(main())
