"""Small helpers shared by the command-line front ends."""
from __future__ import annotations

import argparse
import math
import sys


class ArgumentParser(argparse.ArgumentParser):
    """argparse with a one-line error message and exit code 2 on bad input."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def finite_float(text: str) -> float:
    """argparse type: a finite float (rejects 'nan' and 'inf' as well as non-numbers)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def seed_type(text: str) -> int:
    """argparse type: a random seed (an integer >= 0, as numpy requires)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0: {text!r}")
    return value


def fail(prog: str, message: str, code: int = 2) -> int:
    """Print a one-line error on stderr and return the exit code."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    return code
