"""Where and in what precision the Q-networks run: CUDA when present, else the CPU with bf16
autocast and channels_last when the CPU has native bf16 (AVX512-BF16 / AMX), else plain fp32."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from functools import lru_cache
from pathlib import Path

import torch

PRECISIONS = ("auto", "fp32", "bf16")


@lru_cache(maxsize=1)
def cpu_has_native_bf16() -> bool:
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return "avx512_bf16" in flags or "amx_bf16" in flags


def pick_device(device: str | None = None) -> torch.device:
    if device:
        return torch.device(device)
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def use_bf16(precision: str, device: torch.device) -> bool:
    if precision not in PRECISIONS:
        raise ValueError(f"precision {precision!r}: expected one of {PRECISIONS}")
    if precision == "fp32":
        return False
    if precision == "bf16":
        return True
    return device.type == "cuda" or cpu_has_native_bf16()


def prepare_model(model: torch.nn.Module, device: torch.device, precision: str) -> torch.nn.Module:
    """Move to the device; channels_last on CPUs whose bf16 kernels prefer it."""
    model.to(device)
    fast_layout = device.type == "cpu" and use_bf16(precision, device)
    if fast_layout:
        model.to(memory_format=torch.channels_last)
    for module in model.modules():
        if hasattr(module, "channels_last"):
            module.channels_last = fast_layout
    return model


@contextlib.contextmanager
def autocast(device: torch.device, precision: str) -> Iterator[None]:
    if use_bf16(precision, device):
        with torch.autocast(device.type, dtype=torch.bfloat16):
            yield
    else:
        yield
