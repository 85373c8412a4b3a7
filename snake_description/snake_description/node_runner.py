"""The one ``main()`` of every node executable: start, spin, stop, with one exit rule.

Why it lives here: every package with a node (snake_gait, snake_sim, snake_hw_bridge,
snake_energy) depends on snake_description and snake_description on none of them, so
this is the one place all can import without a cycle. It imports only the standard
library at module level; rclpy is imported inside :func:`run_node`, so snake_description
(the robot's data, imported by ROS-free cores, studies and tests) does not pull rclpy in.

The exit rule, for every node:

* **0** on SIGINT or SIGTERM, once or several times, at any moment: while the executable
  still imports (after its package's ``__init__`` ran :func:`catch_stop_signals_early`),
  while rclpy starts or the node is built, while it spins, while it is destroyed, and
  after that until the process has gone; also when the context is shut down from outside.
  No traceback, no error line.
* **2** for a bad parameter at start: a rejected declare or override (wrong type, out of
  the descriptor's range, read-only), a value the core's validation refuses (``ValueError``
  or ``TypeError``; ``DescriptionError`` is a ``ValueError``) or ``--ros-args`` that rcl
  cannot parse. One line ``<executable>: <reason>`` on stderr.
* **1** for what the node names in ``start_failures`` (the CAN bus that cannot be
  opened): the environment, not the parameter, is wrong. One line too.
* anything else is a bug and keeps its traceback.

How (the failures measured in issue 15 came from rclpy's own signal handlers, which shut
the context down inside the signal handler: a timer still publishing then raised
``RCLError: publisher's context is invalid``, the wait set could not be built, a
``KeyboardInterrupt`` landed inside ``destroy_node`` or inside rclpy's C++ code, which
segfaulted on two SIGINTs 0.2 s apart):

1. rclpy is initialised with ``SignalHandlerOptions.NO``; SIGINT and SIGTERM get Python
   handlers that only record the request (Python runs them between two bytecodes of the
   main thread, never inside a C call). Further signals change nothing.
2. The executor spins in slices of :data:`POLL_S`; the loop ends between two callbacks
   once a stop was requested. Timers are cancelled, then each node's ``destroy_node``
   runs (its own safe stop first: the bridge's core sends the modules a safe stop), then
   rclpy shuts down. The context is valid until every node is destroyed, so no callback
   can publish into a shut-down context.
3. Last, SIGINT and SIGTERM are ignored for the rest of the process: Python's
   finalisation puts the default action back for signals it handled (a late second
   SIGINT killed the process, exit 130) while DDS threads are still being joined.

A signal in the first milliseconds of the interpreter, before the package's
``__init__`` ran, still gets Python's default behaviour; nothing in Python can be earlier.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Callable, Sequence

POLL_S = 0.1            # s, the longest a stop request waits for the spin loop
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
EXIT_STOPPED = 0
EXIT_START_FAILURE = 1
EXIT_BAD_PARAMETER = 2


class _StopRequest:
    """The process's stop request: the first SIGINT/SIGTERM sets it; later ones are ignored."""

    signal_name: str | None = None

    @classmethod
    def handle(cls, signum, _frame) -> None:
        if cls.signal_name is None:
            cls.signal_name = signal.Signals(signum).name


def stop_requested() -> str | None:
    """The name of the first stop signal received ('SIGINT', 'SIGTERM'), or None."""
    return _StopRequest.signal_name


def catch_stop_signals() -> None:
    """SIGINT and SIGTERM only record a stop request from now on (main thread only)."""
    for signum in STOP_SIGNALS:
        signal.signal(signum, _StopRequest.handle)


def catch_stop_signals_early(*executables: str) -> None:
    """Catch stop signals now if this process is one of ``executables`` (by ``argv[0]``).

    Called from a package's ``__init__``, the first code of the package an entry-point
    script runs, so that a Ctrl-C while the node module is still importing (rclpy, numpy:
    most of a node's start-up time) is a normal stop, not a ``KeyboardInterrupt``
    traceback. Anything else importing the package (tests, benchmarks, the starter) keeps
    its own signal handling.
    """
    name = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ''
    if name in executables and threading.current_thread() is threading.main_thread():
        catch_stop_signals()


def _one_line(error: BaseException) -> str:
    return ' '.join(str(error).split()) or type(error).__name__


def _report(program: str, error: BaseException) -> None:
    print(f'{program}: {_one_line(error)}', file=sys.stderr, flush=True)


def run_node(*factories: Callable[[], object], program: str, args: Sequence[str] | None = None,
             start_failures: tuple[type[BaseException], ...] = (),
             until: Callable[[], bool] | None = None, drain_s: float = 0.0,
             drained: Callable[[], bool] | None = None) -> int:
    """Build the nodes, spin them on one executor until stopped, destroy them: the exit code.

    ``factories`` are called in order, each returning a node (the loopback runs two in
    one process); ``program`` is the executable's name for the one-line reasons;
    ``args`` go to ``rclpy.init`` (None: ``sys.argv``). ``until`` ends the spin when it
    returns true (the recorder's ``--duration``); ``drain_s`` keeps taking messages that
    long after the stop, with the timers cancelled (the recorder's in-transit messages),
    or less: until ``drained`` returns true (the recorder: no message for a while).
    A process's main: it leaves SIGINT and SIGTERM ignored.
    """
    catch_stop_signals()
    try:
        return _run(factories, program, args, start_failures, until, drain_s, drained)
    finally:
        for signum in STOP_SIGNALS:
            signal.signal(signum, signal.SIG_IGN)


def _run(factories, program, args, start_failures, until, drain_s, drained) -> int:
    if stop_requested():          # stopped while importing: nothing was started
        return EXIT_STOPPED
    import time

    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.impl.implementation_singleton import rclpy_implementation
    from rclpy.signals import SignalHandlerOptions

    bad_parameter = (ParameterException, ValueError, TypeError)
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except rclpy_implementation.RCLError as error:     # --ros-args rcl cannot parse
        _report(program, error)
        return EXIT_BAD_PARAMETER
    nodes = []
    executor = None
    try:
        try:
            for factory in factories:
                if stop_requested():
                    return EXIT_STOPPED
                nodes.append(factory())
        except start_failures as error:
            _report(program, error)
            return EXIT_START_FAILURE
        except bad_parameter as error:
            _report(program, error)
            return EXIT_BAD_PARAMETER
        executor = SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        while not stop_requested() and not (until is not None and until()):
            executor.spin_once(timeout_sec=POLL_S)
        _cancel_timers(nodes)
        drain_end = time.monotonic() + drain_s
        while time.monotonic() < drain_end and not (drained is not None and drained()):
            executor.spin_once(timeout_sec=min(POLL_S, max(0.0, drain_end - time.monotonic())))
    except ExternalShutdownException:
        pass
    finally:
        _cancel_timers(nodes)
        if executor is not None:
            executor.shutdown()
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
    return EXIT_STOPPED


def _cancel_timers(nodes) -> None:
    for node in nodes:
        for timer in list(node.timers):
            timer.cancel()
