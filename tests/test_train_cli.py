"""`twin train` / `twin eval` on the command line: bad input is one clear line and exit 2; a short
run writes its record; eval reports the metrics of that checkpoint as JSON."""

import json

import pytest

from twin.cli import main


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["train", "--mask", "square", "--out", "{tmp}/r"], "--mask: invalid choice: 'square'"),
        (["train", "--backbone", "resnet", "--out", "{tmp}/r"], "--backbone: invalid choice: 'resnet'"),
        (["train", "--objects", "40", "--out", "{tmp}/r"], "--objects: expected an integer in 1..16"),
        (["train", "--lr", "nan", "--out", "{tmp}/r"], "argument --lr: expected a finite number, got 'nan'"),
        (["train", "--lr", "-1", "--out", "{tmp}/r"], "lr -1.0: expected a finite number >= 0"),
        (["train", "--replay-batch", "0", "--out", "{tmp}/r"], "replay_batch 0: expected 1..256"),
        (["train", "--preset", "vpg", "--out", "{tmp}/r"], "--preset: invalid choice: 'vpg'"),
        (["train", "--steps", "0", "--out", "{tmp}/r"], "--steps: expected an integer >= 1, got '0'"),
        (["train"], "--out RUN_DIR is required"),
        (["train", "--resume", "{tmp}/nothing"], "checkpoint {tmp}/nothing/checkpoint.pt does not exist"),
        (["train", "--scenario", "bogus", "--out", "{tmp}/r"], "unknown scenario"),
        (["eval", "--checkpoint", "{tmp}/none.pt", "--trials", "1"], "{tmp}/none.pt does not exist"),
        (["eval", "--trials", "0"], "--trials: expected an integer >= 1, got '0'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert message.replace("{tmp}", str(tmp_path)) in err[0]
    assert not (tmp_path / "r").exists()  # nothing half-written


def test_a_preset_with_overrides_keeps_the_rest():
    from twin.learning.config import PRESETS, preset

    config = preset("paper", lr=0.01, augment=True)
    assert (config.lr, config.augment, config.optimiser) == (0.01, True, "sgd")
    assert PRESETS["paper"].lr == 1e-4  # the preset itself is untouched
    assert PRESETS["twin"].replay_batch > 1 and PRESETS["paper"].replay_batch == 1


@pytest.mark.slow
def test_short_run_writes_its_record_and_eval_scores_it(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--objects", "2", "--steps", "3", "--seed", "1", "--out", str(run), "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["steps"] == 3
    rows = [json.loads(line) for line in (run / "transitions.jsonl").read_text().splitlines()]
    assert [row["step"] for row in rows] == [0, 1, 2]
    assert {"kind", "row", "col", "rotation", "q", "reward", "success", "loss"} <= set(rows[0])
    assert (run / "learning_curve.png").exists() and (run / "run.json").exists()
    assert main(["train", "--out", str(run)]) == 2  # never overwrites a run
    assert "already holds a run" in capsys.readouterr().err

    assert main(["eval", "--checkpoint", str(run), "--scenario", "random-1", "--trials", "1",
                 "--max-actions", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["results"][0]
    assert result["scenario"] == "random-1" and result["trials"] == 1
    trial = result["per_trial"][0]
    assert 1 <= trial["actions"] <= 2
    assert result["completion"] == (1.0 if trial["completed"] else 0.0)
