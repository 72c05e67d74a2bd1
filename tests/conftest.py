"""Test-wide ROS environment: this host only, and a domain of its own for every test run (and
for every pytest-xdist worker of it); and no process outlives the test module that started it.

A child process left running (a plant, a damper, an identification) stays in the run's ROS
domain and would answer or publish into every later test's graph: after the last test of each
module, any descendant of the test process still alive after a grace period is named, killed,
and reported as an error of that test.
"""

from __future__ import annotations

import fcntl
import os
import random
import shutil
import signal
import sys
import time
from pathlib import Path

# Set before rclpy is imported anywhere, so every context and every child process inherits it.
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
if "FLEXHINGE_TEST_DOMAIN_ID" not in os.environ:
    # Parallel test runs on one machine must never see each other's nodes.
    os.environ["FLEXHINGE_TEST_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 100))
# pytest-xdist workers (gw0, gw1, ...) each take a domain of their own, next to the run's.
_worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
_domain = (int(os.environ["FLEXHINGE_TEST_DOMAIN_ID"]) + int(_worker[2:]) - 1) % 101 + 1
os.environ["FLEXHINGE_TEST_DOMAIN_ID"] = str(_domain)
os.environ["ROS_DOMAIN_ID"] = str(_domain)
# The venv is the ROS prefix of the pip wheels: ament_index lookups must search it.
_prefix = sys.prefix
_ament = os.environ.get("AMENT_PREFIX_PATH", "")
if _prefix not in _ament.split(os.pathsep):
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(p for p in (_prefix, _ament) if p)


import pytest  # noqa: E402


@pytest.fixture(scope="session")
def rig_bags(tmp_path_factory, worker_id) -> list:
    """Open-loop identification bags of the emulated rig (F, V1a, V2a at 0, 5.7 and 8.5 deg),
    recorded once per test run (`rig_bags.record_rig_bags`): on pytest-xdist workers the first
    one to ask records them under a lock in the run's shared temporary folder, the others wait
    and read the same bags."""
    from rig_bags import record_rig_bags

    shared = tmp_path_factory.getbasetemp()
    if worker_id != "master":
        shared = shared.parent  # every worker's base folder lies in the run's own folder
    folder, done = shared / "rig_bags", shared / "rig_bags.done"
    with open(shared / "rig_bags.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        if not done.exists():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir()
            done.write_text("\n".join(str(bag) for bag in record_rig_bags(folder)))
        return [Path(line) for line in done.read_text().splitlines()]


_LEAK_GRACE_S = 10.0
#: helpers Python's multiprocessing starts once and keeps for the interpreter's lifetime
_INTERPRETER_HELPERS = ("multiprocessing.resource_tracker", "multiprocessing.forkserver")


def _descendants(root: int) -> dict[int, str]:
    """Live (not zombie) descendants of process ``root``: pid -> command line."""
    children: dict[int, list[int]] = {}
    commands: dict[int, str] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode().strip()
        except OSError:
            continue  # gone meanwhile
        state, ppid = stat.rsplit(")", 1)[1].split()[:2]
        if state != "Z" and not any(h in command for h in _INTERPRETER_HELPERS):
            children.setdefault(int(ppid), []).append(int(entry.name))
            commands[int(entry.name)] = command
    found: dict[int, str] = {}
    todo = list(children.get(root, []))
    while todo:
        pid = todo.pop()
        found[pid] = commands[pid]
        todo += children.get(pid, [])
    return found


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_teardown(item, nextitem):
    yield  # the module's fixtures are finalised once its last test is torn down
    if nextitem is not None and nextitem.module is item.module:
        return
    deadline = time.monotonic() + _LEAK_GRACE_S
    while (left := _descendants(os.getpid())) and time.monotonic() < deadline:
        time.sleep(0.1)
    if not left:
        return
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    names = "; ".join(f"{pid}: {command[:160]}" for pid, command in sorted(left.items()))
    raise RuntimeError(f"{item.module.__name__} left processes running (killed): {names}")
