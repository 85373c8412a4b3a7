"""The CAN bus as python-can gives it: opening, receiving off-thread, error frames.

The bridge and the emulator know only ``can.BusABC``; ``virtual`` (in-process
tests), ``socketcan`` on ``vcan0`` and on ``can0`` differ only in
:class:`BusConfig`. Frames arrive on a ``can.Notifier`` thread and are handed
over through a bounded queue, so the control loop never blocks on the bus.
"""
from __future__ import annotations

import collections
import dataclasses
import errno
import queue
import threading

import can

SUPPORTED_INTERFACES = ('socketcan', 'virtual')

# SocketCAN error frames (linux/can/error.h): class bits in the id, details in data.
# python-can passes error frames through undecoded and cantools knows only data
# frames, so the few bits the bridge acts on are named here.
CAN_ERR_CRTL = 0x004          # controller problem, details in data[1]
CAN_ERR_BUSOFF = 0x040
CAN_ERR_RESTARTED = 0x100     # controller restarted (restart-ms or manual)
CAN_ERR_CRTL_RX_WARNING = 0x04
CAN_ERR_CRTL_TX_WARNING = 0x08
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_ACTIVE = 0x40    # back to error-active


class ClosedOnExit:
    """``with X(...) as x:`` calls ``x.close()`` (which must be idempotent) at the end."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class BusOpenError(RuntimeError):
    """The bus could not be opened; the message says how to bring it up."""


@dataclasses.dataclass(frozen=True)
class BusConfig:
    interface: str      # 'socketcan' or 'virtual'
    channel: str        # 'can0', 'vcan0', or any name shared by virtual buses
    bitrate: int        # bit/s (socketcan: set with `ip link`, used here for the budget)

    def __post_init__(self):
        if self.interface not in SUPPORTED_INTERFACES:
            raise ValueError(f'interface must be one of {", ".join(SUPPORTED_INTERFACES)}, '
                             f'got {self.interface!r}')
        if not self.channel:
            raise ValueError('channel must not be empty')
        if self.bitrate <= 0:
            raise ValueError(f'bitrate must be > 0 bit/s, got {self.bitrate}')


def open_bus(config: BusConfig) -> can.BusABC:
    """A python-can bus for ``config``; :class:`BusOpenError` with advice if it fails."""
    try:
        return can.Bus(interface=config.interface, channel=config.channel,
                       bitrate=config.bitrate)
    except (can.CanError, OSError) as exc:
        hint = ''
        if config.interface == 'socketcan':
            hint = (f'; is {config.channel} up? e.g. `sudo ip link set {config.channel} up type '
                    f'can bitrate {config.bitrate} restart-ms 100` (vcan: `sudo ip link add dev '
                    f'{config.channel} type vcan && sudo ip link set {config.channel} up`)')
        raise BusOpenError(f'cannot open {config.interface} channel {config.channel!r}: '
                           f'{exc}{hint}') from exc


def is_tx_queue_full(exc: can.CanError) -> bool:
    """True for a full transmit queue: SocketCAN ENOBUFS, or a buffer python-can found full."""
    return getattr(exc, 'error_code', None) == errno.ENOBUFS or 'buffer full' in str(exc) \
        or 'Could not send' in str(exc)


class BoundedRxQueue(can.Listener):
    """A Listener that queues frames for another thread, dropping the oldest when full.

    Like ``can.BufferedReader`` but bounded, with a drop counter and an error
    hook, so a stalled consumer costs frames, not memory.
    """

    def __init__(self, maxsize: int = 1024):
        if maxsize < 1:
            raise ValueError(f'maxsize must be >= 1, got {maxsize}')
        self._queue: queue.Queue[can.Message] = queue.Queue(maxsize)
        self._lock = threading.Lock()
        self.received = 0
        self.dropped = 0
        self.errors: collections.deque[str] = collections.deque(maxlen=16)
        self.error_count = 0

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            self.received += 1
            while True:
                try:
                    self._queue.put_nowait(msg)
                    return
                except queue.Full:
                    try:
                        self._queue.get_nowait()
                        self.dropped += 1
                    except queue.Empty:
                        pass

    def on_error(self, exc: Exception) -> None:
        # Called on the Notifier thread when recv() raised; handled means keep reading.
        with self._lock:
            self.error_count += 1
            self.errors.append(f'{type(exc).__name__}: {exc}')

    def drain(self, limit: int | None = None) -> list[can.Message]:
        """Up to ``limit`` queued frames (all if None), oldest first, without blocking."""
        frames = []
        while limit is None or len(frames) < limit:
            try:
                frames.append(self._queue.get_nowait())
            except queue.Empty:
                break
        return frames


@dataclasses.dataclass
class BusHealth:
    """What the error frames and send failures say about the bus."""
    state: str = 'ok'              # ok | error-warning | error-passive | bus-off
    error_frames: int = 0
    bus_off_count: int = 0
    recoveries: int = 0
    tx_queue_full: int = 0         # frames dropped because the transmit queue was full
    tx_errors: int = 0             # other send failures
    last_tx_error: str = ''

    def on_error_frame(self, msg: can.Message) -> str | None:
        """Update from a SocketCAN error frame; returns 'bus-off' / 'recovered' on a change."""
        self.error_frames += 1
        cls = msg.arbitration_id
        data = bytes(msg.data)
        if cls & CAN_ERR_BUSOFF:
            if self.state != 'bus-off':
                self.state = 'bus-off'
                self.bus_off_count += 1
                return 'bus-off'
            return None
        if cls & CAN_ERR_RESTARTED:
            return self._recover()
        if cls & CAN_ERR_CRTL and len(data) > 1:
            detail = data[1]
            if detail & CAN_ERR_CRTL_ACTIVE:
                return self._recover()
            if detail & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
                self.state = 'error-passive'
            elif detail & (CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING):
                self.state = 'error-warning'
        return None

    def on_data_frame(self) -> str | None:
        """A valid frame arrived: a bus-off controller has come back."""
        return self._recover() if self.state == 'bus-off' else None

    def _recover(self) -> str | None:
        was_bus_off = self.state == 'bus-off'
        self.state = 'ok'
        if was_bus_off:
            self.recoveries += 1
            return 'recovered'
        return None

    def on_send_error(self, exc: Exception) -> None:
        if is_tx_queue_full(exc):
            self.tx_queue_full += 1
        else:
            self.tx_errors += 1
        self.last_tx_error = f'{type(exc).__name__}: {exc}'


# What a send can raise besides CanError: python-can's socketcan backend on a socket
# closed under it (ValueError: fd -1; OSError), e.g. a heartbeat racing a shutdown.
SEND_ERRORS = (can.CanError, OSError, ValueError)


def send_without_blocking(bus: can.BusABC, msg: can.Message, health: BusHealth) -> bool:
    """Send ``msg`` or count why not; never blocks (timeout 0), never raises CanError.

    Also catches what python-can's socketcan backend raises for a socket closed
    under it (SEND_ERRORS)."""
    return counted_send(lambda: bus.send(msg, timeout=0.0), health)


def counted_send(send, health: BusHealth) -> bool:
    """``send()`` (a send that raises on failure); False with the failure counted in
    ``health`` if it raised one of SEND_ERRORS."""
    try:
        send()
        return True
    except SEND_ERRORS as exc:
        health.on_send_error(exc)
        return False


class _NonBlockingSender:
    """What python-can's thread-based cyclic task sends through: its own ``bus.send``
    call has no timeout (a full virtual receiver blocks it for good) and its first
    error ends the task; this one never blocks and counts errors instead."""

    def __init__(self, bus: can.BusABC, health: BusHealth):
        self._bus, self._health = bus, health

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        send_without_blocking(self._bus, msg, self._health)


def start_periodic(bus: can.BusABC, frame: can.Message, period_s: float,
                   health: BusHealth) -> can.broadcastmanager.CyclicSendTaskABC:
    """Send ``frame`` every ``period_s`` until the task is stopped or the bus closes.

    A backend with its own periodic sending keeps it (SocketCAN: the kernel's
    broadcast manager, which keeps time without Python and stops with the socket,
    i.e. when the process dies); others get python-can's thread task made robust.
    """
    if type(bus)._send_periodic_internal is not can.BusABC._send_periodic_internal:
        return bus.send_periodic(frame, period_s)
    return can.broadcastmanager.ThreadBasedCyclicSendTask(
        _NonBlockingSender(bus, health), threading.Lock(), frame, period_s)
