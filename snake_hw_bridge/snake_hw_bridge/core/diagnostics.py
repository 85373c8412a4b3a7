"""Diagnostic records as plain data; conversions.py turns them into messages."""
from __future__ import annotations

import dataclasses
import enum


class Level(enum.IntEnum):
    """Same values as diagnostic_msgs/DiagnosticStatus levels."""
    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


@dataclasses.dataclass(frozen=True)
class DiagnosticItem:
    name: str
    level: Level
    message: str
    hardware_id: str
    values: tuple      # ((key, value as str), ...)


def item(name: str, level: Level, message: str, hardware_id: str, values) -> DiagnosticItem:
    """A record whose values (any type) are turned into strings."""
    return DiagnosticItem(name, level, message, hardware_id,
                          tuple((key, str(value)) for key, value in values))
