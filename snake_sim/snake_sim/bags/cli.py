"""What the command lines share: argparse value types and JSON output.

Used by ``record`` and ``report`` here and by ``start`` in snake_bringup (which
depends on snake_sim).  Standard library only.
"""
from __future__ import annotations

import argparse
import math


def positive_number(text: str) -> float:
    """A finite number > 0 (seconds, kilograms, 1/s: the option's help says which)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'must be a positive number, got {text!r}')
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
