"""Write a calibration document in the form of the shipped ``.toml`` files.

The document is the dictionary :func:`flexhinge_plant.calibration.parse_calibration` validates
(``meta``, ``actuator``, ``deflection`` with ``feedthrough`` and ``mode``); the text has the
layout of ``flexhinge_plant/calibrations/rig.toml``: a commented header, ``[meta]``,
``[actuator.<input>]`` tables, then one ``[[deflection]]`` per deflection with its
``[deflection.feedthrough]`` and ``[[deflection.mode]]`` tables, gains as inline tables
(``b = { F = 0.1, V1a = 0.002 }``), zero gains left out.
"""

from __future__ import annotations

import json
import textwrap
import tomllib
from collections.abc import Mapping, Sequence
from typing import Any

from flexhinge_plant.calibration import INPUT_NAMES, OUTPUT_NAMES, parse_calibration

__all__ = ["calibration_text"]


def _num(value: float) -> str:
    """A float as TOML (6 significant digits, always with a dot or exponent)."""
    text = f"{float(value):.6g}"
    if "e" in text or "." in text or "n" in text:
        return text
    return text + ".0"


def _str(value: str) -> str:
    return json.dumps(value, ensure_ascii=False)


def _inline(gains: Mapping[str, float], names: Sequence[str]) -> str:
    parts = [f"{n} = {_num(gains[n])}" for n in names if gains.get(n, 0.0) != 0.0]
    return "{ " + ", ".join(parts) + " }" if parts else "{}"


def _comment(text: str) -> list[str]:
    return ["# " + line for line in textwrap.wrap(text, 96)] if text else []


def calibration_text(document: Mapping[str, Any], header: Sequence[str] = ()) -> str:
    """The TOML text of a calibration document (validated by reading it back).

    Parameters
    ----------
    document : mapping
        ``meta``, ``actuator`` (input -> fields), ``deflection`` (list of tables with
        ``deflection_deg``, ``note``, ``feedthrough`` (output -> input -> gain) and ``mode``
        (list of ``name, frequency_hz, damping, b, c, note``)).
    header : sequence of str
        Comment lines for the top of the file (without ``#``).

    Returns
    -------
    str
        The file's text.

    Raises
    ------
    flexhinge_plant.calibration.ModelFileError
        If the written text is not a valid calibration (a bug here, never the user's input).
    """
    meta = document["meta"]
    out = [f"# {line}".rstrip() for line in header]
    out += [
        "",
        "[meta]",
        f"name = {_str(meta['name'])}",
        f"description = {_str(meta.get('description', ''))}",
        f"source = {_str(meta.get('source', ''))}",
        f"modal_damping = {_num(meta.get('modal_damping', 0.005))}",
        f"symmetric = {'true' if meta.get('symmetric', True) else 'false'}",
        f"parasitic_mode = {_str(meta['parasitic_mode'])}",
        f"frequency_law = {_str(meta.get('frequency_law', 'pchip'))}",
    ]
    for name, channel in document.get("actuator", {}).items():
        out += ["", *_comment(channel.get("note", "")), f"[actuator.{name}]"]
        for key in ("lowpass_hz", "lowpass_order", "lowpass_damping", "delay_s", "pade_order"):
            if key in channel:
                value = channel[key]
                out.append(f"{key} = {value if isinstance(value, int) else _num(value)}")
    for table in document["deflection"]:
        out += [
            "",
            "# " + "=" * 94,
            "[[deflection]]",
            f"deflection_deg = {_num(table['deflection_deg'])}",
            f"note = {_str(table.get('note', ''))}",
            "# Direct feed-through D (output = { input = gain }), V/V.",
            "[deflection.feedthrough]",
        ]
        for output in OUTPUT_NAMES:
            row = table.get("feedthrough", {}).get(output, {})
            if any(v != 0.0 for v in row.values()):
                out.append(f"{output} = {_inline(row, INPUT_NAMES)}")
        for mode in table["mode"]:
            out += [
                "",
                *_comment(mode.get("note", "")),
                "[[deflection.mode]]",
                f"name = {_str(mode['name'])}",
                f"frequency_hz = {_num(mode['frequency_hz'])}",
                f"damping = {_num(mode['damping'])}",
                f"b = {_inline(mode['b'], INPUT_NAMES)}",
                f"c = {_inline(mode['c'], OUTPUT_NAMES)}",
            ]
    text = "\n".join(out) + "\n"
    parse_calibration(tomllib.loads(text), str(meta["name"]))
    return text
