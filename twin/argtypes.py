"""Argument types for the `twin` command's numeric flags: every number is checked where it is parsed.

`int(-1)` is a fine seed to Python and `float("nan")` a fine speed, so argparse's own `type=int` /
`type=float` let through values that failed later with a traceback, left half-written run folders,
or were quietly replaced by defaults. Each flag's type here says its range; a value outside it is
argparse's one line, `twin CMD: error: argument --FLAG: expected ..., got 'VALUE'`, and exit 2,
before any work starts. Only argparse and math: the CLI's parsing must stay fast.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def _span(low: float | None, high: float | None, low_open: bool = False) -> str:
    lo, hi = (value if value is None or isinstance(value, int) else f"{value:g}" for value in (low, high))
    if low is not None and high is not None:
        return f"in ({lo}, {hi}]" if low_open else f"in {lo}..{hi}"
    if low is not None:
        return f"> {lo}" if low_open else f">= {lo}"
    if high is not None:
        return f"<= {hi}"
    return ""


def integer(low: int | None = None, high: int | None = None) -> Callable[[str], int]:
    """An argparse type: a whole number in [low, high] (either end open when None)."""
    expected = " ".join(filter(None, ("expected an integer", _span(low, high))))

    def parse(text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{expected}, got {text!r}") from None
        if (low is not None and value < low) or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"{expected}, got {text!r}")
        return value

    parse.__name__ = "integer"  # argparse names the type in its own messages
    return parse


def number(low: float | None = None, high: float | None = None,
           low_open: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite number in [low, high] ((low, high] with `low_open`); NaN and
    infinities are refused (every comparison with NaN is false, so it would pass any later check)."""
    expected = " ".join(filter(None, ("expected a finite number", _span(low, high, low_open))))

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{expected}, got {text!r}") from None
        below = low is not None and (value <= low if low_open else value < low)
        if not math.isfinite(value) or below or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"{expected}, got {text!r}")
        return value

    parse.__name__ = "number"
    return parse


SEED = integer(0, 2**32 - 1)  # numpy's seeds
COUNT = integer(1)  # episodes, trials, steps, actions
THREADS = integer(1, 1024)
PORT = integer(1, 65535)
PORT_OR_ANY = integer(0, 65535)  # 0: the OS picks a free one
PERCENT = integer(1, 100)  # speed override caps: the controller takes whole percents
PROBABILITY = number(0, 1)
POSITIVE = number(0, low_open=True)  # lengths, limits, durations
FINITE = number()  # signed values whose range a later check knows (joint angles, poses, lr)
