"""Scene assembly with ``MjSpec``: table, robot, task objects, a wrist camera and four scan cameras.

Frames: the world frame is the robot base frame (x away from the robot, z up); the table top is z = 0.
Every object a task adds is an *instance* with an integer id, which is what segmentation images hold.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from kgm3po.settings import unknown
from kgm3po.sim.geometry import look_at, mat_to_quat, quat_mul, quat_to_mat
from kgm3po.sim.robots import ROBOT_PREFIX, RobotInfo, robot_spec

TABLE_HALF = (0.6, 0.6, 0.02)
TABLE_CENTRE = (0.35, 0.0, -0.02)
OBJECT_GROUP = 0
FULL_ONLY_GROUP = 2
# Collision bitmasks: scene geoms collide with everything, robot geoms only with scene geoms (no robot
# self-collision: the IK keeps the arm in its ordinary posture, and skipping those pairs saves ~10 % physics).
SCENE_CONTYPE, SCENE_CONAFFINITY = 1, 3
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1
SCAN_CAMERAS = ("scan_front_left", "scan_front_right", "scan_side_left", "scan_side_right")
WRIST_CAMERA = "wrist"


@dataclass(frozen=True)
class CameraConfig:
    """Wrist-camera mount and the image sizes used for every camera."""

    width: int = 64
    """Image width in pixels (all cameras)."""
    height: int = 64
    """Image height in pixels (all cameras)."""
    wrist_fovy: float = 65.0
    """Vertical field of view of the wrist camera, degrees."""
    wrist_offset: tuple[float, float, float] = (0.07, 0.0, -0.12)
    """Wrist camera position in the TCP frame (m): beside the hand, behind the fingertips."""
    wrist_look_at: float = 0.15
    """The wrist camera looks at the point this far (m) ahead of the TCP along the approach axis."""
    scan_fovy: float = 55.0
    """Vertical field of view of the four fixed scan cameras, degrees."""


@dataclass(frozen=True)
class SimConfig:
    """Physics and control timing."""

    timestep: float = 0.005
    """Physics step (s); the design allows 0.002-0.005 (docs/architecture.md §2)."""
    control_hz: float = 10.0
    """Control rate (Hz); substeps per action = 1 / (control_hz * timestep)."""
    camera: CameraConfig = field(default_factory=CameraConfig)

    @property
    def substeps(self) -> int:
        return round(1.0 / (self.control_hz * self.timestep))


@dataclass
class Scene:
    """A compiled scene: the model plus the names and ids that tasks, envs and the graph need."""

    model: mujoco.MjModel
    robot: RobotInfo
    config: SimConfig
    instances: list[str]
    """Instance names; a segmentation pixel holds the index into this list (-1: background)."""
    geom_instance: np.ndarray
    """Per geom, its instance id (-1 for none)."""
    home_qpos: np.ndarray
    """Full ``qpos`` of the home configuration (robot at its home TCP pose, objects at their defaults)."""
    obstacle_geoms: np.ndarray
    """Geoms the arm must not touch (table, walls, cabinet bodies): the collision penalty reads them."""
    robot_geoms: np.ndarray
    object_bodies: dict[str, int]

    def instance_id(self, name: str) -> int:
        return self.instances.index(name)


class SceneBuilder:
    """Builds a scene for one robot; tasks call ``add_box`` and friends, then ``compile``."""

    def __init__(self, robot: str, config: SimConfig | None = None) -> None:
        self.config = config or SimConfig()
        self.spec = mujoco.MjSpec()
        self.spec.modelname = f"kgm3po_{robot}"
        robot_mj, self.robot_raw = robot_spec(robot)
        opt = self.spec.option
        opt.timestep = self.config.timestep
        opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        for key, value in self.robot_raw.options.items():
            setattr(opt, key, value)
        if self.robot_raw.options:
            # attach() keeps the parent's options: make the robot's agree to avoid conflict warnings
            for key, value in self.robot_raw.options.items():
                setattr(robot_mj.option, key, value)
        cam = self.config.camera
        vis = self.spec.visual
        vis.global_.offwidth = max(cam.width, 64)
        vis.global_.offheight = max(cam.height, 64)
        vis.quality.shadowsize = 1024
        vis.map.znear = 0.01
        vis.map.zfar = 10.0
        self.spec.stat.extent = 1.0
        self._instances: list[str] = ["table", "robot"]
        self._obstacles: list[str] = ["table"]
        self._add_environment()
        for geom in robot_mj.geoms:
            if geom.contype or geom.conaffinity:
                geom.contype, geom.conaffinity = ROBOT_CONTYPE, ROBOT_CONAFFINITY
        frame = self.spec.worldbody.add_frame()
        self.spec.attach(robot_mj, prefix=ROBOT_PREFIX, frame=frame)
        self._add_wrist_camera()
        self._add_scan_cameras()

    # ---------------------------------------------------------------- fixed parts
    def _add_environment(self) -> None:
        world = self.spec.worldbody
        world.add_light(
            name="key",
            pos=[0.5, -0.6, 1.6],
            dir=[-0.1, 0.4, -1.0],
            diffuse=[0.45] * 3,
            specular=[0.1] * 3,
            castshadow=True,
        )
        world.add_light(
            name="fill",
            pos=[0.3, 0.6, 1.4],
            dir=[0.1, -0.4, -1.0],
            diffuse=[0.25] * 3,
            specular=[0.05] * 3,
            castshadow=False,
        )
        self.spec.visual.headlight.ambient = [0.3, 0.3, 0.3]
        self.spec.visual.headlight.diffuse = [0.15, 0.15, 0.15]
        self.spec.visual.headlight.specular = [0.05, 0.05, 0.05]
        world.add_geom(
            name="floor",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[3, 3, 0.1],
            pos=[0, 0, -0.76],
            rgba=[0.35, 0.37, 0.4, 1],
            group=FULL_ONLY_GROUP,  # a plane costs ~0.15 ms per 64x64 frame in llvmpipe; fast mode skips it
            contype=SCENE_CONTYPE,
            conaffinity=SCENE_CONAFFINITY,
        )
        world.add_geom(
            name="table",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(TABLE_HALF),
            pos=list(TABLE_CENTRE),
            rgba=[0.62, 0.52, 0.42, 1],
            group=OBJECT_GROUP,
            friction=[1.0, 0.005, 0.0001],
            contype=SCENE_CONTYPE,
            conaffinity=SCENE_CONAFFINITY,
        )

    def _add_wrist_camera(self) -> None:
        cam = self.config.camera
        tcp = self.spec.site(ROBOT_PREFIX + self.robot_raw.tcp_site)
        body = tcp.parent
        offset = np.array(cam.wrist_offset)
        # Camera orientation in the TCP frame: look at a point on the approach axis, image-up = TCP +x.
        quat_in_tcp = look_at(offset, np.array([0.0, 0.0, cam.wrist_look_at]), up=np.array([1.0, 0.0, 0.0]))
        tcp_rot = quat_to_mat(np.array(tcp.quat))
        pos = np.array(tcp.pos) + tcp_rot @ offset
        body.add_camera(
            name=WRIST_CAMERA,
            pos=pos.tolist(),
            quat=quat_mul(np.array(tcp.quat), quat_in_tcp).tolist(),
            fovy=cam.wrist_fovy,
        )

    def _add_scan_cameras(self) -> None:
        centre = np.array([0.5, 0.0, 0.0])
        eyes = [(1.05, 0.45, 0.55), (1.05, -0.45, 0.55), (0.35, 0.7, 0.6), (0.35, -0.7, 0.6)]
        for name, eye in zip(SCAN_CAMERAS, eyes, strict=True):
            self.spec.worldbody.add_camera(
                name=name,
                pos=list(eye),
                quat=look_at(np.array(eye), centre).tolist(),
                fovy=self.config.camera.scan_fovy,
            )

    # ---------------------------------------------------------------- task objects
    def add_body(
        self,
        name: str,
        pos: tuple[float, float, float] = (0.5, 0.0, 0.0),
        kind: str = "free",
        parent: mujoco.MjsBody | None = None,
        obstacle: bool = False,
    ) -> mujoco.MjsBody:
        """A registered object body: ``free`` (a free joint), ``fixture`` (mocap: placed by the task, never
        pushed), ``part`` (a child of ``parent``, e.g. a drawer or a handle, joints added by the caller)."""
        if kind not in ("free", "fixture", "part"):
            raise unknown("body kind", kind, ("free", "fixture", "part"), "kinds")
        holder = parent if kind == "part" else self.spec.worldbody
        if holder is None:
            raise ValueError("a part needs a parent body")
        body = holder.add_body(name=name, pos=list(pos), mocap=kind == "fixture")
        if kind == "free":
            body.add_freejoint(name=f"{name}_joint")
        self._register(name, obstacle)
        return body

    @staticmethod
    def add_geom(
        body: mujoco.MjsBody,
        name: str | None,
        shape: str,
        size: tuple[float, ...],
        rgba: tuple[float, ...],
        pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
        quat: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0),
        mass: float = 0.0,
        friction: float = 1.0,
    ) -> mujoco.MjsGeom:
        """A visible, colliding scene geom (``box``, ``cylinder``, ``capsule`` or ``sphere``)."""
        kw: dict = {"name": name} if name else {}
        return body.add_geom(
            type=getattr(mujoco.mjtGeom, f"mjGEOM_{shape.upper()}"),
            size=list(size),
            rgba=list(rgba),
            pos=list(pos),
            quat=list(quat),
            group=OBJECT_GROUP,
            mass=mass,
            friction=[friction, 0.005, 0.0001],
            condim=3,
            contype=SCENE_CONTYPE,
            conaffinity=SCENE_CONAFFINITY,
            **kw,
        )

    def add_box(
        self,
        name: str,
        half_size: tuple[float, float, float],
        rgba: tuple[float, float, float, float],
        pos: tuple[float, float, float] = (0.5, 0.0, 0.02),
        free: bool = True,
        mass: float = 0.05,
        friction: float = 1.0,
        obstacle: bool = False,
    ) -> mujoco.MjsBody:
        """A box object (a free body, or a fixture when ``free=False``) whose geom shares its name."""
        body = self.add_body(name, pos, "free" if free else "fixture", obstacle=obstacle)
        self.add_geom(body, name, "box", half_size, rgba, mass=mass if free else 0.0, friction=friction)
        return body

    def _register(self, name: str, obstacle: bool) -> None:
        if name in self._instances:
            raise ValueError(f"duplicate scene object {name!r}")
        self._instances.append(name)
        if obstacle:
            self._obstacles.append(name)

    # ---------------------------------------------------------------- compile
    def compile(self) -> Scene:
        """Compile the model; ``home_qpos`` is the model's ``qpos0`` until
        ``kgm3po.sim.controller.set_home(scene, tcp_pos, tcp_quat)`` solves the posture for a TCP pose."""
        model = self.spec.compile()
        robot = _prefixed(self.robot_raw)
        geom_instance = np.full(model.ngeom, -1, dtype=np.int32)
        robot_root = model.body(robot.root_body).id
        for g in range(model.ngeom):
            if g == model.geom("table").id:
                geom_instance[g] = 0
            elif _top_body(model, model.geom_bodyid[g]) == robot_root:
                geom_instance[g] = 1
            else:
                geom_instance[g] = _registered_ancestor(model, model.geom_bodyid[g], self._instances)
        obstacle_ids = [i for i, n in enumerate(self._instances) if n in self._obstacles]
        scene = Scene(
            model=model,
            robot=robot,
            config=self.config,
            instances=list(self._instances),
            geom_instance=geom_instance,
            home_qpos=model.qpos0.copy(),
            obstacle_geoms=np.flatnonzero(np.isin(geom_instance, obstacle_ids)),
            robot_geoms=np.flatnonzero(geom_instance == 1),
            object_bodies={n: model.body(n).id for n in self._instances[2:]},  # after table and robot
        )
        return scene


def _top_body(model: mujoco.MjModel, body: int) -> int:
    """The ancestor of ``body`` that is a direct child of the world."""
    while model.body_parentid[body] != 0:
        body = model.body_parentid[body]
    return body


def _registered_ancestor(model: mujoco.MjModel, body: int, instances: list[str]) -> int:
    """Instance id of the nearest ancestor (or self) that is a registered object, -1 if none."""
    while body != 0:
        name = model.body(body).name
        if name in instances:
            return instances.index(name)
        body = model.body_parentid[body]
    return -1


def _prefixed(info: RobotInfo) -> RobotInfo:
    """The robot's names as they appear in the assembled model."""
    p = ROBOT_PREFIX
    names = (
        "arm_joints",
        "arm_actuators",
        "gripper_actuators",
        "gripper_joints",
        "left_finger_bodies",
        "right_finger_bodies",
    )
    changes = {k: tuple(p + n for n in getattr(info, k)) for k in names}
    return replace(info, tcp_site=p + info.tcp_site, root_body=p + info.root_body, **changes)


DOWN_QUAT = mat_to_quat(np.diag([1.0, -1.0, -1.0]))
"""TCP orientation pointing straight down with its x axis along world +x (fingers close along world y)."""
