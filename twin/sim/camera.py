"""The simulated D415: twin.interfaces.Camera over the world's `d415` camera.

Frames carry the config's intrinsics, the simulated time as timestamp, depth limited to the
D415's range (0 outside it, as the real camera reports) and, by default, the D415 depth-noise model
(twin.perception.depth_noise), seeded so that runs repeat.
"""

from __future__ import annotations

import numpy as np

from twin.sim.render import Backend, RGBDRenderer
from twin.sim.world import SimWorld
from twin.types import RGBDFrame


class SimCamera:
    """Reads RGB-D frames from a SimWorld; follows the world across resets (new models)."""

    def __init__(self, world: SimWorld, noise: bool = True, seed: int = 0, backend: Backend = "auto") -> None:
        self.world = world
        self.backend = backend
        self.config = world.config.camera
        self.intrinsics = self.config.intrinsics
        self._renderer: RGBDRenderer | None = None
        self._noise = None
        if noise:
            from twin.perception.depth_noise import D415DepthNoise

            self._noise = D415DepthNoise(baseline=self.config.baseline, fx=self.config.fx, seed=seed)

    def _current_renderer(self) -> RGBDRenderer:
        if self._renderer is None or self._renderer.model is not self.world.model:
            if self._renderer is not None:
                self._renderer.close()
            self._renderer = RGBDRenderer(self.world.model, "d415", self.config.width, self.config.height,
                                          self.backend)
        return self._renderer

    @property
    def render_backend(self) -> str:
        """The backend actually rendering ("gl" or "raycast")."""
        return self._current_renderer().backend

    def read(self) -> RGBDFrame:
        rgb, depth = self._current_renderer().render(self.world.data)
        depth = np.where((depth >= self.config.depth_min) & (depth <= self.config.depth_max), depth, 0.0)
        depth = depth.astype(np.float32)
        if self._noise is not None:
            depth = self._noise.apply(depth, rgb).astype(np.float32)
        return RGBDFrame(rgb=rgb, depth=depth, intrinsics=self.intrinsics, timestamp=self.world.time)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
