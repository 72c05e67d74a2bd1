"""``source tools/env.sh`` sets the environment up and leaves the caller's shell as it was."""

from __future__ import annotations

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _bash(script: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["bash", "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=600
    )


def test_sourcing_keeps_the_callers_shell_options() -> None:
    """A failing command after sourcing does not end the shell; -e, -u, pipefail stay off."""
    run = _bash("set +e; source tools/env.sh; false; echo still here; set -o")
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert lines[0] == "still here"
    options = dict(line.split() for line in lines[1:] if len(line.split()) == 2)
    assert options["errexit"] == "off"
    assert options["nounset"] == "off"
    assert options["pipefail"] == "off"


def test_sourcing_sets_the_project_environment() -> None:
    """The project's commands are on PATH and discovery stays on this host."""
    run = _bash(
        "source tools/env.sh && command -v flexhinge-param && echo $ROS_AUTOMATIC_DISCOVERY_RANGE"
    )
    assert run.returncode == 0, run.stderr
    command, discovery = run.stdout.split()
    assert Path(command).parent == ROOT / ".venv" / "bin"
    assert discovery == "LOCALHOST"


def test_a_strict_caller_keeps_its_options_too() -> None:
    """Sourcing from a `set -euo pipefail` script leaves those options on."""
    run = _bash("set -euo pipefail; source tools/env.sh; set -o | grep -E '^(errexit|pipefail)'")
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["errexit", "on", "pipefail", "on"]
