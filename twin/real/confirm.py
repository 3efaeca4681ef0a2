"""Asking a person before the real arm moves."""

from __future__ import annotations

import sys

from twin.errors import SafetyError


def confirm_motion(question: str, assume_yes: bool) -> None:
    """Return when the operator agreed (or --yes was given); raise SafetyError otherwise."""
    if assume_yes:
        return
    if not sys.stdin.isatty():
        raise SafetyError("refusing to move without confirmation: run interactively or pass --yes")
    if input(f"{question} [y/N] ").strip().lower() not in ("y", "yes"):
        raise SafetyError("motion cancelled by the operator")
