"""CollisionChecker: broad phase, fcl narrow phase (primitives, meshes), clearance semantics, self pairs."""

import math
from dataclasses import dataclass, field
from pathlib import Path

import fcl
import numpy as np
import pytest
import torch
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from robot.geometry.boxes import Box
from robot.geometry.collision import CollisionChecker, CollisionGeometryError
from robot.geometry.separation import aabb_gap, sat_separation
from robot.model.pr2 import load_robot
from robot.worlds.loader import load_world

SHARED = Path(__file__).resolve().parents[2].parent / "shared"


@dataclass
class Shape:
    kind: str
    size: tuple
    origin: np.ndarray = field(default_factory=lambda: np.eye(4))
    mesh_path: Path | None = None


@dataclass
class FakeModel:
    """Just what CollisionChecker.check_link_poses needs: collision shapes per link."""

    collision_shapes: dict


def _pose(x=0.0, y=0.0, z=0.0, yaw=0.0):
    pose = torch.eye(4, dtype=torch.float64)
    pose[:2, :2] = torch.tensor([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    pose[:3, 3] = torch.tensor([x, y, z], dtype=torch.float64)
    return pose


def _box_gap(ca, ha, cb, hb):
    """Closed-form distance between axis-aligned boxes (centres, half extents)."""
    return float(np.linalg.norm(np.maximum(np.abs(np.subtract(ca, cb)) - np.add(ha, hb), 0.0)))


WALL = Box("wall", (1.0, 0.0, 0.5), (0.2, 2.0, 1.0))


def _single(kind, size, margin=0.05, **kw):
    return CollisionChecker(FakeModel({"link": [Shape(kind, size, **kw)]}), [WALL], margin=margin, allowed_pairs=[])


@settings(max_examples=80, deadline=None)
@given(st.floats(-1.0, 2.0), st.floats(-1.5, 1.5), st.floats(-0.5, 1.5))
def test_box_clearance_is_exact_below_margin_and_a_lower_bound_above(x, y, z):
    checker = _single("box", (0.3, 0.4, 0.2), margin=0.1)
    report = checker.check_link_poses({"link": _pose(x, y, z)[None]})
    true = _box_gap((x, y, z), (0.15, 0.2, 0.1), WALL.center, np.array(WALL.size) / 2)
    clearance = float(report.clearance[0])
    if true > 0:
        assert bool(report.in_collision[0]) is False
        assert clearance <= true + 1e-6
        if true < 0.1:
            assert clearance == pytest.approx(true, abs=1e-6)
        else:
            assert clearance >= 0.1
    else:
        assert bool(report.in_collision[0]) and clearance <= 1e-9
        depth = min(np.add((0.15, 0.2, 0.1), np.array(WALL.size) / 2) - np.abs(np.subtract((x, y, z), WALL.center)))
        assert -clearance == pytest.approx(depth, abs=1e-6)


@pytest.mark.parametrize("x", [0.5, 0.7, 0.75, 0.8, 1.0, 1.3])
def test_sphere_and_cylinder_against_closed_form(x):
    sphere = _single("sphere", (0.1,), margin=1.0).check_link_poses({"link": _pose(x, 0, 0.5)[None]})
    assert float(sphere.clearance[0]) == pytest.approx(
        abs(x - 1.0) - 0.2 if abs(x - 1) > 0.1 else -(0.2 - abs(x - 1.0)), abs=1e-5
    )
    cylinder = _single("cylinder", (0.1, 0.4), margin=1.0).check_link_poses({"link": _pose(x, 0, 0.5)[None]})
    if abs(abs(x - 1.0) - 0.2) > 1e-9:  # exactly touching (x = 0.8) may read either way
        assert bool(cylinder.in_collision[0]) == (abs(x - 1.0) < 0.2)


def test_mesh_shapes_use_exact_bvh_verdict(tmp_path):
    """A non-convex L whose notch holds the wall's corner: the hull penetrates, the mesh is 5 cm clear."""
    top = trimesh.creation.box((0.6, 0.1, 0.2))
    top.apply_translation((1.0, 1.1, 0.5))  # x 0.7..1.3, y 1.05..1.15
    left = trimesh.creation.box((0.1, 0.6, 0.2))
    left.apply_translation((0.75, 0.85, 0.5))  # x 0.7..0.8, y 0.55..1.15
    mesh_path = tmp_path / "l.stl"
    trimesh.util.concatenate([top, left]).export(mesh_path)
    checker = _single("mesh", (1.0, 1.0, 1.0), margin=0.5, mesh_path=mesh_path)
    poses = {"link": torch.stack([_pose(), _pose(y=-0.1), _pose(x=-1.0)])}
    report = checker.check_link_poses(poses)
    assert report.in_collision.tolist() == [False, True, False]
    assert float(report.clearance[0]) == 0.0  # hull touches, mesh free: the lower bound 0
    assert float(report.clearance[2]) == pytest.approx(0.9 - 0.3, abs=1e-6)  # top arm ends at x 0.3


def test_missing_mesh_is_a_typed_error(tmp_path):
    with pytest.raises(CollisionGeometryError, match="link 'link'.*not found"):
        _single("mesh", (1.0, 1.0, 1.0), mesh_path=tmp_path / "absent.stl")
    with pytest.raises(CollisionGeometryError, match="unsupported"):
        _single("cone", (1.0,))


def test_self_collision_respects_allowed_pairs():
    model = FakeModel({"a": [Shape("box", (0.2, 0.2, 0.2))], "b": [Shape("box", (0.2, 0.2, 0.2))]})
    poses = {
        "a": torch.stack([_pose(0, 0, 2), _pose(0, 0, 2)]),
        "b": torch.stack([_pose(0.1, 0, 2), _pose(0.5, 0, 2)]),
    }
    checked = CollisionChecker(model, [], allowed_pairs=[]).check_link_poses(poses)
    assert checked.self_collision.tolist() == [True, False]
    allowed = CollisionChecker(model, [], allowed_pairs=[("b", "a")]).check_link_poses(poses)
    assert allowed.self_collision.tolist() == [False, False]


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-2, 2), min_size=12, max_size=12))
def test_aabb_gap_matches_closed_form(values):
    v = np.array(values).reshape(4, 3)
    lo_a, hi_a = np.minimum(v[0], v[1]), np.maximum(v[0], v[1])
    lo_b, hi_b = np.minimum(v[2], v[3]), np.maximum(v[2], v[3])
    got = float(aabb_gap(*(torch.as_tensor(a) for a in (lo_a, hi_a, lo_b, hi_b))))
    assert got == pytest.approx(
        _box_gap((lo_a + hi_a) / 2, (hi_a - lo_a) / 2, (lo_b + hi_b) / 2, (hi_b - lo_b) / 2), abs=1e-12
    )


