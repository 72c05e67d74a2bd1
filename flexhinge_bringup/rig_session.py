"""The rig graph composed in this process: the experiment's and the tests' way to drive it.

`RigSession` builds the bring-up's nodes (`flexhinge_bringup.bringup.make_nodes`) from the shipped
params file in one context under one EventsExecutor, plus any extra nodes of the caller's.  It
either spins in the caller's thread (``executor.spin_once`` / ``spin_until_future_complete``, so
parameter changes land exactly between two samples) or in a background thread
(`spin_in_background`), in which case `call_in_loop` runs a request between two callbacks.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter

from flexhinge_bringup.bringup import NODES, default_params_file, make_nodes
from flexhinge_runtime.node_runtime import StopEvent, make_executor, spin_until_shutdown

__all__ = ["RigSession"]


def _is_retired_handle(err: Exception) -> bool:
    """An event that was queued for a node removed from the executor in the meantime.

    rclpy raises its ``InvalidHandle`` then; it is exported only from its private binding
    module, so it is recognised by name instead of imported.
    """
    return type(err).__name__ == "InvalidHandle"


class RigSession:
    """The rig graph in this process.

    Parameters
    ----------
    ros_args : sequence of str
        Arguments after ``--ros-args`` on top of the shipped params file (``-p node:name:=v``).
    nodes : sequence of str
        Which bring-up nodes to build (default all of `NODES`).
    extra : callable, optional
        Builds more nodes in the session's context (added before the rig's nodes, so their
        subscriptions exist when the plant publishes sample 0).
    program : str
        Program name for rclpy's argument parsing.
    """

    def __init__(
        self,
        ros_args: Sequence[str] = (),
        nodes: Sequence[str] = tuple(NODES),
        extra: Callable[[Context], Sequence[Node]] | None = None,
        program: str = "flexhinge-rig",
    ) -> None:
        self.context = Context()
        args = [program, "--ros-args", "--params-file", str(default_params_file()), *ros_args]
        rclpy.init(args=args, context=self.context)
        built = list(extra(self.context)) if extra is not None else []
        built += make_nodes(self.context, list(nodes))
        self.nodes: dict[str, Node] = {n.get_name(): n for n in built}
        self.executor = make_executor("events", self.context)
        for node in self.nodes.values():
            self.executor.add_node(node)
        # setting it also ends the spin period in progress: a lockstep graph never idles, and a
        # plain Event was seen only when the spin's 10 s join timeout had run out
        self._stop = StopEvent()
        self._thread: threading.Thread | None = None
        self._reset_client = None

    def __enter__(self) -> RigSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def plant(self):
        """The plant node (``None`` in a session without one)."""
        return self.nodes.get("plant")

    def node(self, name: str) -> Node:
        """A node of the graph by name."""
        return self.nodes[name]

    # -- spinning ----------------------------------------------------------------------------

    def spin_in_background(self) -> threading.Thread:
        """Spin the executor in a thread until `stop_background` or `close`."""
        self._stop.clear()
        self._thread = threading.Thread(target=self._spin, name="rig-session", daemon=True)
        self._thread.start()
        return self._thread

    def _spin(self) -> None:
        while self.context.ok() and not self._stop.is_set():
            try:
                spin_until_shutdown(self.executor, self.context, self._stop)
            except ExternalShutdownException:
                return  # the context was shut down (a trip, a signal): the spin is over
            except Exception as err:
                if not _is_retired_handle(err):
                    raise

    def stop_background(self) -> None:
        """Stop a background spin (between two callbacks) and wait for it.

        Raises
        ------
        RuntimeError
            If the spin thread has not ended 10 s later (the graph is then left as it is).
        """
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
            if self._thread.is_alive():
                raise RuntimeError("the rig graph's background spin did not stop within 10 s")
            self._thread = None

    def call_in_loop(self, fn: Callable[[], Any], timeout_s: float = 30.0) -> Any:
        """Run ``fn`` between two callbacks and return its result.

        In the executor thread while spinning in the background; at once otherwise.
        """
        if self._thread is None:
            return fn()
        done = threading.Event()
        box: dict[str, Any] = {}
        host = next(iter(self.nodes.values()))

        def once() -> None:
            # the executor thread may fire the timer before ``create_timer`` has returned here:
            # then there is no timer to cancel yet, and later firings must do nothing
            if "ran" in box:
                return
            box["ran"] = True
            if "timer" in box:
                box["timer"].cancel()
            try:
                box["value"] = fn()
            except Exception as err:  # handed back to the caller
                box["error"] = err
            done.set()

        box["timer"] = host.create_timer(0.0, once, clock=Clock(clock_type=ClockType.STEADY_TIME))
        if not done.wait(timeout_s):
            raise TimeoutError("the rig graph did not run a request in time")
        host.destroy_timer(box["timer"])
        if "error" in box:
            raise box["error"]
        return box.get("value")

    # -- the graph ---------------------------------------------------------------------------

    def set(self, node: str, **values: Any) -> None:
        """Set parameters of a node atomically between two samples; raise if rejected."""
        params = [Parameter(k, value=v) for k, v in values.items()]
        result = self.call_in_loop(lambda: self.nodes[node].set_parameters_atomically(params))
        if not result.successful:
            raise ValueError(f"{node}: {result.reason}")

    def add(self, node: Node) -> None:
        """Add a node to the graph (its executor)."""
        self.nodes[node.get_name()] = node
        self.call_in_loop(lambda: self.executor.add_node(node))

    def retire(self, node: Node) -> None:
        """Take a finished node out of the graph (its parameter services must not linger:
        the next identification snapshots every node it can see)."""
        self.call_in_loop(lambda: self.executor.remove_node(node))
        self.nodes.pop(node.get_name(), None)
        time.sleep(0.3)  # let the executor drain the events already queued for it
        self.call_in_loop(node.destroy_node)

    def reset_fault(self, timeout_s: float = 60.0) -> str:
        """Clear a plant fault through its ``reset_fault`` service (std_srvs/Trigger).

        Asks again every 0.2 s until the hinge is back inside the trip limits, or
        ``timeout_s``; needs the background spin.  Returns the plant's answer.
        """
        from std_srvs.srv import Trigger

        plant = self.plant
        if self._reset_client is None:
            name = f"{plant.get_fully_qualified_name()}/reset_fault"
            self._reset_client = self.call_in_loop(lambda: plant.create_client(Trigger, name))
        deadline = time.monotonic() + timeout_s
        while True:
            future = self.call_in_loop(lambda: self._reset_client.call_async(Trigger.Request()))
            answered = time.monotonic() + 10.0
            while not future.done() and time.monotonic() < answered:
                time.sleep(0.01)
            if not future.done():
                raise TimeoutError("the plant did not answer reset_fault")
            response = future.result()
            if response.success or time.monotonic() > deadline:
                return response.message
            time.sleep(0.2)

    def close(self) -> None:
        """Tear the graph down (the executor stops before the context goes)."""
        self.stop_background()
        for node in list(self.nodes.values()):
            close = getattr(node, "close", None)
            if close is not None:
                close()  # e.g. the real-time plant thread, before its publishers go
        self.executor.shutdown(timeout_sec=5.0)
        rclpy.try_shutdown(context=self.context)
        for node in self.nodes.values():
            node.destroy_node()
