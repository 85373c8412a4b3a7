"""Checks of node parameter values, shared by the nodes (standard library only).

rclpy hands a parameter's value over as a Python bool, int, float or list; these
turn it into the number a node needs or raise ValueError with the parameter's
name, which ``node_runner.run_node`` prints as one line (exit 2).
"""
from __future__ import annotations

import dataclasses
import math


def positive_parameter(name: str, value) -> float:
    """``value`` as a float if it is a finite number > 0 (a bool is not a number here)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
            math.isfinite(value) and value > 0):
        raise ValueError(f'{name} must be a number > 0, got {value!r}')
    return float(value)


def interval_parameter(name: str, value) -> tuple[float, float]:
    """``value`` as (low, high) if it is two finite numbers with low < high."""
    if len(value) != 2 or not all(math.isfinite(v) for v in value) or not value[0] < value[1]:
        raise ValueError(f'{name} must be [low, high] with low < high, got {list(value)}')
    return float(value[0]), float(value[1])


def number_in_range(name: str, value, low: float, high: float) -> float:
    """``value`` as a float if it is a finite number in [low, high] (a bool is not)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or not low <= value <= high:
        raise ValueError(f'{name} must be a number in [{low:g}, {high:g}], got {value!r}')
    return float(value)


def settings_fields(settings_class, values: dict) -> dict:
    """A settings dataclass's keyword arguments: its defaults updated with ``values``,
    an integer standing for a float field's value (100 = 100.0); ValueError naming any
    unknown parameter. (The class then checks the values themselves.)"""
    fields = dataclasses.fields(settings_class)
    unknown = set(values) - {field.name for field in fields}
    if unknown:
        raise ValueError(f'unknown parameters: {sorted(unknown)}')
    merged = {**dataclasses.asdict(settings_class()), **values}
    for field in fields:
        value = merged[field.name]
        if field.type in ('float', float) and isinstance(value, int) and not isinstance(value, bool):
            merged[field.name] = float(value)
    return merged
