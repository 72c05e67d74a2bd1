"""Reading an identification bag: `flexhinge_tuning.bag_frd.read_ident_bag` (one pass over the
chunks by `msg_schemas.bag_scan`) against the same result from the mcap library's own
``iter_messages`` (the baseline: every record built, log-time ordered, as the reader did before).

    python benchmarks/bag_read.py [BAG] [--repeat 5]

Without ``BAG`` it records one: a four-deflection F chirp of the main job's length (3 x 1 s
periods after 1.5 s of settling at each deflection) on the lockstep graph.  Both readers must
return identical samples and definitions; the medians of ``--repeat`` runs each are printed,
the last line ``key=value``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def _library_read(path: Path):
    """The baseline: what ``read_ident_bag`` returns, through ``mcap.reader.iter_messages``."""
    import json

    from flexhinge_msgs.msg import ActuatorSample, SensorSample
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from flexhinge_tuning.bag_frd import APPLIED, DEFINITION, SENSORS, IdentRecord
    from msg_schemas.codec import LoopCodec

    sensor_codec, applied_codec = LoopCodec(SensorSample), LoopCodec(ActuatorSample)
    record = IdentRecord({}, {}, [])
    for file in sorted(path.glob("*.mcap")):
        with open(file, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _, channel, message in reader.iter_messages(topics=[SENSORS, APPLIED]):
                if channel.topic == SENSORS:
                    _, _, step, status, *values = sensor_codec.decode(message.data)
                    record.sensors.setdefault(step, tuple(values))
                    if status & SensorSample.STATUS_FAULT:
                        record.faults.add(step)
                else:
                    _, _, step, *values = applied_codec.decode(message.data)
                    record.applied.setdefault(step, tuple(values[:4]))
            f.seek(0)
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for *_, decoded in reader.iter_decoded_messages(topics=[DEFINITION]):
                record.definitions.append(json.loads(decoded.data))
    return record


def _record_bag(folder: Path) -> Path:
    from flexhinge_bringup.experiment import identify
    from flexhinge_bringup.rig_session import RigSession

    session = RigSession(("-p", "plant:model:=rig", "-p", "plant:max_steps:=0"))
    session.spin_in_background()
    bag = folder / "open_loop_F"
    try:
        identify(
            session,
            "bench_ident_f",
            bag,
            input_name="F",
            deflections=(0.0, 2.8, 5.7, 8.5),
            loop="partially_open",
            period_s=1.0,
            n_periods=3,
            settle_s=1.5,
            log=print,
        )
    finally:
        session.close()
    return bag


def _median_s(read, path: Path, repeat: int):
    times, result = [], None
    for _ in range(repeat):
        started = time.perf_counter()
        result = read(path)
        times.append(time.perf_counter() - started)
    return statistics.median(times), result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bag", nargs="?", type=Path)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)
    from flexhinge_tuning.bag_frd import read_ident_bag

    with tempfile.TemporaryDirectory() as tmp:
        bag = args.bag or _record_bag(Path(tmp))
        size_mb = sum(f.stat().st_size for f in bag.glob("*.mcap")) / 1e6
        base_s, expected = _median_s(_library_read, bag, args.repeat)
        scan_s, got = _median_s(read_ident_bag, bag, args.repeat)
    same = (got.sensors, got.applied, got.definitions, got.faults) == (
        expected.sensors,
        expected.applied,
        expected.definitions,
        expected.faults,
    )
    print(
        f"{bag.name}: {size_mb:.1f} MB, {len(got.sensors)} samples; library iter_messages "
        f"{base_s:.2f} s, bag_scan {scan_s:.2f} s (medians of {args.repeat}); identical: {same}"
    )
    print(
        f"library_read_s={base_s:.3f} scan_read_s={scan_s:.3f} "
        f"speedup={base_s / scan_s:.1f} identical={int(same)}"
    )
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
