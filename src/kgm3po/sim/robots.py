"""Robot arms with grippers, loaded from installed packages and prepared as ``MjSpec`` fragments.

Every robot is normalised to the same conventions so tasks and the controller never special-case it:

* a ``tcp`` site between the fingertips whose +z axis is the approach direction and whose y axis is the
  finger closing direction;
* visual meshes in geom group 2 (``full`` render mode) and collision geometry in group 3 (``fast`` mode);
* gravity compensation on every link, position-servo actuators on the arm joints;
* a gripper command in [-1, 1] (-1 open, +1 closed) mapped linearly onto the gripper actuators.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import mujoco

from kgm3po.settings import unknown
from kgm3po.sim import assets

VISUAL_GROUP = 2
COLLISION_GROUP = 3
PROXY_GROUP = 4
"""Low-polygon stand-ins for high-polygon collision meshes, drawn in ``fast`` mode only."""
HIDDEN_COLLISION_GROUP = 5
"""High-polygon collision meshes: they collide but are never drawn."""
PROXY_MAX_FACES = 1000
ROBOT_PREFIX = "robot/"


@dataclass(frozen=True)
class RobotInfo:
    """What the scene, controller and tasks need to know about a robot (names are post-prefix)."""

    name: str
    arm_joints: tuple[str, ...]
    arm_actuators: tuple[str, ...]
    gripper_actuators: tuple[str, ...]
    gripper_ctrl_open: tuple[float, ...]
    gripper_ctrl_closed: tuple[float, ...]
    gripper_joints: tuple[str, ...]
    """Joints whose mean position measures the opening (``gripper_open_qpos`` → 1, closed → 0)."""
    gripper_open_qpos: float
    gripper_closed_qpos: float
    tcp_site: str
    root_body: str
    home_qpos: tuple[float, ...]
    """Seed posture; the scene refines it by IK to the task's home TCP pose."""
    null_space: bool
    """Redundant arm: add a null-space term that pulls the posture towards ``home_qpos``."""
    left_finger_bodies: tuple[str, ...]
    right_finger_bodies: tuple[str, ...]
    options: dict[str, object] = field(default_factory=dict)
    """``mjOption`` fields this robot needs (the 2F-85 needs an elliptic cone and impratio 10)."""

    @property
    def dof(self) -> int:
        return len(self.arm_joints)


def _split_groups(spec: mujoco.MjSpec) -> None:
    """Put visual-only geoms in the visual group and colliding geoms in the collision group."""
    for geom in spec.geoms:
        visual_only = geom.contype == 0 and geom.conaffinity == 0
        geom.group = VISUAL_GROUP if visual_only else COLLISION_GROUP
        if not visual_only:
            geom.rgba[3] = 1.0


def _add_fast_proxies(spec: mujoco.MjSpec) -> None:
    """Replace high-polygon collision meshes by fitted primitives for the ``fast`` render mode.

    The compiler fits a primitive geom that names a mesh to that mesh, so the stand-in has the right size
    and pose; the mesh keeps colliding but moves to a group that is never drawn.
    """
    model = spec.compile()
    for geom in list(spec.geoms):
        if geom.type != mujoco.mjtGeom.mjGEOM_MESH or geom.group != COLLISION_GROUP:
            continue
        if model.mesh_facenum[model.mesh(geom.meshname).id] <= PROXY_MAX_FACES:
            continue
        geom.group = HIDDEN_COLLISION_GROUP
        shape = mujoco.mjtGeom.mjGEOM_CYLINDER if "base" in geom.meshname else mujoco.mjtGeom.mjGEOM_BOX
        _add_proxy(geom, shape, (0.16, 0.16, 0.17, 1.0))


def _add_proxy(like: mujoco.MjsGeom, shape: mujoco.mjtGeom, rgba: tuple[float, ...]) -> None:
    """A massless, non-colliding geom drawn only in fast mode, posed (and, for primitives, fitted) like
    the mesh geom ``like``."""
    like.parent.add_geom(
        type=shape,
        meshname=like.meshname,
        pos=like.pos,
        quat=like.quat,
        contype=0,
        conaffinity=0,
        group=PROXY_GROUP,
        rgba=list(rgba),
        mass=0.0,
        density=0.0,
    )


def _enable_gravcomp(spec: mujoco.MjSpec) -> None:
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0


def _franka_xml() -> str:
    """One MJCF document assembled from the ``mujocoinclude`` fragments shipped by gymnasium-robotics."""
    root_dir = assets.franka_assets_dir()
    doc = ET.Element("mujoco", model="panda")
    ET.SubElement(doc, "compiler", angle="radian", meshdir=str(root_dir / "meshes"), autolimits="true")
    parts = ET.parse(root_dir / "assets.xml").getroot()
    for child in parts:
        if child.tag in ("asset", "default"):
            doc.append(child)
    world = ET.SubElement(doc, "worldbody")
    world.extend(list(ET.parse(root_dir / "chain.xml").getroot()))
    return ET.tostring(doc, encoding="unicode")


