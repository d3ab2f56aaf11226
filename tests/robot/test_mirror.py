"""Mirror symmetry: the open world is symmetric about y = 0, so a plan and its mirror image (y -> -y, the
other arm) must get the same verdict, first failing stage and z, up to what the bundled model's own
left/right asymmetry decides near contact: its primitives enclose the real PR2's meshes, which are the same
meshes for both arms placed at mirrored frames, not mirror images, so the two arms' boxes differ by up to
2 mm. The kinematics itself is mirror-exact (tests/robot/test_kinematics_ik.py), and so are the IK starts."""

import collections

import pytest
import torch

from robot.model.pr2 import ARM_MIRROR, load_robot
from robot.tester.plans import OPEN_PLAN_SPACE, Plans
from robot.tester.scene import PlanBatch
from robot.tester.tester import Tester
from robot.worlds.loader import load_world

DTYPE = torch.float64
FLIP = torch.tensor([1.0, -1.0], dtype=DTYPE)


def mirrored(plans: Plans) -> Plans:
    return Plans(plans.counter_xy * FLIP, plans.table_xy * FLIP, 1 - plans.arm)


@pytest.fixture(scope="module")
def tester():
    return Tester("open", load_robot())


def test_the_open_world_is_symmetric_about_y_0():
    world = load_world("open")
    boxes = {(b.center[0], b.center[1], b.center[2], b.size, b.yaw) for b in world.boxes}
    assert boxes == {(x, -y, z, size, -yaw) for x, y, z, size, yaw in boxes}
    assert world.robot_start[1] == 0.0 and world.object.position[1] == 0.0 and world.target[1] == 0.0


def test_the_right_arm_starts_its_ik_from_the_mirror_images_of_the_left_arm_starts(tester):
    model, reach = tester.model, tester.scene.reach
    starts = reach._starts
    left, right = starts["left"][:, model.arm_indices("left")], starts["right"][:, model.arm_indices("right")]
    assert torch.equal(right, left * torch.tensor(ARM_MIRROR, dtype=DTYPE))


def test_a_plan_and_its_mirror_image_get_the_same_verdict_stage_and_z(tester):
    """At least 99.5% of 2,000 plans agree; every other one is an arm stage whose passing configuration,
    mirrored, touches the robot itself (the arms' primitives differ by a few mm) and nothing in the world."""
    plans = OPEN_PLAN_SPACE.sample(2000, seed=9)
    report, mirror = tester.test(plans), tester.test(mirrored(plans))
    same = (report.passed == mirror.passed) & (report.z == mirror.z)
    same &= torch.tensor([a == b for a, b in zip(report.first_failing_stage, mirror.first_failing_stage, strict=True)])
    differing = (~same).nonzero().flatten()
    assert len(differing) <= 0.005 * len(plans)
    reasons = collections.Counter()
    if len(differing):
        rows = differing
        sides = (PlanBatch(plans[rows], tester.scene), PlanBatch(mirrored(plans)[rows], tester.scene))
        stage_rows = {"grasp": sides[0].counter, "place": sides[0].table}
        for j, i in enumerate(rows.tolist()):
            flipped = [s for k, s in enumerate(report.stage_names)
                       if report.stage_passed[i, k] != mirror.stage_passed[i, k]]
            assert set(flipped) <= set(stage_rows), f"plan {i}: {flipped} flip"
            for stage in flipped:
                row = range(2 * len(rows))[stage_rows[stage]][j]
                passing, failing = sides if bool(sides[0].reach.ok[row]) else sides[::-1]
                q = _mirror_configuration(tester, passing.reach.q[row], int(passing.plans.arm[j]))
                check = tester.scene.checker.check(q[None], failing.bases[row : row + 1])
                assert bool(check.self_collision[0]) and not bool(check.world_collision[0]), f"plan {i}: {stage}"
                reasons[f"{stage}: self collision on one side"] += 1
    print(f"mirror: {len(plans) - len(differing)} of {len(plans)} agree; the others: {dict(reasons)}")


def _mirror_configuration(tester, q: torch.Tensor, arm: int) -> torch.Tensor:
    """[n] the mirror image of a configuration that moves arm ``arm``'s joints: the other arm's joints with
    the mirrored values, the rest of the carry pose as it is."""
    model = tester.model
    out = tester.scene.carry.clone()
    source, target = ("left", "right") if arm == 0 else ("right", "left")
    out[model.arm_indices(target)] = q[model.arm_indices(source)] * torch.tensor(ARM_MIRROR, dtype=DTYPE)
    return out
