"""Scene objects the tasks share: an open-top bin, a drawer cabinet, a cone-shaped cover, a wall."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from kgm3po.sim.geometry import axis_angle_to_quat, quat_mul, yaw_quat
from kgm3po.sim.scene import SceneBuilder

GREY = (0.55, 0.57, 0.6, 1.0)
WOOD = (0.72, 0.58, 0.4, 1.0)


@dataclass(frozen=True)
class BinSpec:
    inner_half: float = 0.055
    """Half the inner width of the square bin (m)."""
    wall_height: float = 0.05
    """Rim height above the table (m)."""
    wall: float = 0.006
    """Wall thickness (m)."""

    @property
    def radius(self) -> float:
        return (self.inner_half + self.wall) * np.sqrt(2)


def add_bin(builder: SceneBuilder, name: str, spec: BinSpec, rgba=(0.25, 0.45, 0.7, 1.0)) -> mujoco.MjsBody:
    """A square open-top bin (the "square peg" receptacle): a fixture with a floor and four walls."""
    body = builder.add_body(name, (0.5, 0.3, 0.0), kind="fixture")
    h, w, t = spec.inner_half, spec.wall_height, spec.wall
    builder.add_geom(body, f"{name}_floor", "box", (h + t, h + t, 0.002), rgba, pos=(0, 0, 0.002))
    for sx, sy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        size = (t / 2, h + t, w / 2) if sx else (h + t, t / 2, w / 2)
        builder.add_geom(body, None, "box", size, rgba, pos=(sx * (h + t / 2), sy * (h + t / 2), w / 2))
    return body


@dataclass(frozen=True)
class CabinetSpec:
    depth: float = 0.24
    """Outer size along the drawer axis (m)."""
    width: float = 0.30
    """Outer width (m)."""
    height: float = 0.16
    """Outer height (m); low enough for the hand to pass over it."""
    panel: float = 0.01
    """Panel thickness (m)."""
    travel: float = 0.16
    """Drawer range (m)."""
    handle_standoff: float = 0.055
    """Distance of the vertical bar handle in front of the drawer front (m): room for the hand."""
    handle_half_length: float = 0.04
    """Half length of the bar (m)."""
    handle_radius: float = 0.008
    """Half thickness of the square bar (m)."""


def add_cabinet(builder: SceneBuilder, spec: CabinetSpec) -> None:
    """A cabinet (fixture, an obstacle) with one drawer on a slide joint and a vertical bar handle.

    Cabinet frame: the front faces local -x, the drawer opens along -x. Instances: ``cabinet`` (the
    carcass), ``drawer``, ``handle``.
    """
    d, w, h, t = spec.depth / 2, spec.width / 2, spec.height / 2, spec.panel
    cab = builder.add_body("cabinet", (0.65, 0.0, h), kind="fixture", obstacle=True)
    add = builder.add_geom
    add(cab, "cabinet_bottom", "box", (d, w, t / 2), WOOD, pos=(0, 0, -h + t / 2))
    add(cab, "cabinet_top", "box", (d, w, t / 2), WOOD, pos=(0, 0, h - t / 2))
    add(cab, "cabinet_left", "box", (d, t / 2, h), WOOD, pos=(0, w - t / 2, 0))
    add(cab, "cabinet_right", "box", (d, t / 2, h), WOOD, pos=(0, -w + t / 2, 0))
    add(cab, "cabinet_back", "box", (t / 2, w, h), WOOD, pos=(d - t / 2, 0, 0))
    drawer = builder.add_body("drawer", (0, 0, 0), kind="part", parent=cab)
    drawer.add_joint(
        name="drawer_slide",
        type=mujoco.mjtJoint.mjJNT_SLIDE,
        axis=[-1, 0, 0],
        range=[0.0, spec.travel],
        damping=[4.0, 0, 0],
        armature=0.05,
        frictionloss=0.2,
    )
    gap = 0.004
    dw, dh, dd = w - t - gap, h - t - gap, d - t - 0.01
    front = (0.8, 0.75, 0.7, 1.0)
    add(drawer, "drawer_front", "box", (0.006, dw, dh), front, pos=(-d + 0.006, 0, 0), mass=0.3)
    add(drawer, "drawer_bottom", "box", (dd, dw, 0.004), front, pos=(0.0, 0, -dh + 0.004), mass=0.2)
    add(drawer, "drawer_back", "box", (0.004, dw, dh * 0.6), front, pos=(dd - 0.004, 0, -dh * 0.4), mass=0.1)
    hx = -d - spec.handle_standoff
    handle = builder.add_body("handle", (hx, 0, 0), kind="part", parent=drawer)
    dark = (0.2, 0.2, 0.22, 1.0)
    r = spec.handle_radius
    add(handle, "handle_bar", "box", (r, r, spec.handle_half_length), dark, mass=0.05, friction=1.5)
    for z in (-spec.handle_half_length * 0.8, spec.handle_half_length * 0.8):
        add(
            handle,
            None,
            "box",
            (spec.handle_standoff / 2, 0.005, 0.005),
            dark,
            pos=(spec.handle_standoff / 2, 0, z),
            mass=0.01,
        )


@dataclass(frozen=True)
class CoverSpec:
    bottom_radius: float = 0.055
    """Radius of the cone's rim on the table (m)."""
    top_radius: float = 0.025
    """Radius at the top (m)."""
    height: float = 0.08
    """Height of the cone (m), without the knob."""
    panels: int = 8
    """Number of tilted panels the shell is made of."""
    thickness: float = 0.003
    """Half thickness of a panel (m)."""
    knob_half: float = 0.012
    """Half width of the square knob on top, the part the gripper takes."""
    piece_mass: float = 0.01
    """Mass of each piece (panels, cap, knob; kg)."""
    knob_friction: float = 1.0
    """Sliding friction of the knob (MuJoCo's default 1; a rubber knob grips better)."""

    def clearance(self, cover_xy: np.ndarray, cube_xy: np.ndarray, cube_half: float) -> float:
        """How far (xy, m) the rim stands outside the circle around a cube's footprint; negative while the
        cover still overlaps the cube. Measured from the cube where it is now, so a cover pushed along with
        the cube inside it stays over it."""
        gap = float(np.linalg.norm(np.asarray(cover_xy)[:2] - np.asarray(cube_xy)[:2]))
        return gap - self.bottom_radius - cube_half * float(np.sqrt(2))