def franka_spec() -> tuple[mujoco.MjSpec, RobotInfo]:
    """Franka Panda (7-DoF) with the Franka hand."""
    spec = mujoco.MjSpec.from_string(_franka_xml())
    _split_groups(spec)
    _enable_gravcomp(spec)
    arm = [f"robot:panda0_joint{i}" for i in range(1, 8)]
    fingers = ["robot:panda0_finger_joint1", "robot:panda0_finger_joint2"]
    kp = [5000.0] * 4 + [1500.0] * 3
    for name, gain in zip(arm, kp, strict=True):
        joint = spec.joint(name)
        joint.damping = [0.0, 0.0, 0.0]
        joint.armature = 0.1
        act = spec.add_actuator(name=name.replace("robot:", "") + "_act", target=name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=gain, dampratio=1.0)
        act.ctrlrange = joint.range
        act.ctrllimited = 1
    for name in fingers:
        joint = spec.joint(name)
        joint.damping = [10.0, 0.0, 0.0]
        joint.armature = 0.1
        act = spec.add_actuator(name=name.replace("robot:", "") + "_act", target=name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        # Stiff enough to squeeze a 16 mm handle bar (8 mm error per finger) with tens of newtons; the real
        # hand's continuous force is 70 N.
        act.set_to_position(kp=3000.0, kv=60.0)
        act.ctrlrange = [0.0, 0.04]
        act.ctrllimited = 1
        act.forcerange = [-70.0, 70.0]
        act.forcelimited = 1
    for finger in ("panda0_leftfinger", "panda0_rightfinger"):
        # The pads are two dozen capsules: keep them for contact, draw the 32-face finger mesh in fast mode.
        for geom in spec.body(finger).geoms:
            if geom.group == COLLISION_GROUP:
                geom.group = HIDDEN_COLLISION_GROUP
            elif geom.type == mujoco.mjtGeom.mjGEOM_MESH:
                _add_proxy(geom, mujoco.mjtGeom.mjGEOM_MESH, (0.5, 0.6, 0.7, 1.0))
    link7 = spec.body("panda0_link7")
    # Between the finger pads, 1.5 cm short of the fingertips; rotated like the hand so y is the slide axis.
    link7.add_site(name="tcp", pos=[0, 0, 0.2454], quat=[0.92388, 0, 0, -0.382683], size=[0.005] * 3, group=5)
    info = RobotInfo(
        name="franka",
        arm_joints=tuple(arm),
        arm_actuators=tuple(n.replace("robot:", "") + "_act" for n in arm),
        gripper_actuators=tuple(n.replace("robot:", "") + "_act" for n in fingers),
        gripper_ctrl_open=(0.04, 0.04),
        gripper_ctrl_closed=(0.0, 0.0),
        gripper_joints=tuple(fingers),
        gripper_open_qpos=0.04,
        gripper_closed_qpos=0.0,
        tcp_site="tcp",
        root_body="panda0_link0",
        home_qpos=(0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785),
        null_space=True,
        left_finger_bodies=("panda0_leftfinger",),
        right_finger_bodies=("panda0_rightfinger",),
        # Frictional grasps (a drawer handle pulled across the closing axis) slip with pyramidal cones.
        options={"cone": mujoco.mjtCone.mjCONE_ELLIPTIC, "impratio": 10.0},
    )
    return spec, info


def ur5e_spec() -> tuple[mujoco.MjSpec, RobotInfo]:
    """UR5e (6-DoF) with a Robotiq 2F-85, both the unmodified MuJoCo Menagerie models."""
    spec = mujoco.MjSpec.from_file(str(assets.ur5e_xml()))
    gripper = mujoco.MjSpec.from_file(str(assets.robotiq_2f85_xml()))
    # The 2F-85 needs these (stable pad contacts); set them on the parent so attaching agrees.
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    for light in list(spec.lights):
        spec.delete(light)
    spec.site("attachment_site").attach_body(gripper.worldbody.first_body(), "gripper/", "")
    _split_groups(spec)
    _add_fast_proxies(spec)
    _enable_gravcomp(spec)
    base = spec.body("gripper/base")
    # Between the pads, 1.5 cm short of the fingertips (1 cm behind the Menagerie pinch point); y closes.
    base.add_site(name="tcp", pos=[0, 0, 0.1344], quat=[1, 0, 0, 0], size=[0.005] * 3, group=5)
    arm = [
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    ]
    for name in ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"):
        # Stiffer, critically damped servos than the Menagerie's (kp 2000, kv 400: 0.2 s lag) so a commanded
        # displacement is reached within two 10 Hz control steps.
        act = spec.actuator(name)
        act.set_to_position(kp=5000.0 if name in ("shoulder_pan", "shoulder_lift", "elbow") else 1500.0, dampratio=1.0)
        spec.joint(name + "_joint").armature = 0.1
    info = RobotInfo(
        name="ur5e",
        arm_joints=tuple(arm),
        arm_actuators=("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"),
        gripper_actuators=("gripper/fingers_actuator",),
        gripper_ctrl_open=(0.0,),
        gripper_ctrl_closed=(255.0,),
        gripper_joints=("gripper/right_driver_joint", "gripper/left_driver_joint"),
        gripper_open_qpos=0.0,
        gripper_closed_qpos=0.8,
        tcp_site="tcp",
        root_body="base",
        home_qpos=(-1.5708, -1.5708, 1.5708, -1.5708, -1.5708, 0.0),
        null_space=False,
        left_finger_bodies=("gripper/left_pad", "gripper/left_follower"),
        right_finger_bodies=("gripper/right_pad", "gripper/right_follower"),
        options={"cone": mujoco.mjtCone.mjCONE_ELLIPTIC, "impratio": 10.0},
    )
    return spec, info


ROBOTS = {"franka": franka_spec, "ur5e": ur5e_spec}


def check_robot(name: str) -> str:
    """``name`` when it names a robot; else ``ValueError`` listing the valid names (the one robot check)."""
    if name not in ROBOTS:
        raise unknown("robot", name, ROBOTS)
    return name


def robot_spec(name: str) -> tuple[mujoco.MjSpec, RobotInfo]:
    """Build the named robot."""
    return ROBOTS[check_robot(name)]()
