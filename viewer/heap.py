"""The run's process keeps the memory it frees while viewer sinks are on, instead of handing it back.

With sinks on, each action's big arrays (camera frames, heightmaps, Q-maps: ~10 MB) outlive the
loop's use of them until the forwarder thread has shipped them, and glibc's malloc returns such
memory to the kernel (arrays above its mmap threshold are mapped and unmapped one by one; a freed
heap top above the trim threshold is trimmed), so the next action's arrays start on fresh pages:
with the learned policy ~2900 page faults an action in the loop's thread (its kernel CPU +2.8 % of
an action's time, bench_viewer_interleaved). Raised thresholds keep arrays up to 32 MB on the heap
and what is freed mapped: the process keeps the few tens of MB it peaked at.
"""

from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's malloc.h
MMAP_THRESHOLD = 32 * 1024 * 1024  # glibc's largest on 64-bit machines
TRIM_THRESHOLD = 1 << 30


def keep_freed_memory() -> bool:
    """Set glibc's thresholds for this process (for allocations from now on); False where the C
    library has no mallopt (not glibc): nothing changes then."""
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
