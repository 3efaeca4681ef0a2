"""Every bad input on the command line is one line and exit 2, every fault at run time one line and
exit 1, and neither leaves a half-written run folder: numbers out of range (NaN, infinities,
negatives, zero) for every numeric flag, folders where files belong, a file where a run folder
belongs, a checkpoint without its config, a read-only or full disk, a malformed controller reply."""

from __future__ import annotations

import argparse
import errno
import os
import pathlib

import pytest

from twin import argtypes
from twin.cli import build_parser, main


def _one_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def _numeric_flags() -> list[tuple[str, list[str], str, argparse.Action]]:
    """(command, the words before the flag, flag, action) for every flag whose type is a number."""
    found = []

    def walk(parser: argparse.ArgumentParser, words: list[str]) -> None:
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    walk(sub, [*words, name])
            elif action.option_strings and getattr(action.type, "__name__", "") in ("integer", "number"):
                found.append((words[0], words, action.option_strings[-1], action))

    walk(build_parser(), [])
    return found


NUMERIC_FLAGS = _numeric_flags()
BAD_NUMBERS = ["nan", "inf", "-inf", "-1", "0", "1e400", "x"]


def test_every_numeric_flag_of_every_command_has_a_checked_type():
    """No flag is parsed by plain int or float (which take NaN, inf and any sign)."""
    def walk(parser: argparse.ArgumentParser, words: list[str]) -> list[str]:
        loose = []
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    loose += walk(sub, [*words, name])
            elif action.type in (int, float):
                loose.append(" ".join([*words, action.option_strings[-1] if action.option_strings
                                       else action.dest]))
        return loose

    assert walk(build_parser(), ["twin"]) == []
    assert len(NUMERIC_FLAGS) > 40  # run, train, eval, calibrate, emulate, robot, fk, ik, view


@pytest.mark.parametrize(("command", "words", "flag", "action"), NUMERIC_FLAGS,
                         ids=[" ".join([*w, f]) for _, w, f, _ in NUMERIC_FLAGS])
def test_nan_infinities_and_out_of_range_numbers_are_one_line_and_exit_2(capsys, command, words, flag,
                                                                        action):
    """Each value the flag's type refuses ends parsing with one line naming flag and value; the
    values it takes are in range (so a refusal here is the type's, not a later check's)."""
    refused = 0
    for value in BAD_NUMBERS:
        try:
            action.type(value)
        except argparse.ArgumentTypeError:
            refused += 1
            nargs = action.nargs if isinstance(action.nargs, int) else 1
            required = ["--robot", "127.0.0.1"] if command == "robot" else []
            given = [f"{flag}={value}"] if nargs == 1 else [flag, *([value] * nargs)]  # "=": -inf is no flag
            argv = [words[0], *required, *words[1:], *given]
            if command == "view":
                argv.append("x.rrd")
            with pytest.raises(SystemExit) as stop:
                build_parser().parse_args(argv)
            assert stop.value.code == 2
            line = _one_line(capsys)
            assert line.startswith(f"twin {command}") and f"argument {flag}" in line
            assert repr(value) in line or (nargs > 1 and value.startswith("-")), line
    assert refused >= 4, f"{flag} takes {len(BAD_NUMBERS) - refused} of {BAD_NUMBERS}"


@pytest.mark.parametrize("text", ["nan", "inf", "-inf", "1e400", "-1e400"])
def test_no_number_type_takes_a_non_finite_value(text):
    for kind in (argtypes.FINITE, argtypes.POSITIVE, argtypes.PROBABILITY, argtypes.number(-1, 1)):
        with pytest.raises(argparse.ArgumentTypeError, match="expected a finite number"):
            kind(text)


