"""The PR2 robot model: kinematic chain, joint limits, arms, tool frames and collision shapes.

``load_robot()`` loads the bundled model ``robot/model/assets/pr2.urdf`` (primitives only, see
``robot/model/assets/README.md``); ``load_robot(path)`` loads any PR2 URDF, e.g. the real one with its meshes.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import pytorch_kinematics as pk
import torch

from robot.errors import MalformedURDFError, RobotModelError
from robot.model.serial_kinematics import SerialKinematics
from robot.model.urdf_cleanup import CleanURDF, clean_urdf, origin_matrix

BUNDLED_URDF = Path(__file__).resolve().parent / "assets" / "pr2.urdf"
ARMS = ("left", "right")
ARM_JOINT_SUFFIXES = ("shoulder_pan", "shoulder_lift", "upper_arm_roll", "elbow_flex", "forearm_roll",
                      "wrist_flex", "wrist_roll")

# Torso height (torso_lift_joint, metres, range 0 .. 0.33) used in every plan: puts the shoulders at
# 0.051 + 0.739675 + 0.3 = 1.09 m above the floor, above the 1.01 m counter grasps and the 0.80 m table.
PLAN_TORSO_HEIGHT = 0.3
# Driving (carry) pose of the left arm (the right arm mirrors it: pan and the three rolls negated): upper arm
# raised 29 deg above horizontal (shoulder lift -0.5), elbow folded 120 deg so the forearm points back, gripper
# up. The arms cannot fold inside the footprint with the enclosing primitives (the torso and base boxes leave no
# room below or beside the shoulders), so the pose holds what sticks out in front of the base (at most 0.18 m,
# upper arms, lowest point 0.98 m) above the furniture the robot docks at: the counter top (0.91 m) and the
# table (0.80 m); it ends short of the carton, 0.3 m in from the counter's edge. Each arm stays on its own side.
DRIVE_LEFT_ARM = (0.0, -0.5, 0.0, -2.1, 0.0, -0.3, 0.0)
# The mirror image (y -> -y) of a left-arm configuration is the right-arm configuration with these signs: the
# joints about z (pan) and x (the rolls) turn the other way, those about y (lift, elbow and wrist flex) do not.
# The PR2's arm joint limits are mirror images of each other in the same way.
ARM_MIRROR = (-1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0)
TORSO_JOINT = "torso_lift_joint"


@dataclass(frozen=True)
class CollisionShape:
    """One collision primitive of a link. ``size``: box full extents (x, y, z); cylinder (radius, length)
    along its local z; sphere (radius,); mesh: scale (x, y, z). ``origin``: [4, 4] pose in the link frame."""

    kind: Literal["box", "cylinder", "sphere", "mesh"]
    size: tuple[float, ...]
    origin: np.ndarray = field(compare=False)
    mesh_path: Path | None = None


@dataclass(frozen=True)
class ArmChain:
    """The serial chain of one arm from ``root_link`` to ``tool_frame``: from the torso through the arm's 7
    joints, or from the robot's root through the torso lift and the arm (``joints``: the chain's joints)."""

    serial: pk.SerialChain
    root_link: str
    tool_frame: str
    joints: list[str]
    kinematics: SerialKinematics  # fast FK + Jacobian of ``serial``
    mount: SerialKinematics  # the robot's root link -> ``root_link`` (through the torso lift; none from the root)
    mount_joints: list[str]


@dataclass
class RobotModel:
    """A loaded PR2. Joint tensors are ordered as ``joint_names`` (the chain's actuated joints)."""

    urdf_path: Path
    chain: pk.Chain
    joint_names: list[str]
    joint_types: dict[str, str]
    joint_parents: dict[str, str]  # joint -> its parent link
    joint_limits: torch.Tensor  # [n_joints, 2] (lower, upper); continuous joints [-pi, pi]
    arm_joints: dict[str, list[str]]
    tool_frames: dict[str, str]
    collision_shapes: dict[str, list[CollisionShape]]
    root_link: str
    _arm_chains: dict[str, ArmChain] = field(default_factory=dict, repr=False)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def joint_index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise RobotModelError(f"joint '{name}' is not an actuated joint of {self.urdf_path}") from None

    def arm_indices(self, arm: str, torso: bool = False) -> list[int]:
        """The indices of the arm's 7 joints (after the torso lift's with ``torso``)."""
        if arm not in self.arm_joints:
            raise RobotModelError(f"arm must be one of {ARMS}, got '{arm}'")
        return [self.joint_index(n) for n in ([TORSO_JOINT] if torso else []) + self.arm_joints[arm]]

    def arm_chain(self, arm: str, torso: bool = False) -> ArmChain:
        """The arm's serial chain, from the torso (or, with ``torso``, from the robot's root through the torso
        lift) to its tool frame (built once, cached)."""
        key = f"{arm}+torso" if torso else arm
        if key not in self._arm_chains:
            joints = ([TORSO_JOINT] if torso else []) + self.arm_joints[arm]
            root_link = self.root_link if torso else self.joint_parents[self.arm_joints[arm][0]]
            serial = pk.SerialChain(self.chain, self.tool_frames[arm], root_link, dtype=torch.float64)
            if list(serial.get_joint_parameter_names()) != joints:
                raise RobotModelError(f"{self.urdf_path}: the {arm} arm chain's joints are "
                                      f"{serial.get_joint_parameter_names()}, not {joints}")
            mount = pk.SerialChain(self.chain, root_link, dtype=torch.float64)
            self._arm_chains[key] = ArmChain(
                serial, root_link, self.tool_frames[arm], joints, SerialKinematics.from_serial_chain(serial),
                SerialKinematics.from_serial_chain(mount), list(mount.get_joint_parameter_names()))
        return self._arm_chains[key]

    def default_configuration(self) -> torch.Tensor:
        """[n_joints] the driving pose: torso at PLAN_TORSO_HEIGHT, both arms folded (DRIVE_LEFT_ARM and its
        mirror), everything else 0 clamped into its limits (head straight ahead)."""
        q = torch.zeros(self.n_joints, dtype=torch.float64)
        q[self.joint_index(TORSO_JOINT)] = PLAN_TORSO_HEIGHT
        left = torch.tensor(DRIVE_LEFT_ARM, dtype=torch.float64)
        q[self.arm_indices("left")] = left
        q[self.arm_indices("right")] = left * torch.tensor(ARM_MIRROR, dtype=torch.float64)
        return torch.clamp(q, self.joint_limits[:, 0], self.joint_limits[:, 1])


def _shape(collision: ET.Element) -> CollisionShape:
    geometry = next(g for g in collision.find("geometry") if g.tag in ("box", "cylinder", "sphere", "mesh"))
    origin = origin_matrix(collision.find("origin"))
    if geometry.tag == "box":
        return CollisionShape("box", tuple(float(v) for v in geometry.get("size").split()), origin)
    if geometry.tag == "cylinder":
        size = (float(geometry.get("radius")), float(geometry.get("length")))
        return CollisionShape("cylinder", size, origin)
    if geometry.tag == "sphere":
        return CollisionShape("sphere", (float(geometry.get("radius")),), origin)
    scale = tuple(float(v) for v in geometry.get("scale", "1 1 1").split())
    return CollisionShape("mesh", scale, origin, Path(geometry.get("filename")))


def _joint_limits(chain: pk.Chain, names: list[str], types: dict[str, str]) -> torch.Tensor:
    low, high = chain.get_joint_limits()
    limits = torch.tensor([low, high], dtype=torch.float64).T.contiguous()
    continuous = torch.tensor([types[n] == "continuous" for n in names])
    limits[continuous] = torch.tensor([-math.pi, math.pi], dtype=torch.float64)
    return limits


def _build_chain(clean: CleanURDF) -> pk.Chain:
    """The pytorch-kinematics chain in float64 throughout: pytorch-kinematics parses joint origins in float32,
    so every joint offset and axis is replaced by its float64 value from the URDF before the chain's tensors
    are built."""
    try:
        root = pk.build_chain_from_urdf(clean.xml)._root
    except Exception as error:  # pytorch-kinematics raises assorted types for what it cannot parse
        problem = f"{type(error).__name__}: {error}"
        raise MalformedURDFError(clean.path, "pytorch-kinematics", problem) from error
    joints = {j.get("name"): j for j in clean.root.iter("joint")}
    stack = [root]
    while stack:
        frame = stack.pop()
        stack.extend(frame.children)
        joint = joints.get(frame.joint.name)
        if joint is None:
            continue
        offset = torch.tensor(origin_matrix(joint.find("origin")), dtype=torch.float64)
        frame.joint.offset = pk.Transform3d(matrix=offset, dtype=torch.float64)
        axis = joint.find("axis")
        if axis is not None:
            direction = torch.tensor([float(v) for v in axis.get("xyz").split()], dtype=torch.float64)
            frame.joint.axis = direction / direction.norm()
    return pk.Chain(root.to(dtype=torch.float64, device="cpu"), dtype=torch.float64)


def load_robot(urdf: str | Path | None = None) -> RobotModel:
    """Load a PR2 model from its URDF.

    Args:
        urdf: the URDF's path; None: the bundled model ``robot/model/assets/pr2.urdf``.

    Returns:
        The :class:`RobotModel`; joint tensors are ``[n_joints]`` in ``joint_names`` order.

    Raises:
        MalformedURDFError: the file is not a valid URDF (names the file and the element).
        MissingMeshError: a collision mesh it names does not exist (names the link and the file).
        RobotModelError: the URDF is valid but not a PR2 (names the missing joint or frame).
    """
    path = BUNDLED_URDF if urdf is None else Path(urdf)
    clean = clean_urdf(path)
    chain = _build_chain(clean)
    names = list(chain.get_joint_parameter_names())
    arm_joints = {arm: [f"{arm[0]}_{s}_joint" for s in ARM_JOINT_SUFFIXES] for arm in ARMS}
    tool_frames = {arm: f"{arm[0]}_gripper_tool_frame" for arm in ARMS}
    frames = set(chain.get_frame_names(exclude_fixed=False))
    for required in [TORSO_JOINT, *arm_joints["left"], *arm_joints["right"]]:
        if required not in names:
            raise RobotModelError(f"{path}: not a PR2 model, actuated joint '{required}' is missing")
    for frame in tool_frames.values():
        if frame not in frames:
            raise RobotModelError(f"{path}: not a PR2 model, frame '{frame}' is missing")
    shapes = {link.get("name"): [_shape(c) for c in link.findall("collision")]
              for link in clean.root.iter("link")}
    return RobotModel(
        urdf_path=path, chain=chain, joint_names=names, joint_types={n: clean.joint_types[n] for n in names},
        joint_parents={j.get("name"): j.find("parent").get("link") for j in clean.root.iter("joint")},
        joint_limits=_joint_limits(chain, names, clean.joint_types), arm_joints=arm_joints,
        tool_frames=tool_frames, collision_shapes={k: v for k, v in shapes.items() if v},
        root_link=chain._root.name,
    )
