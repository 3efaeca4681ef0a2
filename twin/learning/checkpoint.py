"""Checkpoints: model, optimiser, replay records, every RNG state, counters and config in one file,
written atomically (temp file in the same folder, fsync, os.replace): a kill -9 at any moment leaves
either the previous checkpoint or the new one, never a torn file.

Checkpoints load with `torch.load(weights_only=True)`: a checkpoint is often a file from someone
else, and unpickling an arbitrary object can run code. So a payload holds only tensors and plain
Python types (save turns numpy scalars and arrays into numbers and lists: the numpy RNG state's key
becomes a list of ints, which np.random.set_state takes back); a file holding any other object is
refused, naming it.
"""

from __future__ import annotations

import random
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch

from twin.atomic import atomic_path
from twin.errors import ConfigError

CHECKPOINT_FORMAT = 1
POLICY_KEYS = ("config", "model")  # what a policy is made from: the network's settings and weights


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    with atomic_path(path) as tmp:  # fsyncs before the rename
        torch.save(_plain({"format": CHECKPOINT_FORMAT, **payload}), tmp)


def _plain(value: Any) -> Any:
    """numpy scalars and arrays inside plain dicts, lists and tuples as Python numbers and lists, so
    the file loads with weights_only (a state_dict, an OrderedDict of tensors, is kept as it is)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if type(value) is dict:
        return {key: _plain(item) for key, item in value.items()}
    if type(value) in (list, tuple):
        return type(value)(_plain(item) for item in value)
    return value


def load_checkpoint(path: Path, require: tuple[str, ...] = ()) -> dict[str, Any]:
    """A checkpoint's payload, loaded with weights_only; one ConfigError when it is missing, foreign,
    unsafe, or lacks a key in `require` (a half-made or hand-made file)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"checkpoint {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many types for a torn, foreign or unsafe file
        raise ConfigError(_unreadable(path, error)) from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ConfigError(f"checkpoint {path} is not a twin checkpoint (format {CHECKPOINT_FORMAT})")
    missing = [key for key in require if key not in payload]
    if missing:
        raise ConfigError(f"checkpoint {path} has no {' or '.join(map(repr, missing))} "
                          f"(expected {', '.join(require)})")
    if "config" in require and not isinstance(payload["config"], dict):
        kind = type(payload["config"]).__name__
        raise ConfigError(f"checkpoint {path}: 'config' is a {kind}, expected a table of settings")
    return payload


def _unreadable(path: Path, error: Exception) -> str:
    """One line for a checkpoint torch cannot load; torch's own message spans many."""
    unsafe = re.search(r"Unsupported global: GLOBAL (\S+)", str(error))
    if unsafe:
        return (f"checkpoint {path} refused: it holds a pickled {unsafe.group(1)}, which could run "
                f"code when loaded (expected only tensors and plain types)")
    first_line = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
    return f"checkpoint {path} cannot be read: {first_line}"


def capture_rng_states(generator: np.random.Generator) -> dict[str, Any]:
    """The policy's own generator plus the global python, numpy and torch states."""
    states = {
        "generator": generator.bit_generator.state,
        "python": random.getstate(),
        "numpy": np.random.get_state(),  # its key array is saved as a list (_plain)
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def restore_rng_states(states: dict[str, Any], generator: np.random.Generator) -> None:
    generator.bit_generator.state = states["generator"]
    random.setstate(states["python"])
    np.random.set_state(states["numpy"])
    torch.set_rng_state(states["torch"])
    if "cuda" in states and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])

