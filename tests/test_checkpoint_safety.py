"""Checkpoints load with weights_only: a pickle that would run code is refused in one line before
anything runs, and what twin itself saves (RNG states included) still loads and restores."""

import random

import numpy as np
import pytest
import torch

from twin.errors import ConfigError
from twin.learning.agent import DEFAULT_MODEL, load_policy
from twin.learning.checkpoint import (
    CHECKPOINT_FORMAT,
    capture_rng_states,
    load_checkpoint,
    restore_rng_states,
    save_checkpoint,
)


class _WritesAFile:
    """Unpickled, it writes `marker`: what a crafted checkpoint could do with a shell command."""

    def __init__(self, marker) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return exec, (f"open({self.marker!r}, 'w').write('ran')",)


def test_a_checkpoint_whose_unpickling_runs_code_is_refused_in_one_line_and_runs_nothing(tmp_path):
    marker, path = tmp_path / "ran.txt", tmp_path / "checkpoint.pt"
    torch.save({"format": CHECKPOINT_FORMAT, "model": {}, "extra": _WritesAFile(marker)}, path)
    with pytest.raises(ConfigError) as refused:
        load_checkpoint(path)
    message = str(refused.value)
    assert "\n" not in message and str(path) in message and "exec" in message, message
    assert not marker.exists()
    torch.load(path, weights_only=False)  # the file is armed: a plain unpickling runs its code
    assert marker.read_text() == "ran"


def test_saved_rng_states_load_and_restore_every_generator(tmp_path):
    generator = np.random.default_rng(3)
    random.seed(1), np.random.seed(2), torch.manual_seed(3)
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, {"rng": capture_rng_states(generator)})

    def draws() -> list[float]:
        return [generator.random(), random.random(), float(np.random.rand()), float(torch.rand(1))]

    expected = draws()
    restore_rng_states(load_checkpoint(path)["rng"], generator)
    assert draws() == expected


def test_the_shipped_model_loads_as_a_plain_checkpoint():
    payload = load_checkpoint(DEFAULT_MODEL)
    assert payload["rng"]["numpy"][0] == "MT19937"
    policy = load_policy()
    assert sum(p.numel() for p in policy.net.parameters()) > 0


def test_numpy_numbers_in_a_payload_are_saved_as_plain_python_and_load(tmp_path):
    path = tmp_path / "checkpoint.pt"
    model = {"w": torch.ones(2)}
    save_checkpoint(path, {"model": model, "failed": [("grasp", np.int64(3), np.int32(7), 9)],
                           "mean": np.float32(0.5), "key": np.arange(3, dtype=np.uint32)})
    payload = load_checkpoint(path)
    assert payload["failed"] == [("grasp", 3, 7, 9)] and type(payload["failed"][0][1]) is int
    assert payload["mean"] == 0.5 and payload["key"] == [0, 1, 2]
    assert torch.equal(payload["model"]["w"], model["w"])
