"""Test-wide ROS environment: this host only, and a domain of its own for every test run (and
for every pytest-xdist worker of it)."""

from __future__ import annotations

import os
import random
import sys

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
def rig_bags(tmp_path_factory) -> list:
    """Open-loop identification bags of the emulated rig (F, V1a, V2a at 0, 5.7 and 8.5 deg),
    recorded once per session (`rig_bags.record_rig_bags`)."""
    from rig_bags import record_rig_bags

    return record_rig_bags(tmp_path_factory.mktemp("rig_bags"))
