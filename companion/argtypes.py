"""argparse types and the one-line error shared by every ``slalom`` subcommand: bad input is
one line naming the option and what it expects, exit status 2, never a traceback.

>>> number(positive=True)("2.5")
2.5
>>> floats(2, "SPEED,FROM_DEG")("3,270")
(3.0, 270.0)
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

__all__ = ["InputError", "check_lat_lon", "floats", "number", "one_line_errors", "whole"]


def number(low: float | None = None, high: float | None = None, positive: bool = False):
    """A finite number, at least ``low``, at most ``high``, or above 0 if ``positive``."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        ok = math.isfinite(value)
        ok = ok and (low is None or value >= low) and (high is None or value <= high)
        ok = ok and (not positive or value > 0)
        if not ok:
            if positive:
                want = "a number > 0"
            elif high is not None:
                want = f"a number in {low:g}..{high:g}"
            else:
                want = f"a number >= {low:g}"
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}")
        return value

    return parse


class InputError(ValueError):
    """Bad input found after parsing (an output path, a combination): one line, exit 2."""


def whole(low: int = 0, high: int | None = None):
    """A whole number, at least ``low``, at most ``high``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < low or (high is not None and value > high):
            want = f"{low}..{high}" if high is not None else f"at least {low}"
            raise argparse.ArgumentTypeError(f"expected {want}, got {value}")
        return value

    return parse


def floats(count: int | tuple[int, ...], names: str,
           check: Callable[[list[float]], str | None] | None = None):
    """``count`` (or any of the counts) comma-separated finite numbers named ``names``;
    ``check`` returns a problem to report, or None."""
    counts = (count,) if isinstance(count, int) else count

    def parse(text: str) -> tuple[float, ...]:
        try:
            values = [float(p) for p in text.split(",")]
        except ValueError:
            values = []
        if len(values) not in counts or not all(math.isfinite(v) for v in values):
            raise argparse.ArgumentTypeError(f"expected {names} (numbers), got {text!r}")
        problem = check(values) if check else None
        if problem:
            raise argparse.ArgumentTypeError(f"{problem}, got {text!r}")
        return tuple(values)

    return parse


def check_lat_lon(values: list[float]) -> str | None:
    """For :func:`floats` whose first two values are a latitude and a longitude."""
    ok = -90 <= values[0] <= 90 and -180 <= values[1] <= 180
    return None if ok else "latitude must be in -90..90 and longitude in -180..180"


def one_line_errors(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Make ``parser`` report a usage error as one line (argparse prints the usage too)."""

    def error(message: str):
        parser.exit(2, f"{parser.prog}: error: {message}\n")

    parser.error = error  # type: ignore[method-assign]
    return parser
