"""Packaging: every third-party module the project imports is declared in pyproject.toml (as a
dependency or in an extra), pyrealsense2 only in the `realsense` extra (real mode without it is
one line naming the extra), and the project and its robot description carry their licences."""

from __future__ import annotations

import ast
import sys
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

import pytest

from twin.errors import TwinError

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("twin", "viewer", "calibration")
INSTALLED_AS = {"pinocchio": ["pin"]}  # cmeel wheels install outside the top level that metadata maps


def _name(requirement: str) -> str:
    for stop in "<>=![; ":
        requirement = requirement.split(stop)[0]
    return requirement.strip().lower().replace("_", "-")


def _imports() -> dict[str, str]:
    """Top-level module -> a file importing it, over the packages' code."""
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                         else [node.module] if isinstance(node, ast.ImportFrom) and node.level == 0 else [])
                for name in names:
                    found.setdefault(name.split(".")[0], str(path.relative_to(ROOT)))
    return {m: p for m, p in found.items() if m not in sys.stdlib_module_names and m not in PACKAGES}


def test_every_import_is_declared_and_realsense_is_an_extra():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    required = {_name(r) for r in project["dependencies"]}
    extras = {extra: {_name(r) for r in reqs} for extra, reqs in project["optional-dependencies"].items()}
    declared = required.union(*extras.values())
    distributions = packages_distributions()
    def provided_by(module: str) -> set[str]:
        return {_name(d) for d in INSTALLED_AS.get(module, distributions.get(module, []))}

    undeclared = {module: path for module, path in _imports().items() if not provided_by(module) & declared}
    assert undeclared == {}
    assert "pyrealsense2" not in required and extras["realsense"] == {"pyrealsense2"}
    assert extras["ray"] == {"ray"}
    assert '".[test,realsense,ray]"' in (ROOT / "scripts" / "setup.sh").read_text()


def test_the_realsense_camera_without_pyrealsense2_is_one_line_naming_the_extra(monkeypatch):
    from twin.real import realsense

    monkeypatch.setitem(sys.modules, "pyrealsense2", None)  # import now raises ImportError
    with pytest.raises(TwinError) as error:
        realsense._rs()
    assert "\n" not in str(error.value) and "pip install '.[realsense]'" in str(error.value)


def test_the_project_and_the_robot_description_carry_their_licences():
    assert "Apache License" in (ROOT / "LICENSE").read_text()
    assert "Version 2.0" in (ROOT / "LICENSE").read_text()
    robot = (ROOT / "robots" / "ra605" / "LICENSE").read_text()
    for needle in ("Apache License, Version 2.0", "HIWINCorporation/hiwin_ros2", "BSD-3-Clause",
                   "HIWINCorporation/hiwin_ros", "Copyright (c) 2019, HIWIN"):
        assert needle in robot
