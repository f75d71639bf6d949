"""Camera rendering: RGB (uint8), metric depth and instance segmentation, plus intrinsics and poses.

Conventions (what the scene graph builds on): images are row-major with row 0 at the top. ``intrinsics``
is the OpenCV pinhole matrix K (x right, y down, z forward; pixel centres at integer coordinates) and
``camera_pose`` is the 4x4 world-from-camera transform of that OpenCV frame, so a pixel (u, v) with depth
d back-projects to ``pose @ [d (u - cx) / fx, d (v - cy) / fy, d, 1]``. Depth is the distance along the
optical axis (z), in metres.

Render modes: ``fast`` draws collision / proxy geometry (geom groups 0, 1, 3, 4) with two lights (the
headlight and the key light) and no shadows, reflections or skybox — the training mode; ``full`` draws
the visual meshes (groups 0-2) with every light and shadows — for videos and figures. Neither
multisamples (MSAA would blend depth and ids at edges).

Segmentation costs a second pass. ``segmentation="objects"`` makes it cheap: the second pass draws only the
scene objects (geom group 0, a handful of boxes) and every pixel where the first pass saw something nearer
(the robot) gets the ``occluder`` instance id — the same image as the full pass except for ties at
robot/object contact edges, at a fraction of the cost (llvmpipe pays ~10-30 us per drawn geom at 64x64).
"""

from __future__ import annotations

import atexit
import contextlib
import weakref
from dataclasses import dataclass

import mujoco
import numpy as np

from kgm3po.settings import unknown
from kgm3po.sim.gl import gl_context

_LIVE: weakref.WeakSet[Renderer] = weakref.WeakSet()
RENDER_MODES = ("fast", "full")
FAST_LIGHTS = 2
_FLIP_YZ = np.diag([1.0, -1.0, -1.0])
SEGMENTATION_MODES = ("full", "objects")
OBJECT_GROUPS = (1, 0, 0, 0, 0, 0)
_OCCLUSION_EPS = 1e-7


@dataclass
class Frame:
    """One camera image; fields not requested are ``None``."""

    rgb: np.ndarray | None = None
    """(H, W, 3) uint8."""
    depth: np.ndarray | None = None
    """(H, W) float32 metres along the optical axis."""
    segmentation: np.ndarray | None = None
    """(H, W) int32 instance ids (-1: background)."""


def intrinsics(model: mujoco.MjModel, camera: int, width: int, height: int) -> np.ndarray:
    """OpenCV intrinsic matrix of a MuJoCo camera rendered at ``width`` x ``height``."""
    fovy = np.deg2rad(model.cam_fovy[camera])
    f = 0.5 * height / np.tan(0.5 * fovy)
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def camera_pose(data: mujoco.MjData, camera: int) -> np.ndarray:
    """World-from-camera 4x4 transform of the OpenCV camera frame."""
    pose = np.eye(4)
    pose[:3, :3] = data.cam_xmat[camera].reshape(3, 3) @ _FLIP_YZ
    pose[:3, 3] = data.cam_xpos[camera]
    return pose


