"""``flexhinge-bringup``: start the whole emulated rig graph from one params file.

Nodes: ``plant``, ``nominal_holder``, ``shaker_holder``, ``damper_a``, ``damper_b``.  Two ways:

``--mode composed`` (default)
    every node in this process under one executor (an EventsExecutor by default): much faster,
    since the loop's cost is in messages and wake-ups, not in the maths;
``--mode multiprocess``
    each node its own process, as on a real rig's distributed set-up (``ros2 run`` each); a
    node that crashes is reported in one line while the others go on, and ``--respawn``
    starts it again.

Both stop cleanly on Ctrl-C / SIGTERM.  Arguments after ``--ros-args`` go to every node.
``--foxglove`` also starts the Foxglove bridge (``flexhinge-foxglove``) in its own process.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

from flexhinge_runtime.node_runtime import EXECUTOR_ENV, EXECUTORS, spin_nodes

#: node name -> "module:function" of its entry point
NODES = {
    "plant": "flexhinge_plant.plant_node:main",
    "nominal_holder": "flexhinge_control.holder_node:main_nominal",
    "shaker_holder": "flexhinge_control.holder_node:main_shaker",
    "damper_a": "flexhinge_control.damper_node:main_a",
    "damper_b": "flexhinge_control.damper_node:main_b",
}


def default_params_file() -> Path:
    """The shipped default params file (``flexhinge_bringup/config/rig.yaml``)."""
    return Path(str(resources.files("flexhinge_bringup") / "config" / "rig.yaml"))


def make_nodes(context, names: Sequence[str]) -> list:
    """Build the named rig nodes in one context (composed mode)."""
    from flexhinge_control.damper_node import DamperNode
    from flexhinge_control.holder_node import HolderNode
    from flexhinge_plant.plant_node import PlantNode

    builders = {
        "plant": lambda: PlantNode(context),
        "nominal_holder": lambda: HolderNode("nominal_holder", context),
        "shaker_holder": lambda: HolderNode("shaker_holder", context),
        "damper_a": lambda: DamperNode("a", context),
        "damper_b": lambda: DamperNode("b", context),
    }
    # Controllers first: their subscriptions exist before the plant publishes sample 0.
    ordered = [n for n in NODES if n in names and n != "plant"] + [n for n in names if n == "plant"]
    return [builders[name]() for name in ordered]


def node_command(name: str, ros_args: Sequence[str]) -> list[str]:
    """Command line that runs one node in its own process."""
    module, function = NODES[name].split(":")
    code = f"import sys; from {module} import {function}; sys.exit({function}())"
    return [sys.executable, "-c", code, "--ros-args", *ros_args]


def _exit_reason(code: int) -> str:
    """``exited with 3`` / ``killed by SIGKILL``."""
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exited with {code}"


def _end_with_parent() -> None:
    """In a node process before it starts: SIGTERM when the bring-up dies (even by SIGKILL)."""
    try:
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass  # not Linux: the nodes outlive a killed bring-up


class NodeProcesses:
    """The node processes of a multi-process graph, watched: a crash is reported, not fatal.

    Parameters
    ----------
    names : sequence of str
        Nodes to run (keys of `NODES`).
    ros_args : sequence of str
        ``--ros-args`` arguments of every node.
    respawn : bool
        Start a node again when it ends while the graph runs (as ``respawn`` in a ROS launch
        file), after ``respawn_delay_s``.
    """

    def __init__(
        self,
        names: Sequence[str],
        ros_args: Sequence[str],
        respawn: bool = False,
        respawn_delay_s: float = 1.0,
    ) -> None:
        self.names = list(names)
        self.ros_args = list(ros_args)
        self.respawn = respawn
        self.respawn_delay_s = respawn_delay_s
        self.procs: dict[str, subprocess.Popen] = {}
        self.crashes = 0
        self._respawn_at: dict[str, float] = {}

    def start(self, name: str) -> None:
        """Start (or restart) one node in its own session (a Ctrl-C reaches only the bring-up)."""
        self.procs[name] = subprocess.Popen(
            node_command(name, self.ros_args), start_new_session=True, preexec_fn=_end_with_parent
        )

    def watch(self) -> bool:
        """Report nodes that ended, respawn them when due; False once no node is left."""
        now = time.monotonic()
        for name, proc in list(self.procs.items()):
            if proc.poll() is None:
                continue
            del self.procs[name]
            self.crashes += 1
            then = f"respawning in {self.respawn_delay_s:g} s" if self.respawn else "not respawned"
            print(
                f"flexhinge-bringup: {name} {_exit_reason(proc.returncode)}; "
                f"the other nodes go on; {then}",
                file=sys.stderr,
                flush=True,
            )
            if self.respawn:
                self._respawn_at[name] = now + self.respawn_delay_s
        for name, due in list(self._respawn_at.items()):
            if now >= due:
                del self._respawn_at[name]
                self.start(name)
                print(f"flexhinge-bringup: {name} respawned", file=sys.stderr, flush=True)
        return bool(self.procs or self._respawn_at)

    def stop(self, timeout_s: float = 10.0) -> None:
        """SIGTERM to every node, SIGKILL to those still running after ``timeout_s``."""
        self._respawn_at.clear()
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        for proc in self.procs.values():
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def run_multiprocess(names: Sequence[str], ros_args: Sequence[str], respawn: bool = False) -> int:
    """Start each node in its own process until SIGINT/SIGTERM (or until every node has ended).

    A node that ends meanwhile is reported in one line and, with ``respawn``, started again;
    the others go on.  Returns 0, or 1 if a node ended before the stop.
    """
    stopping = False

    def stop(signum, frame):
        nonlocal stopping
        stopping = True

    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    graph = NodeProcesses(names, ros_args, respawn=respawn)
    try:
        for name in names:
            graph.start(name)
        while not stopping and graph.watch():
            time.sleep(0.1)
        return 1 if graph.crashes else 0
    finally:
        graph.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    parser = argparse.ArgumentParser(prog="flexhinge-bringup", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--params-file",
        type=Path,
        default=None,
        help="ROS params file for all nodes (default: the shipped config/rig.yaml)",
    )
    parser.add_argument("--mode", choices=("composed", "multiprocess"), default="composed")
    parser.add_argument(
        "--executor",
        choices=EXECUTORS,
        default="events",
        help="executor of the composed process / of every node process",
    )
    parser.add_argument(
        "--busy",
        action="store_true",
        help="composed: let the EventsExecutor poll instead of sleeping when idle (faster "
        "lockstep, one core at 100 %%)",
    )
    parser.add_argument(
        "--nodes", default=",".join(NODES), help=f"comma-separated subset of {', '.join(NODES)}"
    )
    parser.add_argument(
        "--foxglove",
        action="store_true",
        help="also start the Foxglove bridge (flexhinge-foxglove, ws://127.0.0.1:8765) in its "
        "own process",
    )
    parser.add_argument(
        "--respawn",
        action="store_true",
        help="multiprocess: start a node again when it ends while the graph runs",
    )
    return parser


def start_foxglove(ros_args: Sequence[str]) -> subprocess.Popen:
    """The Foxglove bridge as a child process, with the graph's params file and arguments."""
    command = [sys.executable, "-m", "flexhinge_foxglove.bridge_node", "--ros-args", *ros_args]
    return subprocess.Popen(command, start_new_session=True)


