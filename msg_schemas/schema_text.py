"""The ``ros2msg`` schema text of a message type, built from the installed ``.msg`` files.

A rosbag2 MCAP file carries, for every message type, the full definition a reader needs to decode
it without the type installed: the type's own ``.msg`` text, then every type it depends on
(recursively, each once) after a separator line of 80 ``=`` and ``MSG: pkg/msg/Type``::

    std_msgs/Header header
    uint64 step
    ================================================================================
    MSG: std_msgs/msg/Header
    builtin_interfaces/Time stamp
    string frame_id
    ================================================================================
    MSG: builtin_interfaces/msg/Time
    int32 sec
    uint32 nanosec

This is the layout rosbag2's MCAP storage plugin writes (it names dependencies as written in the
field, ``pkg/Type``; the ``pkg/msg/Type`` form used here is accepted by ``rosbags``, ``mcap_ros2``
and Foxglove alike).  The ``.msg`` files are looked up as ``share/<pkg>/msg/<Type>.msg`` under every
prefix of ``AMENT_PREFIX_PATH`` and under the running interpreter's prefix (the pip wheels install
the ROS prefix into the venv).  No rclpy import: the bag tools use this without a ROS graph.
"""

from __future__ import annotations

import json
import os
import re
import sys
from functools import lru_cache
from pathlib import Path

__all__ = [
    "SEPARATOR",
    "SchemaNotFoundError",
    "field_types",
    "message_definition",
    "msg_file",
    "normalise_type",
    "service_definitions",
    "type_hash",
]

SEPARATOR = "=" * 80
PRIMITIVES = frozenset(
    {
        "bool",
        "byte",
        "char",
        "float32",
        "float64",
        "int8",
        "uint8",
        "int16",
        "uint16",
        "int32",
        "uint32",
        "int64",
        "uint64",
        "string",
        "wstring",
    }
)
_TYPE_NAME = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(?:msg/)?([A-Za-z][A-Za-z0-9_]*)$")
# A field line: TYPE[array] NAME [default]; constants have '=' after the name.
_FIELD = re.compile(r"^\s*([A-Za-z][A-Za-z0-9_/]*)(?:<=\d+)?(?:\[[^\]]*\])?\s+[A-Za-z]")


class SchemaNotFoundError(LookupError):
    """No installed ``.msg`` file defines the type (the message names the prefixes searched)."""


def normalise_type(type_name: str, package_context: str = "") -> str:
    """``pkg/Type``, ``pkg/msg/Type`` or bare ``Type`` (in ``package_context``) -> ``pkg/msg/Type``.

    Parameters
    ----------
    type_name : str
        A message type as written in a ``.msg`` field or given by a user.
    package_context : str
        Package of the definition the name appears in (for bare names).

    Returns
    -------
    str
        The fully qualified name ``pkg/msg/Type``.
    """
    if "/" not in type_name and package_context:
        type_name = f"{package_context}/{type_name}"
    match = _TYPE_NAME.match(type_name)
    if match is None:
        raise ValueError(f"message type must look like 'pkg/msg/Type', got {type_name!r}")
    return f"{match.group(1)}/msg/{match.group(2)}"


def _prefixes() -> list[Path]:
    found: list[Path] = []
    for entry in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) + [sys.prefix]:
        if entry and Path(entry) not in found:
            found.append(Path(entry))
    return found


def msg_file(type_name: str, suffix: str = ".msg") -> Path:
    """The installed definition file of a type (``share/<pkg>/msg/<Type><suffix>``).

    Raises
    ------
    SchemaNotFoundError
        If no prefix holds it.
    """
    package, _, name = normalise_type(type_name).partition("/msg/")
    prefixes = _prefixes()
    for prefix in prefixes:
        candidate = prefix / "share" / package / "msg" / f"{name}{suffix}"
        if candidate.is_file():
            return candidate
    searched = ", ".join(str(p) for p in prefixes) or "(none)"
    raise SchemaNotFoundError(
        f"no {package}/msg/{name}{suffix} under the prefixes {searched} "
        "(is the package installed and AMENT_PREFIX_PATH set?)"
    )


