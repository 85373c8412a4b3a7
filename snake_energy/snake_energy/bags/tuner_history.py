"""The gait tuner's history read back from a bag (ROS-free).

``ros2 run snake_gait gait_tuner`` publishes every trial on ``/gait_tuner/history``
(``snake_description.interface``: a latched std_msgs/Float64MultiArray, one row of
``TUNER_TRIAL_LAYOUT`` per trial, the second dimension's label the columns joined by
commas), which ``record`` records by default; the last message holds every trial.
``study tuner-path`` draws it over the model's power map.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from snake_description import interface

from .reader import BagReader


class TunerHistoryError(ValueError):
    """The bag holds no usable tuner history (one line, for a command's error)."""


def read_tuner_history(bag_path: str | Path,
                       topic: str = interface.TUNER_HISTORY_TOPIC) -> list[dict]:
    """The trials of the last ``topic`` message in the bag, in the order tried: dicts of
    ``interface.TUNER_TRIAL_LAYOUT`` (rad, rad, rad, rad/s, W, m/s, -).

    Raises TunerHistoryError (no such topic, no trial, a layout other than ours) or
    BagError (the bag cannot be read)."""
    layout = interface.TUNER_TRIAL_LAYOUT
    with BagReader(bag_path) as bag:
        if topic not in bag.topics:
            raise TunerHistoryError(f'{bag_path}: no {topic} in the bag (topics: '
                                    f'{", ".join(sorted(bag.topics)) or "none"}); record it '
                                    f'while the gait tuner runs')
        last = None
        for raw in bag.raw_messages([topic]):
            last = raw
        if last is None:
            raise TunerHistoryError(f'{bag_path}: {topic} has no message')
        msg = bag.decode(last)
    labels = msg.layout.dim[1].label if len(msg.layout.dim) == 2 else ''
    if labels != ','.join(layout):
        raise TunerHistoryError(f'{topic}: columns {labels!r}, expected {",".join(layout)!r}')
    data = np.asarray(msg.data, dtype=float)
    if data.size == 0 or data.size % len(layout):
        raise TunerHistoryError(f'{topic}: {data.size} values, not a whole number of trials '
                                f'of {len(layout)} (or none)')
    return [dict(zip(layout, map(float, row))) for row in data.reshape(-1, len(layout))]
