"""The ChArUco calibration target: its parameters, the OpenCV board, and a printable image at true scale.

Board frame (OpenCV's): origin at the board's outer top-left corner as printed, x along the
`squares_x` direction, y along `squares_y` (down the printed image), z into the board, so a camera
looking at the printed face sees +z pointing away from it. Lengths are metres.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from twin.atomic import atomic_path
from twin.errors import ConfigError

MM_PER_INCH = 25.4


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board: squares across x and y, the square and marker side (m), an ArUco dictionary."""

    squares_x: int = 8
    squares_y: int = 6
    square_length: float = 0.016
    marker_length: float = 0.012
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        if self.squares_x < 3 or self.squares_y < 3:
            raise ConfigError(f"board squares {self.squares_x}x{self.squares_y}: expected at least 3x3")
        if not 0 < self.marker_length < self.square_length:
            raise ConfigError(
                f"board marker_length {self.marker_length}: expected 0 < marker < square "
                f"({self.square_length})"
            )
        if not hasattr(cv2.aruco, self.dictionary):
            raise ConfigError(f"board dictionary {self.dictionary!r}: not an OpenCV ArUco dictionary")

    @property
    def size(self) -> tuple[float, float]:
        """Outer width (x) and height (y) of the chequered area in metres."""
        return self.squares_x * self.square_length, self.squares_y * self.square_length

    @property
    def centre(self) -> np.ndarray:
        """The board centre in the board frame (3,)."""
        width, height = self.size
        return np.array([width / 2, height / 2, 0.0])

    def cv_board(self) -> cv2.aruco.CharucoBoard:
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(
            (self.squares_x, self.squares_y), self.square_length, self.marker_length, dictionary
        )

    def corner_points(self) -> np.ndarray:
        """The inner chessboard corners (N, 3) in the board frame, indexed by ChArUco corner id."""
        return np.asarray(self.cv_board().getChessboardCorners(), dtype=float)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict, where: str = "board") -> BoardSpec:
        names = set(cls.__dataclass_fields__)
        if not isinstance(data, dict) or set(data) != names:
            raise ConfigError(f"{where}: expected keys {sorted(names)}, got {data!r}")
        try:
            return cls(
                squares_x=int(data["squares_x"]),
                squares_y=int(data["squares_y"]),
                square_length=float(data["square_length"]),
                marker_length=float(data["marker_length"]),
                dictionary=str(data["dictionary"]),
            )
        except (TypeError, ValueError) as error:
            raise ConfigError(f"{where}: {error}") from None


@dataclass(frozen=True)
class TableMarker:
    """The touch test's target: one ArUco marker printed `size` m wide (black square), lying on the
    table. Its id is outside the board's marker ids, so board detection never confuses the two."""

    marker_id: int = 40
    size: float = 0.03
    dictionary: str = "DICT_4X4_50"


def board_image(spec: BoardSpec, pixels_per_square: int = 100, margin_squares: float = 0.5) -> np.ndarray:
    """The board as a grey image with a white margin, `pixels_per_square` pixels per square side."""
    margin = int(round(margin_squares * pixels_per_square))
    width = spec.squares_x * pixels_per_square + 2 * margin
    height = spec.squares_y * pixels_per_square + 2 * margin
    return spec.cv_board().generateImage((width, height), marginSize=margin, borderBits=1)


def write_board(spec: BoardSpec, out: str | Path, dpi: int = 600) -> Path:
    """Write a printable board at true scale: PNG (with its DPI recorded) or PDF, plus a parameters
    caption in the PDF. The printed square must measure `square_length`: print at 100 %, no fit-to-page."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".png", ".pdf"):
        raise ConfigError(f"board output {out}: expected a .png or .pdf file name")
    pixels_per_square = int(round(spec.square_length * 1000 / MM_PER_INCH * dpi))
    image = board_image(spec, pixels_per_square)
    with atomic_path(out, suffix=suffix) as tmp:
        if suffix == ".png":
            _write_png(image, tmp, dpi)
        else:
            _write_pdf(spec, image, tmp, dpi)
    return out


def _write_png(image: np.ndarray, path: Path, dpi: int) -> None:
    from PIL import Image

    Image.fromarray(image).save(path, format="PNG", dpi=(dpi, dpi))


def _write_pdf(spec: BoardSpec, image: np.ndarray, path: Path, dpi: int) -> None:
    """An A4 page with the board at true size and its parameters printed under it."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    a4_w, a4_h = 210 / MM_PER_INCH, 297 / MM_PER_INCH
    img_w, img_h = image.shape[1] / dpi, image.shape[0] / dpi
    figure = Figure(figsize=(a4_w, a4_h))
    left, bottom = (a4_w - img_w) / 2 / a4_w, (a4_h - img_h - 1.0) / a4_h
    axes = figure.add_axes((left, bottom, img_w / a4_w, img_h / a4_h))
    axes.imshow(image, cmap="gray", vmin=0, vmax=255, interpolation="nearest")
    axes.set_axis_off()
    caption = (
        f"ChArUco {spec.squares_x}x{spec.squares_y} squares, square {spec.square_length * 1000:.2f} mm, "
        f"marker {spec.marker_length * 1000:.2f} mm, {spec.dictionary}. Print at 100 % (no scaling); "
        f"check that one square measures {spec.square_length * 1000:.2f} mm."
    )
    figure.text(0.5, bottom - 0.4 / a4_h, caption, ha="center", va="top", fontsize=7, wrap=True)
    figure.savefig(path, format="pdf", dpi=dpi)
