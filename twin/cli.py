"""The `twin` command: each sub-command lives in its own module under twin/commands.

A command module defines `register(subparsers)`, which adds its parser and sets `func` to a callable
taking the parsed namespace and returning an exit code. Modules are discovered, so adding a command
never touches this file.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
from typing import NoReturn

from twin import commands
from twin.errors import TwinError


class OneLineParser(argparse.ArgumentParser):
    """Bad usage is one line, `twin CMD: error: ...`, and exit status 2, as every other bad input
    (argparse's own would print the whole usage first)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="twin", description="A digital twin of a HIWIN RA605 push-and-grasp cell: simulate, train, "
        "calibrate, watch, and drive the real arm with the same policy.")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"twin.commands.{info.name}")
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # --help (0) or bad usage (2), already printed
        return stop.code if isinstance(stop.code, int) else 2
    try:
        return int(args.func(args) or 0)
    except TwinError as error:  # bad input (2) or a fault at run time (RuntimeFault: 1)
        print(f"twin {args.command}: error: {error}", file=sys.stderr)
        return error.exit_code
    except OSError as error:  # a full disk, a read-only folder, ...: the system's fault, one line
        if isinstance(error, BrokenPipeError):
            return _reader_left()
        print(f"twin {args.command}: error: {_os_error_line(error)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"twin {args.command}: interrupted", file=sys.stderr)
        return 130


def _reader_left() -> int:
    """`twin scenarios | head`: the reader left; say nothing more."""
    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 141


def _os_error_line(error: OSError) -> str:
    """"runs/x/run.json: Read-only file system", not the errno's repr and a traceback."""
    what = error.strerror or str(error) or type(error).__name__
    return what if error.filename is None else f"{error.filename}: {what}"

if __name__ == "__main__":
    sys.exit(main())
