"""Bad input from the command line gets one line naming the file or argument and the problem.

Each case runs the real command in a subprocess and checks the exit status, that the output is
one line with the expected words, and that no traceback or exception text leaked.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent


def _files(folder: Path) -> dict[str, Path]:
    bad_yaml = folder / "bad.yaml"
    bad_yaml.write_text("plant:\n  ros__parameters:\n    model: [unclosed\n")
    empty = folder / "empty.npz"
    empty.write_bytes(b"")
    text = folder / "text.mat"
    text.write_text("this is a text file, not MATLAB data\n")
    noise = folder / "noise.npz"
    noise.write_bytes(bytes(range(256)) * 8)
    return {"bad_yaml": bad_yaml, "empty": empty, "text": text, "noise": noise}


PLANT = "flexhinge-plant"
CASES = {
    "missing params file": (
        [PLANT, "--ros-args", "--params-file", "{tmp}/missing.yaml"],
        ["--params-file", "missing.yaml", "no such file"],
    ),
    "params file with a YAML syntax error": (
        [PLANT, "--ros-args", "--params-file", "{bad_yaml}"],
        ["bad.yaml", "not valid YAML", "line 4"],
    ),
    "empty -p value": (
        [PLANT, "--ros-args", "-p", "required_commands:="],
        ["-p required_commands:=", "value is empty"],
    ),
    "integer out of range": (
        [PLANT, "--ros-args", "-p", "seed:=99999999999999999999999"],
        ["seed", "[0, 9223372036854775807]"],
    ),
    "empty .npz": ([PLANT, "--ros-args", "-p", "model:={empty}"], ["empty.npz", "is empty"]),
    "text file named .mat": (
        [PLANT, "--ros-args", "-p", "model:={text}"],
        ["text.mat", "is not a MATLAB .mat file"],
    ),
    "random bytes .npz": (
        [PLANT, "--ros-args", "-p", "model:={noise}"],
        ["noise.npz", "is not an .npz archive"],
    ),
    "missing model file": (
        [PLANT, "--ros-args", "-p", "model:=/nonexistent.mat"],
        ["/nonexistent.mat", "no such file"],
    ),
    "negative region tolerance": (
        ["flexhinge-tune", "--region-tol", "-1"],
        ["--region-tol", "[0, inf)", "-1"],
    ),
    "zero periods": (
        ["flexhinge-experiment", "--periods", "0", "--out", "{tmp}/out"],
        ["--periods", "[1, 10000]", "got 0"],
    ),
    "negative period": (
        ["flexhinge-experiment", "--period", "-2", "--out", "{tmp}/out"],
        ["--period", "[0.001, 3600]", "got -2"],
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_one_line(case: str, tmp_path: Path) -> None:
    command, words = CASES[case]
    names = {k: str(v) for k, v in _files(tmp_path).items()} | {"tmp": str(tmp_path)}
    argv = [str(BIN / command[0])] + [a.format(**names) for a in command[1:]]
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    done = subprocess.run(argv, capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    output = (done.stdout + done.stderr).strip()
    assert done.returncode == 2, output
    assert len(output.splitlines()) == 1, output
    for word in words:
        assert word in output, output
    for leak in ("Traceback", "Exception", "Error:", "FATAL"):
        assert leak not in output, output
    assert not (tmp_path / "out").exists()  # a refused experiment leaves no output folder


def test_split_ros_args_keeps_the_commands_own_name_value_arguments():
    """``FROM:=TO`` outside ``--ros-args`` belongs to the command (``--remap``, ``param set``)."""
    from flexhinge_runtime.ros_args import split_ros_args

    argv = ["replay", "run1", "--remap", "/a:=/b", "--ros-args", "-p", "x:=1", "--", "--fast"]
    assert split_ros_args(argv) == (
        ["replay", "run1", "--remap", "/a:=/b", "--fast"],
        ["-p", "x:=1"],
    )


def test_an_empty_ros_args_section_is_no_error():
    """``node --ros-args`` with nothing after it, as ``node_command(name, [])`` starts a node."""
    from flexhinge_runtime.ros_args import check_ros_args

    check_ros_args(["damper_a", "--ros-args"])
    check_ros_args(["damper_a", "--ros-args", "--", "--ros-args", "-p", "x:=1"])