class Renderer:
    """Offscreen renderer for one model at one resolution and render mode."""

    def __init__(
        self,
        model: mujoco.MjModel,
        width: int,
        height: int,
        mode: str = "fast",
        geom_instance: np.ndarray | None = None,
        occluder: int = -1,
    ) -> None:
        if mode not in RENDER_MODES:
            raise unknown("render mode", mode, RENDER_MODES, "modes")
        self.model, self.width, self.height, self.mode = model, width, height, mode
        self.geom_instance = geom_instance
        self.occluder = occluder
        """Instance id given to pixels where a non-object geom (the robot) hides the objects."""
        self._gl = gl_context(width, height)
        _LIVE.add(self)
        vis = model.vis
        q = vis.quality
        saved = (vis.global_.offwidth, vis.global_.offheight, q.offsamples, q.numslices, q.numstacks, q.numquads)
        vis.global_.offwidth, vis.global_.offheight = width, height
        # No multisampling in either mode: resolving MSAA blends depth and segmentation ids at object edges.
        q.offsamples = 0
        if mode == "fast":  # coarse tessellation of capsules and cylinders
            q.numslices, q.numstacks, q.numquads = 8, 2, 1
        try:
            self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        finally:
            vis.global_.offwidth, vis.global_.offheight = saved[0], saved[1]
            q.offsamples, q.numslices, q.numstacks, q.numquads = saved[2:]
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(model, maxgeom=1000)
        self._opt = mujoco.MjvOption()
        groups = (1, 1, 0, 1, 1, 0) if mode == "fast" else (1, 1, 1, 0, 0, 0)
        self._opt.geomgroup[:] = groups
        self._opt.sitegroup[:] = 0  # sites are markers for code, not scenery
        self._seg_opt = mujoco.MjvOption()
        self._seg_opt.geomgroup[:] = OBJECT_GROUPS
        self._seg_opt.sitegroup[:] = 0
        self._seg_zbuf = np.empty((height, width), np.float32)
        self._lut_key: tuple | None = None
        self._lut = np.zeros(1, np.int32)
        flags = self._scene.flags
        fast = mode == "fast"
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = not fast
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        flags[mujoco.mjtRndFlag.mjRND_FOG] = False
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.empty((height, width, 3), np.uint8)
        self._zbuf = np.empty((height, width), np.float32)
        extent = model.stat.extent
        self._near = np.float64(np.float32(model.vis.map.znear * extent))
        self._far = np.float64(np.float32(model.vis.map.zfar * extent))

    def render(
        self,
        data: mujoco.MjData,
        camera: int,
        rgb: bool = True,
        depth: bool = False,
        segmentation: bool | str = False,
    ) -> Frame:
        """Render one camera; RGB and depth share one pass, segmentation (``True``/``"full"`` or
        ``"objects"``, see the module docstring) takes a second."""
        seg_mode = "full" if segmentation is True else segmentation or None
        if seg_mode is not None and seg_mode not in SEGMENTATION_MODES:
            raise unknown("segmentation mode", seg_mode, SEGMENTATION_MODES, "")
        self._gl.make_current()
        self._cam.fixedcamid = camera
        mujoco.mjv_updateScene(self.model, data, self._opt, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        if self.mode == "fast":  # headlight + key light only: each light costs ~0.15 ms per frame in llvmpipe
            self._scene.nlight = min(self._scene.nlight, FAST_LIGHTS)
        frame = Frame()
        need_z = depth or seg_mode == "objects"
        if rgb or need_z:
            mujoco.mjr_render(self._rect, self._scene, self._ctx)
            mujoco.mjr_readPixels(self._rgb if rgb else None, self._zbuf if need_z else None, self._rect, self._ctx)
            if rgb:
                frame.rgb = self._rgb[::-1].copy()
            if depth:
                frame.depth = self._metric_depth(self._zbuf[::-1])
        if seg_mode == "full":
            frame.segmentation = self._segment()
        elif seg_mode == "objects":
            frame.segmentation = self._segment_objects(data)
        return frame

    def _metric_depth(self, zbuf: np.ndarray) -> np.ndarray:
        # Reverse-Z perspective depth buffer (MuJoCo >= 3.3): z = near * (far - d) / (d * (far - near)) ...
        # solved for d: d = near * far / (near + z * (far - near)).
        n, f = self._near, self._far
        return (n * f / (n + zbuf.astype(np.float64) * (f - n))).astype(np.float32)

    def _segment(self, zbuf: np.ndarray | None = None) -> np.ndarray:
        """Second pass in segmentation colours over the current scene; ids decoded through a lookup table."""
        flags = self._scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        try:
            mujoco.mjr_render(self._rect, self._scene, self._ctx)
            mujoco.mjr_readPixels(self._rgb, zbuf, self._rect, self._ctx)
        finally:
            flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = False
            flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = False
        ids = self._rgb[::-1]
        if self._scene.ngeom < 255:  # ids fit the red channel: one table lookup on the uint8 image
            return self._segment_lut(256)[ids[..., 0]]
        segid = ids[..., 0] + (ids[..., 1].astype(np.int32) << 8) + (ids[..., 2].astype(np.int32) << 16)
        return self._segment_lut(self._scene.ngeom + 1)[np.clip(segid, 0, self._scene.ngeom)]

    def _segment_lut(self, size: int) -> np.ndarray:
        """segid + 1 -> instance id; rebuilt only when the drawn geom list changes (it is fixed per model and
        option set, so in practice once per pass kind)."""
        scn = self._scene
        n = scn.ngeom
        key = (size, n, scn.geoms[0].objid, scn.geoms[n - 1].objid) if n else (size, 0)
        if key != self._lut_key:
            lut = np.full(max(size, n + 1), -1, dtype=np.int32)
            for i in range(n):
                g = scn.geoms[i]
                if g.objtype == mujoco.mjtObj.mjOBJ_GEOM and g.segid >= 0:
                    lut[g.segid + 1] = self.geom_instance[g.objid] if self.geom_instance is not None else g.objid
            self._lut, self._lut_key = lut, key
        return self._lut

    def _segment_objects(self, data: mujoco.MjData) -> np.ndarray:
        """Objects-only segmentation pass; pixels where the first pass (``self._zbuf``) saw something nearer
        than the objects are labelled ``occluder``. The reverse-Z buffer grows towards the camera."""
        mujoco.mjv_updateScene(
            self.model, data, self._seg_opt, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )
        seg = self._segment(self._seg_zbuf)
        # Both passes rasterise the object triangles identically, so an unoccluded object pixel has the same
        # depth-buffer value in both; anything strictly nearer in the first pass is an occluder.
        seg[(self._zbuf > self._seg_zbuf + _OCCLUSION_EPS)[::-1]] = self.occluder
        return seg

    def close(self) -> None:
        """Free the GL resources in this renderer's own context (freeing them in whichever context is
        current would delete another renderer's buffers)."""
        ctx = getattr(self, "_ctx", None)
        if ctx is not None:
            self._gl.make_current()
            ctx.free()
            self._ctx = None
            self._gl.free()

    def __del__(self) -> None:
        # no module globals here: at interpreter teardown they may already be None (``contextlib`` was)
        try:  # noqa: SIM105
            self.close()
        except Exception:
            pass


@atexit.register
def _close_all() -> None:
    """Free every GL context before interpreter teardown (OSMesa's own finaliser fails noisily then)."""
    for renderer in list(_LIVE):
        with contextlib.suppress(Exception):
            renderer.close()
