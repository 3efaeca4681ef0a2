"""RGB-D images of a MuJoCo camera: OpenGL offscreen rendering, or ray casting when there is no GL.

Both backends return the same thing: colour (H, W, 3) uint8 and depth (H, W) float32 in metres
along the camera's optical axis (not along the ray), 0 where nothing was hit. The camera's
pinhole model is read from the MuJoCo model (focal lengths, principal point, in OpenCV pixel
convention: pixel (u, v) is centred at u, v), so both backends and twin.perception agree.

- "gl": mujoco.Renderer on the offscreen buffer (MUJOCO_GL=egl or osmesa), shadows and reflections
  off for speed.
- "raycast": one mujoco.mj_multiRay ray per pixel (two threads; MuJoCo releases the GIL), depth
  from the hit distance, colour from the hit geom's rgba (or its material's) — flat, unlit colour.
- "auto": "gl" when an OpenGL context can be created, otherwise "raycast".
"""

from __future__ import annotations

import logging
from concurrent.futures import ThreadPoolExecutor
from typing import Literal

import mujoco
import numpy as np

from twin.types import CameraIntrinsics

Backend = Literal["auto", "gl", "raycast"]
VISIBLE_GROUPS = np.array([1, 1, 1, 0, 0, 0], dtype=np.uint8)  # as mujoco.MjvOption's default
RAY_THREADS = 2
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


def gl_available() -> bool:
    """Whether an offscreen OpenGL context can be created in this process."""
    context_cls = getattr(mujoco, "GLContext", None)
    if context_cls is None:
        return False
    try:
        context = context_cls(16, 16)
        context.free()
    except Exception:  # noqa: BLE001  (any failure to make a context means: no GL here)
        return False
    return True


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
                            __import__("os").environ.get("MUJOCO_GL"))
        self.backend: Literal["gl", "raycast"] = backend
        self.model = model
        self.camera_id = model.camera(camera_name).id
        self.width, self.height = width, height
        self.intrinsics = camera_intrinsics(model, self.camera_id, width, height)
        self._renderer: mujoco.Renderer | None = None
        self._pool: ThreadPoolExecutor | None = None
        if backend == "gl":
            self._renderer = mujoco.Renderer(model, height, width)
            flags = self._renderer.scene.flags
            for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                         mujoco.mjtRndFlag.mjRND_SKYBOX):
                flags[flag] = False
            self._far = model.vis.map.zfar * model.stat.extent
        else:
            self._setup_rays()

    # -- ray casting ----------------------------------------------------------------------------
    def _setup_rays(self) -> None:
        k = self.intrinsics
        u, v = np.meshgrid(np.arange(self.width), np.arange(self.height))
        # Camera-frame (OpenCV) ray directions with unit z, so a hit distance is the optical depth.
        self._rays_cv = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u, float)], axis=-1)
        self._rays_cv = self._rays_cv.reshape(-1, 3)
        n = self._rays_cv.shape[0]
        self._geom_id = np.empty(n, dtype=np.int32)
        self._dist = np.empty(n, dtype=np.float64)
        self._pool = ThreadPoolExecutor(max_workers=RAY_THREADS, thread_name_prefix="raycast")
        self._bounds = np.linspace(0, n, RAY_THREADS + 1).astype(int)
        mat_rgba = self.model.mat_rgba
        geom_rgba = np.where((self.model.geom_matid >= 0)[:, None],
                             mat_rgba[np.maximum(self.model.geom_matid, 0)], self.model.geom_rgba)
        # One extra row (index -1) for rays that hit nothing: black, as the GL clear colour.
        colours = np.clip(geom_rgba[:, :3] * 255.0 + 0.5, 0, 255)
        self._palette = np.vstack([colours, [0, 0, 0]]).astype(np.uint8)

    def _cast(self, data: mujoco.MjData, start: int, stop: int, origin: np.ndarray, rays: np.ndarray) -> None:
        mujoco.mj_multiRay(self.model, data, origin, rays[start:stop].reshape(-1), VISIBLE_GROUPS, True, -1,
                           self._geom_id[start:stop], self._dist[start:stop], None, stop - start, 100.0)

    def _render_raycast(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        rot_cv = data.cam_xmat[self.camera_id].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
        origin = data.cam_xpos[self.camera_id].copy()
        rays = np.ascontiguousarray(self._rays_cv @ rot_cv.T)
        jobs = [self._pool.submit(self._cast, data, a, b, origin, rays)
                for a, b in zip(self._bounds[:-1], self._bounds[1:], strict=True)]
        for job in jobs:
            job.result()
        hit = self._geom_id >= 0
        depth = np.where(hit, self._dist, 0.0).astype(np.float32).reshape(self.height, self.width)
        rgb = self._palette[self._geom_id].reshape(self.height, self.width, 3)
        return rgb, depth

    # -- OpenGL ---------------------------------------------------------------------------------
    def _render_gl(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        renderer = self._renderer
        renderer.update_scene(data, camera=self.camera_id)
        rgb = renderer.render()
        renderer.enable_depth_rendering()
        try:
            depth = renderer.render()
        finally:
            renderer.disable_depth_rendering()
        depth[depth >= 0.99 * self._far] = 0.0  # nothing there: the far plane
        return rgb, depth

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
        renderer = self._renderer
        renderer.update_scene(data, camera=self.camera_id)
        renderer.enable_segmentation_rendering()
        try:
            seg = renderer.render()
        finally:
            renderer.disable_segmentation_rendering()
        is_geom = seg[:, :, 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
        return np.where(is_geom, seg[:, :, 0], -1).astype(np.int32)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._pool is not None:
            self._pool.shutdown(wait=False)
            self._pool = None

    def __enter__(self) -> RGBDRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
