"""Throughput of the PR2 model: loading, batched FK (all collision links), arm FK, arm IK and side grasps.

Per-core figures (torch.set_num_threads(1)); each timing is the median of several repeats. Prints a table
and writes benchmarks/results/robot_kinematics.json.

    PYTHONPATH=. python benchmarks/robot_kinematics.py
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import torch

from robot.model.ik import solve_arm_ik, solve_side_grasp_ik
from robot.model.kinematics import link_poses
from robot.model.pr2 import load_robot

RESULTS = Path(__file__).resolve().parent / "results" / "robot_kinematics.json"
REAL_URDF = Path(__file__).resolve().parents[1].parent / "shared" / "pr2_description" / "pr2.urdf"


def median_seconds(run, repeats: int) -> float:
    run()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def random_configurations(model, batch: int, seed: int) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    low, high = model.joint_limits.T
    q = low + torch.rand(batch, model.n_joints, generator=generator, dtype=torch.float64) * (high - low)
    torso = model.joint_index("torso_lift_joint")
    q[:, torso] = model.default_configuration()[torso]
    return q


def counter_cartons(count_x: int = 25, count_y: int = 40):
    """Carton positions on a grid in front of the base (x 0.4..0.9 m, y -0.5..0.5 m, z 1.01 m)."""
    x, y = torch.meshgrid(torch.linspace(0.4, 0.9, count_x, dtype=torch.float64),
                          torch.linspace(-0.5, 0.5, count_y, dtype=torch.float64), indexing="ij")
    return torch.stack([x.flatten(), y.flatten(), torch.full((x.numel(),), 1.01, dtype=torch.float64)], 1)


def main() -> None:
    argparse.ArgumentParser(description=__doc__).parse_args()
    torch.set_num_threads(1)
    rows = []
    rows.append({"what": "load_robot() bundled", "batch": 1,
                 "seconds": median_seconds(lambda: load_robot(), 5)})
    if REAL_URDF.is_file():
        rows.append({"what": "load_robot(real pr2.urdf)", "batch": 1,
                     "seconds": median_seconds(lambda: load_robot(REAL_URDF), 5)})
    model = load_robot()
    for batch in (1, 100, 1000, 10000):
        q = random_configurations(model, batch, seed=0)
        base = torch.zeros(batch, 3, dtype=torch.float64)
        rows.append({"what": "link_poses (36 frames)", "batch": batch,
                     "seconds": median_seconds(lambda q=q, base=base: link_poses(model, q, base), 5)})
    arm = model.arm_chain("left")
    for batch in (1000, 10000):
        q = torch.rand(batch, 7, dtype=torch.float64)
        q_array = q.numpy()
        rows.append({"what": "arm FK + Jacobian (SerialKinematics, compiled)", "batch": batch,
                     "seconds": median_seconds(lambda q=q_array: arm.kinematics.forward(q), 5)})
        seconds = median_seconds(lambda q=q: arm.serial.jacobian_tensor(q, ret_eef_pose=True), 3)
        rows.append({"what": "arm FK + Jacobian (pytorch-kinematics)", "batch": batch, "seconds": seconds})
    q = random_configurations(model, 1000, seed=1)
    base = torch.randn(1000, 3, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    for side in ("left", "right"):
        target = link_poses(model, q, base, frames=[model.tool_frames[side]])[model.tool_frames[side]]
        for seeds in (4, 8):
            result = solve_arm_ik(model, side, target, base, num_seeds=seeds)
            seconds = median_seconds(
                lambda t=target, s=seeds, a=side: solve_arm_ik(model, a, t, base, num_seeds=s), 3)
            rows.append({"what": f"solve_arm_ik {side}, reachable random targets, {seeds} seeds",
                         "batch": 1000, "seconds": seconds,
                         "success_rate": result.success.double().mean().item()})
    cartons = counter_cartons()
    zeros = torch.zeros(len(cartons), 3, dtype=torch.float64)
    for side in ("left", "right"):
        grasp = solve_side_grasp_ik(model, side, cartons, zeros)
        seconds = median_seconds(lambda a=side: solve_side_grasp_ik(model, a, cartons, zeros), 3)
        rows.append({"what": f"solve_side_grasp_ik {side}, counter grid (5 yaws)", "batch": len(cartons),
                     "seconds": seconds, "success_rate": grasp.ik.success.double().mean().item()})
    for row in rows:
        row["per_second"] = row["batch"] / row["seconds"]
    print(f"{'what':58s} {'batch':>6s} {'seconds':>9s} {'items/s':>10s} {'success':>8s}")
    for row in rows:
        success = f"{row['success_rate']:.3f}" if "success_rate" in row else ""
        print(f"{row['what']:58s} {row['batch']:6d} {row['seconds']:9.4f} {row['per_second']:10.0f} "
              f"{success:>8s}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        "threads": 1, "torch": torch.__version__, "machine": platform.machine(),
        "processor": platform.processor(), "results": rows}, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
