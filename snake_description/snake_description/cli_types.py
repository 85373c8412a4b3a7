"""What the command lines share: argparse value types and strict-JSON output.

Used by ``simulate``, ``study``, ``record`` and ``report`` here and by ``start``
in snake_bringup (which depends on snake_sim).  Standard library only, so that
importing it costs nothing.
"""
from __future__ import annotations

import argparse
import math


def _number(text: str, kind=float):
    try:
        return kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a number, got {text!r}') from None


def finite_number(text: str) -> float:
    """Any finite number (rad, rad/s: the option's help says which)."""
    value = _number(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f'must be finite, got {text!r}')
    return value


def positive_number(text: str) -> float:
    """A finite number > 0 (seconds, kilograms, 1/s: the option's help says which)."""
    value = _number(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'must be a positive number, got {text!r}')
    return value


def positive_integer(text: str) -> int:
    """An integer > 0 (counts: links, workers)."""
    value = _number(text, int)
    if value <= 0:
        raise argparse.ArgumentTypeError(f'must be a positive integer, got {text!r}')
    return value


def absolute_topic(text: str) -> str:
    """A fully qualified topic name (starting with '/')."""
    if not text.startswith('/'):
        raise argparse.ArgumentTypeError(f'topic names must be absolute, got {text!r}')
    return text


def nan_to_none(value):
    """value with every non-finite float (a figure not available) as None, for strict JSON;
    dicts, lists and tuples (which become lists) are converted recursively."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: nan_to_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [nan_to_none(v) for v in value]
    return value
