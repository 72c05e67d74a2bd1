"""The Foxglove layout of the rig, built with foxglove-sdk's layout types.

The shipped file ``flexhinge_foxglove/layouts/rig.json`` is this layout; regenerate it with
``python -m flexhinge_foxglove.layout``.  In Foxglove (or Lichtblick): *Layouts* -> *Import from
file* -> ``rig.json``.

Left, four plots over time: the end effector's z1 (sensor and truth); the piezo sensor voltages
V1b and V2b; the nominal-stage angle theta in degrees against its setpoint (the holder's
``deflection_deg`` as it is set, from ``/parameter_events``); the dampers' output voltages
V1a and V2a with their saturation flags.  Right: the damper laws as state transitions, the
diagnostics of the graph, every node's parameters (editable), and a button for
``/plant/reset_fault``.
"""

from __future__ import annotations

import json
import sys
from importlib import resources
from pathlib import Path

import foxglove.layouts as fl

__all__ = ["LAYOUT_FILE", "layout_text", "message_paths", "rig_layout", "shipped_layout_path"]

LAYOUT_FILE = "rig.json"
#: the holder's setpoint as it is set (a point at every change), in degrees
SETPOINT_PATH = (
    '/parameter_events{node=="/nominal_holder"}'
    '.changed_parameters[:]{name=="deflection_deg"}.value.double_value'
)


def _plot(title: str, series: list[tuple[str, str]], y_label: str) -> fl.PlotPanel:
    paths = [fl.PlotSeries(value=path, label=label) for path, label in series]
    config = fl.PlotConfig(paths=paths, show_legend=True, y_axis_label=y_label)
    return fl.PlotPanel(title=title, config=config)


def _column(*panels: fl.BasePanel) -> fl.SplitContainer:
    return fl.SplitContainer(
        direction="column", items=[fl.SplitItem(content=panel) for panel in panels]
    )


def rig_layout() -> fl.Layout:
    """The rig's layout (see the module docstring)."""
    plots = _column(
        _plot("z1", [("/rig/sensors.z1_m", "z1 sensor"), ("/rig/truth.z1_m", "z1 true")], "m"),
        _plot("Piezo sensors", [("/rig/sensors.v1b_v", "V1b"), ("/rig/sensors.v2b_v", "V2b")], "V"),
        _plot(
            "theta against its setpoint",
            [("/rig/sensors.theta_rad.@degrees", "theta"), (SETPOINT_PATH, "setpoint")],
            "deg",
        ),
        _plot(
            "Dampers",
            [
                ("/damper_a/state.actuator_v", "V1a (damper A)"),
                ("/damper_b/state.actuator_v", "V2a (damper B)"),
                ("/damper_a/state.saturated", "A saturated"),
                ("/damper_b/state.saturated", "B saturated"),
            ],
            "V",
        ),
    )
    laws = fl.StateTransitionsPanel(
        title="Damper laws",
        config=fl.StateTransitionsConfig(
            paths=[
                fl.StateTransitionsSeries(value="/damper_a/state.law", label="damper A"),
                fl.StateTransitionsSeries(value="/damper_b/state.law", label="damper B"),
            ]
        ),
    )
    diagnostics = fl.DiagnosticsSummaryPanel(
        title="Diagnostics", config=fl.DiagnosticsSummaryConfig(topic_to_render="/diagnostics")
    )
    reset = fl.ServiceCallPanel(
        title="Plant fault",
        config=fl.ServiceCallConfig(
            service_name="/plant/reset_fault", request_payload="{}", button_text="Reset fault"
        ),
    )
    side = _column(laws, diagnostics, fl.ParametersPanel(title="Parameters"), reset)
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[fl.SplitItem(proportion=3, content=plots), fl.SplitItem(content=side)],
        )
    )


def message_paths(layout: fl.Layout) -> list[str]:
    """Every message path the layout's panels read (plots and state transitions)."""
    found: list[str] = []

    def visit(content) -> None:
        for item in getattr(content, "items", []) or []:
            visit(item.content)
        config = getattr(content, "config", None)
        for series in getattr(config, "paths", None) or []:
            found.append(series.value)

    visit(layout.content)
    return found


def layout_text(layout: fl.Layout) -> str:
    """The layout as the JSON file a viewer imports (indented, for readable diffs)."""
    return json.dumps(json.loads(layout.to_json()), indent=2) + "\n"


def shipped_layout_path() -> Path:
    """The installed ``layouts/rig.json``."""
    return Path(str(resources.files("flexhinge_foxglove") / "layouts" / LAYOUT_FILE))


def main(argv: list[str] | None = None) -> int:
    """Write the layout to the given file (default: the package's ``layouts/rig.json``)."""
    args = sys.argv[1:] if argv is None else argv
    target = Path(args[0]) if args else shipped_layout_path()
    target.write_text(layout_text(rig_layout()), encoding="utf-8")
    print(f"wrote {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
