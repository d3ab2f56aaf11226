"""Speed and agreement of the robot tester, one CPU thread.

Measures: full-robot collision checks per second (bundled primitives and real meshes; batched and one at a
time), path sweeps per second, one-plan and batched plan tests, per-stage pass rates in both worlds, and
the verdict agreement of the bundled model with the real-mesh model (when ../shared is present). Prints a
table, writes benchmarks/results/robot_tester.json and draws docs/robot_worlds.png.

    PYTHONPATH=. python benchmarks/robot_tester.py [--plans 1000] [--crosscheck 300]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import torch

from robot.geometry.collision import CollisionChecker
from robot.model.pr2 import load_robot
from robot.tester.plans import OPEN_PLAN_SPACE, remap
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plans", type=int, default=1000, help="plans in the batched test")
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
    waypoints = PlanBatch(plans, tester.scene).waypoints
    yaw = torch.zeros(len(plans), dtype=DTYPE)
    sweep = _timed(lambda: tester.scene.sweeper.check(waypoints, yaw, yaw))
    results["path_sweeps_per_s"] = len(plans) / sweep

    singles = [_timed(lambda i=i: tester.test(plans[i]), repeat=1) for i in range(20)]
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
    render_panels(
        [
            (open_world, plans[:shown], report),
            (apartment, remap(plans[:shown], "open", "apartment"), apartment_report),
        ],
        ROOT / "docs" / "robot_worlds.png",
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
    print(f"{'path sweeps/s (batched)':58s} {results['path_sweeps_per_s']:12.0f}")
    t = results["tester"]
    print(f"{'plan test, one plan, median ms':58s} {t['single_plan_median_ms']:12.1f}")
    print(f"{'plan test, batch of ' + str(t['batch_plans']) + ', ms/plan':58s} {t['batch_ms_per_plan']:12.1f}")
    for world, rates in results["stage_pass_rates"].items():
        print(f"pass rates {world:10s} " + " ".join(f"{k}={v:.3f}" for k, v in rates.items()))
    if "crosscheck" in results:
        c = results["crosscheck"]
        print(
            f"bundled vs real meshes on {c['plans']} plans: verdicts agree {c['verdict_agreement']:.1%}, "
            f"first failing stage agrees {c['first_failing_stage_agreement']:.1%}"
        )
        print("  per stage: " + " ".join(f"{k}={v:.3f}" for k, v in c["stage_agreement"].items()))


if __name__ == "__main__":
    main()
