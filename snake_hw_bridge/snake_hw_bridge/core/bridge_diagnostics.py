"""The CAN bridge's diagnostic records (ROS-free): the bridge's state and control rate,
the bus, and every module, from what :class:`.bridge.BridgeCore` counts and tracks.
The node turns them into /diagnostics (conversions.py).
"""
from __future__ import annotations

import collections
import dataclasses
import math
from typing import TYPE_CHECKING

from . import protocol as proto
from .bridge_state import LATE_FEEDBACK_CYCLES, MOVING, BridgeState, ModuleTrack
from .diagnostics import DiagnosticItem, Level, item
from .loop_rate import RATE_WARN_FRACTION, RateFigures
from .trajectory import MAX_TRAJECTORY_POINTS

if TYPE_CHECKING:
    from .bridge import BridgeCore


class BridgeDiagnostics:
    """Makes the records; remembers the counters of its previous call, so that warnings
    about dropped or malformed frames and the bus load cover the time since then."""

    def __init__(self):
        self._mark: _Mark | None = None

    def items(self, core: BridgeCore, now_s: float) -> list[DiagnosticItem]:
        """The bridge, the bus and every module, as diagnostic records."""
        rate = core.loop_rate.window()
        mark = self._mark or _Mark(now_s, collections.Counter(), 0, 0)
        self._mark = _Mark(now_s, collections.Counter(core.counts), core.bits_seen,
                           core.health.tx_queue_full)
        hw = f'{core.config.interface}:{core.config.channel}' if core.config else 'can'
        return [_state_item(core, now_s, rate), _bus_item(core, now_s, mark, hw),
                *(_module_item(m, now_s, hw) for m in core.modules)]

def _bus_item(core: BridgeCore, now_s: float, mark: _Mark, hw: str) -> DiagnosticItem:
    health, counts = core.health, core.counts
    bitrate = core.config.bitrate if core.config else proto.BITRATE_BPS
    interval = now_s - mark.time_s
    load = (core.bits_seen - mark.bits) / (interval * bitrate) if interval > 0 else 0.0
    bad_keys = [f'rx_{k.value}' for k in proto.FrameErrorKind]
    new_bad = sum(counts[k] - mark.counts[k] for k in bad_keys)
    new_full = health.tx_queue_full - mark.tx_queue_full
    warnings = [health.state if health.state == 'error-passive' else '',
                f'{new_full} frames dropped: transmit queue full' if new_full else '',
                f'{new_bad} malformed/unknown frames ignored' if new_bad else '',
                f'{core.rx.dropped} received frames dropped' if core.rx.dropped else '']
    warnings = [w for w in warnings if w]
    if health.state == 'bus-off':
        level, message = Level.ERROR, 'bus-off'
    elif warnings:
        level, message = Level.WARN, ', '.join(warnings)
    elif health.recoveries:
        level, message = Level.OK, f'{health.state} (recovered from bus-off ' \
                                   f'{health.recoveries}x)'
    else:
        level, message = Level.OK, health.state
    cfg = core.config
    values = [('interface', cfg.interface if cfg else ''),
              ('channel', cfg.channel if cfg else ''), ('bitrate_bps', bitrate),
              ('bus_state', health.state), ('tx_frames', counts['tx_frames']),
              ('tx_queue_full', health.tx_queue_full), ('tx_errors', health.tx_errors),
              ('last_tx_error', health.last_tx_error), ('rx_frames', counts['rx_frames']),
              *((k, counts[k]) for k in bad_keys),
              ('last_rx_error', core.last_rx_error), ('rx_queue_dropped', core.rx.dropped),
              ('rx_listener_errors', core.rx.error_count),
              ('rx_other_host_frames', counts['rx_other_host_frames']),
              ('error_frames', health.error_frames), ('bus_off_count', health.bus_off_count),
              ('bus_recoveries', health.recoveries),
              ('bus_load_percent', f'{100 * load:.1f}')]
    return item('can bus', level, message, hw, values)


