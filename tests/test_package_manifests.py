"""Every package.xml, in the source tree and as installed (what ``ros2 pkg xml`` reads), is a valid
format-3 manifest whose dependencies are real: ROS packages in the ament index, rosdep keys of
Python libraries that import here, and every ROS package the Python code imports is declared."""

from __future__ import annotations

import ast
import importlib.util
import re
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_share_directory, get_packages_with_prefixes
from catkin_pkg.package import parse_package

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = sorted(p.name for p in (ROOT / "ament" / "share").iterdir())
#: rosdep keys of Python libraries and the module each provides
PYTHON_KEYS = {
    "python3-numpy": "numpy",
    "python3-scipy": "scipy",
    "python3-yaml": "yaml",
    "python3-matplotlib": "matplotlib",
    "python3-distributed": "distributed",
}
NAME = re.compile(r"^[a-z][a-z0-9_]*$|^python3-[a-z0-9-]+$")


def _manifests(package: str) -> list[Path]:
    installed = Path(get_package_share_directory(package)) / "package.xml"
    return [ROOT / "ament" / "share" / package / "package.xml", installed]


def _dependencies(manifest) -> set[str]:
    groups = (
        manifest.build_depends,
        manifest.buildtool_depends,
        manifest.build_export_depends,
        manifest.exec_depends,
        manifest.test_depends,
    )
    return {dep.name for group in groups for dep in group}


def _imported_ros_packages(package: str) -> set[str]:
    ros_packages = set(get_packages_with_prefixes())
    found = set()
    for path in (ROOT / package).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            found |= {n.split(".")[0] for n in names} & ros_packages
    return found - {package}


def test_every_ament_package_has_a_manifest() -> None:
    assert set(PACKAGES) == {p.name for p in (ROOT / "ament" / "resource_index").iterdir()}
    assert {"flexhinge_plant", "flexhinge_runtime", "flexhinge_bringup"} <= set(PACKAGES)


@pytest.mark.parametrize("package", PACKAGES)
def test_manifest_is_valid_format_3_with_real_dependencies(package: str) -> None:
    ros_packages = set(get_packages_with_prefixes())
    source, installed = _manifests(package)
    assert installed.read_text() == source.read_text(), f"{installed} is not the shipped manifest"
    for path in (source, installed):
        manifest = parse_package(str(path))  # raises InvalidPackage for a malformed manifest
        manifest.validate()
        assert manifest.package_format == 3
        assert manifest.name == package
        assert manifest.get_build_type() == "ament_python"
        for name in _dependencies(manifest):
            assert NAME.match(name), f"{path}: {name!r} is not a dependency name"
            if name in PYTHON_KEYS:
                assert importlib.util.find_spec(PYTHON_KEYS[name]), f"{path}: {name}"
            else:
                assert name in ros_packages, f"{path}: {name} is not a ROS package here"


@pytest.mark.parametrize("package", PACKAGES)
def test_every_imported_ros_package_is_declared(package: str) -> None:
    manifest = parse_package(str(_manifests(package)[0]))
    missing = _imported_ros_packages(package) - _dependencies(manifest)
    assert not missing, f"{package}/package.xml does not declare {sorted(missing)}"