@pytest.fixture(scope="module")
def pr2():
    model = load_robot()
    return model, CollisionChecker(model, load_world("open").boxes)


def test_bundled_pr2_default_pose_is_free_in_the_open_and_hits_the_counter(pr2):
    model, checker = pr2
    q = model.default_configuration().expand(3, -1)
    base = torch.tensor([[0.0, 0.0, 0.0], [2.4, 0.0, 0.0], [1.0, 0.0, 0.0]], dtype=torch.float64)
    report = checker.check(q, base)
    assert report.in_collision.tolist() == [False, True, False]
    assert not report.self_collision.any()
    assert report.closest[1].startswith("base_link/") or report.closest[1].endswith("/counter")
    assert ("l_shoulder_pan_link", "torso_lift_link") in checker.allowed_pairs


def test_batched_check_equals_one_by_one(pr2):
    model, checker = pr2
    generator = torch.Generator().manual_seed(3)
    q = model.default_configuration().expand(6, -1).clone()
    arm = [model.joint_index(j) for j in model.arm_joints["right"]]
    limits = model.joint_limits[arm]
    q[:, arm] = limits[:, 0] + torch.rand(6, 7, generator=generator, dtype=torch.float64) * (
        limits[:, 1] - limits[:, 0]
    )
    base = torch.tensor([[1.4 + 0.1 * i, 0.05 * i, 0.0] for i in range(6)], dtype=torch.float64)
    batch = checker.check(q, base)
    for i in range(6):
        one = checker.check(q[i : i + 1], base[i : i + 1])
        assert one.in_collision.item() == batch.in_collision[i].item()
        assert one.clearance.item() == pytest.approx(batch.clearance[i].item(), abs=1e-12)


@pytest.mark.skipif(not (SHARED / "pr2_description" / "pr2.urdf").is_file(), reason="needs ../shared")
def test_real_mesh_model_agrees_on_clear_cases():
    real = load_robot(SHARED / "pr2_description" / "pr2.urdf")
    checker = CollisionChecker(real, load_world("open").boxes)
    assert any(s.mesh is not None for s in checker.shapes)
    base = torch.tensor([[0.0, 0.0, 0.0], [2.4, 0.0, 0.0]], dtype=torch.float64)
    report = checker.check(real.default_configuration().expand(2, -1), base)
    assert report.in_collision.tolist() == [False, True] and not report.self_collision.any()


def _random_rotation(angles):
    (a, b, c) = angles
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return rz @ ry @ rx


angles = st.tuples(*[st.floats(-math.pi, math.pi)] * 3)
sizes = st.tuples(*[st.floats(0.05, 0.6)] * 3)


