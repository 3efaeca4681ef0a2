"""Regenerate the README's sample outputs from the commands themselves.

Each block between `<!-- sample: COMMAND -->` and `<!-- /sample -->` is replaced by what
`COMMAND` prints now (indented four spaces, as Markdown code). tests/test_readme.py checks that each
sample still has the shape of what its command prints.

    .venv/bin/python scripts/readme_samples.py          # rewrite README.md in place
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"
BLOCK = re.compile(r"(<!-- sample: (?P<command>.+?) -->\n)(?P<body>.*?)(<!-- /sample -->)", re.S)


def run_sample(command: str) -> str:
    """What `command` (a `twin ...` line) prints on stdout."""
    argv = shlex.split(command)
    if argv[0] != "twin":
        raise SystemExit(f"sample command {command!r}: expected a `twin ...` command")
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    done = subprocess.run([sys.executable, "-m", "twin.cli", *argv[1:]], capture_output=True, text=True,
                          env=env, timeout=600, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{command}: exit {done.returncode}: {done.stderr.strip()[-500:]}")
    return done.stdout


def samples(text: str) -> list[tuple[str, str]]:
    """(command, sample body without its indentation) for each sample block."""
    return [(m["command"], "\n".join(line[4:] for line in m["body"].splitlines() if line.strip()))
            for m in BLOCK.finditer(text)]


def main() -> int:
    text = README.read_text()

    def fresh(match: re.Match) -> str:
        body = "".join(f"    {line}\n" for line in run_sample(match["command"]).splitlines())
        return f"{match.group(1)}\n{body}\n{match.group(4)}"

    README.write_text(BLOCK.sub(fresh, text))
    print(f"{README}: {len(samples(text))} samples regenerated")
    return 0


if __name__ == "__main__":
    sys.exit(main())
