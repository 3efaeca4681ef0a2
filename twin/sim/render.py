"""RGB-D images of a MuJoCo camera: OpenGL offscreen rendering, or ray casting when there is no GL.

Both backends return the same thing: colour (H, W, 3) uint8 and depth (H, W) float32 in metres
along the camera's optical axis (not along the ray), 0 where nothing was hit. The camera's
pinhole model is read from the MuJoCo model (focal lengths, principal point, in OpenCV pixel
convention: pixel (u, v) is centred at u, v), so both backends and twin.perception agree.

- "gl": MuJoCo's OpenGL renderer on the offscreen buffer (MUJOCO_GL=egl or osmesa), set up as
  mujoco.Renderer does but reading colour and depth from one render pass; shadows, reflections and
  skybox off for speed.
- "raycast": one mujoco.mj_multiRay ray per pixel (two threads; MuJoCo releases the GIL), depth
  from the hit distance, colour from the hit geom's rgba (or its material's) lit by the model's
  lights with Lambert shading (no shadows, no highlights).
- "auto": "gl" when an OpenGL context can be created, otherwise "raycast".
"""

from __future__ import annotations

import functools
import importlib
import logging
import os
from concurrent.futures import ThreadPoolExecutor
from typing import Literal

import mujoco
import numpy as np

from twin.types import CameraIntrinsics

Backend = Literal["auto", "gl", "raycast"]
VISIBLE_GROUPS = np.array([1, 1, 1, 0, 0, 0], dtype=np.uint8)  # as mujoco.MjvOption's default
RAY_THREADS = 2
LIGHT_LEVELS = 512  # ray-cast shading resolution (finer than 8-bit colour steps)
MAX_SCENE_GEOMS = 2000  # the cell has ~60 geoms; a smaller scene allocates faster per reset
log = logging.getLogger(__name__)


def camera_intrinsics(model: mujoco.MjModel, camera: int | str, width: int, height: int) -> CameraIntrinsics:
    """The pinhole intrinsics (OpenCV convention) that MuJoCo renders camera `camera` with."""
    cam = model.camera(camera).id
    sensor = model.cam_sensorsize[cam]
    if sensor[0] > 0 and sensor[1] > 0:
        fx_len, fy_len, px_len, py_len = model.cam_intrinsic[cam]
        fx = fx_len / sensor[0] * width
        fy = fy_len / sensor[1] * height
        # MuJoCo's principal offset shifts the image the other way; +0.5: pixel centres (see world)
        cx = width / 2 - px_len / sensor[0] * width - 0.5
        cy = height / 2 - py_len / sensor[1] * height - 0.5
    else:
        fy = height / 2 / np.tan(np.radians(model.cam_fovy[cam]) / 2)
        fx, cx, cy = fy, width / 2 - 0.5, height / 2 - 0.5
    return CameraIntrinsics(width, height, float(fx), float(fy), float(cx), float(cy))


@functools.cache
def _gl_context_class() -> type | None:
    """The first of MuJoCo's offscreen GL context classes that can make a context here, or None
    (no GL, or MUJOCO_GL=disable). MUJOCO_GL's choice comes first, except GLFW without a display
    (mujoco was imported before twin.sim could pick a headless backend); then EGL, then OSMesa."""
    default = getattr(mujoco, "GLContext", None)
    if default is None:
        return None
    candidates = []
    if not default.__module__.startswith("mujoco.glfw") or os.environ.get("DISPLAY"):
        candidates.append(lambda: default)
    candidates += [lambda name=name: importlib.import_module(name).GLContext
                   for name in ("mujoco.egl", "mujoco.osmesa")]
    for candidate in candidates:
        try:
            context_cls = candidate()
            context_cls(16, 16).free()
        except Exception:  # noqa: BLE001  (any failure to load or make a context: try the next)
            continue
        return context_cls
    return None


def gl_available() -> bool:
    """Whether an offscreen OpenGL context can be created in this process (probed once)."""
    return _gl_context_class() is not None