@settings(max_examples=80, deadline=None)
@given(angles, angles, sizes, sizes, st.tuples(*[st.floats(-0.8, 0.8)] * 3))
def test_oriented_box_separation_is_exact_verdict_and_lower_bound(rot_a, rot_b, half_a, half_b, offset):
    """The mid phase (static SAT) against fcl's box-box collision test and distance (fcl's penetration
    depths are not asked for: EPA crashes on some deep symmetric overlaps; depths are checked in closed form
    above)."""
    ra, rb = _random_rotation(rot_a), _random_rotation(rot_b)
    a = fcl.CollisionObject(fcl.Box(*(2 * np.array(half_a))), fcl.Transform(ra, np.zeros(3)))
    b = fcl.CollisionObject(fcl.Box(*(2 * np.array(half_b))), fcl.Transform(rb, np.array(offset)))
    t = lambda v: torch.as_tensor(np.asarray(v, dtype=float))[None]  # noqa: E731
    separation = float(
        sat_separation(t(np.zeros(3)), t(ra.T), t(half_a), t(offset), t(rb.T), t(half_b))[0]
    )
    if fcl.collide(a, b, fcl.CollisionRequest(), fcl.CollisionResult()):
        assert separation <= 1e-9
    else:
        true = max(fcl.distance(a, b, fcl.DistanceRequest(), fcl.DistanceResult()), 0.0)
        assert separation <= true + 1e-6
        if true > 1e-6:
            assert separation > 0


@pytest.mark.parametrize("yaw, depth", [(0.0, 0.1), (math.pi / 2, 0.65)])
def test_deep_overlap_reports_the_boxes_penetration_depth(yaw, depth):
    """A slab inside an equal slab (same centre): contact, clearance = minus the smallest overlap along the
    separating axes (fcl's EPA is not asked: it crashes on some deep symmetric overlaps of rotated boxes)."""
    model = FakeModel({"link": [Shape("box", (0.1, 1.2, 1.2))]})
    wall = Box("slab", (1.0, 0.0, 0.5), (0.1, 1.2, 1.2))
    checker = CollisionChecker(model, [wall], allowed_pairs=[])
    report = checker.check_link_poses({"link": _pose(1.0, 0.0, 0.5, yaw)[None]})
    assert bool(report.world_collision[0])
    assert float(report.clearance[0]) == pytest.approx(-depth, abs=1e-9)


def test_pruned_narrow_phase_finds_the_exact_minimum_of_free_configurations():
    """With a margin that makes every pair a candidate, the clearance of a free configuration is the min of
    fcl's distance over all shape / box pairs, and its contact verdict matches theirs."""
    model = load_robot()
    checker = CollisionChecker(model, load_world("open").boxes, margin=10.0)
    generator = torch.Generator().manual_seed(11)
    q = model.default_configuration().expand(24, -1).clone()
    for arm in ("left", "right"):
        joints = [model.joint_index(j) for j in model.arm_joints[arm]]
        limits = model.joint_limits[joints]
        q[:, joints] = limits[:, 0] + torch.rand(24, 7, generator=generator, dtype=torch.float64) * (
            limits[:, 1] - limits[:, 0]
        )
    base = torch.stack([torch.linspace(1.3, 1.9, 24), torch.linspace(-0.3, 0.3, 24), torch.zeros(24)], 1)
    report = checker.check(q, base.to(torch.float64))
    from robot.model.kinematics import link_poses

    poses = checker.shape_poses(link_poses(model, q, base.to(torch.float64), frames=checker.links)).numpy()
    boxes = [fcl.CollisionObject(fcl.Box(*b.size), fcl.Transform(b.pose()[:3, :3], b.pose()[:3, 3])) for b in
             checker.boxes]
    free = 0
    for b in range(24):
        touching, distances = False, []
        for s, shape in enumerate(checker.shapes):
            shape.convex.setTransform(fcl.Transform(poses[b, s, :3, :3], poses[b, s, :3, 3]))
            for box in boxes:
                touching |= bool(fcl.collide(shape.convex, box, fcl.CollisionRequest(), fcl.CollisionResult()))
                distances.append(max(fcl.distance(shape.convex, box, fcl.DistanceRequest(), fcl.DistanceResult()), 0.0))
        assert bool(report.world_collision[b]) == touching
        if not touching:
            free += 1
            assert float(report.clearance[b]) == pytest.approx(min(distances), abs=1e-9)
    assert 0 < free < 24


def test_check_rigid_equals_check_of_the_expanded_configuration(pr2):
    model, checker = pr2
    q = model.default_configuration().clone()
    q[model.joint_index("l_elbow_flex_joint")] = -0.3  # a self pair that moves
    base = torch.tensor([[0.0, 0.0, 0.0], [2.4, 0.0, 0.3], [1.2, 0.2, -1.0]], dtype=torch.float64)
    for configuration in (model.default_configuration(), q):
        rigid, full = checker.check_rigid(configuration, base), checker.check(configuration.expand(3, -1), base)
        assert rigid.in_collision.tolist() == full.in_collision.tolist()
        assert rigid.self_collision.tolist() == full.self_collision.tolist()
        torch.testing.assert_close(rigid.clearance, full.clearance, rtol=0, atol=1e-12)
        assert rigid.closest == full.closest
