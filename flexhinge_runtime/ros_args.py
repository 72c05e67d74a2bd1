"""Command lines with ``--ros-args``: split them, build them, and check them before rcl does.

rcl refuses a missing params file, a params file with a YAML syntax error or an empty ``-p``
value by raising from ``rclpy.init`` with a message that names neither the problem plainly nor,
for the YAML case, the place.  `check_ros_args` finds these first and raises `RosArgsError` with
one line naming the argument or the file; `rcl_error_line` shortens whatever rcl still refuses.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Sequence

import yaml

__all__ = ["RosArgsError", "check_ros_args", "rcl_error_line", "ros_param", "split_ros_args"]

_PARAM_FLAGS = ("-p", "--param")
_FILE_FLAGS = ("--params-file",)


class RosArgsError(ValueError):
    """A ``--ros-args`` argument that rcl would refuse; the message is one line."""


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """Split ``argv`` into the command's own arguments and the ROS arguments.

    The ROS arguments are the contents of every ``--ros-args ... [--]`` section, in order (to be
    handed on to a node as ``["--ros-args", *ros]``); the command's own arguments are the rest.
    `rclpy.utilities.remove_ros_args` is not used for the own part: rcl also strips every token
    of the deprecated remap form ``from:=to`` outside ``--ros-args`` (with a warning), and that is
    how this project's commands take ``--remap /a:=/b`` and ``name:=value``.
    """
    own: list[str] = []
    ros: list[str] = []
    inside = False
    for arg in argv:
        if arg == "--ros-args":
            inside = True
        elif arg == "--" and inside:
            inside = False
        else:
            (ros if inside else own).append(arg)
    return own, ros


def _ros_sections(argv: Sequence[str]) -> Iterator[list[str]]:
    section: list[str] | None = None
    for arg in argv:
        if arg == "--ros-args":
            if section is not None:
                yield section
            section = []
        elif arg == "--" and section is not None:
            yield section
            section = None
        elif section is not None:
            section.append(arg)
    if section is not None:
        yield section


def ros_param(name: str, value: object) -> list[str]:
    """``-p name:=value``; strings are quoted so that ``123`` or ``true`` stay strings."""
    if isinstance(value, str):
        text = json.dumps(value)
    elif isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, float):
        text = repr(value)
    else:
        text = str(value)
    return ["-p", f"{name}:={text}"]


def check_ros_args(argv: Sequence[str]) -> None:
    """Refuse the ``--ros-args`` that rcl would refuse, with one line each.

    Parameters
    ----------
    argv : sequence of str
        A whole command line (``sys.argv`` form).

    Raises
    ------
    RosArgsError
        A ``-p`` rule without ``name:=value`` or with an empty value; a ``--params-file`` that
        is missing, unreadable, not valid YAML, or not a mapping of node names to
        ``ros__parameters``.
    """
    for section in _ros_sections(argv):
        for flag, value in zip(section, [*section[1:], None], strict=False):  # [] too
            if flag in _PARAM_FLAGS:
                _check_param_rule(flag, value)
            elif flag in _FILE_FLAGS:
                _check_params_file(flag, value)


def _check_param_rule(flag: str, rule: str | None) -> None:
    if rule is None:
        raise RosArgsError(f"{flag} needs a name:=value after it")
    name, found, value = rule.partition(":=")
    if not found or not name:
        raise RosArgsError(f"{flag} {rule}: expected name:=value (e.g. {flag} gain:=0.5)")
    if not value.strip():
        raise RosArgsError(
            f"{flag} {rule}: the value is empty; for an empty string write {flag} \"{name}:=''\""
        )


def _check_params_file(flag: str, path: str | None) -> None:
    if path is None:
        raise RosArgsError(f"{flag} needs a file after it")
    if not os.path.isfile(path):
        raise RosArgsError(f"{flag} {path}: no such file")
    try:
        with open(path, encoding="utf-8") as f:
            doc = yaml.safe_load(f)
    except OSError as err:
        raise RosArgsError(f"{flag} {path}: cannot be read ({err.strerror})") from None
    except UnicodeDecodeError:
        raise RosArgsError(f"{flag} {path}: not a text (YAML) file") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or "syntax error"
        raise RosArgsError(f"{flag} {path}: not valid YAML: {problem}{where}") from None
    if not isinstance(doc, dict) or not all(
        isinstance(v, dict) and isinstance(v.get("ros__parameters"), dict) for v in doc.values()
    ):
        raise RosArgsError(
            f"{flag} {path}: expected node names (or /**) each with a ros__parameters mapping"
        )


def rcl_error_line(err: Exception) -> str:
    """rcl's start-up error in one line, without its C source locations."""
    text = " ".join(str(err).split())
    return text.split(", at /")[0]