def test_range_types_keep_their_ends():
    assert argtypes.SEED("0") == 0 and argtypes.SEED(str(2**32 - 1)) == 2**32 - 1
    with pytest.raises(argparse.ArgumentTypeError, match=r"expected an integer in 0\.\.4294967295, got '-1'"):
        argtypes.SEED("-1")
    assert argtypes.PERCENT("100") == 100
    for text in ("0", "101", "50.5"):
        with pytest.raises(argparse.ArgumentTypeError, match="expected an integer in 1..100"):
            argtypes.PERCENT(text)
    with pytest.raises(argparse.ArgumentTypeError, match=r"expected a finite number > 0, got '0'"):
        argtypes.POSITIVE("0")
    assert argtypes.POSITIVE("1e-9") == 1e-9


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "--seed", "-1"], "argument --seed: expected an integer in 0..4294967295, got '-1'"),
        (["train", "--seed", "-1", "--out", "{tmp}/r"], "argument --seed: expected an integer"),
        (["eval", "--seed", "-1"], "argument --seed: expected an integer"),
        (["run", "--cell", "{tmp}"], "cell file {tmp} is a folder; expected a file"),
        (["train", "--cell", "{tmp}", "--out", "{tmp}/r"], "cell file {tmp} is a folder; expected a file"),
        (["run", "--mode", "real", "--robot", "127.0.0.1", "--calibration", "{tmp}"],
         "calibration file {tmp} is a folder; expected a file"),
        (["calibrate", "verify", "--calibration", "{tmp}"], "calibration file {tmp} is a folder"),
        (["train", "--out", "{tmp}/file", "--steps", "1"],
         "--out {tmp}/file is a file; expected a run folder"),
        (["calibrate", "board", "--dpi", "-5", "--out", "{tmp}/b.png"], "argument --dpi: expected an int"),
        (["run", "--mode", "real", "--max-speed", "nan"], "argument --max-speed: expected an integer in 1"),
        (["run", "--mode", "real", "--max-speed", "inf"], "argument --max-speed: expected an integer in 1"),
        (["calibrate", "--max-speed", "nan"], "argument --max-speed: expected an integer in 1..100"),
        (["eval", "--max-actions", "-1"], "argument --max-actions: expected an integer >= 1, got '-1'"),
        (["eval", "--max-actions", "0"], "argument --max-actions: expected an integer >= 1, got '0'"),
        (["eval", "--threads", "0"], "argument --threads: expected an integer in 1..1024, got '0'"),
        (["train", "--threads", "0", "--out", "{tmp}/r"], "argument --threads: expected an integer in 1.."),
        (["eval", "--checkpoint", "{tmp}/no-config.pt", "--trials", "1"],
         "checkpoint {tmp}/no-config.pt has no 'config' (expected config, model)"),
        (["calibrate", "intrinsics", "--intrinsics", "{tmp}/file"],
         "--intrinsics {tmp}/file: `twin calibrate intrinsics` does not use intrinsics"),
        (["calibrate", "board", "--intrinsics", "{tmp}/file", "--out", "{tmp}/b.png"],
         "`twin calibrate board` does not use intrinsics"),
        (["calibrate", "verify", "--intrinsics", "{tmp}/file", "--calibration", "{tmp}/file"],
         "`twin calibrate verify --mode sim` does not use intrinsics"),
        (["robot", "--robot", "127.0.0.1", "--protocol", "{tmp}", "status"],
         "protocol assumptions file {tmp} is a folder; expected a file"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, argv, message):
    from twin.learning.checkpoint import save_checkpoint

    (tmp_path / "file").write_text("not a folder")
    save_checkpoint(tmp_path / "no-config.pt", {"model": {}})
    before = sorted(tmp_path.iterdir())
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(argv) == 2
    assert message.replace("{tmp}", str(tmp_path)) in _one_line(capsys)
    assert sorted(tmp_path.iterdir()) == before  # nothing half-written


