"""Heightmaps kept for replay: one immutable compressed file per observation, written atomically,
so checkpoints stay small (they refer to observations by id) and a kill never corrupts one."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twin.atomic import atomic_path
from twin.types import Heightmaps, Workspace


class ObservationStore:
    """Observations by integer id, on disk under `directory` (or in memory when it is None)."""

    def __init__(self, directory: Path | None, workspace: Workspace) -> None:
        self.directory = Path(directory) if directory is not None else None
        self.workspace = workspace
        self._memory: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        if self.directory is not None:
            self.directory.mkdir(parents=True, exist_ok=True)

    def _path(self, obs_id: int) -> Path:
        return self.directory / f"{obs_id:07d}.npz"

    def put(self, obs_id: int, heightmaps: Heightmaps) -> None:
        color = np.ascontiguousarray(heightmaps.color, dtype=np.uint8)
        depth = np.ascontiguousarray(heightmaps.depth, dtype=np.float32)
        if self.directory is None:
            self._memory[obs_id] = (color, depth)
            return
        # One small file per step: no fsync (as before), which would slow every training step.
        # A handle, not the path: given a name, numpy would append ".npz" to it.
        with atomic_path(self._path(obs_id), fsync=False) as tmp, open(tmp, "wb") as handle:
            np.savez_compressed(handle, color=color, depth=depth)

    def get(self, obs_id: int) -> Heightmaps:
        if self.directory is None:
            color, depth = self._memory[obs_id]
        else:
            with np.load(self._path(obs_id)) as data:
                color, depth = data["color"], data["depth"]
        return Heightmaps(color=color, depth=depth, workspace=self.workspace)
