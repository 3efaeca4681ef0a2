"""Where the viewer's work runs (viewer.placement): with two CPUs or more, the sinks' process and the
run's forwarder and listener threads keep to the last CPU, and the loop keeps off it only inside
off_sinks_cpus (its own mask is what torch's worker threads inherit: narrowed for good, they would
share one CPU)."""

from __future__ import annotations

import argparse
import os
import threading
import time
from pathlib import Path

import pytest

from twin.events import EventBus
from twin.runtime import RunControl
from viewer import placement
from viewer.placement import confine_this_thread, off_sinks_cpus, sinks_cpus
from viewer.sink import free_port
from viewer.sinks import start_sinks

TWO_CPUS = pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")


def test_the_sinks_take_the_last_allowed_cpu_and_one_cpu_is_left_alone() -> None:
    assert sinks_cpus({0, 1}) == {1}
    assert sinks_cpus({0, 2, 5}) == {5}
    assert sinks_cpus({3}) is None


def test_idle_openmp_workers_are_calmed_only_before_torch_loads_and_never_against_the_user(monkeypatch):
    monkeypatch.delenv("GOMP_SPINCOUNT", raising=False)
    monkeypatch.delitem(placement.sys.modules, "torch", raising=False)
    placement.calm_idle_openmp_workers()
    assert os.environ["GOMP_SPINCOUNT"] == placement.OPENMP_SPIN_COUNT
    monkeypatch.setenv("GOMP_SPINCOUNT", "123")
    placement.calm_idle_openmp_workers()
    assert os.environ["GOMP_SPINCOUNT"] == "123"
    monkeypatch.delenv("GOMP_SPINCOUNT")
    monkeypatch.setitem(placement.sys.modules, "torch", object())  # libgomp has read it already
    placement.calm_idle_openmp_workers()
    assert "GOMP_SPINCOUNT" not in os.environ


@TWO_CPUS
def test_a_confined_thread_keeps_to_its_cpu_and_leaves_its_starter_alone() -> None:
    before = os.sched_getaffinity(0)
    seen: list[set[int]] = []

    def confined() -> None:
        confine_this_thread({max(before)})
        seen.append(os.sched_getaffinity(0))

    thread = threading.Thread(target=confined)
    thread.start()
    thread.join()
    assert seen == [{max(before)}]
    assert os.sched_getaffinity(0) == before


@TWO_CPUS
def test_the_loop_keeps_off_the_sinks_cpu_only_inside_the_block() -> None:
    before = os.sched_getaffinity(0)
    with off_sinks_cpus():
        inside = os.sched_getaffinity(0)
    assert inside == before - sinks_cpus() and inside
    assert os.sched_getaffinity(0) == before
    with pytest.raises(RuntimeError), off_sinks_cpus():
        raise RuntimeError("a failed step")
    assert os.sched_getaffinity(0) == before  # restored on the way out of a failure too


def _thread_cpus(pid: int) -> dict[str, set[int]]:
    """Each thread of process `pid` (its name and id), and the CPUs it may run on."""
    cpus = {}
    for task in os.listdir(f"/proc/{pid}/task"):
        name = Path(f"/proc/{pid}/task/{task}/comm").read_text().strip()
        cpus[f"{name}/{task}"] = os.sched_getaffinity(int(task))
    return cpus


@TWO_CPUS
def test_the_sinks_process_and_the_forwarder_keep_to_one_cpu_and_the_loop_stays_free() -> None:
    loop_cpus = os.sched_getaffinity(0)
    args = argparse.Namespace(viewer="viser", viewer_host="127.0.0.1", viewer_port=free_port(),
                              viewer_optional=False, record=None, cell=None)
    (host,) = start_sinks(args, EventBus(), RunControl(), None)
    try:
        deadline = time.monotonic() + 10.0  # the child confines itself once its sinks have started
        while set().union(*_thread_cpus(host.pid).values()) != sinks_cpus() and time.monotonic() < deadline:
            time.sleep(0.05)
        child = _thread_cpus(host.pid)
        assert all(cpus == sinks_cpus() for cpus in child.values()), child
        helpers = {thread.name: os.sched_getaffinity(thread.native_id) for thread in threading.enumerate()
                   if thread.name in ("viewer-forwarder", "viewer-listener")}
        assert helpers == {"viewer-forwarder": sinks_cpus(), "viewer-listener": sinks_cpus()}
        assert os.sched_getaffinity(0) == loop_cpus
    finally:
        host.close()
