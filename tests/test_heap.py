"""viewer.heap: with sinks on, the run's process keeps what it frees: a big array comes from the heap
(not a mapping of its own, unmapped at free) and its memory stays the process's after it is freed.
Read back with glibc's own mallinfo2, in fresh interpreters (this one's thresholds are its own)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROBE = """
import ctypes, json, sys
import numpy as np
from viewer.heap import keep_freed_memory

FIELDS = ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks",
          "keepcost")

class MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in FIELDS]

libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = MallInfo2
kept = keep_freed_memory() if sys.argv[1] == "keep" else None
before = libc.mallinfo2()
array = np.ones(2_000_000)  # 16 MB: one action's Q-maps are 6.4 MB, its camera frames 2 MB
during = libc.mallinfo2()
del array
after = libc.mallinfo2()
print(json.dumps({"kept": kept, "mapped_blocks": [before.hblks, during.hblks, after.hblks],
                  "heap_bytes": [before.arena, during.arena, after.arena]}))
"""


def _probe(mode: str) -> dict:
    result = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, cwd=ROOT,
                            timeout=60, check=True)
    return json.loads(result.stdout)


def test_a_freed_big_array_stays_on_the_heap_once_sinks_keep_freed_memory():
    try:
        default = _probe("default")
    except subprocess.CalledProcessError as error:
        if "mallinfo2" in error.stderr:
            pytest.skip("the C library is not glibc >= 2.33")
        raise
    kept = _probe("keep")
    # by default the array gets a mapping of its own, and it is gone (unmapped) once freed
    assert default["mapped_blocks"][1] == default["mapped_blocks"][0] + 1
    assert default["mapped_blocks"][2] == default["mapped_blocks"][0]
    # kept: it comes from the heap, and the heap still holds its memory after the free
    assert kept["kept"] is True
    assert kept["mapped_blocks"][1] == kept["mapped_blocks"][0]
    assert kept["heap_bytes"][1] >= kept["heap_bytes"][0] + 15_000_000  # (less what was free already)
    assert kept["heap_bytes"][2] == kept["heap_bytes"][1]
