"""Errors that the command line turns into one-line messages and a non-zero exit."""


class TwinError(Exception):
    """Base of every error a user should see as one clear line (bad input, unreachable pose, ...)."""


class ConfigError(TwinError):
    """A config, arrangement, calibration or checkpoint file is malformed or does not match."""


class UnreachableError(TwinError):
    """A pose cannot be reached: the message names the limit and by how much."""


class SafetyError(TwinError):
    """A command was refused before it left the process because it would break a safety limit."""
