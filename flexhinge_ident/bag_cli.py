"""``flexhinge-bag``: record, inspect, replay and recover rosbag2 MCAP bags of the rig.

ros2cli / rosbag2 are not installable everywhere the emulator runs, so this command does what
``ros2 bag`` does for the rig's bags (which ``ros2 bag``, Foxglove, PlotJuggler and ``rosbags``
read as well)::

    flexhinge-bag info bags/example_ident              # topics, types, counts, duration
    flexhinge-bag info bags/example_ident --json
    flexhinge-bag record -o run1                        # every rig topic, until Ctrl-C / SIGTERM
    flexhinge-bag record -o run2 /rig/sensors /clock    # chosen topics; --all: the whole graph
    flexhinge-bag replay run1                           # original timing (sim time)
    flexhinge-bag replay run1 --fast --topics /rig/sensors --remap /rig/sensors:=/old/sensors
    flexhinge-bag recover run3                          # after a SIGKILL: -> run3_recovered

Exit codes: 0 success, 1 a bag that cannot be used (one line naming the file and the problem),
2 usage error.  ``record`` and ``replay`` accept ``--ros-args ...`` for the node
(``-p``, ``--params-file``, remapping).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from flexhinge_ident.bag_errors import BagError
from flexhinge_runtime.ros_args import ros_param as _p
from flexhinge_runtime.ros_args import split_ros_args

EXIT_OK, EXIT_BAG, EXIT_USAGE = 0, 1, 2
PROG = "flexhinge-bag"


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("info", help="topics, types, counts, duration of a bag")
    p.add_argument("bag", help="bag directory, its metadata.yaml, or an .mcap file")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")

    p = sub.add_parser("recover", help="rebuild a readable bag from an unfinished one")
    p.add_argument("bag", help="bag directory (with or without metadata.yaml) or .mcap file")
    p.add_argument("-o", "--output", help="new bag directory (default: <bag>_recovered)")
    p.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")

    p = sub.add_parser("record", help="record rig topics until Ctrl-C / SIGTERM")
    p.add_argument("topics", nargs="*", help="topics to record (default: every rig topic)")
    p.add_argument("-o", "--output", help="bag directory to create (default: rig_<date>-<time>)")
    p.add_argument("-a", "--all", action="store_true", help="every topic of the graph")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default=None, help="rig QoS")
    p.add_argument("--compression", choices=("zstd", "lz4", "none"), default=None)
    p.add_argument("--queue-depth", type=int, default=None, help="subscription depth")
    p.add_argument("--chunk-size", type=int, default=None, help="MCAP chunk size, bytes")
    p.add_argument("--flush-period", type=float, default=None, help="seconds between flushes")
    p.add_argument("--time-source", choices=("auto", "clock", "node"), default=None)
    p.add_argument("--progress", type=float, default=None, help="seconds between status lines")
    p.add_argument("--params-file", type=Path, default=None, help="ROS params file for the node")

    p = sub.add_parser("replay", help="republish a bag's topics into the running graph")
    p.add_argument("bag")
    p.add_argument("--rate", type=float, default=None, help="speed factor (1 = recorded timing)")
    p.add_argument("--fast", action="store_true", help="as fast as possible (--rate 0)")
    p.add_argument("--topics", nargs="+", default=None, help="replay only these topics")
    p.add_argument("--remap", nargs="+", default=None, metavar="FROM:=TO", help="rename topics")
    p.add_argument("--wait-for-subscribers", type=int, default=None, metavar="N")
    p.add_argument("--wait-timeout", type=float, default=None, metavar="S")
    p.add_argument("--start-delay", type=float, default=None, metavar="S")
    p.add_argument("--params-file", type=Path, default=None, help="ROS params file for the node")
    return parser


def _info(args: argparse.Namespace) -> int:
    from flexhinge_ident.bag_info import format_info, info_dict
    from flexhinge_ident.bag_reader import BagReader

    with BagReader(args.bag) as reader:
        info = reader.info()
    if args.json:
        print(json.dumps(info_dict(info), indent=2))
    else:
        print(format_info(info))
    return EXIT_OK


def _recover(args: argparse.Namespace) -> int:
    from flexhinge_ident.bag_reader import BagReader
    from flexhinge_ident.recover import recover_bag

    report = recover_bag(args.bag, args.output, compression=args.compression)
    with BagReader(report.output) as reader:  # proves the result opens
        reader.info()
    print(report.summary())
    return EXIT_OK


def _record(args: argparse.Namespace, ros_args: list[str]) -> int:
    from flexhinge_ident.recorder_node import main as recorder_main

    params: list[str] = []
    if args.output:
        out = Path(args.output)
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise BagError(out, "already exists: choose a new bag directory")
        params += _p("output", args.output)
    topics = list(args.topics) + (["*"] if args.all else [])
    if topics:
        params += _p("topics", ",".join(topics))
    for name, value in (
        ("time_mode", args.mode),
        ("compression", args.compression),
        ("queue_depth", args.queue_depth),
        ("chunk_size_bytes", args.chunk_size),
        ("flush_period_s", args.flush_period),
        ("time_source", args.time_source),
        ("progress_period_s", args.progress),
    ):
        if value is not None:
            params += _p(name, value)
    files = ["--params-file", str(args.params_file)] if args.params_file else []
    return recorder_main([PROG, "--ros-args", *files, *params, *ros_args])


def _replay(args: argparse.Namespace, ros_args: list[str]) -> int:
    from flexhinge_ident.bag_reader import BagReader
    from flexhinge_ident.replay_node import main as replay_main

    with BagReader(args.bag) as reader:  # one clear error before any ROS start-up
        in_bag = {t.name for t in reader.info().topics}
    for name in args.topics or ():
        if name not in in_bag:
            raise BagError(args.bag, f"no topic {name} in the bag; it has {', '.join(in_bag)}")
    params = _p("bag", str(args.bag))
    rate = 0.0 if args.fast else args.rate
    if rate is not None:
        params += _p("rate", float(rate))
    if args.topics:
        params += _p("topics", ",".join(args.topics))
    if args.remap:
        for item in args.remap:
            if ":=" not in item:
                print(f"{PROG}: --remap wants FROM:=TO, got {item!r}", file=sys.stderr)
                return EXIT_USAGE
        params += _p("remap", ",".join(args.remap))
    for name, value in (
        ("wait_for_subscribers", args.wait_for_subscribers),
        ("wait_timeout_s", args.wait_timeout),
        ("start_delay_s", args.start_delay),
    ):
        if value is not None:
            params += _p(name, value)
    files = ["--params-file", str(args.params_file)] if args.params_file else []
    return replay_main([PROG, "--ros-args", *files, *params, *ros_args])


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``flexhinge-bag``."""
    argv, ros_args = split_ros_args(list(sys.argv[1:] if argv is None else argv))
    args = build_parser().parse_args(argv)
    try:
        if args.command == "info":
            return _info(args)
        if args.command == "recover":
            return _recover(args)
        if args.command == "record":
            return _record(args, ros_args)
        return _replay(args, ros_args)
    except BagError as err:
        print(f"{PROG}: {err}", file=sys.stderr)
        return EXIT_BAG
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