def _state_item(core: BridgeCore, now_s: float, rate: RateFigures | None) -> DiagnosticItem:
    counts = core.counts
    level = {BridgeState.ENABLED: Level.OK, BridgeState.DISABLED: Level.OK,
             BridgeState.HOLDING: Level.WARN, BridgeState.ESTOP: Level.ERROR,
             BridgeState.FAULT: Level.ERROR}[core.state]
    message = f'{core.state.value}: {core.reason}'
    configured = core.settings.control_rate_hz
    rate = rate or RateFigures(0, math.nan, 0.0, 0.0)
    shortfall = rate.shortfall(configured)
    # Only while the modules are driven: a slow loop then follows the gait late and
    # jittery; disabled, it moves nothing (the keys still say how fast it runs).
    if shortfall > 1.0 - RATE_WARN_FRACTION and core.state in MOVING:
        level = max(level, Level.WARN)
        message += (f'; control loop slow: {rate.rate_hz:.1f} Hz, {100 * shortfall:.0f} % '
                    f'below the configured {configured:g} Hz (longest cycle '
                    f'{1e3 * rate.longest_s:.1f} ms)')
    values = [('state', core.state.value), ('reason', core.reason),
              ('control_rate_hz', configured),
              ('achieved_rate_hz', f'{rate.rate_hz:.1f}' if rate.cycles else ''),
              ('rate_shortfall_percent', f'{100 * shortfall:.1f}'),
              ('cycle_jitter_ms', f'{1e3 * rate.jitter_s:.2f}'),
              ('longest_cycle_ms', f'{1e3 * rate.longest_s:.1f}'),
              ('cycles', counts['cycles']),
              ('trajectories_accepted', counts['trajectories_accepted']),
              ('trajectories_rejected', counts['trajectories_rejected']),
              ('trajectories_too_long', counts['trajectories_too_long']),
              ('trajectories_superseded', core.intake.superseded),
              ('max_trajectory_points', MAX_TRAJECTORY_POINTS),
              ('last_rejection', core.last_rejection),
              ('stamps_skewed', counts['stamps_skewed']),
              ('last_stamp_skew_s', f'{core.last_stamp_skew_s:.3f}'),
              ('setpoint_clamps', counts['setpoint_clamps']),
              ('cycles_without_sync', counts['cycles_without_sync']),
              ('command_age_s', f'{now_s - core.last_command_s:.3f}')]
    return item('bridge', level, message, 'bridge', values)


def _module_item(m: ModuleTrack, now_s: float, hw: str) -> DiagnosticItem:
    heard = m.last_heard_s
    state = m.reported_state
    if heard == -math.inf:
        level, message = Level.STALE, 'no frames received'
    elif m.stale:
        level, message = Level.ERROR, f'stale: silent for {now_s - heard:.3f} s'
    elif m.faulted:
        level, message = Level.ERROR, m.fault_text
    elif m.lag_cycles > LATE_FEEDBACK_CYCLES:
        level, message = Level.WARN, f'feedback late by {m.lag_cycles} cycles'
    else:
        level, message = Level.OK, state.name if state is not None else 'ok'
    fb, st = m.feedback, m.status
    values = [('node_id', m.node_id), ('joint', m.joint or ''),
              ('state', state.name if state is not None else ''),
              ('fault_code', m.fault_code.name), ('age_s', f'{now_s - heard:.3f}'),
              ('feedback_lag_cycles', m.lag_cycles), ('late_replies', m.late_replies),
              ('feedback_frames', m.feedback_frames),
              ('unconfirmed_state', m.unconfirmed_state.name if m.unconfirmed_state
               else ''),
              ('unconfirmed_state_reports', m.unconfirmed_reports),
              ('position_rad', f'{fb.position:.4f}' if fb else ''),
              ('velocity_rad_s', f'{fb.velocity:.3f}' if fb else ''),
              ('torque_nm', f'{fb.torque:.3f}' if fb else ''),
              ('bus_voltage_v', f'{st.bus_voltage:.2f}' if st else ''),
              ('temperature_c', f'{st.temperature:.1f}' if st else '')]
    return item(m.label, level, message, f'{hw}/node{m.node_id}', values)


@dataclasses.dataclass(frozen=True)
class _Mark:
    """Counters at the previous diagnostics call."""
    time_s: float
    counts: collections.Counter
    bits: int
    tx_queue_full: int