def add_cover(builder: SceneBuilder, name: str, spec: CoverSpec, rgba=(0.9, 0.45, 0.1, 1.0)) -> None:
    """A hollow cone-shaped cover (a ring of tilted panels, a cap and a knob) that can hide a cube under it.

    Made of convex pieces so MuJoCo collides with it as a hollow shell.
    """
    body = builder.add_body(name, (0.5, -0.3, 0.0), kind="free")
    r0, r1, h = spec.bottom_radius, spec.top_radius, spec.height
    tilt = np.arctan2(r0 - r1, h)
    slant = np.hypot(h, r0 - r1)
    mid = (r0 + r1) / 2
    half_width = mid * np.tan(np.pi / spec.panels) * 1.08
    for i in range(spec.panels):
        theta = 2 * np.pi * i / spec.panels
        quat = quat_mul(yaw_quat(theta), axis_angle_to_quat(np.array([0.0, -tilt, 0.0])))
        pos = (mid * np.cos(theta), mid * np.sin(theta), h / 2)
        builder.add_geom(
            body,
            None,
            "box",
            (spec.thickness, half_width, slant / 2),
            rgba,
            pos=pos,
            quat=tuple(quat),
            mass=spec.piece_mass,
        )
    builder.add_geom(
        body, f"{name}_cap", "cylinder", (r1 + spec.thickness, 0.003), rgba, pos=(0, 0, h), mass=spec.piece_mass
    )
    k = spec.knob_half
    builder.add_geom(
        body,
        f"{name}_knob",
        "box",
        (k, k, 0.015),
        (0.2, 0.2, 0.22, 1.0),
        pos=(0, 0, h + 0.015),
        mass=spec.piece_mass,
        friction=spec.knob_friction,
    )


def add_wall(builder: SceneBuilder, name: str, half_size: tuple[float, float, float]) -> None:
    """A static wall (fixture, an obstacle for the collision penalty)."""
    body = builder.add_body(name, (0.6, 0.0, half_size[2]), kind="fixture", obstacle=True)
    builder.add_geom(body, name, "box", half_size, GREY)


def set_fixture_pose(sim, body: int, pos: np.ndarray, yaw: float = 0.0) -> None:
    """Place a mocap fixture."""
    mocap = sim.model.body_mocapid[body]
    sim.data.mocap_pos[mocap] = pos
    sim.data.mocap_quat[mocap] = yaw_quat(yaw)