def field_types(text: str, package_context: str) -> list[str]:
    """Non-primitive field types of a ``.msg`` text, fully qualified, in order of appearance.

    Comments and constants are skipped; array and bounded-string suffixes are removed.
    """
    found: list[str] = []
    for raw in text.splitlines():
        match = _FIELD.match(raw.split("#", 1)[0])
        if match is None or match.group(1) in PRIMITIVES:
            continue  # constants are always primitive, so they never add a dependency
        qualified = normalise_type(match.group(1), package_context)
        if qualified not in found:
            found.append(qualified)
    return found


@lru_cache(maxsize=256)
def _read(type_name: str) -> str:
    return msg_file(type_name).read_text(encoding="utf-8")


@lru_cache(maxsize=256)
def message_definition(type_name: str) -> str:
    """The full ``ros2msg`` schema text of a type: its definition, then every dependency.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` (``pkg/Type`` is accepted).

    Returns
    -------
    str
        Top-level ``.msg`` text, then for each dependency (depth first, each once, ``builtin``
        interfaces included) a line of 80 ``=``, ``MSG: pkg/msg/Type`` and its ``.msg`` text.

    Raises
    ------
    SchemaNotFoundError
        If the type or one of its dependencies has no installed ``.msg`` file.
    """
    root = normalise_type(type_name)
    return _with_dependencies(_read(root), root.partition("/msg/")[0], root)


def _with_dependencies(text: str, package: str, root: str = "") -> str:
    """``text``, then every type its fields use (depth first, each once), after separators."""
    seen = {root}
    parts = [text.rstrip("\n")]

    def visit(current_text: str, current_package: str, depth: int) -> None:
        if depth > 50:
            raise RecursionError(f"message definition of {root or package} nests too deeply")
        for dependency in field_types(current_text, current_package):
            if dependency in seen:
                continue
            seen.add(dependency)
            dependency_text = _read(dependency)
            parts.append(f"{SEPARATOR}\nMSG: {dependency}\n{dependency_text.rstrip(chr(10))}")
            visit(dependency_text, dependency.partition("/msg/")[0], depth + 1)

    visit(text, package, 0)
    return "\n".join(parts) + "\n"


@lru_cache(maxsize=256)
def type_hash(type_name: str) -> str:
    """The ``RIHS01_...`` type description hash of a type, from its installed ``.json``.

    Returns ``""`` when the interface package ships no type description (older builds).
    """
    root = normalise_type(type_name)
    try:
        doc = json.loads(msg_file(root, ".json").read_text(encoding="utf-8"))
    except (SchemaNotFoundError, OSError, ValueError):
        return ""
    for entry in doc.get("type_hashes", []):
        if entry.get("type_name") == root:
            return str(entry.get("hash_string", ""))
    return ""


@lru_cache(maxsize=64)
def service_definitions(type_name: str) -> tuple[str, str]:
    """The ``ros2msg`` schema texts of a service's request and response.

    Parameters
    ----------
    type_name : str
        ``pkg/srv/Type``.

    Returns
    -------
    tuple of str
        Request and response definitions in the layout of `message_definition`: the part of the
        ``.srv`` file before / after its ``---`` line, then every type it uses (the schemas
        Foxglove's ROS 2 bridge advertises as ``pkg/srv/Type_Request`` / ``_Response``).

    Raises
    ------
    SchemaNotFoundError
        If no prefix holds ``share/<pkg>/srv/<Type>.srv``, or a type it uses is not installed.
    """
    package, sep, name = type_name.partition("/srv/")
    if not sep or not package or not name:
        raise ValueError(f"service type must look like 'pkg/srv/Type', got {type_name!r}")
    prefixes = _prefixes()
    candidates = [p / "share" / package / "srv" / f"{name}.srv" for p in prefixes]
    found = next((c for c in candidates if c.is_file()), None)
    if found is None:
        searched = ", ".join(str(p) for p in prefixes) or "(none)"
        raise SchemaNotFoundError(f"no {type_name}.srv under the prefixes {searched}")
    lines = found.read_text(encoding="utf-8").splitlines()
    split = next((i for i, line in enumerate(lines) if line.strip() == "---"), len(lines))
    request, response = "\n".join(lines[:split]), "\n".join(lines[split + 1 :])
    return _with_dependencies(request, package), _with_dependencies(response, package)
