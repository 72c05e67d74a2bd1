"""The ament layout `ros2 run` needs is installed for every node package."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

import pytest
from ament_index_python.packages import (
    get_package_prefix,
    get_package_share_directory,
    get_packages_with_prefixes,
)

ROOT = Path(__file__).resolve().parent.parent
NODE_PACKAGES = (
    "flexhinge_runtime",
    "flexhinge_plant",
    "flexhinge_control",
    "flexhinge_ident",
    "flexhinge_tuning",
    "flexhinge_bringup",
    "flexhinge_robustness",
    "flexhinge_foxglove",
    "flexhinge_fit",
)


def _console_scripts() -> dict[str, str]:
    with open(ROOT / "pyproject.toml", "rb") as f:
        return tomllib.load(f)["project"]["scripts"]


@pytest.mark.parametrize("package", NODE_PACKAGES + ("flexhinge_msgs",))
def test_package_is_in_the_resource_index_with_its_package_xml(package):
    assert package in get_packages_with_prefixes()
    share = Path(get_package_share_directory(package))
    manifest = (share / "package.xml").read_text()
    assert f"<name>{package}</name>" in manifest


def test_every_ros2_run_executable_is_installed_and_runnable():
    """Each file in ament/lib/<pkg>/ lands in <prefix>/lib/<pkg>/ as an executable."""
    shipped = sorted((ROOT / "ament" / "lib").glob("*/*"))
    assert shipped, "no ros2 run executables are shipped"
    for source in shipped:
        package = source.parent.name
        assert package in NODE_PACKAGES
        installed = Path(get_package_prefix(package)) / "lib" / package / source.name
        assert installed.is_file(), installed
        assert os.access(installed, os.X_OK), f"{installed} is not executable"
        assert installed.read_text() == source.read_text()


def test_ros2_run_executables_and_console_scripts_call_the_same_entry_points():
    """`ros2 run pkg exe` and a console script here start the same function."""
    targets = set(_console_scripts().values())
    shipped = sorted((ROOT / "ament" / "lib").glob("*/*"))
    for source in shipped:
        line = next(x for x in source.read_text().splitlines() if x.startswith("from "))
        _, module, _, function = line.split()
        assert f"{module}:{function}" in targets, f"{source} calls {module}.{function}"
    # ... and every node-package console script can be started with ros2 run.
    called = set()
    for source in shipped:
        line = next(x for x in source.read_text().splitlines() if x.startswith("from "))
        called.add("{1}:{3}".format(*line.split()))
    assert targets <= called, f"console scripts without a ros2 run executable: {targets - called}"