def stop_child(proc: subprocess.Popen, timeout_s: float = 10.0) -> None:
    """Ctrl-C a child process and wait for it (killed if it does not stop in time)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``flexhinge-bringup``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, extra = argv[:i], argv[i + 1 :]
    args = build_parser().parse_args(argv)
    names = [n.strip() for n in args.nodes.split(",") if n.strip()]
    unknown = [n for n in names if n not in NODES]
    if unknown:
        print(
            f"flexhinge-bringup: unknown node(s) {unknown}; the graph has {list(NODES)}",
            file=sys.stderr,
        )
        return 2
    params_file = args.params_file or default_params_file()
    if not params_file.is_file():
        print(f"flexhinge-bringup: params file {params_file} not found", file=sys.stderr)
        return 2
    ros_args = ["--params-file", str(params_file), *extra]
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    bridge = start_foxglove(ros_args) if args.foxglove else None
    try:
        if args.mode == "multiprocess":
            os.environ[EXECUTOR_ENV] = args.executor
            return run_multiprocess(names, ros_args, respawn=args.respawn)
        return spin_nodes(
            lambda context: make_nodes(context, names),
            ["flexhinge-bringup", "--ros-args", *ros_args],
            executor=args.executor,
            busy=args.busy,
        )
    finally:
        if bridge is not None:
            stop_child(bridge)


if __name__ == "__main__":
    sys.exit(main())
