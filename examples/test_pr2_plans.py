"""Test pick-and-place plans with the PR2 tester (kinematics + FCL collision checks) and draw them.

Run: ``.venv/bin/python examples/test_pr2_plans.py [--out build/example_plans.png]``

Four hand-written plans in the apartment (one that passes, one whose table approach is too far from the
target for the arm, one whose counter approach is too far from the milk, one that is not a valid plan),
then 500 sampled open-world plans remapped into the apartment, tested as one batch.
"""

from __future__ import annotations

import argparse
import math

from robot.tester.plans import OPEN_PLAN_SPACE, Plans, remap
from robot.tester.render import render
from robot.tester.tester import Tester


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="build/example_plans.png", help="PNG to write (default: %(default)s)")
    args = parser.parse_args()

    tester = Tester("apartment")
    plans = Plans.from_records([
        {"counter_x": 1.59, "counter_y": 2.73, "table_x": 4.21, "table_y": 3.88, "arm": "right"},
        {"counter_x": 1.59, "counter_y": 2.73, "table_x": 3.60, "table_y": 4.00, "arm": "right"},
        {"counter_x": 1.30, "counter_y": 2.60, "table_x": 4.21, "table_y": 3.88, "arm": "left"},
        {"counter_x": math.nan, "counter_y": 2.73, "table_x": 4.21, "table_y": 3.88, "arm": "up"},
    ])
    report = tester.test(plans)
    for i, plan in enumerate(plans.to_records()):
        verdict = "passed" if report.passed[i] else f"failed at {report.first_failing_stage[i]}"
        print(f"plan {i}: {plan}")
        if report.reason[i] is not None:
            print(f"  rejected: {report.reason[i]}")
            continue
        clearance = ", ".join(
            f"{stage} {float(c):+.3f} m" for stage, c in zip(report.clearance_stages, report.clearance[i], strict=True)
        )
        print(f"  {verdict}; clearances {clearance}; final height z = {float(report.z[i]):.2f} m")

    sampled = remap(OPEN_PLAN_SPACE.sample(500, seed=0), "open", "apartment")
    batch = tester.test(sampled)
    counts = {stage: batch.first_failing_stage.count(stage) for stage in batch.stage_names}
    print(f"\n500 sampled plans: {int(batch.passed.sum())} passed in {batch.seconds:.2f} s "
          f"({1e3 * batch.seconds_per_plan:.1f} ms per plan); first failing stage: {counts}")
    shown = sampled[:60]  # a readable picture: 60 of them, same verdicts (a plan's verdict is batch-independent)
    print(f"wrote {render(tester.world, args.out, shown, tester.test(shown))}")


if __name__ == "__main__":
    main()
