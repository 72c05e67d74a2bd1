"""Starting and stopping rig nodes: one process per node, or many nodes under one executor.

Every node of the rig is started through `spin_nodes`, so all of them handle ``--ros-args``
(``-p``, ``--params-file``, remapping), SIGINT and SIGTERM the same way and shut down cleanly.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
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
    spinner: Executor, context: Context, stop: threading.Event | None = None, once: bool = False
) -> None:
    """Spin until the context shuts down (or ``stop`` is set), sleeping while idle.

    rclpy's EventsExecutor ``spin()`` polls (one core at 100 % while idle, measured here), which
    starves the other processes of a multi-process graph; ``spin_once`` with a timeout blocks.
    """
    events = type(spinner).__name__ == "EventsExecutor"
    if stop is None and not events and not once:
        spinner.spin()
        return
    stopper = _ShutdownFuture()
    context.on_shutdown(stopper.fire)
    while context.ok() and not (stop is not None and stop.is_set()):
        if events:
            # runs the callbacks from C++ for up to 0.1 s, without the per-callback Python loop
            # of spin_once (~6 % more steps/s); a shutdown stops it after the callback in
            # progress, so no callback runs on a shut-down context
            spinner.spin_until_future_complete(stopper.next(), timeout_sec=0.1)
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


def spin_nodes(
    make_nodes: Callable[[Context], Sequence[Node]],
    args: Sequence[str] | None = None,
    executor: str | None = None,
    busy: bool = False,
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
        Let an EventsExecutor poll (``spin()``: one core at 100 %, ~25 % more steps/s in a
        composed lockstep graph) instead of sleeping when idle.

    Returns
    -------
    int
        Process exit code: 0 after a clean shutdown (Ctrl-C, SIGTERM, or ``rclpy.shutdown``),
        2 when the nodes could not be built from their parameters (the reason is printed).
    """
    # An emulator must never reach a real rig on the network: this host only, unless asked.
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = Context()
    # Ctrl-C: rclpy's handler (installed with the context) shuts the context down, which ends the
    # spin.  Python's own SIGINT handler would raise a KeyboardInterrupt on top, in whatever
    # Python code the main thread runs: often a node's callback, which the executor then logs as
    # a fatal exception.  It is left out while the nodes spin.
    previous_sigint = _leave_sigint_to_rclpy()
    argv = list(sys.argv if args is None else args)
    try:
        check_ros_args(argv)
        # rclpy installs its SIGINT/SIGTERM handlers only for the default context unless asked:
        # without them SIGTERM kills the process before it can clean up (e.g. finish a bag).
        rclpy.init(args=argv, context=context, signal_handler_options=SignalHandlerOptions.ALL)
    except (RosArgsError, RuntimeError) as err:  # rcl refuses its arguments: RCLError
        if previous_sigint is not None:
            signal.signal(signal.SIGINT, previous_sigint)
        print(f"{_program()}: {rcl_error_line(err)}", file=sys.stderr)
        return 2
    nodes: list[Node] = []
    exit_code = 0
    spinner: Executor | None = None
    try:
        nodes = list(make_nodes(context))
        kind = executor or os.environ.get(EXECUTOR_ENV, "events")
        spinner = make_executor(kind, context)
        for node in nodes:
            spinner.add_node(node)
        if busy and kind == "events":
            spinner.spin()
        else:
            spin_until_shutdown(spinner, context, once=kind == "spin_once")
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as err:
        # Bad start-up parameters (ParameterError, model file errors): one clear line, no trace.
        print(f"{_program()}: {err}", file=sys.stderr)
        exit_code = 2
    except Exception:
        if context.ok():
            raise
        # A callback in flight when Ctrl-C / SIGTERM shut the context down: not an error.
    finally:
        if spinner is not None:
            spinner.shutdown()
        for node in nodes:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        if previous_sigint is not None:
            signal.signal(signal.SIGINT, previous_sigint)
    return exit_code


def _leave_sigint_to_rclpy():
    """Replace Python's SIGINT handler by one that does nothing; the previous one (or None)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGINT, lambda signum, frame: None)


def _program() -> str:
    return os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else "flexhinge"
