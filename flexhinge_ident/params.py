"""The one declaration of the parameters of the recorder, replay and identification nodes.

Pure Python (no rclpy): `flexhinge_runtime.params.ParamSpec` lists and their validators, which
`flexhinge_runtime.ros_params.ParameterBinding` declares on the nodes.  The identification
validator also builds the `ChirpSpec`, so an invalid chirp is rejected at start-up with the same
clear message as any other parameter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from flexhinge_ident.chirp import (
    AVM30_15_FORCE_CONSTANT_N_PER_A,
    INPUTS,
    SWEEPS,
    THESIS_COIL_CURRENT_A,
    ChirpError,
    ChirpSpec,
    coil_force_n,
)
from flexhinge_ident.excitation_quality import QualityTarget
from flexhinge_plant.calibration import OUTPUT_NAMES
from flexhinge_runtime.params import ParameterError, ParamSpec, spec_table

__all__ = [
    "CLAIMED_OUTPUTS",
    "IDENT_SPECS",
    "RECORDER_SPECS",
    "REPLAY_SPECS",
    "IdentSettings",
    "RecorderSettings",
    "ReplaySettings",
    "parse_deflections",
    "parse_list",
    "parse_remap",
    "validate_ident",
    "validate_recorder",
    "validate_replay",
]

# Every node of the graph gets the shared /** section of the params file (sample rate, time mode,
# use_sim_time), so every node declares these.
_SAMPLE_RATE = ParamSpec(
    "sample_rate_hz",
    float,
    2000.0,
    "Hz",
    "sample rate of the rig (the shared params file's; the identification uses the plant's own)",
    low=1.0,
    high=100_000.0,
)

#: The outputs an identification on each input claims by default (the thesis' FRFs: figure 11
#: M -> theta, figure 12 F -> z1, figure 13 V1a -> V1b, and its mirror V2a -> V2b).
CLAIMED_OUTPUTS = {"M": ("theta",), "F": ("z1",), "V1a": ("V1b",), "V2a": ("V2b",)}

_COMMON_RECORD = (
    _SAMPLE_RATE,
    ParamSpec(
        "topics",
        str,
        "",
        "",
        "comma-separated topics to record; '' = every rig topic (msg_schemas.topics and "
        "/ident/*), '*' = every topic of the graph",
    ),
    ParamSpec(
        "time_mode",
        str,
        "lockstep",
        "",
        "QoS of the rig's loop topics: lockstep (reliable) or realtime (best effort)",
        choices=("lockstep", "realtime"),
    ),
    ParamSpec(
        "queue_depth",
        int,
        10_000,
        "messages",
        "depth of the recorder's subscriptions (a burst must fit, or messages drop)",
        low=1,
        high=1_000_000,
    ),
    ParamSpec(
        "compression",
        str,
        "zstd",
        "",
        "MCAP chunk compression",
        choices=("zstd", "lz4", "none"),
    ),
    ParamSpec(
        "chunk_size_bytes",
        int,
        1 << 20,
        "B",
        "an MCAP chunk is compressed and written when it holds this much",
        low=4096,
        high=1 << 30,
    ),
    ParamSpec(
        "flush_period_s",
        float,
        1.0,
        "s",
        "wall time between forced chunk writes (what a killed recorder can lose); 0 = only "
        "when a chunk is full",
        low=0.0,
        high=3600.0,
    ),
    ParamSpec(
        "time_source",
        str,
        "auto",
        "",
        "log time of the messages: clock (sim time: a rig loop message at its sample's stamp, "
        "others at the last /clock received), node (the node's clock: system time, or sim "
        "time with use_sim_time), auto (clock if /clock is recorded, else node)",
        choices=("auto", "clock", "node"),
    ),
    ParamSpec(
        "progress_period_s",
        float,
        2.0,
        "s",
        "wall time between progress lines on stderr; 0 = none",
        low=0.0,
        high=3600.0,
    ),
)

RECORDER_SPECS: dict[str, ParamSpec] = spec_table(
    (
        ParamSpec(
            "output",
            str,
            "",
            "",
            "bag directory to create; '' = rig_<date>-<time> in the working directory",
        ),
        *_COMMON_RECORD,
        ParamSpec(
            "join_lockstep",
            bool,
            True,
            "",
            "when the plant runs in lockstep, join its loop (channel 'recorder'): the plant "
            "waits until each sample is written, so nothing is lost; false: record alongside",
        ),
        ParamSpec("plant_node", str, "/plant", "", "the plant node whose lockstep to join"),
    )
)
RECORDER_READ_ONLY = tuple(n for n in RECORDER_SPECS if n != "progress_period_s")

REPLAY_SPECS: dict[str, ParamSpec] = spec_table(
    (
        ParamSpec("bag", str, "", "", "bag directory (or .mcap file) to replay"),
        _SAMPLE_RATE,
        ParamSpec(
            "time_mode",
            str,
            "lockstep",
            "",
            "time mode of the graph (informational: replay keeps each topic's recorded QoS)",
            choices=("lockstep", "realtime"),
        ),
        ParamSpec(
            "rate",
            float,
            1.0,
            "",
            "playback speed relative to the recorded timing (log times, i.e. sim time for "
            "lockstep recordings); 0 = as fast as possible",
            low=0.0,
            high=1000.0,
        ),
        ParamSpec("topics", str, "", "", "comma-separated topics to replay; '' = all"),
        ParamSpec(
            "remap",
            str,
            "",
            "",
            "comma-separated from:=to topic remappings applied when publishing",
        ),
        ParamSpec(
            "force",
            bool,
            False,
            "",
            "replay onto a loop topic that already has a publisher (a live rig graph); without "
            "it the replay refuses: old and new samples would mix (remap the topic instead)",
        ),
        ParamSpec(
            "wait_for_subscribers",
            int,
            0,
            "",
            "before starting, wait until every replayed topic has this many subscribers",
            low=0,
            high=1000,
        ),
        ParamSpec(
            "wait_timeout_s",
            float,
            10.0,
            "s",
            "give up waiting for subscribers after this long (replay anyway, with a warning)",
            low=0.0,
            high=3600.0,
        ),
        ParamSpec(
            "start_delay_s",
            float,
            0.0,
            "s",
            "pause before the first message (after discovery)",
            low=0.0,
            high=3600.0,
        ),
        ParamSpec(
            "queue_depth",
            int,
            10_000,
            "messages",
            "minimum keep-last depth of the replay publishers (bursts at high rates)",
            low=1,
            high=1_000_000,
        ),
        ParamSpec(
            "exit_when_done",
            bool,
            True,
            "",
            "shut the node down after the last message",
        ),
    )
)
REPLAY_READ_ONLY = tuple(REPLAY_SPECS)

IDENT_SPECS: dict[str, ParamSpec] = spec_table(
    (
        ParamSpec(
            "input",
            str,
            "F",
            "",
            "plant input the chirp is added to",
            choices=INPUTS,
        ),
        ParamSpec("sweep", str, "log", "", "sweep law of each period", choices=SWEEPS),
        ParamSpec("f0_hz", float, 10.0, "Hz", "start frequency", low=0.0, low_open=True),
        ParamSpec("f1_hz", float, 200.0, "Hz", "end frequency", low=0.0, low_open=True),
        ParamSpec(
            "period_s",
            float,
            1.0,
            "s",
            "length of one sweep period (= FRF segment length: resolution 1/period_s)",
            low=0.001,
            high=3600.0,
        ),
        ParamSpec(
            "n_periods",
            int,
            4,
            "",
            "periods per deflection, the dropped transient ones included",
            low=1,
            high=10_000,
        ),
        ParamSpec(
            "drop_periods",
            int,
            1,
            "",
            "leading periods that are the plant's transient",
            low=0,
            high=10_000,
        ),
        ParamSpec(
            "sweep_margin",
            float,
            0.0,
            "",
            "sweep beyond the claimed band [f0_hz, f1_hz]: from f0_hz/(1+m) to f1_hz*(1+m)",
            low=0.0,
            high=1.0,
        ),
        ParamSpec(
            "coherence_target",
            float,
            0.0,
            "",
            "measured mode: play periods (and raise the amplitude) until the H1 coherence of "
            "every claimed output reaches this over [f0_hz, f1_hz]; 0 = fixed n_periods",
            low=0.0,
            high=1.0,
            high_open=True,
        ),
        ParamSpec(
            "claim_outputs",
            str,
            "",
            "",
            "measured mode: comma-separated outputs whose coherence is claimed (theta, z1, z2, "
            "V1b, V2b); '' = the input's own (M: theta, F: z1, V1a: V1b, V2a: V2b)",
        ),
        ParamSpec(
            "kept_periods",
            int,
            4,
            "",
            "measured mode: periods averaged for the estimate (>= 3: coherence from fewer "
            "averages is biased towards 1)",
            low=3,
            high=10_000,
        ),
        ParamSpec(
            "settle_change_tolerance",
            float,
            0.02,
            "",
            "measured mode: largest estimated rest of the transient, relative to the response, "
            "to call the response settled",
            low=0.0,
            low_open=True,
            high=1.0,
        ),
        ParamSpec(
            "max_transient_s",
            float,
            20.0,
            "s",
            "measured mode: rig time that may be dropped as transient at one amplitude",
            low=0.0,
            low_open=True,
            high=3600.0,
        ),
        ParamSpec(
            "max_amplitude_factor",
            float,
            1.0,
            "",
            "measured mode: largest amplitude as a multiple of the nominal one (1 = never raise; "
            "it is doubled while the coherence is short)",
            low=1.0,
            high=100.0,
        ),
        ParamSpec(
            "coil_current_a",
            float,
            THESIS_COIL_CURRENT_A,
            "A",
            "input F: voice-coil current amplitude (thesis: 100 mA)",
            low=0.0,
            high=10.0,
        ),
        ParamSpec(
            "force_constant_n_per_a",
            float,
            AVM30_15_FORCE_CONSTANT_N_PER_A,
            "N/A",
            "input F: force constant of the voice coil (AVM30-15, 4.63 N continuous taken at 1 A; "
            "set the datasheet k_f)",
            low=0.0,
            low_open=True,
            high=1000.0,
        ),
        ParamSpec(
            "torque_amplitude_nm",
            float,
            0.2,
            "N m",
            "input M: torque amplitude",
            low=0.0,
            high=100.0,
        ),
        ParamSpec(
            "voltage_amplitude_v",
            float,
            20.0,
            "V",
            "inputs V1a / V2a: piezo voltage amplitude",
            low=0.0,
            high=1500.0,
        ),
        ParamSpec(
            "deflections_deg",
            str,
            "0,2.8,5.7,8.5",
            "deg",
            "comma-separated deflections to identify at, in order",
        ),
        ParamSpec(
            "loop",
            str,
            "partially_open",
            "",
            "partially_open: holders on, dampers off during the run; closed: dampers as they are",
            choices=("partially_open", "closed"),
        ),
        ParamSpec(
            "settle_s",
            float,
            2.0,
            "s",
            "rig time to wait after moving to a deflection before exciting",
            low=0.0,
            high=3600.0,
        ),
        ParamSpec(
            "settle_tolerance_deg",
            float,
            0.02,
            "deg",
            "also wait until |theta - setpoint| is within this; 0 = time only",
            low=0.0,
            high=10.0,
        ),
        ParamSpec(
            "settle_timeout_s",
            float,
            20.0,
            "s",
            "rig time after which the chirp starts anyway (marked not settled in the bag)",
            low=0.0,
            high=3600.0,
        ),
        ParamSpec(
            "output",
            str,
            "",
            "",
            "bag directory to create; '' = ident_<input>_<date>-<time> in the working directory",
        ),
        ParamSpec("plant_node", str, "/plant", "", "the plant node"),
        ParamSpec("holder_node", str, "/nominal_holder", "", "the nominal-stage holder node"),
        ParamSpec(
            "damper_nodes",
            str,
            "/damper_a,/damper_b",
            "",
            "damper nodes (switched off in partially_open loop)",
        ),
        ParamSpec(
            "graph_timeout_s",
            float,
            30.0,
            "s",
            "wall time to wait for the graph's nodes and topics",
            low=0.1,
            high=3600.0,
        ),
        ParamSpec(
            "restore",
            bool,
            True,
            "",
            "restore the setpoint, the dampers and the plant's required_commands at the end",
        ),
        ParamSpec(
            "exit_when_done",
            bool,
            True,
            "",
            "shut the node's context down after the run (false when composed with the graph)",
        ),
        *_COMMON_RECORD,
    )
)
IDENT_READ_ONLY = tuple(n for n in IDENT_SPECS if n != "progress_period_s")


def parse_list(text: str) -> tuple[str, ...]:
    """Split a comma-separated parameter, dropping blanks."""
    return tuple(item.strip() for item in text.split(",") if item.strip())


def parse_remap(text: str) -> dict[str, str]:
    """``from:=to,from2:=to2`` -> dict; raises `ParameterError`."""
    out: dict[str, str] = {}
    for item in parse_list(text):
        source, sep, target = item.partition(":=")
        if not sep or not source.strip() or not target.strip():
            raise ParameterError("remap", f"remap entries must be from:=to, got {item!r}")
        out[source.strip()] = target.strip()
    return out


def parse_deflections(text: str) -> tuple[float, ...]:
    """``"0,2.8"`` -> ``(0.0, 2.8)``; raises `ParameterError`."""
    values = []
    for item in parse_list(text):
        try:
            value = float(item)
        except ValueError:
            raise ParameterError(
                "deflections_deg", f"deflections_deg must be numbers in deg, got {item!r}"
            ) from None
        if not math.isfinite(value) or abs(value) > 10.0:
            raise ParameterError(
                "deflections_deg", f"deflections_deg must be within +/-10 deg, got {item!r}"
            )
        values.append(value)
    if not values:
        raise ParameterError("deflections_deg", "deflections_deg lists no deflection")
    return tuple(values)


@dataclass(frozen=True)
class RecorderSettings:
    """A validated recorder configuration."""

    output: str
    topics: tuple[str, ...]
    all_topics: bool
    time_mode: str
    queue_depth: int
    compression: str
    chunk_size_bytes: int
    flush_period_s: float
    time_source: str
    progress_period_s: float
    join_lockstep: bool = False
    plant_node: str = "/plant"


def _record_settings(v: dict[str, Any]) -> dict[str, Any]:
    topics = parse_list(v["topics"])
    for name in topics:
        if name != "*" and not name.startswith("/"):
            raise ParameterError("topics", f"topics must be absolute names (/...), got {name!r}")
    return {
        "topics": tuple(t for t in topics if t != "*"),
        "all_topics": "*" in topics,
        "time_mode": v["time_mode"],
        "queue_depth": v["queue_depth"],
        "compression": v["compression"],
        "chunk_size_bytes": v["chunk_size_bytes"],
        "flush_period_s": v["flush_period_s"],
        "time_source": v["time_source"],
        "progress_period_s": v["progress_period_s"],
    }


def validate_recorder(values: dict[str, Any]) -> RecorderSettings:
    """Validate a complete recorder parameter set."""
    v = {name: spec.check(values[name]) for name, spec in RECORDER_SPECS.items()}
    return RecorderSettings(
        output=v["output"],
        join_lockstep=v["join_lockstep"],
        plant_node=v["plant_node"],
        **_record_settings(v),
    )


@dataclass(frozen=True)
class ReplaySettings:
    """A validated replay configuration."""

    bag: str
    rate: float
    topics: tuple[str, ...]
    remap: dict[str, str]
    wait_for_subscribers: int
    wait_timeout_s: float
    start_delay_s: float
    queue_depth: int
    exit_when_done: bool
    force: bool = False


def validate_replay(values: dict[str, Any]) -> ReplaySettings:
    """Validate a complete replay parameter set."""
    v = {name: spec.check(values[name]) for name, spec in REPLAY_SPECS.items()}
    if not v["bag"]:
        raise ParameterError("bag", "bag must name the bag directory or .mcap file to replay")
    return ReplaySettings(
        bag=v["bag"],
        rate=v["rate"],
        topics=parse_list(v["topics"]),
        remap=parse_remap(v["remap"]),
        wait_for_subscribers=v["wait_for_subscribers"],
        wait_timeout_s=v["wait_timeout_s"],
        start_delay_s=v["start_delay_s"],
        queue_depth=v["queue_depth"],
        exit_when_done=v["exit_when_done"],
        force=v["force"],
    )


@dataclass(frozen=True)
class IdentSettings:
    """A validated identification configuration."""

    chirp: ChirpSpec  # with the node's sample rate; the plant's rate is checked at start
    chirp_extra: dict[str, Any]
    quality: QualityTarget | None  # measured mode, or None (fixed n_periods)
    deflections_deg: tuple[float, ...]
    loop: str
    settle_s: float
    settle_tolerance_deg: float
    settle_timeout_s: float
    output: str
    plant_node: str
    holder_node: str
    damper_nodes: tuple[str, ...]
    graph_timeout_s: float
    restore: bool
    exit_when_done: bool
    record: RecorderSettings


def chirp_for(values: dict[str, Any], sample_rate_hz: float) -> tuple[ChirpSpec, dict[str, Any]]:
    """The chirp of a (validated) ident parameter set at a sample rate, and its extra keys."""
    name = values["input"]
    extra: dict[str, Any] = {}
    if name == "F":
        amplitude = coil_force_n(values["coil_current_a"], values["force_constant_n_per_a"])
        extra = {
            "coil_current_a": values["coil_current_a"],
            "force_constant_n_per_a": values["force_constant_n_per_a"],
        }
    elif name == "M":
        amplitude = values["torque_amplitude_nm"]
    else:
        amplitude = values["voltage_amplitude_v"]
    try:
        spec = ChirpSpec(
            amplitude=amplitude,
            input=name,
            sweep=values["sweep"],
            f0_hz=values["f0_hz"],
            f1_hz=values["f1_hz"],
            period_s=values["period_s"],
            n_periods=values["n_periods"],
            drop_periods=values["drop_periods"],
            sample_rate_hz=sample_rate_hz,
            sweep_margin=values["sweep_margin"],
        )
    except ChirpError as err:
        raise ParameterError("chirp", f"chirp: {err}") from None
    return spec, extra


def validate_ident(values: dict[str, Any], sample_rate_hz: float = 2000.0) -> IdentSettings:
    """Validate a complete identification parameter set."""
    v = {name: spec.check(values[name]) for name, spec in IDENT_SPECS.items()}
    spec, extra = chirp_for(v, sample_rate_hz)
    quality = quality_for(v, spec)
    dampers = parse_list(v["damper_nodes"])
    record = RecorderSettings(output=v["output"], **_record_settings(v))
    return IdentSettings(
        chirp=spec,
        chirp_extra=extra,
        quality=quality,
        deflections_deg=parse_deflections(v["deflections_deg"]),
        loop=v["loop"],
        settle_s=v["settle_s"],
        settle_tolerance_deg=v["settle_tolerance_deg"],
        settle_timeout_s=max(v["settle_timeout_s"], v["settle_s"]),
        output=v["output"],
        plant_node=v["plant_node"],
        holder_node=v["holder_node"],
        damper_nodes=dampers,
        graph_timeout_s=v["graph_timeout_s"],
        restore=v["restore"],
        exit_when_done=v["exit_when_done"],
        record=record,
    )


def quality_for(values: dict[str, Any], chirp: ChirpSpec) -> QualityTarget | None:
    """The measured-mode target of a (validated) ident parameter set, or None (fixed periods)."""
    if values["coherence_target"] == 0:
        return None
    names = parse_list(values["claim_outputs"]) or CLAIMED_OUTPUTS[chirp.input]
    unknown = [n for n in names if n not in OUTPUT_NAMES]
    if unknown:
        raise ParameterError(
            "claim_outputs",
            f"claim_outputs must name outputs among {', '.join(OUTPUT_NAMES)}, got "
            f"{', '.join(map(repr, unknown))}",
        )
    return QualityTarget(
        coherence_min=values["coherence_target"],
        band_hz=chirp.band_hz,
        channels=tuple(names),
        kept_periods=values["kept_periods"],
        settle_tolerance=values["settle_change_tolerance"],
        max_transient_periods=max(1, math.ceil(values["max_transient_s"] / chirp.period_s)),
        max_amplitude_factor=values["max_amplitude_factor"],
    )
