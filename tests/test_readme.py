"""The README's sample output is what its command prints now, number for number aside."""

import re
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
import readme_samples  # noqa: E402

NUMBER = re.compile(r"[+-]?\d+(\.\d+)?")


def shape(line: str) -> str:
    return NUMBER.sub("N", line.rstrip())


SAMPLES = readme_samples.samples(readme_samples.README.read_text())


def test_the_readme_has_samples():
    assert SAMPLES, "no <!-- sample: ... --> block in README.md"


@pytest.mark.slow
@pytest.mark.parametrize(("command", "sample"), SAMPLES)
def test_each_sample_has_the_shape_of_its_commands_output(command, sample):
    printed = {shape(line) for line in readme_samples.run_sample(command).splitlines()}
    missing = [line for line in sample.splitlines() if shape(line) not in printed]
    assert not missing, f"README lines that `{command}` no longer prints: {missing}"
