"""The command line behaves as users of other tools expect: `twin --help` and `twin CMD --help` are
quick and load no MuJoCo, torch or viewer; a sub-command's options go before or after its action;
options that take one of a few values say so with argparse's `choices` (listed where the code that
uses them keeps them)."""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import pytest

from twin.cli import build_parser

HEAVY = ("mujoco", "torch", "viser", "viewer", "rerun", "cv2", "calibration", "ray")
def _commands() -> dict[str, argparse.ArgumentParser]:
    return next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)).choices


COMMANDS = sorted(_commands())
HELP_LIMIT_S = 0.5


def _help(argv: list[str]) -> tuple[float, set[str], str]:
    """Wall time, modules imported (from -X importtime) and output of `python -m twin.cli ARGV`."""
    started = time.perf_counter()
    result = subprocess.run([sys.executable, "-X", "importtime", "-m", "twin.cli", *argv],
                            capture_output=True, text=True, timeout=60)
    wall = time.perf_counter() - started
    assert result.returncode == 0, result.stderr[-500:]
    modules = {line.rsplit("|", 1)[-1].strip() for line in result.stderr.splitlines()
               if line.startswith("import time:")}
    return wall, modules, result.stdout


def test_the_commands_are_all_there():
    assert {"run", "train", "eval", "calibrate", "emulate", "robot", "fk", "ik", "view", "export",
            "scenarios"} <= set(COMMANDS)


@pytest.mark.parametrize("argv", [["--help"], *([command, "--help"] for command in COMMANDS),
                                  ["robot", "status", "--help"]], ids=" ".join)
def test_help_is_fast_and_loads_nothing_heavy(argv):
    walls = []
    for _ in range(3):  # the best of three: a busy machine may stall one start
        wall, modules, out = _help(argv)
        heavy = sorted(m for m in modules if m.split(".")[0] in HEAVY)
        assert heavy == [], f"`twin {' '.join(argv)}` imported {heavy[:8]}"
        assert "usage: twin" in out
        walls.append(wall)
        if wall < HELP_LIMIT_S:
            break
    best = min(walls)
    assert best < HELP_LIMIT_S, f"`twin {' '.join(argv)}` took {best:.2f} s (best of {len(walls)})"


def test_parsing_every_command_imports_nothing_heavy():
    """Parsing (what happens before a command runs) loads no heavy module: each command imports
    what it needs when it runs, so one command never pays for another's."""
    script = (
        "import sys\n"
        "from twin.cli import build_parser\n"
        "parser = build_parser()\n"
        "for argv in (['run'], ['train', '--out', 'x'], ['eval'], ['calibrate', 'board'], ['emulate'],\n"
        "             ['robot', 'status', '--robot', 'h'], ['fk', '--deg', '0', '0', '0', '0', '0', '0'],\n"
        "             ['ik', '--xyzabc', '0', '0', '0', '0', '0', '0'], ['view', 'x.rrd'], ['scenarios'],\n"
        "             ['export', 'r', '--out', 'o']):\n"
        "    parser.parse_args(argv)\n"
        f"print(sorted({{m for m in sys.modules if m.split('.')[0] in {HEAVY!r}}}))\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr[-500:]
    assert result.stdout.strip() == "[]"


@pytest.mark.parametrize("argv", [
    ["robot", "status", "--json", "--robot", "127.0.0.1"],
    ["robot", "--json", "status", "--robot", "127.0.0.1"],
    ["robot", "--robot", "127.0.0.1", "status", "--json"],
    ["robot", "--robot", "127.0.0.1", "--json", "status"],
])
def test_robot_options_go_before_or_after_the_action(argv):
    args = build_parser().parse_args(argv)
    assert (args.robot, args.json, args.action, args.ports, args.yes) == (
        "127.0.0.1", True, "status", "1503,1504,1505", False)


def test_robot_options_after_the_action_override_nothing_given_before():
    args = build_parser().parse_args(["robot", "--robot", "a", "--speed", "10", "--yes", "jog", "--joint",
                                      "2", "--deg", "5", "--ports", "1,2,3"])
    assert (args.robot, args.speed, args.yes, args.ports, args.joint, args.deg) == ("a", 10, True, "1,2,3", 2,
                                                                                     5.0)


def test_robot_without_a_controller_address_is_one_line_and_exit_2(capsys):
    from twin.cli import main

    assert main(["robot", "status", "--json"]) == 2
    assert capsys.readouterr().err.strip() == (
        "twin robot: error: --robot HOST is required (the HRSS controller's address)")


def _choices(command: str, flag: str) -> tuple:
    action = next(a for a in _commands()[command]._actions if flag in a.option_strings)
    return tuple(action.choices)


def test_enum_options_offer_exactly_the_values_the_code_takes():
    from twin.learning.config import MASKS, OPTIMISERS, REPLAY_RULES
    from twin.learning.device import PRECISIONS
    from twin.learning.network import BACKBONES, BORDERS
    from twin.policies import policy_names

    assert _choices("train", "--mask") == _choices("eval", "--mask") == MASKS
    assert _choices("train", "--backbone") == BACKBONES
    assert _choices("train", "--optimiser") == OPTIMISERS
    assert _choices("train", "--replay-rule") == REPLAY_RULES
    assert _choices("train", "--border") == BORDERS
    assert _choices("train", "--precision") == PRECISIONS
    assert list(_choices("run", "--policy")) == policy_names()


def test_every_board_dictionary_offered_is_one_opencv_has():
    import cv2

    offered = _choices("calibrate", "--dictionary")
    assert "DICT_4X4_50" in offered and all(hasattr(cv2.aruco, name) for name in offered)


@pytest.mark.parametrize(("argv", "message"), [
    (["eval", "--mask", "square"], "argument --mask: invalid choice: 'square'"),
    (["run", "--policy", "clairvoyant"], "argument --policy: invalid choice: 'clairvoyant'"),
    (["calibrate", "board", "--dictionary", "DICT_9X9_1"], "argument --dictionary: invalid choice"),
])
def test_a_value_not_among_the_choices_is_one_line_and_exit_2(capsys, argv, message):
    with pytest.raises(SystemExit) as stop:
        build_parser().parse_args(argv)
    assert stop.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]
