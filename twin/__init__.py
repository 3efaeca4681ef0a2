"""twin: a MuJoCo digital twin of a HIWIN RA605 push-and-grasp cell and the policy that drives it."""

from pathlib import Path

__version__ = "0.1.0"

REPO_ROOT = Path(__file__).resolve().parents[1]
ROBOT_DIR = REPO_ROOT / "robots" / "ra605"
DATA_DIR = Path(__file__).resolve().parent / "data"
