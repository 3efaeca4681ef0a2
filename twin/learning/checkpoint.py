"""Checkpoints: model, optimiser, replay records, every RNG state, counters and config in one file,
written atomically (temp file in the same folder, fsync, os.replace): a kill -9 at any moment leaves
either the previous checkpoint or the new one, never a torn file."""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from twin.atomic import atomic_path
from twin.errors import ConfigError

CHECKPOINT_FORMAT = 1


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    with atomic_path(path) as tmp:  # fsyncs before the rename
        torch.save({"format": CHECKPOINT_FORMAT, **payload}, tmp)


def load_checkpoint(path: Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"checkpoint {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as error:  # torch raises many types for a torn or foreign file
        raise ConfigError(f"checkpoint {path} cannot be read: {error}") from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ConfigError(f"checkpoint {path} is not a twin checkpoint (format {CHECKPOINT_FORMAT})")
    return payload


def capture_rng_states(generator: np.random.Generator) -> dict[str, Any]:
    """The policy's own generator plus the global python, numpy and torch states."""
    states = {
        "generator": generator.bit_generator.state,
        "python": random.getstate(),
        "numpy": np.random.get_state(),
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
