"""Which CPU the viewer's work runs on. With two CPUs or more, the sinks' process and the run's
forwarder and listener threads keep to the last CPU this process may use, and the loop keeps off
it while it moves the arm (`off_sinks_cpus`), so that the loop keeps its CPU, and its caches.

Why (bench/bench_viewer_interleaved.py, viewer on, 2 CPUs, 30-36 paired episodes): with the
scheduler free to put any thread anywhere, the loop's actions took +5.4 % (heuristic policy) and
+6.7 to +7.2 % (learned) longer, and the loop's own CPU time rose by about as much, nearly all of
it while the arm moved: the same work, run slower on a CPU it shared with the sinks or had just
moved to. With the sinks kept to one CPU: +2.4 % and +4.6 % (up to +9 % in other runs). Keeping
the loop off that CPU for good gave +0.8 / +0.5 %, but a thread's CPU mask is inherited by every
thread it starts: torch's worker threads, started at the first decision, then shared one CPU and
each decision took three times as long. So the loop keeps off only while it moves the arm
(MuJoCo, rendering: one thread), and decides wherever the scheduler puts it. And before torch
loads, its idle OpenMP workers are told to sleep soon (`calm_idle_openmp_workers`).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

# Spins of an idle OpenMP worker (torch's, libgomp) before it sleeps: libgomp's default, 300000,
# is ~15 ms on this machine, after every decision, on whichever CPU the worker sat; with the sinks
# busy on theirs, that was the loop's (recording only, learned policy, 30 paired episodes: +11.0 %
# per action; every worker passive: +3.1 %, but decisions 51 -> 59 ms). Within a decision the gaps
# between parallel regions are far shorter than this.
OPENMP_SPIN_COUNT = "10000"


def sinks_cpus(allowed: set[int] | None = None) -> set[int] | None:
    """The CPUs for the viewer's work: the highest of `allowed` (default: those the calling thread
    may use), or None (leave them all) when there are fewer than two."""
    allowed = os.sched_getaffinity(0) if allowed is None else allowed
    return {max(allowed)} if len(allowed) >= 2 else None


def confine_this_thread(cpus: set[int] | None) -> None:
    """Keep the calling thread to `cpus` (None: leave it where it may run)."""
    if cpus:
        with contextlib.suppress(OSError):  # a container that forbids it: run unconfined
            os.sched_setaffinity(0, cpus)


def threads_of_this_process() -> list[int]:
    """The thread ids of this process now (Linux keeps a CPU mask and a nice value per thread)."""
    return [int(task) for task in os.listdir("/proc/self/task")]


def confine_this_process(cpus: set[int] | None) -> None:
    """Keep every thread of this process to `cpus`; threads started later inherit their starter's."""
    if not cpus:
        return
    for thread in threads_of_this_process():
        with contextlib.suppress(OSError):  # a thread that just ended, or a forbidding container
            os.sched_setaffinity(thread, cpus)


@contextlib.contextmanager
def off_sinks_cpus() -> Iterator[None]:
    """The calling thread kept off the sinks' CPU (`sinks_cpus`) while the block runs, its own CPU
    mask restored after: for the loop's single-threaded work only, since threads started inside
    the block would inherit the narrower mask."""
    before = os.sched_getaffinity(0)
    rest = before - (sinks_cpus(before) or before)
    confined = False
    if rest:
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, rest)
            confined = True
    try:
        yield
    finally:
        if confined:
            with contextlib.suppress(OSError):
                os.sched_setaffinity(0, before)


def calm_idle_openmp_workers() -> None:
    """Make torch's idle OpenMP workers sleep soon instead of spinning (OPENMP_SPIN_COUNT), unless
    the user chose (GOMP_SPINCOUNT set) or torch is loaded already (libgomp reads it at load)."""
    if "torch" not in sys.modules:
        os.environ.setdefault("GOMP_SPINCOUNT", OPENMP_SPIN_COUNT)
