"""Domain randomisation as an event manager of named terms (Isaac Lab style: function, mode, parameters).

Modes: ``startup`` (at the first reset and at every explicitly seeded reset, so that a seed fixes the
whole episode whatever ran before), ``reset`` (every reset, after the task laid out its
scene), ``interval`` (every ``interval`` control steps, before the physics) and ``observation`` (applied
to each rendered image: RGB and depth noise). Model parameters a term changes are restored to their
nominal values before each re-draw, so draws never compound. ``scale`` (0..1, set by the curriculum)
multiplies every range. All draws come from a generator seeded from the env's, so a seed still fixes the
episode bit for bit.

Presets: ``none`` (no terms) and ``default`` (everything on, moderate ranges). A task can override
``Task.event_terms(preset)`` to change its own set.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from kgm3po.settings import unknown
from kgm3po.sim.backend import MujocoBackend
from kgm3po.sim.geometry import axis_angle_to_quat, quat_mul

EVENT_MODES = ("startup", "reset", "interval", "observation")
PRESETS = ("none", "default")


@dataclass
class EventContext:
    """What an event term may touch."""

    sim: MujocoBackend
    bodies: list[int]
    """Bodies the task lets randomisation act on (its movable objects)."""
    free_bodies: list[int]
    recoloured: list[int]
    """Geoms the task re-colours at every reset (their jitter is relative to the task's colour)."""
    rng: np.random.Generator
    scale: float = 1.0
    nominal: dict[str, np.ndarray] = field(default_factory=dict)
    cache: dict[str, np.ndarray] = field(default_factory=dict)
    """Per-episode scratch space of terms (cleared at every reset)."""
    banks: dict[tuple, np.ndarray] = field(default_factory=dict)
    """Unit-normal noise banks of the observation terms, kept across episodes (redrawn after a seeded reset,
    so a seed still fixes an episode): drawing one costs ~3 ms, an eighth of a 24-step episode's render time."""

    def noise_bank(self, name: str, shape: tuple[int, ...], size: int) -> np.ndarray:
        """``size`` frames of standard normals of ``shape`` (float32) for the observation term ``name``."""
        key = (name, shape, size)
        bank = self.banks.get(key)
        if bank is None:
            bank = self.banks[key] = self.rng.standard_normal((size, *shape), dtype=np.float32)
        return bank

    def restore(self, key: str, array: np.ndarray) -> np.ndarray:
        """Reset ``array`` (a model field) to its saved nominal value, saving it the first time."""
        if key not in self.nominal:
            self.nominal[key] = array.copy()
        array[...] = self.nominal[key]
        return self.nominal[key]

    def factor(self, spread: float, size: int | tuple[int, ...] = ()) -> np.ndarray:
        s = spread * self.scale
        return self.rng.uniform(1.0 - s, 1.0 + s, size)

    def offset(self, spread: float, size: int | tuple[int, ...] = ()) -> np.ndarray:
        s = spread * self.scale
        return self.rng.uniform(-s, s, size)


EventFn = Callable[..., Any]


@dataclass(frozen=True)
class EventTerm:
    """One named randomisation: ``fn(ctx, params)`` (``fn(ctx, params, image)`` for observation terms)."""

    name: str
    fn: EventFn
    mode: str
    params: Mapping[str, Any] = field(default_factory=dict)
    interval: int = 1
    """Control steps between calls (``interval`` mode)."""

    def __post_init__(self) -> None:
        if self.mode not in EVENT_MODES:
            raise ValueError(f"event {self.name!r}: unknown mode {self.mode!r}; valid modes: {', '.join(EVENT_MODES)}")


# ------------------------------------------------------------------ physics terms
def object_mass(ctx: EventContext, p: Mapping[str, Any]) -> None:
    """Scale the mass and inertia of the task's movable objects by U[1 - spread, 1 + spread]."""
    m = ctx.sim.model
    mass = ctx.restore("body_mass", m.body_mass)
    inertia = ctx.restore("body_inertia", m.body_inertia)
    for b in ctx.bodies:
        if mass[b] > 0:
            f = float(ctx.factor(p["spread"]))
            m.body_mass[b] = mass[b] * f
            m.body_inertia[b] = inertia[b] * f
    # mass-dependent constants (the constraint solver's inverse weights); mj_setConst works at qpos0 and
    # leaves the data there, so keep the state the task laid out
    d = ctx.sim.data
    state = (d.qpos.copy(), d.qvel.copy(), d.mocap_pos.copy(), d.mocap_quat.copy())
    mujoco.mj_setConst(m, d)
    d.qpos[:], d.qvel[:], d.mocap_pos[:], d.mocap_quat[:] = state


def object_friction(ctx: EventContext, p: Mapping[str, Any]) -> None:
    """Scale the sliding friction of the objects' geoms by U[1 - spread, 1 + spread]."""
    m = ctx.sim.model
    friction = ctx.restore("geom_friction", m.geom_friction)
    for g in np.flatnonzero(np.isin(m.geom_bodyid, ctx.bodies)):
        m.geom_friction[g, 0] = friction[g, 0] * float(ctx.factor(p["spread"]))


def joint_damping(ctx: EventContext, p: Mapping[str, Any]) -> None:
    """Scale the damping and friction loss of the named task joints (e.g. a drawer slide)."""
    m = ctx.sim.model
    damping = ctx.restore("dof_damping", m.dof_damping)
    frictionloss = ctx.restore("dof_frictionloss", m.dof_frictionloss)
    for name in p["joints"]:
        dof = m.jnt_dofadr[m.joint(name).id]
        m.dof_damping[dof] = damping[dof] * float(ctx.factor(p["spread"]))
        m.dof_frictionloss[dof] = frictionloss[dof] * float(ctx.factor(p["spread"]))


def push(ctx: EventContext, p: Mapping[str, Any]) -> None:
    """With probability ``prob``, push a random free object horizontally for one control step."""
    d = ctx.sim.data
    d.xfrc_applied[:] = 0.0
    if ctx.free_bodies and ctx.rng.random() < p["prob"]:
        body = ctx.free_bodies[int(ctx.rng.integers(len(ctx.free_bodies)))]
        angle = ctx.rng.uniform(0, 2 * np.pi)
        force = ctx.rng.uniform(0, p["force"]) * ctx.scale
        d.xfrc_applied[body, :2] = force * np.array([np.cos(angle), np.sin(angle)])


# ------------------------------------------------------------------ appearance terms
def colours(ctx: EventContext, p: Mapping[str, Any]) -> None:
    """Jitter the table and floor colours (``surface``) and the objects' colours (``objects``, small: the
    goal names a colour)."""
    m = ctx.sim.model
    rgba = m.geom_rgba
    surfaces = [m.geom("table").id, m.geom("floor").id]
    nominal = ctx.restore("surface_rgba", rgba[surfaces])
    rgba[surfaces, :3] = np.clip(nominal[:, :3] + ctx.offset(p["surface"], (2, 3)), 0, 1)
    objects = np.flatnonzero(np.isin(m.geom_bodyid, ctx.bodies))
    fixed = np.setdiff1d(objects, ctx.recoloured)
    rgba[fixed] = ctx.restore("object_rgba", rgba[fixed])  # not re-coloured by the task: back to nominal
    rgba[objects, :3] = np.clip(rgba[objects, :3] + ctx.offset(p["objects"], (len(objects), 3)), 0, 1)


def lighting(ctx: EventContext, p: Mapping[str, Any]) -> None:
    """Scale light intensities, move the lights, vary the ambient level."""
    m = ctx.sim.model
    diffuse = ctx.restore("light_diffuse", m.light_diffuse)
    pos = ctx.restore("light_pos", m.light_pos)
    m.light_diffuse[:] = diffuse * ctx.factor(p["intensity"], (m.nlight, 1))
    m.light_pos[:] = pos + ctx.offset(p["position"], pos.shape)
    ambient = ctx.restore("headlight_ambient", m.vis.headlight.ambient)
    m.vis.headlight.ambient[:] = np.clip(ambient + ctx.offset(p["ambient"]), 0, 1)


def camera_pose(ctx: EventContext, p: Mapping[str, Any]) -> None:
    """Jitter every camera's mounting position (m) and orientation (rad)."""
    m = ctx.sim.model
    pos = ctx.restore("cam_pos", m.cam_pos)
    quat = ctx.restore("cam_quat", m.cam_quat)
    for c in range(m.ncam):
        m.cam_pos[c] = pos[c] + ctx.offset(p["position"], 3)
        m.cam_quat[c] = quat_mul(quat[c], axis_angle_to_quat(ctx.offset(p["rotation"], 3)))


def camera_intrinsics(ctx: EventContext, p: Mapping[str, Any]) -> None:
    """Jitter every camera's vertical field of view (degrees)."""
    m = ctx.sim.model
    fovy = ctx.restore("cam_fovy", m.cam_fovy)
    m.cam_fovy[:] = fovy + ctx.offset(p["fovy"], m.ncam)


# ------------------------------------------------------------------ observation terms
def rgb_noise(ctx: EventContext, p: Mapping[str, Any], image: np.ndarray) -> np.ndarray:
    """Additive Gaussian pixel noise (std in uint8 levels).

    Drawing 12k normals per frame costs as much as a third of the render, so every frame adds one of ``bank``
    unit-normal frames (drawn once, ``EventContext.noise_bank``) picked at random, scaled by the std.
    """
    bank = ctx.noise_bank("rgb_noise", image.shape, p.get("bank", 16))
    noise = np.rint(bank[ctx.rng.integers(len(bank))] * np.float32(p["std"] * ctx.scale))
    return np.clip(image + noise, 0, 255).astype(np.uint8)


def depth_noise(ctx: EventContext, p: Mapping[str, Any], depth: np.ndarray) -> np.ndarray:
    """Gaussian depth noise: ``std`` metres plus ``relative`` x depth (unit normals from a bank, like
    ``rgb_noise``)."""
    bank = ctx.noise_bank("depth_noise", depth.shape, p.get("bank", 16))
    std = (np.float32(p["std"]) + np.float32(p["relative"]) * depth) * np.float32(ctx.scale)
    return depth + bank[ctx.rng.integers(len(bank))] * std


def default_terms() -> list[EventTerm]:
    """Every term on, with moderate ranges (the ``default`` preset)."""
    return [
        EventTerm("object_mass", object_mass, "startup", {"spread": 0.3}),
        EventTerm("object_friction", object_friction, "reset", {"spread": 0.2}),
        EventTerm("push", push, "interval", {"prob": 0.05, "force": 0.8}, interval=1),
        EventTerm("colours", colours, "reset", {"surface": 0.08, "objects": 0.04}),
        EventTerm("lighting", lighting, "reset", {"intensity": 0.3, "position": 0.2, "ambient": 0.08}),
        EventTerm("camera_pose", camera_pose, "reset", {"position": 0.005, "rotation": 0.03}),
        EventTerm("camera_intrinsics", camera_intrinsics, "reset", {"fovy": 1.5}),
        EventTerm("rgb_noise", rgb_noise, "observation", {"std": 3.0, "kind": "rgb"}),
        EventTerm("depth_noise", depth_noise, "observation", {"std": 0.002, "relative": 0.005, "kind": "depth"}),
    ]


class EventManager:
    """Applies the terms of each mode at the right time."""

    def __init__(
        self,
        terms: list[EventTerm],
        sim: MujocoBackend,
        bodies: list[int],
        free_bodies: list[int],
        recoloured: list[int] | None = None,
    ) -> None:
        names = [t.name for t in terms]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate event term names: {names}")
        self.terms = terms
        self.ctx = EventContext(
            sim=sim, bodies=bodies, free_bodies=free_bodies, recoloured=recoloured or [], rng=np.random.default_rng(0)
        )
        self._started = False

    @property
    def scale(self) -> float:
        return self.ctx.scale

    @scale.setter
    def scale(self, value: float) -> None:
        self.ctx.scale = float(np.clip(value, 0.0, 1.0))

    def reset(self, rng: np.random.Generator, seeded: bool = False) -> None:
        """Re-seed from the env's generator; startup terms on the first or a seeded reset; then reset terms."""
        self.ctx.rng = np.random.default_rng(rng.integers(2**63))
        self.ctx.cache.clear()
        if seeded:
            self.ctx.banks.clear()
        self.ctx.sim.data.xfrc_applied[:] = 0.0
        if seeded or not self._started:
            self._run("startup")
            self._started = True
        self._run("reset")

    def step(self, step: int) -> None:
        for t in self.terms:
            if t.mode == "interval" and step % t.interval == 0:
                t.fn(self.ctx, t.params)

    def observe(self, kind: str, image: np.ndarray) -> np.ndarray:
        """Apply the observation terms for ``kind`` (``rgb`` or ``depth``)."""
        for t in self.terms:
            if t.mode == "observation" and t.params.get("kind") == kind:
                image = t.fn(self.ctx, t.params, image)
        return image

    def _run(self, mode: str) -> None:
        for t in self.terms:
            if t.mode == mode:
                t.fn(self.ctx, t.params)
        self.ctx.sim.forward()


def preset_terms(preset: str) -> list[EventTerm]:
    if preset not in PRESETS:
        raise unknown("randomisation preset", preset, PRESETS, "presets")
    return [] if preset == "none" else default_terms()
