"""Time bases and clocks of a bag's topics (ROS-free).

Time base, chosen per topic: a topic whose messages all carry a non-zero
``header.stamp`` is timed by its header stamps (the publisher's clock: sim
time under ``use_sim_time``, sample time on hardware); otherwise by the bag's
log time (the recorder's receive time).  :attr:`.series.BagSeries.time_bases` says
which was used.

Clocks.  Every topic's latency, the median of (receive time - its time), is
measured and compared with /joint_states' (:attr:`.series.BagSeries.clock_offsets_s`:
the difference, what would put the topic on the joint-state clock).  A topic
timed on another base than /joint_states (receive times against header
stamps, or the reverse) is always shifted by that offset when it exceeds
:data:`CLOCK_TOLERANCE_NS`: the two are different clocks.  Two header-stamped
topics are taken to share one clock unless ``align_clocks`` is given: on one
machine they do, and their latencies differ only because a publisher ran late
(a sim behind real time under load stamps its states with the time they were
due and sends them late), so shifting would move the reference against the
joint states.  With ``align_clocks`` (bags from publishers on machines with
unsynchronised clocks) header-stamped topics are shifted too; without it an
offset above the tolerance is only a warning.  Applied shifts:
:attr:`.series.BagSeries.clock_shifts_s`.  Only a constant offset is corrected.
"""
from __future__ import annotations

import numpy as np

# Receive-latency differences between topics stay below this on one unloaded
# machine; a larger clock offset is shifted (other time base, or align_clocks)
# or warned about.  At the gait's joint speeds 20 ms is ~4 % tracking error.
CLOCK_TOLERANCE_NS = 20_000_000


def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time -> int ns."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def duration_to_ns(duration) -> int:
    """builtin_interfaces/Duration -> int ns."""
    return int(duration.sec) * 1_000_000_000 + int(duration.nanosec)


class TopicClocks:
    """Per source (a topic, or a status on one): the time base chosen and the
    median receive latency (receive time - its time, ns)."""

    def __init__(self):
        self.bases: dict = {}
        self.latencies_ns: dict = {}

    def choose(self, source, header_ns, log_ns) -> np.ndarray:
        """Header stamps if every one is non-zero, else log (receive) times."""
        header_ns = np.asarray(header_ns, dtype=np.int64)
        log_ns = np.asarray(log_ns, dtype=np.int64)
        if len(header_ns) and np.all(header_ns > 0):
            self.bases[source] = 'header'
            self.latencies_ns[source] = int(np.median(log_ns - header_ns))
            return header_ns
        self.bases[source] = 'receive'
        self.latencies_ns[source] = 0
        return log_ns

    def offset_ns(self, source, master) -> int:
        """ns that would put ``source``'s times on ``master``'s clock (by latencies)."""
        return self.latencies_ns[source] - self.latencies_ns[master]

    def shift_ns(self, source, master, align_clocks: bool) -> int:
        """ns to add to ``source``'s times: its offset where it is taken as a clock offset."""
        offset = self.offset_ns(source, master)
        same_base = self.bases[source] == self.bases[master] == 'header'
        if abs(offset) <= CLOCK_TOLERANCE_NS or (same_base and not align_clocks):
            return 0
        return offset