@pytest.fixture
def read_only_dir(tmp_path, monkeypatch):
    """A folder that cannot be written: by its mode when we are not root (root writes anyway),
    else a mkdir that fails as on a read-only mount."""
    folder = tmp_path / "ro"
    folder.mkdir()
    if os.geteuid() != 0:
        folder.chmod(0o555)
        yield folder
        folder.chmod(0o755)
        return
    real_mkdir = pathlib.Path.mkdir

    def mkdir(self, *args, **kwargs):
        if folder in (self, *self.parents) and self != folder:
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(self))
        return real_mkdir(self, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "mkdir", mkdir)
    yield folder


def test_a_read_only_output_folder_is_one_line_and_exit_1(read_only_dir, capsys):
    out = read_only_dir / "run"
    assert main(["train", "--out", str(out), "--steps", "1", "--quiet"]) == 1
    line = _one_line(capsys)
    assert line.startswith("twin train: error: ") and str(out) in line
    assert any(word in line for word in ("Read-only file system", "Permission denied")), line
    assert not out.exists()


def test_a_full_disk_mid_start_leaves_no_run_folder(tmp_path, capsys, monkeypatch):
    import twin.learning.trainer as trainer

    def full(*_args, **_kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp_path / "runs" / "a" / "run.json"))

    monkeypatch.setattr(trainer, "write_json_atomic", full)
    out = tmp_path / "runs" / "a"
    assert main(["train", "--out", str(out), "--steps", "1", "--quiet"]) == 1
    assert _one_line(capsys) == f"twin train: error: {out / 'run.json'}: No space left on device"
    assert list(tmp_path.iterdir()) == []  # neither the run folder nor the parent it made


def test_a_controller_reply_whose_string_overruns_the_frame_is_one_line_and_exit_1(capsys):
    from twin.config import load_cell_config
    from twin.real import hrss_protocol as hp
    from twin.real.emulator import Emulator, EmulatorSettings

    settings = EmulatorSettings(ports=(0, 0, 0), camera=False)
    with Emulator(load_cell_config(), settings) as emulator:
        emulator.controller._handlers[hp.CommandId.GET_ROBOT_VERSION] = lambda _: (
            hp.Result.OK, [300, *hp.ascii_words("HRSS 3.2")])
        ports = ",".join(map(str, emulator.ports))
        assert main(["robot", "--robot", "127.0.0.1", "--ports", ports, "status"]) == 1
    line = _one_line(capsys)
    assert line == ("twin robot: error: controller reply to GET_ROBOT_VERSION: string length 300 exceeds "
                    "the frame (246 characters at most)")


def test_a_malformed_reply_is_a_runtime_fault_and_a_value_error():
    from twin.errors import RuntimeFault
    from twin.real import hrss_protocol as hp

    reply = hp.Reply(int(hp.CommandId.GET_ROBOT_VERSION), 0, (0, 400, *([65] * 246)))
    with pytest.raises(hp.MalformedReply) as raised:
        hp.parse_string(reply)
    assert isinstance(raised.value, RuntimeFault) and isinstance(raised.value, ValueError)
    assert raised.value.exit_code == 1
    with pytest.raises(hp.MalformedReply, match="controller reply is 499 bytes, expected 500"):
        hp.decode_reply(bytes(499))


def test_a_recording_that_cannot_be_used_is_bad_input_and_a_lost_camera_a_fault(tmp_path):
    pytest.importorskip("pyrealsense2")
    from twin.real.realsense import CameraSourceError, CameraUnavailableError, RecordingCamera

    with pytest.raises(CameraSourceError, match="does not exist") as missing:
        RecordingCamera(tmp_path / "none.bag")
    assert missing.value.exit_code == 2
    (tmp_path / "notes.bag").write_text("not a recording")
    with pytest.raises(CameraSourceError, match="cannot play recording") as foreign:
        RecordingCamera(tmp_path / "notes.bag")
    assert foreign.value.exit_code == 2
    assert CameraUnavailableError("no camera frame within 1000 ms").exit_code == 1
