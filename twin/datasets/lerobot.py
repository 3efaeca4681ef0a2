"""A run folder written in LeRobot's dataset layout (v2.1: one Parquet file per episode), readable
with pyarrow alone:

    meta/info.json                 fps, counts, path template, every column's dtype / shape / names
    meta/tasks.jsonl               the one task
    meta/episodes.jsonl            episode_index, tasks, length
    meta/episodes_stats.jsonl      per episode and column: min, max, mean, std, count
    data/chunk-000/episode_000000.parquet  one row per executed action

A frame is an action (fps 1: timestamp = frame_index). Its observation is the heightmaps the action
was chosen from: the colour heightmap as an image the way LeRobot keeps images in Parquet (a struct
of PNG bytes and a path), the depth heightmap as float32 rows (metres above the table, exact). The
action is the gym env's (twin.gym): [primitive 0 push / 1 grasp, rotation bin, row, col]; `next.*`
is what it did. The scene after an episode's last action is not a frame; its id in the run's
observations/ folder is in `next.observation.heightmap_id`, as every row's own is in
`observation.heightmap_id`. Columns a real run does not log (position, angle, Q, ...) are null.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from twin.atomic import atomic_dir
from twin.datasets.run_folder import ActionRecord, RunFolder
from twin.errors import ConfigError
from twin.gym.env import PRIMITIVES

CODEBASE_VERSION = "v2.1"
FPS = 1  # one frame per action
CHUNKS_SIZE = 1000  # episodes per data/chunk-* folder
DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
TASK = "clear the table: push and grasp every object into the bin"
COLOR, DEPTH = "observation.images.color_heightmap", "observation.depth_heightmap"


@dataclass(frozen=True)
class LeRobotSettings:
    out: Path  # the dataset folder to create (must not exist)
    robot_type: str = "hiwin_ra605_xeg32"


@dataclass(frozen=True)
class Column:
    """One feature: its LeRobot description, its Arrow type and its value for an action."""

    dtype: str
    shape: tuple[int, ...]
    names: list[str] | None
    arrow: pa.DataType
    value: Callable[[ActionRecord, Any], Any]  # (action, frame context) -> the cell's value


def _scalar(dtype: str, arrow: pa.DataType, value: Callable[[ActionRecord, Any], Any]) -> Column:
    return Column(dtype, (1,), None, arrow, value)


IMAGE = pa.struct([("bytes", pa.binary()), ("path", pa.string())])  # Hugging Face's Image storage


def columns(size: int) -> dict[str, Column]:
    """Every column of a frame, for heightmaps of `size` x `size`."""
    return {
        COLOR: Column("image", (size, size, 3), ["height", "width", "channel"], IMAGE,
                      lambda a, c: {"bytes": _png(c.heightmaps.color), "path": f"{a.state_id:07d}.png"}),
        DEPTH: Column("float32", (size, size), ["row", "col"], pa.list_(pa.list_(pa.float32())),
                      lambda a, c: c.heightmaps.depth.astype(np.float32).tolist()),
        "observation.heightmap_id": _scalar("int64", pa.int64(), lambda a, c: a.state_id),
        "action": Column("int64", (4,), ["primitive", "rotation", "row", "col"], pa.list_(pa.int64()),
                         lambda a, c: [PRIMITIVES.index(a.kind), a.rotation, *a.pixel]),
        "action.position": Column("float32", (3,), ["x", "y", "z"], pa.list_(pa.float32()),
                                  lambda a, c: None if a.position is None else list(a.position)),
        "action.angle": _scalar("float32", pa.float32(), lambda a, c: a.angle),
        "q_value": _scalar("float32", pa.float32(), lambda a, c: a.q),
        "explored": _scalar("bool", pa.bool_(), lambda a, c: a.explored),
        "epsilon": _scalar("float32", pa.float32(), lambda a, c: a.epsilon),
        "next.reward": _scalar("float32", pa.float32(), lambda a, c: a.reward),
        "next.success": _scalar("bool", pa.bool_(), lambda a, c: a.success),
        "next.refused": _scalar("bool", pa.bool_(), lambda a, c: a.refused),
        "next.reason": _scalar("string", pa.string(), lambda a, c: a.reason),
        "next.done": _scalar("bool", pa.bool_(), lambda a, c: c.done),
        "next.done_reason": _scalar("string", pa.string(), lambda a, c: a.done_reason),
        "next.observation.heightmap_id": _scalar("int64", pa.int64(), lambda a, c: a.next_id),
        "loss": _scalar("float32", pa.float32(), lambda a, c: a.loss),
        "run.step": _scalar("int64", pa.int64(), lambda a, c: a.step),
        "timestamp": _scalar("float32", pa.float32(), lambda a, c: a.frame / FPS),
        "frame_index": _scalar("int64", pa.int64(), lambda a, c: a.frame),
        "episode_index": _scalar("int64", pa.int64(), lambda a, c: c.episode_index),
        "index": _scalar("int64", pa.int64(), lambda a, c: c.index),
        "task_index": _scalar("int64", pa.int64(), lambda a, c: 0),
    }


@dataclass
class _Frame:
    heightmaps: Any
    done: bool
    episode_index: int
    index: int


def _png(rgb: np.ndarray) -> bytes:
    ok, encoded = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:
        raise ConfigError(f"a colour heightmap {rgb.shape} could not be encoded as PNG")
    return encoded.tobytes()


def write_lerobot(run: RunFolder, settings: LeRobotSettings) -> Path:
    """Write the dataset into a temporary folder beside settings.out and rename it there at the end:
    a failure leaves nothing behind. ConfigError when out exists or the run has no actions."""
    out = Path(settings.out)
    if out.exists():
        raise ConfigError(f"--out {out} already exists; expected a new folder")
    if not run.actions:
        raise ConfigError(f"{run.path}: no executed actions to export")
    episodes: dict[int, list[ActionRecord]] = {}
    for action in run.actions:
        episodes.setdefault(action.episode, []).append(action)
    size = run.heightmaps(run.actions[0].state_id).depth.shape[0]
    table = columns(size)
    schema = pa.schema([(name, column.arrow) for name, column in table.items()])
    with atomic_dir(out) as tmp:
        index, lengths, stats = 0, [], []
        for episode_index, actions in enumerate(episodes.values()):
            cells: dict[str, list] = {name: [] for name in table}
            for i, action in enumerate(actions):
                is_last = i == len(actions) - 1
                frame = _Frame(run.heightmaps(action.state_id),
                               action.done if action.done is not None else is_last, episode_index, index)
                for name, column in table.items():
                    cells[name].append(column.value(action, frame))
                index += 1
            chunk = episode_index // CHUNKS_SIZE
            path = tmp / DATA_PATH.format(episode_chunk=chunk, episode_index=episode_index)
            path.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(pa.Table.from_pydict(cells, schema=schema), path)
            lengths.append(len(actions))
            colors = np.stack([run.heightmaps(a.state_id).color for a in actions])
            stats.append({"episode_index": episode_index, "stats": _stats(table, cells, colors)})
        _write_meta(tmp, run, settings, table, lengths, stats)
    return out


def _stats(table: dict[str, Column], cells: dict[str, list], colors: np.ndarray) -> dict[str, dict]:
    """LeRobot's per-episode statistics of every numeric column with no nulls; the colour heightmap
    per channel in 0..1 (from `colors`, its frames), the depth heightmap none (one figure per pixel
    would dwarf the file)."""
    stats = {}
    for name, column in table.items():
        if column.dtype == "string" or name == DEPTH or any(v is None for v in cells[name]):
            continue
        image = column.dtype == "image"
        values = colors.reshape(-1, 3) / 255.0 if image else np.asarray(cells[name], np.float64).reshape(
            len(cells[name]), -1)
        shape = (3, 1, 1) if image else values.shape[1:]
        stats[name] = {key: f(values, axis=0).reshape(shape).tolist()
                       for key, f in (("min", np.min), ("max", np.max), ("mean", np.mean), ("std", np.std))}
        stats[name]["count"] = [len(cells[name])]
    return stats


def _write_meta(root: Path, run: RunFolder, settings: LeRobotSettings, table: dict[str, Column],
                lengths: list[int], stats: list[dict]) -> None:
    meta = root / "meta"
    meta.mkdir()
    info = {
        "codebase_version": CODEBASE_VERSION, "robot_type": settings.robot_type,
        "total_episodes": len(lengths), "total_frames": sum(lengths), "total_tasks": 1, "total_videos": 0,
        "total_chunks": (len(lengths) - 1) // CHUNKS_SIZE + 1, "chunks_size": CHUNKS_SIZE, "fps": FPS,
        "splits": {"train": f"0:{len(lengths)}"}, "data_path": DATA_PATH, "video_path": None,
        "features": {name: {"dtype": c.dtype, "shape": list(c.shape), "names": c.names}
                     for name, c in table.items()},
        "twin": {"source": str(run.path), "run": run.info.get("settings"), "config": run.info.get("config")},
    }
    (meta / "info.json").write_text(json.dumps(info, indent=4))
    (meta / "tasks.jsonl").write_text(json.dumps({"task_index": 0, "task": TASK}) + "\n")
    (meta / "episodes.jsonl").write_text("".join(
        json.dumps({"episode_index": i, "tasks": [TASK], "length": n}) + "\n" for i, n in enumerate(lengths)))
    (meta / "episodes_stats.jsonl").write_text("".join(json.dumps(s) + "\n" for s in stats))
