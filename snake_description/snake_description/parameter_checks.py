"""Checks of node parameter values, shared by the nodes (standard library only).

rclpy hands a parameter's value over as a Python bool, int, float or list; these
turn it into the number a node needs or raise ValueError with the parameter's
name, which ``node_runner.run_node`` prints as one line (exit 2).
"""
from __future__ import annotations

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
