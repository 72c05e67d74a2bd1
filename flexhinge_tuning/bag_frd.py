"""Measured FRFs from identification bags, for tuning on measured data (``flexhinge-tune --bags``).

An identification bag (``flexhinge-ident``) holds the samples the plant latched
(``/rig/sensors``), the actuator values it applied (``/rig/applied``) and, per deflection, the
chirp it played (``/ident/excitation_definition``).  The bag is read with the ``mcap`` package
(rosbag2's MCAP storage; the loop messages decoded by the project's CDR codec, the definition by
``mcap_ros2``), and each chirp is turned into an FRF estimate by `estimate_frf` (H1 over the
kept periods).  The estimates of several bags (one per excited input: F, V1a, V2a) are joined
per deflection with `assemble_frd` into the multi-input data `FrdSource` tunes on.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flexhinge_tuning.errors import TuningInputError
from flexhinge_tuning.frf import (
    INPUT_NAMES,
    FrfEstimate,
    PeriodicExcitation,
    assemble_frd,
    estimate_frf,
)

__all__ = ["IdentRecord", "frd_from_bags", "frf_at_each_deflection", "ident_bags", "read_ident_bag"]

SENSORS, APPLIED, DEFINITION = "/rig/sensors", "/rig/applied", "/ident/excitation_definition"
#: ident input name -> column of the applied-actuator row (torque, force, v1a, v2a)
_APPLIED_COLUMN = {"M": 0, "F": 1, "V1a": 2, "V2a": 3}
_OUTPUTS = ("theta", "z1", "z2", "V1b", "V2b")
#: the inputs a damper tuning needs: the disturbance and both piezo actuators
TUNING_INPUTS = ("F", "V1a", "V2a")


@dataclass
class IdentRecord:
    """The decoded series of one identification bag, keyed by plant step."""

    sensors: dict[int, tuple[float, ...]]
    applied: dict[int, tuple[float, ...]]
    definitions: list[dict[str, Any]]
    faults: set[int] = field(default_factory=set)
    #: why the plant tripped during the run (the bag's custom data ``plant_fault``), or ""
    trip_cause: str = ""


def ident_bags(paths: Iterable[str | Path]) -> list[Path]:
    """The bag folders named by ``paths``: bags themselves, or folders holding bags."""
    bags: list[Path] = []
    for given in paths:
        path = Path(given)
        if (path / "metadata.yaml").is_file():
            bags.append(path)
        elif path.is_dir():
            inner = sorted(p for p in path.iterdir() if (p / "metadata.yaml").is_file())
            if not inner:
                raise TuningInputError(
                    f"{path}: neither a bag (no metadata.yaml) nor a folder of bags"
                )
            bags += inner
        else:
            raise TuningInputError(f"{path}: no such bag folder")
    return bags


def read_ident_bag(path: str | Path) -> IdentRecord:
    """Sensor samples, applied actuator values and chirp definitions of an identification bag.

    One pass over the bag's chunks that builds only the messages of those three topics
    (`msg_schemas.bag_scan`); the samples are decoded by their fixed layout
    (`msg_schemas.codec.LoopCodec`), the definitions by the bag's own schema (``mcap_ros2``).

    Raises
    ------
    TuningInputError
        If the folder holds no readable MCAP file.
    """
    from flexhinge_msgs.msg import ActuatorSample, SensorSample
    from mcap.exceptions import McapError
    from mcap.reader import SeekingReader
    from mcap_ros2.decoder import DecoderFactory

    from msg_schemas.bag_scan import SCAN_ERRORS, channel_messages
    from msg_schemas.codec import LoopCodec

    files = sorted(Path(path).glob("*.mcap"))
    if not files:
        raise TuningInputError(f"{path}: the bag has no .mcap file")
    sensor_codec, applied_codec = LoopCodec(SensorSample), LoopCodec(ActuatorSample)
    record = IdentRecord({}, {}, [])
    for file in files:
        try:
            with open(file, "rb") as f:
                summary = SeekingReader(f).get_summary()
                if summary is None:
                    raise McapError("no summary section (not indexed)")
                topic_of = {
                    cid: c.topic
                    for cid, c in summary.channels.items()
                    if c.topic in (SENSORS, APPLIED, DEFINITION)
                }
                decode_definition = None
                for message in channel_messages(f, summary.chunk_indexes, topic_of):
                    topic, data = topic_of[message.channel_id], message.data
                    if topic == SENSORS:
                        _, _, step, status, *values = sensor_codec.decode(data)
                        record.sensors.setdefault(step, tuple(values))
                        if status & SensorSample.STATUS_FAULT:
                            record.faults.add(step)
                    elif topic == APPLIED:
                        _, _, step, *values = applied_codec.decode(data)
                        record.applied.setdefault(step, tuple(values[:4]))
                    else:
                        if decode_definition is None:
                            channel = summary.channels[message.channel_id]
                            schema = summary.schemas[channel.schema_id]
                            decode_definition = DecoderFactory().decoder_for("cdr", schema)
                        record.definitions.append(json.loads(decode_definition(data).data))
        except (*SCAN_ERRORS, OSError, KeyError) as err:
            raise TuningInputError(
                f"{file}: cannot be read as a bag ({err}); try flexhinge-bag recover"
            ) from None
    return record


def frf_at_each_deflection(record: IdentRecord, sample_rate_hz: float) -> dict[float, FrfEstimate]:
    """H1 estimates from the applied input to every output, one per chirp in the bag.

    The input is the actuator value the plant applied (controller command + chirp, after
    saturation) over step ``k``; the response is the sample latched at the end of that step.
    """
    if not record.definitions:
        raise TuningInputError(
            "the bag has no /ident/excitation_definition: not an identification bag (no "
            "excitation to estimate from)"
        )
    estimates: dict[float, FrfEstimate] = {}
    for definition in record.definitions:
        start = int(definition["start_step"])
        n = int(definition["period_samples"]) * int(definition["n_periods"])
        steps = range(start, start + n)
        for topic, series, first in (
            (APPLIED, record.applied, start),
            (SENSORS, record.sensors, start + 1),
        ):
            missing = [k for k in range(first, first + n) if k not in series]
            if missing:
                raise TuningInputError(
                    f"the bag lacks {topic} for {len(missing)} of the {n} steps of the chirp at "
                    f"{definition['deflection_deg']:g} deg (first missing: step {missing[0]})"
                )
        column = _APPLIED_COLUMN[definition["input"]]
        u = np.array([record.applied[k][column] for k in steps])
        y = np.array([record.sensors[k + 1] for k in steps])
        excitation = PeriodicExcitation.from_chirp_definition(definition, first_step=start)
        estimates[float(definition["deflection_deg"])] = estimate_frf(
            u,
            y,
            sample_rate_hz,
            excitation,
            input_name=definition["input"],
            output_names=_OUTPUTS,
        )
    return estimates


def frd_from_bags(
    paths: Sequence[str | Path],
    inputs: Sequence[str] = TUNING_INPUTS,
    deflections_deg: Sequence[float] | None = None,
) -> dict[float, FrfEstimate]:
    """Per deflection, one multi-input FRF estimate joined from identification bags.

    Parameters
    ----------
    paths : sequence of str or Path
        Bag folders, or folders of bags (e.g. one bag per excited input F, V1a, V2a).
    inputs : sequence of str
        Inputs every deflection needs (default F, V1a, V2a: what tuning the dampers needs).
    deflections_deg : sequence of float, optional
        Only these of the bags' deflections (default: every one they hold).

    Returns
    -------
    dict of float to FrfEstimate
        Deflection (deg) -> estimate with the inputs M, F, V1a, V2a (a column not excited is
        NaN), ready for `FrdSource`.

    Raises
    ------
    TuningInputError
        A bag that is not an identification bag, two bags exciting one input at one deflection,
        or a deflection without one of ``inputs``.
    """
    by_deflection: dict[float, dict[str, FrfEstimate]] = {}
    for bag in ident_bags(paths):
        record = read_ident_bag(bag)
        if not record.definitions:
            raise TuningInputError(
                f"{bag}: no /ident/excitation_definition: not an identification bag"
            )
        rates = {float(d["sample_rate_hz"]) for d in record.definitions}
        for deg, estimate in frf_at_each_deflection(record, rates.pop()).items():
            (excited,) = estimate.input_names
            per_input = by_deflection.setdefault(deg, {})
            if excited in per_input:
                raise TuningInputError(
                    f"{bag}: a second identification of {excited} at {deg:g} deg"
                )
            per_input[excited] = estimate
    wanted = None if deflections_deg is None else {float(d) for d in deflections_deg}
    return {
        deg: _joined(deg, per_input, inputs)
        for deg, per_input in sorted(by_deflection.items())
        if wanted is None or deg in wanted
    }


def _joined(deg: float, per_input: Mapping[str, FrfEstimate], inputs: Sequence[str]) -> FrfEstimate:
    missing = [name for name in inputs if name not in per_input]
    if missing:
        raise TuningInputError(
            f"{deg:g} deg: no bag excites {', '.join(missing)} (tuning needs {', '.join(inputs)})"
        )
    name = f"bags_{deg:g}_deg".replace(".", "p")  # python-control names may not hold '.'
    return assemble_frd(per_input, inputs=INPUT_NAMES, require_all=False, name=name)
