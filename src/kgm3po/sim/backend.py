"""The one seam between tasks/envs and the physics + rendering engine (MuJoCo on the CPU here).

Tasks and envs talk to a ``MujocoBackend``: reset to a state, apply an action for one control step,
read privileged state, render a camera. A GPU backend (MuJoCo Warp on the same MJCF) would implement the
same methods without touching the tasks.
"""

from __future__ import annotations

import mujoco
import numpy as np

from kgm3po.sim.controller import ControllerConfig, DiffIKController
from kgm3po.sim.rendering import Frame, Renderer
from kgm3po.sim.scene import Scene

GRASP_MAX_NORMAL_COS = 0.5
"""A finger contact counts for a grasp when |contact normal · approach axis| is at most this (≥ 60° apart)."""


class MujocoBackend:
    """Physics, controller and cameras of one scene."""

    def __init__(self, scene: Scene, controller: ControllerConfig | None = None) -> None:
        self.scene = scene
        self.model = scene.model
        self.data = mujoco.MjData(self.model)
        self.controller = DiffIKController(scene, controller)
        robot = scene.robot
        m = self.model
        self.arm_qadr = self.controller.qadr
        self.arm_dadr = self.controller.dadr
        self.grip_qadr = np.array([m.joint(n).qposadr[0] for n in robot.gripper_joints])
        self._grip_qadr = [int(a) for a in self.grip_qadr]
        self._renderers: dict[tuple[int, int, str], Renderer] = {}
        self._robot_geom = np.zeros(m.ngeom, bool)
        self._robot_geom[scene.robot_geoms] = True
        self._obstacle_geom = np.zeros(m.ngeom, bool)
        self._obstacle_geom[scene.obstacle_geoms] = True
        self._left = self._body_geom_mask(robot.left_finger_bodies)
        self._pairs_key: tuple[float, int] | None = None
        self._pairs = np.zeros((0, 2), dtype=np.int32)
        self._right = self._body_geom_mask(robot.right_finger_bodies)

    def _body_geom_mask(self, bodies: tuple[str, ...]) -> np.ndarray:
        ids = [self.model.body(b).id for b in bodies]
        return np.isin(self.model.geom_bodyid, ids)

    # ------------------------------------------------------------------ stepping
    def reset(self, qpos: np.ndarray) -> None:
        """Zero velocities, set ``qpos``, hold the arm there and anchor the controller."""
        mujoco.mj_resetData(self.model, self.data)
        self._pairs_key = None
        self.data.qpos[:] = qpos
        mujoco.mj_forward(self.model, self.data)
        self.data.ctrl[self.controller.arm_act] = qpos[self.arm_qadr]
        self.data.ctrl[self.controller.grip_act] = self.controller.grip_open
        self.controller.reset(self.data)

    def step(self, action: np.ndarray) -> None:
        """One control step: IK for the action, then the physics substeps."""
        self.controller.command(self.data, action)
        mujoco.mj_step(self.model, self.data, nstep=self.scene.config.substeps)

    def forward(self) -> None:
        mujoco.mj_forward(self.model, self.data)
        self._pairs_key = None

    # ------------------------------------------------------------------ state
    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.controller.tcp_pose(self.data)

    def arm_qpos(self) -> np.ndarray:
        return self.data.qpos[self.arm_qadr].copy()

    def arm_qvel(self) -> np.ndarray:
        return self.data.qvel[self.arm_dadr].copy()

    def gripper_opening(self) -> float:
        """1 fully open ... 0 fully closed."""
        robot = self.scene.robot
        # plain float arithmetic: np.mean / np.clip on a scalar cost ~10 us, and this runs several times a step
        qpos, (first, *rest) = self.data.qpos, self._grip_qadr
        q = float(qpos[first])
        for a in rest:  # summed in numpy's order: first + the rest
            q += float(qpos[a])
        q /= len(self._grip_qadr)
        x = (q - robot.gripper_closed_qpos) / (robot.gripper_open_qpos - robot.gripper_closed_qpos)
        return min(max(x, 0.0), 1.0)

    def _contact_pairs(self) -> np.ndarray:
        """Geom pairs in contact, read once per physics state (evaluate() asks several times)."""
        key = (self.data.time, self.data.ncon)
        if key != self._pairs_key:
            n = self.data.ncon
            self._pairs = self.data.contact.geom[:n].copy() if n else np.zeros((0, 2), dtype=np.int32)
            self._pairs_key = key
        return self._pairs

    def _contacts_between(self, mask_a: np.ndarray, mask_b: np.ndarray) -> np.ndarray:
        """Per active contact: whether it joins a geom selected by ``mask_a`` and one selected by ``mask_b``."""
        pairs = self._contact_pairs()
        g1, g2 = pairs[:, 0], pairs[:, 1]
        return (mask_a[g1] & mask_b[g2]) | (mask_a[g2] & mask_b[g1])

    def touching(self, mask_a: np.ndarray, mask_b: np.ndarray) -> bool:
        """Whether any geom selected by ``mask_a`` is in contact with one selected by ``mask_b``."""
        return bool(np.any(self._contacts_between(mask_a, mask_b)))

    def geoms_of(self, instance: str) -> np.ndarray:
        """Boolean geom mask of a scene instance."""
        return self.scene.geom_instance == self.scene.instance_id(instance)

    def grasping(self, object_mask: np.ndarray) -> bool:
        """Both fingers hold the object from the side: each touches it with a contact whose normal is at least
        60° away from the approach axis (``GRASP_MAX_NORMAL_COS``).

        Touching alone is not a grasp: fingertips pressed down on a cube's top face touch it with both fingers
        too (normals near the approach axis), and a policy learned to be paid for that (BENCHMARKS.md). The
        expert's grasps touch the sides (normals ~90° from the axis)."""
        n = self.data.ncon
        if not n:
            return False
        approach = self.data.site_xmat[self.controller.site].reshape(3, 3)[:, 2]
        lateral = np.abs(self.data.contact.frame[:n, :3] @ approach) <= GRASP_MAX_NORMAL_COS
        return bool(
            np.any(lateral & self._contacts_between(self._left, object_mask))
            and np.any(lateral & self._contacts_between(self._right, object_mask))
        )

    def arm_collision(self) -> bool:
        """The robot touches an obstacle (table, walls, cabinet bodies)."""
        return self.touching(self._robot_geom, self._obstacle_geom)

    # ------------------------------------------------------------------ cameras
    def renderer(self, width: int, height: int, mode: str) -> Renderer:
        key = (width, height, mode)
        if key not in self._renderers:
            self._renderers[key] = Renderer(
                self.model, width, height, mode, self.scene.geom_instance, self.scene.instance_id("robot")
            )
        return self._renderers[key]

    def render(
        self,
        camera: int | str,
        width: int | None = None,
        height: int | None = None,
        mode: str = "fast",
        rgb: bool = True,
        depth: bool = False,
        segmentation: bool | str = False,
    ) -> Frame:
        cam_cfg = self.scene.config.camera
        cam = self.model.camera(camera).id if isinstance(camera, str) else camera
        r = self.renderer(width or cam_cfg.width, height or cam_cfg.height, mode)
        return r.render(self.data, cam, rgb=rgb, depth=depth, segmentation=segmentation)

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()
