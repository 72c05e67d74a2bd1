"""The shipped Foxglove layout is the generated one, and every path it plots exists."""

from __future__ import annotations

import json
import re

import pytest

from flexhinge_foxglove.layout import layout_text, message_paths, rig_layout, shipped_layout_path
from msg_schemas.schema_text import PRIMITIVES, SEPARATOR, message_definition, normalise_type
from msg_schemas.topics import ALL_TOPICS

TOPIC_TYPES = {t.name: t.type_name for t in ALL_TOPICS} | {
    "/parameter_events": "rcl_interfaces/msg/ParameterEvent"
}


def _fields(type_name: str) -> dict[str, str]:
    """field name -> type (``pkg/msg/Type`` or a primitive) of a type, from its schema text."""
    root = normalise_type(type_name)
    blocks = {root: message_definition(root).split(SEPARATOR)[0]}
    for block in message_definition(root).split(SEPARATOR + "\n")[1:]:
        name, _, text = block.partition("\n")
        blocks[name.removeprefix("MSG: ")] = text
    out = {}
    for line in (raw.split("#", 1)[0] for raw in blocks[root].splitlines()):
        match = re.match(
            r"^\s*([A-Za-z0-9_/]+)(?:<=\d+)?(\[[^\]]*\])?\s+([a-z][a-z0-9_]*)\s*$", line
        )
        if match:
            kind = match.group(1)
            package = root.partition("/msg/")[0]
            out[match.group(3)] = kind if kind in PRIMITIVES else normalise_type(kind, package)
    return out


def _resolve(path: str) -> str:
    """The type a message path ends on; raises KeyError for a topic or field that is not there."""
    plain = re.sub(r"\{[^}]*\}", "", path)  # message filters
    plain = re.sub(r"\.@[a-z_]+", "", plain).replace("[:]", "")  # functions, array slices
    topic = next(t for t in sorted(TOPIC_TYPES, key=len, reverse=True) if plain.startswith(t + "."))
    kind = TOPIC_TYPES[topic]
    for name in plain[len(topic) + 1 :].split("."):
        kind = _fields(kind)[name]
    return kind


def test_the_shipped_layout_is_the_generated_one():
    assert shipped_layout_path().read_text() == layout_text(rig_layout())
    document = json.loads(shipped_layout_path().read_text())
    assert document["version"] == 1 and document["content"]["type"] == "split"


@pytest.mark.parametrize("path", message_paths(rig_layout()))
def test_every_plotted_path_names_a_field_of_the_rig(path):
    assert _resolve(path) in ("float64", "bool", "string")


def test_the_check_sees_a_wrong_field():
    with pytest.raises(KeyError):
        _resolve("/rig/sensors.z3_m")
