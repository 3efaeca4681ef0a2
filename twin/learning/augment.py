"""The square's symmetries (the dihedral group of 8) applied to a replayed transition.

A grasp or push looks the same to the physics when the whole table is mirrored or turned by a
quarter: the heightmap is a top-down orthographic view of a square workspace, and every object
shape has its mirror image among the shapes. So one executed action teaches the network about
eight: the maps are transformed, and the action's pixel and rotation bin with them. Turning by
90 degrees maps rotation bins exactly onto bins (the bin count is a multiple of 4).

An element is (transpose, flip_rows, flip_cols), applied in that order to arrays indexed
[row, col]; an angle phi (from +col towards +row) becomes pi/2 - phi under the transpose, -phi
under a row flip and pi - phi under a column flip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.types import Heightmaps


@dataclass(frozen=True)
class Symmetry:
    transpose: bool = False
    flip_rows: bool = False
    flip_cols: bool = False

    def maps(self, array: np.ndarray) -> np.ndarray:
        """An (S, S, ...) map seen under this symmetry."""
        if self.transpose:
            array = np.swapaxes(array, 0, 1)
        if self.flip_rows:
            array = array[::-1]
        if self.flip_cols:
            array = array[:, ::-1]
        return np.ascontiguousarray(array)

    def pixel(self, pixel: tuple[int, int], size: int) -> tuple[int, int]:
        row, col = pixel
        if self.transpose:
            row, col = col, row
        if self.flip_rows:
            row = size - 1 - row
        if self.flip_cols:
            col = size - 1 - col
        return row, col

    def rotation(self, rotation: int, num_rotations: int) -> int:
        """The rotation bin of a direction seen under this symmetry."""
        if self.transpose:
            rotation = num_rotations // 4 - rotation
        if self.flip_rows:
            rotation = -rotation
        if self.flip_cols:
            rotation = num_rotations // 2 - rotation
        return rotation % num_rotations

    def heightmaps(self, heightmaps: Heightmaps) -> Heightmaps:
        return Heightmaps(color=self.maps(heightmaps.color), depth=self.maps(heightmaps.depth),
                          workspace=heightmaps.workspace)


SYMMETRIES = tuple(Symmetry(t, r, c) for t in (False, True) for r in (False, True) for c in (False, True))


def random_symmetry(rng: np.random.Generator) -> Symmetry:
    return SYMMETRIES[int(rng.integers(len(SYMMETRIES)))]
