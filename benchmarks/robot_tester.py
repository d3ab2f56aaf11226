"""Speed and agreement of the robot tester, one CPU thread.

Measures: full-robot collision checks per second (bundled primitives and real meshes; batched and one at a
time), base plans (both legs' shortest paths) and path sweeps per second, one-plan and batched plan tests,
per-stage pass rates and first failing stages in both worlds, the share of open-world successes the
apartment excludes (and by which stage), mirror symmetry (a plan against its mirror image), the effect of
solving the torso lift with the arm, and the verdict agreement of the bundled model with the real-mesh model
(when ../shared is present). Prints a table, writes benchmarks/results/robot_tester.json and draws
docs/robot_worlds.png.

    PYTHONPATH=. python benchmarks/robot_tester.py [--plans 2000] [--crosscheck 300]
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import platform
import statistics
import time
from pathlib import Path

import torch

from robot.geometry.collision import CollisionChecker
from robot.model.pr2 import load_robot
from robot.tester.plans import OPEN_PLAN_SPACE, Plans, remap
from robot.tester.render import render_panels
from robot.tester.scene import PlanBatch
from robot.tester.tester import Tester
from robot.worlds.loader import load_world

ROOT = Path(__file__).resolve().parents[1]
REAL_URDF = ROOT.parent / "shared" / "pr2_description" / "pr2.urdf"
DTYPE = torch.float64


def _timed(fn, repeat: int = 3) -> float:
    """Least CPU time of this process over ``repeat`` calls (s). On one torch thread that is the time the
    work takes on one core, whatever else the (shared) machine runs; wall time would count waiting too."""
    best = float("inf")
    for _ in range(repeat):
        start = time.process_time()
        fn()
        best = min(best, time.process_time() - start)
    return best


def grasp_configurations(tester: Tester, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """IK grasp configurations at random counter approaches: the near-contact case the tester checks."""
    plans = OPEN_PLAN_SPACE.sample(n, seed=7)
    base = torch.cat([plans.counter_xy, torch.zeros(n, 1, dtype=DTYPE)], 1)
    milk = torch.tensor(tester.world.object.position, dtype=DTYPE).expand(n, 3)
    reach = tester.scene.reach.solve(plans.arm, milk, base)
    return reach.q, base


def transfer(q: torch.Tensor, source, target) -> torch.Tensor:
    """Configurations of ``source`` [B, n] as configurations of ``target`` (same joint names; the
    target's other joints at its default configuration)."""
    out = target.default_configuration().expand(q.shape[0], -1).clone()
    for i, name in enumerate(source.joint_names):
        if name in target.joint_names:
            out[:, target.joint_index(name)] = q[:, i]
    return out


def collision_rates(model, world, q, base) -> dict:
    checker = CollisionChecker(model, world.boxes)
    n = q.shape[0]
    batched = _timed(lambda: checker.check(q, base))
    singles = [_timed(lambda i=i: checker.check(q[i : i + 1], base[i : i + 1]), repeat=1) for i in range(50)]
    contact = checker.check(q, base).in_collision.double().mean().item()
    return {
        "configurations": n,
        "batched_checks_per_s": n / batched,
        "single_check_ms": 1e3 * statistics.median(singles),
        "fraction_in_collision": contact,
    }


def stage_rates(report) -> dict:
    rates = {s: report.stage_passed[:, k].double().mean().item() for k, s in enumerate(report.stage_names)}
    rates["passed"] = report.passed.double().mean().item()
    return rates


def first_failing(report) -> dict:
    """Plans per first failing stage ("passed" for None), in stage order."""
    counts = collections.Counter(report.first_failing_stage)
    return {name: counts.get(name, 0) for name in report.stage_names} | {"passed": counts.get(None, 0)}


def excluded(open_report, other_report) -> dict:
    """Of the plans that pass in the open world, the share that fail in the other world, and by stage."""
    feasible = open_report.passed.nonzero().flatten().tolist()
    stages = collections.Counter(other_report.first_failing_stage[i] for i in feasible if not other_report.passed[i])
    return {"open_feasible": len(feasible), "excluded": sum(stages.values()),
            "excluded_share": sum(stages.values()) / max(len(feasible), 1), "by_stage": dict(stages)}


def mirror_agreement(tester, plans, report) -> dict:
    """The plans' mirror images (y -> -y, the other arm) in the open world, which is symmetric about y = 0."""
    flip = torch.tensor([1.0, -1.0], dtype=DTYPE)
    mirror = tester.test(Plans(plans.counter_xy * flip, plans.table_xy * flip, 1 - plans.arm))
    same = (report.passed == mirror.passed) & (report.z == mirror.z)
    same &= torch.tensor([a == b for a, b in zip(report.first_failing_stage, mirror.first_failing_stage, strict=True)])
    flips = {s: int((report.stage_passed[:, k] != mirror.stage_passed[:, k]).sum()) for k, s in
             enumerate(report.stage_names)}
    return {"plans": len(plans), "agreement": same.double().mean().item(), "stage_flips": flips}


def torso_effect(model, world, plans, report) -> dict:
    """The same plans with the torso lift solved in the arm IK (``Tester(torso_ik=True)``)."""
    torso = Tester(world, model, torso_ik=True).test(plans)
    gained = {s: int((~report.stage_passed[:, k] & torso.stage_passed[:, k]).sum()) for k, s in
              enumerate(report.stage_names)}
    lost = {s: int((report.stage_passed[:, k] & ~torso.stage_passed[:, k]).sum()) for k, s in
            enumerate(report.stage_names)}
    return {"passed_fixed_torso": report.passed.double().mean().item(),
            "passed_torso_ik": torso.passed.double().mean().item(),
            "verdicts_changed": int((report.passed != torso.passed).sum()),
            "stage_gained": gained, "stage_lost": lost, "stage_pass_rates_torso_ik": stage_rates(torso)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plans", type=int, default=2000, help="plans in the batched test")
    parser.add_argument("--crosscheck", type=int, default=300, help="plans in the bundled/real comparison")
    args = parser.parse_args()
    torch.set_num_threads(1)

    bundled = load_robot()
    open_world, apartment = load_world("open"), load_world("apartment")
    tester = Tester(open_world, bundled)
    q, base = grasp_configurations(tester, 500)
    results = {
        "machine": platform.processor() or platform.machine(),
        "threads": 1,
        "load_average_at_start": os.getloadavg()[0],
        "timing": "CPU time of the process (one torch thread), best of 3 where repeated",
        "collision": {"bundled": collision_rates(bundled, open_world, q, base)},
    }
    carry = tester.scene.carry.expand(500, -1)
    results["collision"]["bundled_carry_pose"] = collision_rates(bundled, open_world, carry, base)
    if REAL_URDF.is_file():
        real = load_robot(REAL_URDF)
        results["collision"]["real_meshes"] = collision_rates(real, open_world, transfer(q, bundled, real), base)

    plans = OPEN_PLAN_SPACE.sample(args.plans, seed=0)
    base = tester.scene.base
    base.plan(plans[:50])
    results["base_plans_per_s"] = len(plans) / _timed(lambda: base.plan(plans))
    routes = base.to_table["left"].roadmap.routes(plans.table_xy, plans.counter_xy)  # the longer leg's paths
    sweep = _timed(lambda: base.to_table["left"].sweep(routes.waypoints))
    results["path_sweeps_per_s"] = len(plans) / sweep

    singles = [_timed(lambda i=i: tester.test(plans[i]), repeat=1) for i in range(40)]
    start = time.process_time()
    report = tester.test(plans)
    batch_cpu = time.process_time() - start
    apartment_report = Tester(apartment, bundled).test(remap(plans, "open", "apartment"))
    results["tester"] = {
        "single_plan_median_ms": 1e3 * statistics.median(singles),
        "batch_plans": len(plans),
        "batch_cpu_seconds": batch_cpu,
        "batch_ms_per_plan": 1e3 * batch_cpu / len(plans),
        "batch_wall_seconds": report.seconds,
    }
    results["stage_pass_rates"] = {"open": stage_rates(report), "apartment": stage_rates(apartment_report)}
    results["first_failing_stage"] = {"open": first_failing(report), "apartment": first_failing(apartment_report)}
    results["apartment_excludes"] = excluded(report, apartment_report)
    results["mirror"] = mirror_agreement(tester, plans, report)
    results["torso"] = torso_effect(bundled, open_world, plans, report)

    if REAL_URDF.is_file() and args.crosscheck:
        subset = plans[: args.crosscheck]
        real_report = Tester(open_world, real).test(subset)
        same_verdict = (real_report.passed == report.passed[: args.crosscheck]).double().mean().item()
        same_stage = sum(
            a == b
            for a, b in zip(real_report.first_failing_stage, report.first_failing_stage[: args.crosscheck], strict=True)
        )
        per_stage = (real_report.stage_passed == report.stage_passed[: args.crosscheck]).double().mean(0)
        results["crosscheck"] = {
            "plans": len(subset),
            "verdict_agreement": same_verdict,
            "passed_bundled": report.passed[: args.crosscheck].double().mean().item(),
            "passed_real": real_report.passed.double().mean().item(),
            "stage_agreement": dict(zip(report.stage_names, per_stage.tolist(), strict=True)),
            "first_failing_stage_agreement": same_stage / len(subset),
            "real_mesh_batch_ms_per_plan": 1e3 * real_report.seconds_per_plan,
        }

    shown = 150
    moved = remap(plans[:shown], "open", "apartment")
    render_panels(
        [(open_world, plans[:shown], report), (apartment, moved, apartment_report)],
        ROOT / "docs" / "robot_worlds.png",
        paths=[PlanBatch(plans[:shown], tester.scene).path,
               PlanBatch(moved, Tester(apartment, bundled).scene).path],
    )
    out = ROOT / "benchmarks" / "results" / "robot_tester.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2))
    _print(results)


def _print(results: dict) -> None:
    print(f"{'measure':58s} value")
    for name, row in results["collision"].items():
        print(f"{'collision checks/s, batched (' + name + ')':58s} {row['batched_checks_per_s']:12.0f}")
        print(f"collision check, one configuration ({name}), median ms   {row['single_check_ms']:12.2f}")
    print(f"{'base plans/s (both legs, batched)':58s} {results['base_plans_per_s']:12.0f}")
    print(f"{'path sweeps/s (planned counter -> table paths, batched)':58s} {results['path_sweeps_per_s']:12.0f}")
    t = results["tester"]
    print(f"{'plan test, one plan, median ms':58s} {t['single_plan_median_ms']:12.1f}")
    print(f"{'plan test, batch of ' + str(t['batch_plans']) + ', ms/plan':58s} {t['batch_ms_per_plan']:12.1f}")
    for world, rates in results["stage_pass_rates"].items():
        print(f"pass rates {world:10s} " + " ".join(f"{k}={v:.3f}" for k, v in rates.items()))
    for world, counts in results["first_failing_stage"].items():
        print(f"first failing {world:10s} " + " ".join(f"{k}={v}" for k, v in counts.items()))
    e = results["apartment_excludes"]
    print(f"apartment excludes {e['excluded']} of {e['open_feasible']} open-world successes: {e['by_stage']}")
    m = results["mirror"]
    print(f"mirror images agree on {m['agreement']:.2%} of {m['plans']} plans; stage flips {m['stage_flips']}")
    torso = results["torso"]
    print(f"torso IK: passed {torso['passed_fixed_torso']:.3f} -> {torso['passed_torso_ik']:.3f}, "
          f"{torso['verdicts_changed']} verdicts change; gained {torso['stage_gained']}, lost {torso['stage_lost']}")
    if "crosscheck" in results:
        c = results["crosscheck"]
        print(
            f"bundled vs real meshes on {c['plans']} plans: verdicts agree {c['verdict_agreement']:.1%}, "
            f"first failing stage agrees {c['first_failing_stage_agreement']:.1%}"
        )
        print("  per stage: " + " ".join(f"{k}={v:.3f}" for k, v in c["stage_agreement"].items()))


if __name__ == "__main__":
    main()
