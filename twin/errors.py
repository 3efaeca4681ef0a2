"""Errors that the command line turns into one-line messages and a non-zero exit: 2 for bad input
(TwinError and most subclasses), 1 for a fault at run time (RuntimeFault)."""

from __future__ import annotations

from pathlib import Path


class TwinError(Exception):
    """Base of every error a user should see as one clear line (bad input, unreachable pose, ...)."""

    exit_code = 2  # the command's exit status (twin.cli)


class ConfigError(TwinError):
    """A config, arrangement, calibration or checkpoint file is malformed or does not match."""


class UnreachableError(TwinError):
    """A pose cannot be reached: the message names the limit and by how much."""


class SafetyError(TwinError):
    """A command was refused before it left the process because it would break a safety limit."""


class RuntimeFault(TwinError):
    """The command was fine but failed while it ran (a controller, camera or link fault, a stop, a
    calibration that did not converge): exit status 1, where bad input is 2."""

    exit_code = 1


def read_text_input(path: str | Path, what: str) -> str:
    """The text of a file the user named: a missing file, a folder, no permission or bytes that are
    not UTF-8 are one ConfigError naming `what` and the path (not an OSError's traceback)."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{what} {path} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"{what} {path} is a folder; expected a file") from None
    except PermissionError:
        raise ConfigError(f"{what} {path} cannot be read: permission denied") from None
    except UnicodeDecodeError as error:
        raise ConfigError(f"{what} {path} is not UTF-8 text ({error.reason} at byte {error.start})") from None
