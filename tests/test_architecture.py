"""The package dependencies run one way: interface and runtime <- plant <- control <- ident,
tuning <- the applications (bringup, foxglove, fit, robustness; ``docs/architecture.md``). Every
import of every module is checked, including the ones inside functions. ``flexhinge_fit`` sits on
top of the experiment's bring-up (it identifies the rig to validate a fit)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: a package may import a package of a strictly lower layer, never one of its own layer or above
LAYERS = {
    "msg_schemas": 0,
    "flexhinge_msgs": 0,
    "flexhinge_runtime": 1,
    "flexhinge_plant": 2,
    "flexhinge_control": 3,
    "flexhinge_ident": 4,
    "flexhinge_tuning": 4,
    "flexhinge_bringup": 6,
    "flexhinge_robustness": 5,
    "flexhinge_foxglove": 5,
    "flexhinge_fit": 7,
}


def _project_imports(path: Path) -> list[tuple[int, str]]:
    imported = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        imported += [(node.lineno, name.split(".")[0]) for name in names]
    return [(line, top) for line, top in imported if top in LAYERS]


def _modules(package: str) -> list[Path]:
    return sorted(p for p in (ROOT / package).rglob("*.py") if "flexhinge_msgs" not in p.parts)


@pytest.mark.parametrize("package", [p for p in LAYERS if (ROOT / p).is_dir()])
def test_imports_point_only_to_lower_layers(package):
    wrong = [
        f"{path.relative_to(ROOT)}:{line} imports {top}"
        for path in _modules(package)
        for line, top in _project_imports(path)
        if top != package and LAYERS[top] >= LAYERS[package]
    ]
    assert not wrong, "\n".join(wrong)


def test_every_project_package_has_a_layer():
    with open(ROOT / "pyproject.toml", "rb") as f:
        import tomllib

        packaged = tomllib.load(f)["tool"]["hatch"]["build"]["targets"]["wheel"]["packages"]
    assert set(packaged) <= set(LAYERS)


def test_the_check_sees_a_wrong_import(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("def f():\n    from flexhinge_bringup.bringup import main\n")
    assert _project_imports(module) == [(2, "flexhinge_bringup")]


#: what a node process leaves out of its start-up (``benchmarks/node_start.py``: it halves the
#: plant's and the recorder's), with the few modules that still need it at run time
NOT_AT_START = {
    "flexhinge_plant.plant_node": ("control", "scipy.signal", "matplotlib"),
    "flexhinge_ident.recorder_node": ("control", "scipy.signal", "matplotlib"),
    "flexhinge_control.damper_node": ("control", "matplotlib"),
}


@pytest.mark.parametrize("module", list(NOT_AT_START))
def test_a_node_process_starts_without_the_offline_libraries(module):
    import subprocess
    import sys

    code = (
        f"import sys, {module}; "
        f"print(' '.join(m for m in {NOT_AT_START[module]!r} if m in sys.modules))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    )
    assert done.stdout.split() == [], f"{module} imports {done.stdout.strip()} at start"
