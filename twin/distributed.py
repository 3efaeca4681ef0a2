"""Ray glue: independent runs (sweeps, evaluations) as Ray tasks, and the one place Ray is imported.

Sweeps (`bench/bench_learning_speed.py`, `bench/bench_task_performance.py`, `twin eval` over several
scenarios) hand `run_all` a function and its jobs. With one worker (`--workers 1`, or Ray not
installed and not asked for) the jobs run one after another in this process, as before; otherwise
each job is a Ray task, on a local Ray started in this process (as many workers as fit the cores,
each run's torch threads counted) or on an existing cluster (`--ray-address`). Results come back to
the caller's `on_done` in this process, one at a time, as tasks finish: the driver alone writes the
results files, so two runs finishing at once can never lose or double an entry.

Ray is an optional extra: `pip install 'twin[ray]'`. Asking for it without it is one line
(ConfigError), never a traceback.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, TypeVar

from twin.errors import ConfigError, TwinError

RAY_EXTRA = "pip install 'twin[ray]'"
AUTH_TOKEN = Path.home() / ".ray" / "auth_token"  # where `ray start` keeps its cluster's token

Job = TypeVar("Job")
Result = TypeVar("Result")


@dataclass(frozen=True)
class RaySettings:
    """How independent runs are spread: `workers` None fits them to the cores, 1 runs them serially
    here; `address` joins an existing cluster (what `ray start --head` printed) instead of starting
    a local Ray; `threads_per_run` is each run's torch threads (what a worker reserves)."""

    workers: int | None = None
    address: str | None = None
    threads_per_run: int = 1

    def __post_init__(self) -> None:
        if self.workers is not None and self.workers < 1:
            raise ConfigError(f"--workers {self.workers}: expected at least 1")
        if self.threads_per_run < 1:
            raise ConfigError(f"--threads {self.threads_per_run}: expected at least 1")


def _token_mode() -> None:
    """`ray start` turns token authentication on, but a driver sends the token (~/.ray/auth_token)
    only in token mode, which Ray reads when it is imported: so before the first import."""
    if "RAY_AUTH_MODE" not in os.environ and (os.environ.get("RAY_AUTH_TOKEN") or AUTH_TOKEN.is_file()):
        os.environ["RAY_AUTH_MODE"] = "token"


def ray_installed() -> bool:
    _token_mode()
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def import_ray() -> ModuleType:
    """The ray module, or a one-line error naming the extra that installs it."""
    _token_mode()
    try:
        import ray
    except ImportError:
        raise ConfigError(f"Ray is not installed: {RAY_EXTRA}") from None
    return ray


def workers_that_fit(threads_per_run: int, cpus: int | None = None) -> int:
    """How many runs of `threads_per_run` torch threads the cores hold at once (at least one)."""
    return max(1, (cpus or os.cpu_count() or 1) // threads_per_run)


def parallel_workers(settings: RaySettings, jobs: int) -> int:
    """How many jobs run at once: 1 is the serial path (no Ray). Ray is required only where it was
    asked for (an address or more than one worker); by default its absence means serial."""
    if settings.workers == 1 or (jobs <= 1 and settings.address is None):
        return 1
    if settings.address is None and settings.workers is None and not ray_installed():
        return 1
    import_ray()  # asked for: a one-line error without it
    if settings.workers is not None:
        return settings.workers
    return workers_that_fit(settings.threads_per_run) if settings.address is None else jobs


def connect(settings: RaySettings, cpus: int | None = None) -> ModuleType:
    """Ray, initialised: joined to `settings.address`, or a local instance of `cpus` CPUs started in
    this process, even where a `ray start` cluster runs on this machine (already initialised, e.g. by
    a test fixture: kept as it is)."""
    ray = import_ray()
    if ray.is_initialized():
        return ray
    if settings.address is None:
        ray.init(address="local", include_dashboard=False, log_to_driver=True,
                 num_cpus=cpus or workers_that_fit(settings.threads_per_run) * settings.threads_per_run)
        return ray
    try:
        ray.init(address=settings.address, log_to_driver=True)
    except (ConnectionError, ray.exceptions.AuthenticationError) as error:
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise ConfigError(f"cannot join the Ray cluster at {settings.address}: {first}") from None
    return ray


def _call_with_threads(fn: Callable[[Any], Any], threads: int, job: Any) -> Any:
    """A job inside a Ray worker: the same torch threads as the serial path, so the same figures."""
    import torch

    torch.set_num_threads(threads)
    return fn(job)


def run_all(fn: Callable[[Job], Result], jobs: Sequence[Job], settings: RaySettings,
            on_done: Callable[[Job, Result], None]) -> None:
    """fn(job) for every job, serially or as Ray tasks; on_done(job, result) in this process as each
    finishes (serially: in order). A task's exception is re-raised here once the others are done."""
    workers = parallel_workers(settings, len(jobs))
    if workers == 1:
        for job in jobs:
            on_done(job, fn(job))
        return
    ray = connect(settings, cpus=workers * settings.threads_per_run)
    # a worker lost with its machine is retried (Ray's default); a run resumes from its own folder
    task = ray.remote(num_cpus=settings.threads_per_run)(_call_with_threads)
    pending = {task.remote(fn, settings.threads_per_run, job): job for job in jobs}
    failure: BaseException | None = None
    while pending:
        [ref], _ = ray.wait(list(pending), num_returns=1)
        job = pending.pop(ref)
        try:
            result = ray.get(ref)
        except ray.exceptions.RayTaskError as error:  # a bad input stays one line; others keep Ray's trace
            cause = getattr(error, "cause", None)
            failure = failure or (cause if isinstance(cause, TwinError) else error.as_instanceof_cause())
            continue
        on_done(job, result)
    if failure is not None:
        raise failure
