"""`twin emulate` as a process and `twin robot` against it, as a technician would use them."""

import json
import os
import subprocess
import sys

import pytest

from twin.cli import main


@pytest.fixture(scope="module")
def emulator_process(tmp_path_factory):
    log = tmp_path_factory.mktemp("cli") / "commands.jsonl"
    command = [sys.executable, "-m", "twin.cli", "emulate", "--json", "--no-camera", "--duration", "60",
               "--port", "0", "--event-port", "0", "--file-port", "0", "--log", str(log)]  # fmt: skip
    process = subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    info = json.loads(process.stdout.readline())
    yield info, log
    process.terminate()
    process.wait(timeout=10)


def ports_option(info) -> str:
    return ",".join(map(str, info["ports"]))


def test_status_json_reports_the_emulated_controller(emulator_process, capsys):
    info, _ = emulator_process
    assert main(["robot", "--robot", "127.0.0.1", "--ports", ports_option(info), "--json", "status"]) == 0
    status = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert status["hrss_mode"] == "EXT" and status["joints_deg"] == [90.0, 0.0, 0.0, 0.0, -90.0, 0.0]
    assert status["tool0"]["xyz_mm"] == pytest.approx(
        [-368.0, 0.0, 293.5], abs=0.1
    )  # HIWIN's home check value


def test_jog_moves_the_arm_and_unsafe_moves_are_refused_unsent(emulator_process, capsys):
    info, log = emulator_process
    base = ["robot", "--robot", "127.0.0.1", "--ports", ports_option(info), "--json"]
    assert main([*base, "--yes", "jog", "--joint", "1", "--deg", "-5"]) == 0
    status = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert status["joints_deg"][0] == pytest.approx(85.0, abs=0.25)
    assert main([*base, "--yes", "move", "--deg", "0", "100", "0", "0", "-90", "0"]) == 2
    assert "joint limit: J2 = 100.00 deg" in capsys.readouterr().err
    assert main([*base, "jog", "--joint", "1", "--deg", "5"]) == 2  # no --yes, no terminal
    assert "without confirmation" in capsys.readouterr().err
    assert main([*base, "--speed", "50", "--yes", "home"]) == 2
    assert "exceeds the cell's cap 20 %" in capsys.readouterr().err
    motions = [json.loads(line) for line in log.read_text().splitlines()]
    motions = [m for m in motions if m["name"].startswith("PTP")]
    assert len(motions) == 1 and motions[0]["args"]["joints_deg"][0] == pytest.approx(85.0, abs=0.01)


def test_reset_clears_controller_alarms(tmp_path, capsys):
    from twin.config import load_cell_config
    from twin.real.emulator import Emulator, EmulatorSettings, Fault

    settings = EmulatorSettings(ports=(0, 0, 0), camera=False, faults=(Fault("alarm", value=0x010203),))
    with Emulator(load_cell_config(), settings) as emulator:
        base = ["robot", "--robot", "127.0.0.1", "--ports", ",".join(map(str, emulator.ports)), "--json"]
        assert main([*base, "status"]) == 0
        assert json.loads(capsys.readouterr().out.splitlines()[-1])["alarms"] == ["Err01-02-03"]
        assert main([*base, "--yes", "home"]) == 1  # a fault of the controller: exit 1
        assert "controller alarm Err01-02-03" in capsys.readouterr().err
        assert main([*base, "reset"]) == 0
        assert json.loads(capsys.readouterr().out.splitlines()[-1])["alarms"] == []


def test_bad_fault_spec_is_a_one_line_error(capsys):
    assert main(["emulate", "--fault", "melt@3", "--duration", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("twin emulate: error: unknown fault kind 'melt'") and "\n" not in err


def test_unreachable_controller_is_a_one_line_error(capsys):
    assert main(["robot", "--robot", "127.0.0.1", "--ports", "1,2,3", "status"]) == 1  # runtime fault
    assert "cannot connect to the controller at 127.0.0.1:1" in capsys.readouterr().err


def test_protocol_file_changes_the_wire_layout_on_both_sides(tmp_path, capsys):
    from twin.config import load_cell_config
    from twin.real.emulator import Emulator, EmulatorSettings
    from twin.real.hrss_protocol import load_assumptions

    protocol = tmp_path / "hrss.toml"
    protocol.write_text("ptp_velocity_has_smoothing_word = false\nacc_time_wire_per_s = 1000\n")
    settings = EmulatorSettings(ports=(0, 0, 0), camera=False, assumptions=load_assumptions(protocol),
                                log_path=tmp_path / "log.jsonl")  # fmt: skip
    with Emulator(load_cell_config(), settings) as emulator:
        base = ["robot", "--robot", "127.0.0.1", "--ports", ",".join(map(str, emulator.ports)), "--json"]
        assert main([*base, "--protocol", str(protocol), "--yes", "jog", "--joint", "6", "--deg", "10"]) == 0
        status = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert status["joints_deg"][5] == pytest.approx(10.0, abs=0.25)
        (ptp,) = [r for r in emulator.log_records() if r["name"] == "PTP_JOINT_WITH_VELOCITY"]
        assert ptp["args"]["acc_time_s"] == pytest.approx(0.3) and not ptp["args"]["smoothing"]


def test_twin_emulate_says_when_its_cell_falls_behind_real_time(capsys, monkeypatch):
    """A starved physics thread (a busy CPU) makes the emulated arm slower than a real one: the
    command says so on stderr rather than pass it off as the cell's speed."""
    import twin.real.emulator as emulator_module

    class Starved(emulator_module.Emulator):
        def __enter__(self):
            entered = super().__enter__()
            self.cell.lag_s = 0.6  # as if the physics thread had dropped 0.6 s of simulated time
            return entered

    monkeypatch.setattr(emulator_module, "Emulator", Starved)
    assert main(["emulate", "--port", "0", "--event-port", "0", "--file-port", "0", "--no-camera",
                 "--duration", "0.6", "--log", os.devnull]) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines() if "behind real time" in line]
    assert warnings == ["twin emulate: warning: the emulated cell is 0.60 s behind real time (a busy CPU); "
                        "its arm and gripper move slower than a real cell's"]