class RGBDRenderer:
    """Renders camera `camera_name` of `model` at width x height (see the module docstring)."""

    def __init__(self, model: mujoco.MjModel, camera_name: str, width: int, height: int,
                 backend: Backend = "auto") -> None:
        if backend not in ("auto", "gl", "raycast"):
            raise ValueError(f"backend {backend!r}: expected 'auto', 'gl' or 'raycast'")
        if backend == "auto":
            backend = "gl" if gl_available() else "raycast"
            if backend == "raycast":
                log.warning("no OpenGL context available (MUJOCO_GL=%s): rendering by ray casting",
                            os.environ.get("MUJOCO_GL"))
        self.backend: Literal["gl", "raycast"] = backend
        self.model = model
        self.camera_id = model.camera(camera_name).id
        self.width, self.height = width, height
        self.intrinsics = camera_intrinsics(model, self.camera_id, width, height)
        self._pool: ThreadPoolExecutor | None = None
        self._gl_context = None
        if backend == "gl":
            self._setup_gl()
        else:
            self._setup_rays()

    # -- ray casting ----------------------------------------------------------------------------
    def _setup_rays(self) -> None:
        k = self.intrinsics
        u, v = np.meshgrid(np.arange(self.width), np.arange(self.height))
        # Camera-frame (OpenCV) ray directions with unit z, so a hit distance is the optical depth.
        self._rays_cv = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u, float)], axis=-1)
        self._rays_cv = self._rays_cv.reshape(-1, 3)
        self._rays_world: np.ndarray | None = None
        self._rays_rotation: np.ndarray | None = None
        n = self._rays_cv.shape[0]
        self._geom_id = np.empty(n, dtype=np.int32)
        self._dist = np.empty(n, dtype=np.float64)
        self._normal = np.empty((n, 3), dtype=np.float64)
        self._pool = ThreadPoolExecutor(max_workers=RAY_THREADS, thread_name_prefix="raycast")
        self._bounds = np.linspace(0, n, RAY_THREADS + 1).astype(int)
        m = self.model
        material_rgba = m.mat_rgba[np.maximum(m.geom_matid, 0)]
        geom_rgba = np.where((m.geom_matid >= 0)[:, None], material_rgba, m.geom_rgba)
        # One extra row (index -1) for rays that hit nothing: black, as the GL clear colour.
        self._albedo = np.vstack([geom_rgba[:, :3], [0.0, 0.0, 0.0]]).astype(np.float32)
        # Lambert shading with the model's lights (headlight along the view, scene lights as
        # directional): close to the GL image without shadows and highlights.
        self._ambient = float(m.vis.headlight.ambient.mean() + m.light_ambient.mean(axis=1).sum())
        self._headlight = float(m.vis.headlight.diffuse.mean()) if m.vis.headlight.active else 0.0
        self._light_diffuse = m.light_diffuse.mean(axis=1) if m.nlight else np.zeros(0)
        self._light_max = self._ambient + self._headlight + float(self._light_diffuse.sum())
        levels = np.linspace(0.0, self._light_max, LIGHT_LEVELS, dtype=np.float32)
        shaded = self._albedo[:, None, :] * levels[None, :, None] * 255.0 + 0.5
        self._shaded = np.clip(shaded, 0, 255).astype(np.uint8)  # (geoms + 1, levels, 3)

    def _cast(self, data: mujoco.MjData, start: int, stop: int, origin: np.ndarray, rays: np.ndarray) -> None:
        mujoco.mj_multiRay(self.model, data, origin, rays[start:stop].reshape(-1), VISIBLE_GROUPS, True, -1,
                           self._geom_id[start:stop], self._dist[start:stop],
                           self._normal[start:stop].reshape(-1), stop - start, 100.0)

    def _shade(self, data: mujoco.MjData, forward: np.ndarray) -> np.ndarray:
        """Colour per pixel: the hit geom's albedo times ambient + Lambert terms of the lights (the
        headlight is directional along the camera's optical axis, as in MuJoCo), looked up in a
        table of LIGHT_LEVELS light levels per geom (one gather instead of float maths per pixel)."""
        self._normal[self._geom_id < 0] = 0.0  # no hit: no normal (the albedo there is black)
        directions = np.vstack([forward, -data.light_xdir]).astype(np.float32)  # towards the lights
        cosines = self._normal.astype(np.float32) @ directions.T
        light = self._ambient + self._headlight * np.abs(cosines[:, 0])
        if len(self._light_diffuse):
            light += np.clip(cosines[:, 1:], 0.0, None) @ self._light_diffuse.astype(np.float32)
        level = (light * np.float32((LIGHT_LEVELS - 1) / self._light_max) + np.float32(0.5)).astype(np.intp)
        return self._shaded[self._geom_id, level]

    def _world_rays(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Ray directions in the world and the camera's rotation (OpenCV), recomputed only when
        the camera moved."""
        rot_cv = data.cam_xmat[self.camera_id].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
        if self._rays_world is None or not np.array_equal(rot_cv, self._rays_rotation):
            self._rays_world = np.ascontiguousarray(self._rays_cv @ rot_cv.T)
            self._rays_rotation = rot_cv
        return self._rays_world, rot_cv

    def _render_raycast(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        rays, rot_cv = self._world_rays(data)
        origin = data.cam_xpos[self.camera_id].copy()
        jobs = [self._pool.submit(self._cast, data, a, b, origin, rays)
                for a, b in zip(self._bounds[:-1], self._bounds[1:], strict=True)]
        for job in jobs:
            job.result()
        hit = self._geom_id >= 0
        depth = np.where(hit, self._dist, 0.0).astype(np.float32).reshape(self.height, self.width)
        rgb = self._shade(data, rot_cv[:, 2]).reshape(self.height, self.width, 3)
        return rgb, depth

    # -- OpenGL ---------------------------------------------------------------------------------
    def _setup_gl(self) -> None:
        """MuJoCo's own renderer (as mujoco.Renderer builds it), read once per frame for colour and
        depth together: one render pass instead of mujoco.Renderer's two."""
        model = self.model
        self._gl_context = _gl_context_class()(self.width, self.height)
        self._gl_context.make_current()
        self._scene = mujoco.MjvScene(model, maxgeom=MAX_SCENE_GEOMS)
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                     mujoco.mjtRndFlag.mjRND_SKYBOX):
            self._scene.flags[flag] = False
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = self.camera_id
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR  # reverse z: 1 near, 0 far
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        self._zbuffer = np.empty((self.height, self.width), dtype=np.float32)
        self._near = model.vis.map.znear * model.stat.extent
        self._far = model.vis.map.zfar * model.stat.extent

    def _render_gl(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        self._gl_context.make_current()
        mujoco.mjv_updateScene(self.model, data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        mujoco.mjr_render(self._rect, self._scene, self._context)
        mujoco.mjr_readPixels(self._rgb, self._zbuffer, self._rect, self._context)
        near, far = self._near, self._far
        z = self._zbuffer[::-1]  # GL rows run bottom-up
        # Invert the reverse-z perspective mapping: z = 1 at the near plane, 0 at the far plane.
        # float32 is ample: at 0.6 m its rounding moves depth by ~1e-7 m.
        depth = np.float32(far * near) / (z * np.float32(far - near) + np.float32(near))
        depth[depth >= 0.99 * far] = 0.0  # nothing there: the far plane
        return self._rgb[::-1].copy(), depth

    def render(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """(rgb uint8 HxWx3, depth float32 HxW metres along the optical axis, 0 = no hit)."""
        if self.backend == "gl":
            return self._render_gl(data)
        return self._render_raycast(data)

    def render_segmentation(self, data: mujoco.MjData) -> np.ndarray:
        """Ground truth: the id of the geom seen at each pixel (int32 HxW, -1 where none)."""
        if self.backend == "raycast":
            self._render_raycast(data)
            return self._geom_id.reshape(self.height, self.width).copy()
        self._gl_context.make_current()
        mujoco.mjv_updateScene(self.model, data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        flags = self._scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        try:
            mujoco.mjr_render(self._rect, self._scene, self._context)
            mujoco.mjr_readPixels(self._rgb, None, self._rect, self._context)
        finally:
            flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = False
        colour = self._rgb[::-1].astype(np.int64)
        segid = colour[..., 0] + (colour[..., 1] << 8) + (colour[..., 2] << 16)  # 0 = background
        lookup = np.full(self._scene.ngeom + 1, -1, dtype=np.int32)
        for i in range(self._scene.ngeom):
            geom = self._scene.geoms[i]
            if geom.objtype == int(mujoco.mjtObj.mjOBJ_GEOM) and geom.segid >= 0:
                lookup[geom.segid + 1] = geom.objid
        return lookup[np.clip(segid, 0, self._scene.ngeom)]

    def close(self) -> None:
        if self._gl_context is not None:
            self._gl_context.make_current()
            self._context.free()
            self._gl_context.free()
            self._gl_context = None
        if self._pool is not None:
            self._pool.shutdown(wait=False)
            self._pool = None

    def __enter__(self) -> RGBDRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
