"""Starting and stopping rig nodes: one process per node, or many nodes under one executor.

Every node of the rig is started through `spin_nodes`, so all of them handle ``--ros-args``
(``-p``, ``--params-file``, remapping), SIGINT and SIGTERM the same way and shut down cleanly.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence

import rclpy
from rclpy.context import Context
from rclpy.executors import (
    Executor,
    ExternalShutdownException,
    MultiThreadedExecutor,
    SingleThreadedExecutor,
)
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from flexhinge_runtime.ros_args import RosArgsError, check_ros_args, rcl_error_line

EXECUTORS = ("events", "single", "multi", "spin_once")
#: environment variable naming the executor of a node process started without one
EXECUTOR_ENV = "FLEXHINGE_EXECUTOR"


def make_executor(kind: str, context: Context) -> Executor:
    """Create an executor by name.

    Parameters
    ----------
    kind : {"events", "single", "multi", "spin_once"}
        ``events`` is rclpy's EventsExecutor (several times faster here than the others for the
        lockstep loop); ``single`` / ``multi`` are the classic executors; ``spin_once`` is a
        SingleThreadedExecutor driven by a plain ``spin_once`` loop (the straightforward way,
        kept as the benchmarks' baseline).
    context : rclpy.context.Context
        The context the executor serves.
    """
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    if kind in ("single", "spin_once"):
        return SingleThreadedExecutor(context=context)
    if kind == "multi":
        return MultiThreadedExecutor(context=context)
    raise ValueError(f"executor must be one of {', '.join(EXECUTORS)}; got {kind!r}")


def spin_until_shutdown(
    spinner: Executor,
    context: Context,
    stop: threading.Event | None = None,
    once: bool = False,
    busy: bool = False,
) -> None:
    """Spin until the context shuts down (or ``stop`` is set), sleeping while idle.

    rclpy's EventsExecutor ``spin()`` polls (one core at 100 % while idle, measured here), which
    starves the other processes of a multi-process graph; ``spin_once`` with a timeout blocks.
    ``busy`` lets an EventsExecutor spin in periods of 1 s instead of 0.1 s.
    """
    events = type(spinner).__name__ == "EventsExecutor"
    if stop is None and not events and not once:
        spinner.spin()
        return
    stopper = _ShutdownFuture()
    context.on_shutdown(stopper.fire)
    if isinstance(stop, StopEvent):
        stop.add_callback(stopper.fire)  # a busy loop never idles: end its spin period now
    period_s = 1.0 if busy else 0.1
    while context.ok() and not (stop is not None and stop.is_set()):
        if events:
            # runs the callbacks from C++ for up to one period, without the per-callback Python
            # loop of spin_once (~6 % more steps/s); a shutdown stops it after the callback in
            # progress, so no callback runs on a shut-down context
            spinner.spin_until_future_complete(stopper.next(), timeout_sec=period_s)
        else:
            spinner.spin_once(timeout_sec=0.1)


class _ShutdownFuture:
    """A fresh future per spin period (nothing piles up on it), completed by a shutdown."""

    def __init__(self) -> None:
        self.future = Future()

    def next(self) -> Future:
        self.future = Future()  # the previous one is dropped (completing it would stop a spin)
        return self.future

    def fire(self) -> None:
        if not self.future.done():
            self.future.set_result(None)


def raw_publisher(publisher: Publisher) -> Callable[[bytes], None]:
    """The publish function of ``publisher`` for serialised bytes, for the loop's hot path.

    rclpy's `Publisher.publish` checks the argument's type and takes the handle's guard on every
    call (about half the cost of publishing bytes to an unsubscribed topic).  This returns the
    underlying ``publish_raw`` when rclpy has one, else ``publisher.publish``.  Only for
    publishers that live as long as their callers (the loop nodes' own).
    """
    return _unguarded(publisher, "publish_raw", publisher.publish)


def subscription_counter(publisher: Publisher) -> Callable[[], int]:
    """``publisher.get_subscription_count`` without rclpy's per-call guard (see `raw_publisher`)."""
    return _unguarded(publisher, "get_subscription_count", publisher.get_subscription_count)


def _unguarded(publisher: Publisher, method: str, fallback: Callable) -> Callable:
    """``method`` of the rclpy publisher's implementation object, or ``fallback``."""
    found = getattr(getattr(publisher, "_Publisher__publisher", None), method, None)
    return found if callable(found) else fallback


class StopEvent(threading.Event):
    """A `threading.Event` that also runs callbacks when it is set (e.g. to end a spin)."""

    def __init__(self) -> None:
        super().__init__()
        self._callbacks: list[Callable[[], None]] = []

    def add_callback(self, callback: Callable[[], None]) -> None:
        """Run ``callback()`` whenever the event is set."""
        self._callbacks.append(callback)

    def set(self) -> None:
        """Set the event, then run the callbacks."""
        super().set()
        for callback in self._callbacks:
            callback()


class StopSignals:
    """SIGINT / SIGTERM as a request to stop, taken between two callbacks.

    rclpy's own handlers shut the context down inside the signal handler, that is while a
    callback or the plant's real-time thread may be publishing: that publish then fails
    ("[FATAL] ... publisher's context is invalid", "Failed to publish log message to rosout";
    measured in about half of the stops of a running lockstep graph).  Here a signal only sets
    `event` and ends the spin period in progress; the spin loop returns between two callbacks,
    the nodes wind down and close on a live context, and the context is shut down last.  A
    second signal cuts the wind-down short.  While the nodes are still being built (no
    callback runs yet) a signal raises `KeyboardInterrupt`, so a long start-up stops at once.
    """

    def __init__(self) -> None:
        self.event = StopEvent()
        self.count = 0
        #: raise KeyboardInterrupt at a signal (while the nodes are built, before spinning)
        self.interrupting = True
        #: the process ends after this long past the first signal, however far the stop got
        self.exit_after_s = 30.0
        self._previous: dict[int, object] = {}

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def _handle(self, signum: int, frame: object) -> None:
        self.count += 1
        if self.count == 1:
            _exit_if_stuck(self.exit_after_s)
        self.event.set()
        if self.interrupting:
            raise KeyboardInterrupt  # e.g. a controller design at start-up: no callback runs yet


def _exit_if_stuck(after_s: float) -> None:
    """End the process ``after_s`` from now unless it has ended by itself.

    Seen once in many stops: Fast DDS's participant teardown (``rmw_destroy_node`` ->
    ``DomainParticipant::set_listener``) spinning for minutes at 100 % of a core.  A process
    asked to stop must stop: after ``after_s`` it says where and exits with status 1.
    """

    def watch() -> None:
        time.sleep(after_s)
        print(
            f"{_program()}: not stopped {after_s:g} s after the signal (stuck in the middleware's "
            "teardown); exiting",
            file=sys.stderr,
            flush=True,
        )
        os._exit(1)

    threading.Thread(target=watch, name="stop-watchdog", daemon=True).start()


def wind_down(
    spinner: Executor, context: Context, nodes: Sequence[Node], stop: StopSignals, grace_s: float
) -> None:
    """Give nodes that ask for it the time to leave the graph as they found it.

    A node with a ``stop_requested()`` method gets it called once the stop is asked for; it
    returns a `rclpy.task.Future` to spin until (e.g. the identification restoring the
    dampers, the setpoint and the plant's ``required_commands``), or ``None``.  The spin ends
    when every such future is done, after ``grace_s``, or at a second signal.
    """
    pending = []
    for node in nodes:
        requested = getattr(node, "stop_requested", None)
        future = requested() if requested is not None else None
        if future is not None:
            pending.append(future)
    signals = stop.count
    deadline = time.monotonic() + grace_s
    while (
        pending
        and context.ok()
        and stop.count <= signals
        and time.monotonic() < deadline
        and not all(f.done() for f in pending)
    ):
        spinner.spin_once(timeout_sec=0.05)


def spin_nodes(
    make_nodes: Callable[[Context], Sequence[Node]],
    args: Sequence[str] | None = None,
    executor: str | None = None,
    busy: bool = False,
    grace_s: float = 5.0,
) -> int:
    """Initialise rclpy, build nodes, spin them under one executor until shutdown.

    Parameters
    ----------
    make_nodes : callable
        Builds the nodes in the given context (called after ``rclpy.init``).
    args : sequence of str, optional
        Command line including ``--ros-args ...``; defaults to ``sys.argv``.
    executor : str, optional
        Executor kind, see `make_executor`; default: ``$FLEXHINGE_EXECUTOR`` or ``events``.
    busy : bool
        Let an EventsExecutor run its callbacks without sleeping between spin periods (see
        `spin_until_shutdown`).
    grace_s : float
        Longest wind-down after SIGINT / SIGTERM (see `wind_down`).

    Returns
    -------
    int
        Process exit code: 0 after a clean shutdown (Ctrl-C, SIGTERM, or ``rclpy.shutdown``),
        2 when the nodes could not be built from their parameters (the reason is printed).
    """
    # An emulator must never reach a real rig on the network: this host only, unless asked.
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = Context()
    argv = list(sys.argv if args is None else args)
    try:
        check_ros_args(argv)
        # The signals are this process's own (`StopSignals`), not rclpy's.
        rclpy.init(args=argv, context=context, signal_handler_options=SignalHandlerOptions.NO)
    except (RosArgsError, RuntimeError) as err:  # rcl refuses its arguments: RCLError
        print(f"{_program()}: {rcl_error_line(err)}", file=sys.stderr)
        return 2
    nodes: list[Node] = []
    exit_code = 0
    spinner: Executor | None = None
    with StopSignals() as stop:
        try:
            nodes = list(make_nodes(context))
            kind = executor or os.environ.get(EXECUTOR_ENV, "events")
            spinner = make_executor(kind, context)
            for node in nodes:
                spinner.add_node(node)
            stop.interrupting = False
            if not stop.event.is_set():
                spin_until_shutdown(
                    spinner, context, stop.event, once=kind == "spin_once", busy=busy
                )
            if stop.event.is_set() and context.ok():
                wind_down(spinner, context, nodes, stop, grace_s)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except ValueError as err:
            # Bad start-up parameters (ParameterError, model file errors): one clear line.
            print(f"{_program()}: {err}", file=sys.stderr)
            exit_code = 2
        except Exception:
            if context.ok():
                raise
            # A callback in flight when the context was shut down from outside: not an error.
        finally:
            if spinner is not None:
                spinner.shutdown()
            for node in nodes:
                close = getattr(node, "close", None)
                if close is not None:
                    close()
                node.destroy_node()
            rclpy.try_shutdown(context=context)
    return exit_code


def _program() -> str:
    return os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else "flexhinge"
