"""Arm IK of the bundled PR2: solutions verified by FK, limits, determinism, side grasps, fast arm FK."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from model_fixtures import bundled_model
from scipy.spatial.transform import Rotation

from robot.errors import RobotModelError
from robot.model.ik import pose_error, solve_arm_ik, solve_side_grasp_ik
from robot.model.kinematics import link_poses
from robot.model.pr2 import ARM_MIRROR


def reachable_targets(model, arm: str, batch: int, seed: int, any_torso: bool = False):
    """Tool poses of random in-limit configurations (torso at the plan height, or anywhere in its range with
    ``any_torso``): IK targets known reachable."""
    generator = torch.Generator().manual_seed(seed)
    low, high = model.joint_limits.T
    q = low + torch.rand(batch, model.n_joints, generator=generator, dtype=torch.float64) * (high - low)
    if not any_torso:
        torso = model.joint_index("torso_lift_joint")
        q[:, torso] = model.default_configuration()[torso]
    base = torch.randn(batch, 3, generator=generator, dtype=torch.float64)
    return link_poses(model, q, base, frames=[model.tool_frames[arm]])[model.tool_frames[arm]], base


@pytest.mark.parametrize("arm", ["left", "right"])
def test_ik_solutions_reach_their_targets_by_fk_within_the_limits(arm):
    model = bundled_model()
    target, base = reachable_targets(model, arm, 200, seed=11)
    result = solve_arm_ik(model, arm, target, base)
    assert result.success.double().mean() >= 0.97
    reached = link_poses(model, result.q, base, frames=[model.tool_frames[arm]])[model.tool_frames[arm]]
    torch.testing.assert_close(result.tool_pose, reached, rtol=0, atol=1e-12)
    error = torch.from_numpy(pose_error(reached, target))
    torch.testing.assert_close(error[:, :3].norm(dim=1), result.position_error, rtol=0, atol=1e-9)
    torch.testing.assert_close(error[:, 3:].norm(dim=1), result.orientation_error, rtol=0, atol=1e-9)
    assert (result.position_error[result.success] <= 0.01).all()
    assert (result.orientation_error[result.success] <= 0.1).all()
    assert (result.q >= model.joint_limits[:, 0]).all() and (result.q <= model.joint_limits[:, 1]).all()


def test_ik_changes_only_the_chosen_arm():
    model = bundled_model()
    target, base = reachable_targets(model, "left", 20, seed=12)
    q_start = model.default_configuration().expand(20, -1).clone()
    q_start[:, model.joint_index("head_pan_joint")] = 0.4
    result = solve_arm_ik(model, "left", target, base, q_start)
    others = [i for i in range(model.n_joints) if i not in model.arm_indices("left")]
    torch.testing.assert_close(result.q[:, others], q_start[:, others], rtol=0, atol=0)


def test_ik_is_deterministic_for_a_seed():
    model = bundled_model()
    target, base = reachable_targets(model, "right", 30, seed=13)
    first = solve_arm_ik(model, "right", target, base, seed=3)
    again = solve_arm_ik(model, "right", target, base, seed=3)
    torch.testing.assert_close(first.q, again.q, rtol=0, atol=0)
    assert torch.equal(first.success, again.success)


def test_unreachable_targets_fail_honestly():
    model = bundled_model()
    target, base = reachable_targets(model, "left", 4, seed=14)
    target[:, :3, 3] += 3.0  # 5 m away from the base: far beyond the arm's 0.9 m reach
    result = solve_arm_ik(model, "left", target, base, num_seeds=2, max_iterations=20)
    assert not result.success.any() and (result.position_error > 1.0).all()


def test_side_grasp_of_a_counter_carton_is_reachable_with_both_arms():
    model = bundled_model()
    carton = torch.tensor([[0.6, 0.1, 1.01], [0.55, -0.15, 0.9]], dtype=torch.float64)
    base = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], dtype=torch.float64)
    for arm in ("left", "right"):
        grasp = solve_side_grasp_ik(model, arm, carton, base)
        assert grasp.ik.success.all()
        tool = link_poses(model, grasp.ik.q, base, frames=[model.tool_frames[arm]])[model.tool_frames[arm]]
        assert (tool[:, :3, 3] - carton).norm(dim=1).max() <= 0.01
        heading = torch.stack([grasp.approach_yaw.cos(), grasp.approach_yaw.sin()], 1)
        assert (tool[:, :2, 0] * heading).sum(1).min() >= math.cos(0.1)  # tool x along the approach
        assert tool[:, 2, 0].abs().max() <= math.sin(0.1)  # ... and horizontal


def test_side_grasp_yaw_freedom_is_used_only_when_needed():
    model = bundled_model()
    carton = torch.tensor([[0.6, 0.0, 1.01], [0.45, 0.55, 1.01]], dtype=torch.float64)
    base = torch.zeros(2, 3, dtype=torch.float64)
    only_straight = solve_side_grasp_ik(model, "left", carton, base, yaw_offsets=(0.0,))
    free = solve_side_grasp_ik(model, "left", carton, base)
    assert free.ik.success.sum() >= only_straight.ik.success.sum()
    straight = torch.atan2(carton[:, 1], carton[:, 0])
    solved_straight = only_straight.ik.success
    torch.testing.assert_close(free.approach_yaw[solved_straight], straight[solved_straight])


def test_arm_fast_kinematics_equals_pytorch_kinematics():
    model = bundled_model()
    for arm in ("left", "right"):
        chain = model.arm_chain(arm)
        generator = torch.Generator().manual_seed(15)
        q = torch.rand(50, 7, generator=generator, dtype=torch.float64) * 6 - 3
        jacobian, pose = chain.serial.jacobian_tensor(q, ret_eef_pose=True)
        fast_pose, fast_jacobian = chain.kinematics.forward(q.numpy())
        torch.testing.assert_close(torch.from_numpy(fast_pose), pose, rtol=0, atol=1e-12)
        torch.testing.assert_close(torch.from_numpy(fast_jacobian), jacobian, rtol=0, atol=1e-12)


unit = st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: sum(x * x for x in v) > 1e-2)
angles = st.one_of(st.floats(0, math.pi), st.sampled_from([0.0, 1e-9, 1e-5, math.pi - 1e-5, math.pi - 1e-9]))


@given(unit, angles, unit, st.floats(0, math.pi))
def test_pose_error_rotation_is_the_log_map_taking_current_to_target(axis, angle, other_axis, other_angle):
    axis, other_axis = np.array(axis) / np.linalg.norm(axis), np.array(other_axis) / np.linalg.norm(other_axis)
    current = np.eye(4)[None].copy()
    current[0, :3, :3] = Rotation.from_rotvec(other_axis * other_angle).as_matrix()
    target = current.copy()
    target[0, :3, :3] = Rotation.from_rotvec(axis * angle).as_matrix() @ current[0, :3, :3]
    target[0, :3, 3] = [0.1, -0.2, 0.3]
    error = pose_error(current, target)[0]
    np.testing.assert_allclose(error[:3], [0.1, -0.2, 0.3], rtol=0, atol=1e-15)
    assert np.linalg.norm(error[3:]) == pytest.approx(angle, abs=1e-7)
    # exp(error) @ current = target (both signs of the axis are right at exactly pi)
    np.testing.assert_allclose(Rotation.from_rotvec(error[3:]).as_matrix() @ current[0, :3, :3], target[0, :3, :3],
                               rtol=0, atol=1e-7)
    if angle < math.pi - 1e-3:
        np.testing.assert_allclose(error[3:], axis * angle, rtol=0, atol=1e-9)


def test_bad_ik_arguments_are_named():
    model = bundled_model()
    target, base = reachable_targets(model, "left", 2, seed=16)
    with pytest.raises(RobotModelError, match="arm must be one of"):
        solve_arm_ik(model, "middle", target, base)
    with pytest.raises(RobotModelError, match="^base must have shape"):
        solve_arm_ik(model, "left", target, base[:1])
    with pytest.raises(RobotModelError, match="^target must have shape"):
        solve_arm_ik(model, "left", target[:, :3], base)


@pytest.mark.parametrize("arm", ["left", "right"])
def test_ik_with_the_torso_lift_reaches_by_fk_within_the_urdf_limits(arm):
    model = bundled_model()
    target, base = reachable_targets(model, arm, 200, seed=12, any_torso=True)
    result = solve_arm_ik(model, arm, target, base, torso=True)
    fixed = solve_arm_ik(model, arm, target, base)  # the torso at the plan height cannot reach all of them
    assert result.success.double().mean() >= 0.9 >= fixed.success.double().mean() + 0.1
    reached = link_poses(model, result.q, base, frames=[model.tool_frames[arm]])[model.tool_frames[arm]]
    torch.testing.assert_close(result.tool_pose, reached, rtol=0, atol=1e-12)
    torso = result.q[:, model.joint_index("torso_lift_joint")]
    assert (torso >= 0.0).all() and (torso <= 0.33).all() and torso.std() > 0.01  # it moved, within 0 .. 0.33
    others = [i for i in range(model.n_joints) if i not in model.arm_indices(arm, torso=True)]
    torch.testing.assert_close(result.q[:, others], model.default_configuration().expand(200, -1)[:, others])


def test_mirrored_targets_from_mirrored_starts_give_mirrored_solutions():
    """The PR2's arms are mirror images (y -> -y): the right arm's IK of the mirrored target from the mirrored
    start is the mirror image of the left arm's."""
    model = bundled_model()
    target, base = reachable_targets(model, "left", 100, seed=13)
    flip = torch.diag(torch.tensor([1.0, -1.0, 1.0, 1.0], dtype=torch.float64))
    mirrored_target = flip @ target @ flip
    mirrored_base = base * torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64)
    sign = torch.tensor(ARM_MIRROR, dtype=torch.float64)
    left = solve_arm_ik(model, "left", target, base, num_seeds=1)
    start = model.default_configuration().expand(100, -1).clone()
    right = solve_arm_ik(model, "right", mirrored_target, mirrored_base, start, num_seeds=1)
    assert torch.equal(left.success, right.success)
    torch.testing.assert_close(right.q[:, model.arm_indices("right")], left.q[:, model.arm_indices("left")] * sign,
                               rtol=0, atol=1e-9)
