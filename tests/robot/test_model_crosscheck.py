"""The bundled PR2 against the real one: same FK, and primitives that enclose the real collision meshes."""

import math

import numpy as np
import torch
import trimesh
from model_fixtures import bundled_model, needs_real_pr2, real_model

from robot.model.kinematics import link_poses

pytestmark = needs_real_pr2
FINGERS = ("l_finger", "r_finger", "l_finger_tip", "r_finger_tip")
FINGER_JOINTS = [f"{s}_gripper_{f}_joint" for s in "lr" for f in FINGERS]
FINGER_OPENING = 0.548


def real_configuration(bundled_q: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """The real robot's joint vector for bundled configurations: shared joints copied, fingers at the bundled
    opening, laser tilt at 0, casters and wheels at random angles (they do not move any kept frame)."""
    bundled, real = bundled_model(), real_model()
    low, high = real.joint_limits.T
    uniform = torch.rand(bundled_q.shape[0], real.n_joints, generator=generator, dtype=torch.float64)
    q = low + uniform * (high - low)
    for name in real.joint_names:
        if name in bundled.joint_names:
            q[:, real.joint_index(name)] = bundled_q[:, bundled.joint_index(name)]
        elif name in FINGER_JOINTS:
            q[:, real.joint_index(name)] = FINGER_OPENING
        elif name == "laser_tilt_mount_joint":
            q[:, real.joint_index(name)] = 0.0
    return q


def test_fk_of_every_bundled_frame_equals_the_real_urdf():
    bundled, real = bundled_model(), real_model()
    generator = torch.Generator().manual_seed(0)
    low, high = bundled.joint_limits.T
    q = low + torch.rand(64, bundled.n_joints, generator=generator, dtype=torch.float64) * (high - low)
    base = torch.randn(64, 3, generator=generator, dtype=torch.float64)
    frames = list(bundled.chain.get_frame_names(exclude_fixed=False))
    ours = link_poses(bundled, q, base, frames=frames)
    theirs = link_poses(real, real_configuration(q, generator), base, frames=frames)
    assert len(frames) == 37
    for frame in frames:
        torch.testing.assert_close(ours[frame], theirs[frame], rtol=0, atol=1e-9, msg=frame)


def _inside_any(points: np.ndarray, shapes, tolerance: float) -> np.ndarray:
    inside = np.zeros(len(points), dtype=bool)
    for shape in shapes:
        local = (points - shape.origin[:3, 3]) @ shape.origin[:3, :3]
        if shape.kind == "box":
            inside |= (np.abs(local) <= np.array(shape.size) / 2 + tolerance).all(1)
        elif shape.kind == "cylinder":
            radius, length = shape.size
            inside |= (np.hypot(local[:, 0], local[:, 1]) <= radius + tolerance) & (
                np.abs(local[:, 2]) <= length / 2 + tolerance)
        else:
            inside |= np.linalg.norm(local, axis=1) <= shape.size[0] + tolerance
    return inside


def _real_points(link: str) -> np.ndarray:
    """Every vertex of the real link's collision meshes, plus dense surface samples of its real primitives."""
    chunks = []
    for shape in real_model().collision_shapes[link]:
        if shape.kind == "mesh":
            points = trimesh.load(shape.mesh_path, force="mesh").vertices * np.array(shape.size)
        elif shape.kind == "cylinder":
            radius, length = shape.size
            angle, z = np.meshgrid(np.linspace(0, 2 * math.pi, 90), np.linspace(-length / 2, length / 2, 5))
            points = np.stack([radius * np.cos(angle), radius * np.sin(angle), z], -1).reshape(-1, 3)
        else:
            assert shape.kind == "box"
            points = np.array(np.meshgrid(*[[-s / 2, s / 2] for s in shape.size])).reshape(3, -1).T
        chunks.append(trimesh.transform_points(points, shape.origin))
    return np.concatenate(chunks)


def _mesh_links():
    return [link for link in bundled_model().collision_shapes if link in real_model().collision_shapes]


def test_bundled_primitives_enclose_every_real_mesh_vertex():
    bundled = bundled_model()
    links = _mesh_links()
    assert links == list(bundled.collision_shapes)  # every bundled collision link has a real counterpart
    for link in links:
        points = _real_points(link)
        inside = _inside_any(points, bundled.collision_shapes[link], tolerance=1e-6)
        assert inside.all(), f"{link}: {np.count_nonzero(~inside)} of {len(points)} real points outside"


def test_base_link_encloses_the_casters_at_any_rotation():
    bundled, real = bundled_model(), real_model()
    generator = torch.Generator().manual_seed(5)
    q = real_configuration(bundled.default_configuration().expand(16, -1), generator)
    parts = ("rotation", "l_wheel", "r_wheel")
    casters = [f"{c}_caster_{part}_link" for c in ("fl", "fr", "bl", "br") for part in parts]
    poses = link_poses(real, q, torch.zeros(16, 3, dtype=torch.float64), frames=["base_link", *casters])
    base_inverse = torch.linalg.inv(poses["base_link"])
    for caster in casters:
        local = (base_inverse @ poses[caster]).numpy()
        points = _real_points(caster)
        for pose in local:
            in_base = trimesh.transform_points(points, pose)
            inside = _inside_any(in_base, bundled.collision_shapes["base_link"], 1e-6)
            assert inside.all(), caster
