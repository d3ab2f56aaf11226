"""The robot model loader: bundled and real PR2, URDF clean-up, typed errors."""

import math
import re

import numpy as np
import pytest
import torch
from model_fixtures import bundled_model, needs_real_pr2, real_model

from robot.errors import MalformedURDFError, MissingMeshError, RobotModelError
from robot.model.pr2 import BUNDLED_URDF, PLAN_TORSO_HEIGHT, load_robot
from robot.model.urdf_cleanup import resolve_mesh_path

ARM_JOINTS = ["shoulder_pan", "shoulder_lift", "upper_arm_roll", "elbow_flex", "forearm_roll", "wrist_flex",
              "wrist_roll"]


def test_bundled_model_has_the_pr2_joints_in_chain_order():
    bundled = bundled_model()
    assert bundled.joint_names == list(bundled.chain.get_joint_parameter_names())
    assert set(bundled.joint_names) == {"torso_lift_joint", "head_pan_joint", "head_tilt_joint",
                                        *(f"{s}_{j}_joint" for s in "lr" for j in ARM_JOINTS)}
    assert bundled.arm_joints["left"] == [f"l_{j}_joint" for j in ARM_JOINTS]
    assert bundled.arm_joints["right"] == [f"r_{j}_joint" for j in ARM_JOINTS]
    assert bundled.tool_frames == {"left": "l_gripper_tool_frame", "right": "r_gripper_tool_frame"}
    assert bundled.joint_index("l_elbow_flex_joint") == bundled.joint_names.index("l_elbow_flex_joint")
    with pytest.raises(RobotModelError, match="no_such_joint"):
        bundled.joint_index("no_such_joint")


def test_bundled_urdf_is_self_contained():
    text = BUNDLED_URDF.read_text()
    assert "<mesh" not in text and "package://" not in text


def test_joint_limits_are_the_real_pr2_limits_and_continuous_joints_get_pi():
    bundled = bundled_model()
    limits = {n: tuple(bundled.joint_limits[i].tolist()) for i, n in enumerate(bundled.joint_names)}
    assert limits["torso_lift_joint"] == (0.0, 0.33)
    assert limits["l_elbow_flex_joint"] == (-2.3213, 0.0)
    assert limits["r_shoulder_pan_joint"] == (-2.2853981634, 0.714601836603)
    for name in ("l_forearm_roll_joint", "l_wrist_roll_joint", "r_forearm_roll_joint", "r_wrist_roll_joint"):
        assert bundled.joint_types[name] == "continuous"
        assert limits[name] == (-math.pi, math.pi)


def test_collision_shapes_of_the_bundled_model_are_primitives():
    bundled = bundled_model()
    links = bundled.collision_shapes
    assert {"base_link", "torso_lift_link", "head_tilt_link", "l_gripper_palm_link",
            "r_gripper_r_finger_tip_link"} <= set(links)
    for shapes in links.values():
        for shape in shapes:
            assert shape.kind in ("box", "cylinder", "sphere") and shape.mesh_path is None
            assert shape.origin.shape == (4, 4) and all(v > 0 for v in shape.size)
            np.testing.assert_allclose(shape.origin[:3, :3] @ shape.origin[:3, :3].T, np.eye(3), atol=1e-12)
    # the base body cut in two (tools/author_pr2_primitives.py: loose fits are cut), and the four swept casters
    assert len(links["base_link"]) == 6 and [s.kind for s in links["base_link"][2:]] == ["cylinder"] * 4
    assert len(links["torso_lift_link"]) == 4 and len(links["l_shoulder_pan_link"]) == 3


def test_default_configuration_is_within_limits():
    bundled = bundled_model()
    q = bundled.default_configuration()
    assert q.shape == (bundled.n_joints,) and q.dtype == torch.float64
    assert (q >= bundled.joint_limits[:, 0]).all() and (q <= bundled.joint_limits[:, 1]).all()
    assert q[bundled.joint_index("torso_lift_joint")] == PLAN_TORSO_HEIGHT


@needs_real_pr2
def test_real_urdf_loads_as_it_is():
    real = real_model()
    assert "r_gripper_motor_screw_joint" in real.joint_names
    assert (torch.isfinite(real.joint_limits)).all()
    meshes = {s.mesh_path for shapes in real.collision_shapes.values() for s in shapes if s.kind == "mesh"}
    assert len(meshes) == 18 and all(p.is_file() and p.is_absolute() for p in meshes)


def test_package_and_relative_mesh_paths_resolve_next_to_the_urdf(tmp_path):
    urdf = tmp_path / "my_robot" / "robot.urdf"
    expected = tmp_path / "my_robot" / "meshes" / "a.stl"
    assert resolve_mesh_path("package://my_robot/meshes/a.stl", urdf) == expected
    assert resolve_mesh_path("meshes/a.stl", urdf) == tmp_path / "my_robot" / "meshes/a.stl"
    assert resolve_mesh_path("package://other/a.stl", urdf) == tmp_path / "my_robot" / "a.stl"


def _write(tmp_path, body: str):
    path = tmp_path / "broken.urdf"
    path.write_text(f'<robot name="r">{body}</robot>')
    return path


TWO_LINKS = '<link name="a"/><link name="b"/>'


@pytest.mark.parametrize(("body", "culprit"), [
    (TWO_LINKS + '<joint name="j" type="revolute"><parent link="a"/><child link="b"/></joint>', "joint 'j'"),
    (TWO_LINKS + '<joint name="j" type="fixed"><parent link="a"/><child link="zz"/></joint>', "zz"),
    (TWO_LINKS + '<joint name="j" type="fixed"><parent link="a"/><child link="b"/>'
                 '<origin xyz="1 two 3"/></joint>', "joint 'j'"),
    (TWO_LINKS + '<joint name="j" type="floating"><parent link="a"/><child link="b"/></joint>', "floating"),
    ('<link name="a"><collision><geometry><box size="1 1"/></geometry></collision></link>', "link 'a'"),
    ('<link name="a"><collision><geometry><cylinder radius="-1" length="1"/></geometry></collision></link>',
     "link 'a'"),
    (TWO_LINKS, "root link"),
    ('<link name="a"/><link name="a"/>', "link 'a'"),
])
def test_malformed_urdf_errors_name_the_culprit(tmp_path, body, culprit):
    with pytest.raises(MalformedURDFError, match=re.escape(culprit)):
        load_robot(_write(tmp_path, body))


def test_invalid_xml_is_a_malformed_urdf(tmp_path):
    path = tmp_path / "bad.urdf"
    path.write_text("<robot><link name='a'></robot>")
    with pytest.raises(MalformedURDFError, match="XML"):
        load_robot(path)


def test_missing_mesh_names_the_file_and_link(tmp_path):
    path = _write(tmp_path, '<link name="hand"><collision><geometry><mesh filename="meshes/gone.stl"/>'
                            '</geometry></collision></link>')
    with pytest.raises(MissingMeshError, match=r"hand.*meshes/gone\.stl") as error:
        load_robot(path)
    assert error.value.resolved == tmp_path / "meshes" / "gone.stl"


def test_a_valid_urdf_without_pr2_arms_is_rejected(tmp_path):
    with pytest.raises(RobotModelError, match="torso_lift_joint"):
        joint = '<joint name="j" type="fixed"><parent link="a"/><child link="b"/></joint>'
        load_robot(_write(tmp_path, TWO_LINKS + joint))
