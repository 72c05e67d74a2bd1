"""Command lines with --ros-args: split for the command and its node, checked before rcl."""

from __future__ import annotations

import pytest

from flexhinge_runtime.ros_args import RosArgsError, check_ros_args, split_ros_args


def test_split_keeps_the_commands_own_name_to_value_arguments() -> None:
    """``--remap /a:=/b`` stays the command's (rcl would strip it as a deprecated remap)."""
    argv = ["run1", "--remap", "/a:=/b", "--ros-args", "-p", "x:=1", "--", "--fast"]
    assert split_ros_args([*argv, "--ros-args", "-r", "a:=b"]) == (
        ["run1", "--remap", "/a:=/b", "--fast"],
        ["-p", "x:=1", "-r", "a:=b"],
    )
    assert split_ros_args(["--help"]) == (["--help"], [])


@pytest.mark.parametrize(
    ("argv", "reason"),
    [
        (["--ros-args", "-p"], "-p needs a name:=value"),
        (["--ros-args", "-p", "gain"], "-p gain: expected name:=value"),
        (["--ros-args", "--param", "gain:= "], "the value is empty"),
        (["--ros-args", "--params-file"], "--params-file needs a file"),
        (["--ros-args", "--params-file", "/no/such.yaml"], "/no/such.yaml: no such file"),
    ],
)
def test_check_refuses_what_rcl_would(argv: list[str], reason: str) -> None:
    with pytest.raises(RosArgsError, match=reason):
        check_ros_args(["prog", *argv])


def test_check_reads_params_files(tmp_path) -> None:
    good = tmp_path / "good.yaml"
    good.write_text("/**:\n  ros__parameters:\n    use_sim_time: true\n")
    check_ros_args(["prog", "--ros-args", "--params-file", str(good), "-p", "a:=1"])
    flat = tmp_path / "flat.yaml"
    flat.write_text("gain: 1\n")
    with pytest.raises(RosArgsError, match="ros__parameters mapping"):
        check_ros_args(["prog", "--ros-args", "--params-file", str(flat)])
    broken = tmp_path / "broken.yaml"
    broken.write_text("a: [1\n")
    with pytest.raises(RosArgsError, match=r"not valid YAML: .* at line 2"):
        check_ros_args(["prog", "--ros-args", "--params-file", str(broken)])
