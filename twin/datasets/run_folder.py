"""A training run folder read as one record per executed action, the same for `twin train` runs and
`twin run --mode real --train` runs (both write twin.learning.transitions_log's schema).

The log (transitions.jsonl) says what each action was and did, and which stored heightmaps it was
chosen from and led to (state_id, next_id); logs written before the rows carried those (the shipped
model's training record among them) take them from the checkpoint's replay records instead.
Rows after the checkpoint's step count are left out: `twin train --resume` cuts them too (a run
killed between the log write and the checkpoint).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twin.config import load_cell_config
from twin.errors import ConfigError
from twin.learning.checkpoint import load_checkpoint
from twin.learning.observations import ObservationStore
from twin.learning.trainer import CHECKPOINT, RUN_INFO, TRANSITIONS
from twin.types import Heightmaps

OBSERVATIONS = "observations"  # the ObservationStore folder of Trainer.new and OnlineTraining


@dataclass(frozen=True)
class ActionRecord:
    """One executed (or refused) action: what the log says, plus its observations' ids."""

    step: int
    episode: int
    frame: int  # action index within its episode
    kind: str
    rotation: int
    pixel: tuple[int, int]
    reward: float
    success: bool
    refused: bool
    reason: str
    state_id: int
    next_id: int
    position: tuple[float, float, float] | None  # Base frame, m (sim runs)
    angle: float | None
    q: float | None
    explored: bool | None
    epsilon: float | None
    loss: float | None
    done: bool | None
    done_reason: str | None


@dataclass
class RunFolder:
    path: Path
    info: dict[str, Any]  # run.json ({} for a real run, which writes none)
    actions: list[ActionRecord]
    store: ObservationStore

    def heightmaps(self, obs_id: int) -> Heightmaps:
        """The stored heightmaps with this id; ConfigError naming the folder when unreadable."""
        try:
            return self.store.get(obs_id)
        except (OSError, KeyError, ValueError) as error:
            raise ConfigError(f"{self.store.directory}: observation {obs_id} unreadable: {error}") from None


def read_run_folder(path: Path) -> RunFolder:
    """The run at `path`; ConfigError (one line naming the file and the fault) when it is not one."""
    path = Path(path)
    for name in (TRANSITIONS, CHECKPOINT, OBSERVATIONS):
        if not (path / name).exists():
            raise ConfigError(f"{path}: not a training run folder (no {name}); expected the --out of "
                              "`twin train` or of `twin run --mode real --train`")
    info = _read_json(path / RUN_INFO) if (path / RUN_INFO).is_file() else {}
    payload = load_checkpoint(path / CHECKPOINT)
    steps = int(payload["state"]["step"])
    learner = payload["learner"]
    records = [*learner["replay"], *([learner["pending"]] if learner["pending"] else [])]
    ids = {int(r["step"]): (int(r["state_id"]), int(r["next_id"])) for r in records}
    rows = _read_rows(path / TRANSITIONS)
    if len(rows) < steps:
        raise ConfigError(f"{path / TRANSITIONS}: {len(rows)} rows; {path / CHECKPOINT} is at step {steps}")
    actions, frames = [], {}
    for row in rows[:steps]:
        try:
            actions.append(_record(row, frames, ids))
        except (KeyError, TypeError, ValueError) as error:
            raise ConfigError(f"{path / TRANSITIONS} step {row.get('step')}: bad or missing {error}") \
                from None
    cell = info.get("settings", {}).get("cell")  # heightmaps are over the run's workspace
    store = ObservationStore(path / OBSERVATIONS, load_cell_config(cell).workspace.bounds)
    return RunFolder(path, info, actions, store)


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise ConfigError(f"{path}: not readable JSON: {error}") from None


def _read_rows(path: Path) -> list[dict]:
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        try:
            rows.append(json.loads(line))
        except ValueError as error:
            raise ConfigError(f"{path} line {number}: not valid JSON: {error}") from None
    return rows


def _record(row: dict, frames: dict[int, int], ids: dict[int, tuple[int, int]]) -> ActionRecord:
    step, episode = int(row["step"]), int(row["episode"])
    if "state_id" in row:
        ids = {**ids, step: (int(row["state_id"]), int(row["next_id"]))}
    if step not in ids:
        raise ValueError("observation ids: neither the row nor the checkpoint's replay records have them")
    frames[episode] = frames.get(episode, -1) + 1

    def optional(key: str, kind: type) -> Any:
        return None if row.get(key) is None else kind(row[key])

    return ActionRecord(
        step=step, episode=episode, frame=frames[episode], kind=str(row["kind"]),
        rotation=int(row["rotation"]),
        pixel=(int(row["row"]), int(row["col"])), reward=float(row["reward"]), success=bool(row["success"]),
        refused=bool(row["refused"]), reason=str(row["reason"]), state_id=ids[step][0], next_id=ids[step][1],
        position=None if row.get("position") is None else tuple(float(v) for v in row["position"]),
        angle=optional("angle", float), q=optional("q", float), explored=optional("explored", bool),
        epsilon=optional("epsilon", float), loss=optional("loss", float), done=optional("done", bool),
        done_reason=optional("done_reason", str))
