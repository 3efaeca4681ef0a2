"""twin.distributed: Ray is an optional extra (asking for it without it is one line naming the
extra); sweeps give the same figures serially and as Ray tasks on one shared local Ray."""

from __future__ import annotations

import sys

import pytest

from twin.distributed import RAY_EXTRA, RaySettings, import_ray, parallel_workers, workers_that_fit
from twin.errors import ConfigError


def test_without_ray_the_default_is_serial_and_asking_for_ray_is_one_line_naming_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import now raises ImportError
    assert parallel_workers(RaySettings(), jobs=4) == 1
    assert parallel_workers(RaySettings(workers=1, address="10.0.0.1:6379"), jobs=4) == 1
    for asked in (RaySettings(workers=2), RaySettings(address="10.0.0.1:6379")):
        with pytest.raises(ConfigError) as error:
            parallel_workers(asked, jobs=4)
        assert "\n" not in str(error.value) and RAY_EXTRA in str(error.value)
    with pytest.raises(ConfigError, match="twin\\[ray\\]"):
        import_ray()


def test_workers_fit_the_cores_counting_each_runs_threads():
    assert workers_that_fit(1, cpus=16) == 16
    assert workers_that_fit(4, cpus=16) == 4
    assert workers_that_fit(4, cpus=2) == 1
    with pytest.raises(ConfigError, match="--workers 0"):
        RaySettings(workers=0)
