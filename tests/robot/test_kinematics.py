"""Forward kinematics, base transforms and side-grasp poses of the bundled PR2."""

import math

import pytest
import torch
from model_fixtures import bundled_model

from robot.errors import RobotModelError
from robot.model.kinematics import approach_yaw_towards, base_transform, link_poses, pose_frames, side_grasp_pose


def random_configurations(model, batch: int, seed: int) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    low, high = model.joint_limits.T
    return low + torch.rand(batch, model.n_joints, generator=generator, dtype=torch.float64) * (high - low)


def test_link_poses_cover_every_collision_link_and_both_tool_frames():
    bundled = bundled_model()
    poses = link_poses(bundled, bundled.default_configuration().expand(3, -1), torch.zeros(3, 3))
    assert set(poses) == set(bundled.collision_shapes) | {"l_gripper_tool_frame", "r_gripper_tool_frame"}
    assert list(poses) == pose_frames(bundled)
    for pose in poses.values():
        assert pose.shape == (3, 4, 4) and pose.dtype == torch.float64


def test_moving_the_base_moves_every_link_rigidly():
    bundled = bundled_model()
    q = random_configurations(bundled, 16, seed=1)
    generator = torch.Generator().manual_seed(2)
    base = torch.randn(16, 3, generator=generator, dtype=torch.float64)
    at_origin = link_poses(bundled, q, torch.zeros(16, 3))
    moved = link_poses(bundled, q, base)
    world_base = base_transform(base)
    for name, pose in moved.items():
        torch.testing.assert_close(pose, world_base @ at_origin[name], rtol=0, atol=1e-12)


def test_base_transform_is_a_planar_rigid_motion():
    pose = base_transform(torch.tensor([[1.0, -2.0, math.pi / 2]], dtype=torch.float64))[0]
    torch.testing.assert_close(pose @ torch.tensor([1.0, 0.0, 0.5, 1.0], dtype=torch.float64),
                               torch.tensor([1.0, -1.0, 0.5, 1.0], dtype=torch.float64), rtol=0, atol=1e-12)


def test_tool_frame_is_18_cm_ahead_of_the_wrist_along_the_palm_axis():
    bundled = bundled_model()
    q = random_configurations(bundled, 8, seed=3)
    poses = link_poses(bundled, q, torch.zeros(8, 3), frames=["l_wrist_roll_link", "l_gripper_tool_frame"])
    wrist, tool = poses["l_wrist_roll_link"], poses["l_gripper_tool_frame"]
    torch.testing.assert_close(tool[:, :3, 3], wrist[:, :3, 3] + 0.18 * wrist[:, :3, 0], rtol=0, atol=1e-12)


def test_torso_lift_raises_the_shoulders_by_exactly_the_joint_travel():
    bundled = bundled_model()
    q = bundled.default_configuration().expand(2, -1).clone()
    q[:, bundled.joint_index("torso_lift_joint")] = torch.tensor([0.0, 0.25])
    frame = "l_shoulder_pan_link"
    shoulder = link_poses(bundled, q, torch.zeros(2, 3), frames=[frame])[frame]
    torch.testing.assert_close(shoulder[1, :3, 3] - shoulder[0, :3, 3],
                               torch.tensor([0.0, 0.0, 0.25], dtype=torch.float64), rtol=0, atol=1e-12)
    assert shoulder[0, 2, 3].item() == pytest.approx(0.051 + 0.739675)


def test_side_grasp_pose_points_the_tool_x_axis_horizontally_at_the_yaw():
    xyz = torch.tensor([[1.0, 0.5, 1.01], [0.0, 0.0, 0.8]], dtype=torch.float64)
    yaw = torch.tensor([0.3, -2.0], dtype=torch.float64)
    pose = side_grasp_pose(xyz, yaw)
    torch.testing.assert_close(pose[:, :3, 3], xyz)
    heading = torch.stack([yaw.cos(), yaw.sin(), torch.zeros(2, dtype=torch.float64)], 1)
    torch.testing.assert_close(pose[:, :3, 0], heading)
    torch.testing.assert_close(pose[:, :3, 2], torch.tensor([[0.0, 0, 1], [0, 0, 1]], dtype=torch.float64))
    assert torch.linalg.det(pose[:, :3, :3]).allclose(torch.ones(2, dtype=torch.float64))


def test_approach_yaw_points_from_the_base_to_the_object():
    base = torch.tensor([[0.0, 0.0, 1.0], [1.0, 1.0, 0.0]], dtype=torch.float64)
    xyz = torch.tensor([[1.0, 1.0, 1.0], [1.0, 0.0, 0.8]], dtype=torch.float64)
    torch.testing.assert_close(approach_yaw_towards(base, xyz),
                               torch.tensor([math.pi / 4, -math.pi / 2], dtype=torch.float64))


@pytest.mark.parametrize(("q_shape", "base_shape", "culprit"), [
    ((2, 5), (2, 3), "q"), ((2, 17), (3, 3), "base"), ((2, 17), (2, 2), "base"),
])
def test_bad_shapes_name_the_argument(q_shape, base_shape, culprit):
    bundled = bundled_model()
    with pytest.raises(RobotModelError, match=f"^{culprit} must have shape"):
        link_poses(bundled, torch.zeros(q_shape), torch.zeros(base_shape))


def test_unknown_frame_is_named():
    bundled = bundled_model()
    with pytest.raises(RobotModelError, match="no_frame"):
        link_poses(bundled, torch.zeros(1, 17), torch.zeros(1, 3), frames=["no_frame"])
