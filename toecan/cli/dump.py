"""``toecan dump``: candump-style view of a bus or a log, with the CANopen and DBC meaning of each frame."""

from __future__ import annotations

import argparse
import signal
from typing import Any

from toecan.cli.common import (
    EXIT_USAGE,
    UsageError,
    add_bus_arguments,
    bus_kwargs_from_args,
    check_interface,
    fail,
    positive_int,
    stop_on_signals,
)

_EPILOG = """\
sources: a candump -L log (.log), candump text (any other name; '-' = stdin,
in the default view with or without -t/-a), python-can logs by extension
(.asc .blf .csv .db .mf4 .trc), each also gzip-compressed (.gz); their
interfaces are named as candump would (python-can's channel 0 = can0). Without
a file, the live bus: -i/--interface, -c/--channel (as toecan sim and master
take them, and python-can's own tools), or python-can's configuration
(~/.canrc, can.ini, CAN_INTERFACE, CAN_CHANNEL, CAN_BITRATE).

filters (candump's): 123:7FF passes ids with id & 7FF == 123, 123~7FF the
others, #MASK error frames of those classes, j makes all filters required
(default: any). Several per -F, comma-separated, or several -F.

output: the default view is candump's line, then '  :: ' and the meaning
(cantools decode still reads it). -L prints candump's log form only (canplayer,
cantools and python-can read it; a well-formed input line is copied byte for
byte); its summary goes to stderr. After a file the summary follows unless
--no-summary; --no-decode prints frames only.

bad input: a malformed line (or a damaged ASC/TRC/CSV record) is reported on
stderr with its line number and skipped, also a line of megabytes; timestamps
need candump's six fraction digits. An input with lines but not one CAN frame
(prose, the wrong file) is not a CAN log: exit status 1. An empty file is a log
of an idle bus: 0 frames, exit status 0.

exit status: 0 done (malformed lines skipped, see above), 1 runtime failure
(not a CAN log, truncated, unreadable, the bus cannot open or fails), 2 usage
(bad options, unreadable --dbc/--eds), 130 interrupted (Ctrl-C; SIGTERM on a
live bus): the summary is still printed.

examples:
  toecan dump candump-2024-05-01.log            meaning of every frame, then the summary
  toecan dump --summary --bitrate 250000 bus.log.gz
  candump -L vcan0 | toecan dump -               live, through candump
  toecan dump -i socketcan -c vcan0 -F 181:7FF,281:7FF
  toecan dump -i virtual -c toecan --duration 10   the bus of toecan sim -i virtual -c toecan
  toecan dump -L --no-decode -F 700~780 in.log > no-heartbeats.log
"""


def _node_id(text: str) -> int:
    try:
        value = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"node id {text!r} is not a number") from None
    if not 1 <= value <= 127:
        raise argparse.ArgumentTypeError(f"node id must be 1..127, got {text!r}")
    return value


def _pair(text: str, what: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key or not value:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return key, value


def _node_name(text: str) -> tuple[int, str]:
    name, node = _pair(text, "NAME=ID (e.g. FL=5)")
    return _node_id(node), name


def _eds(text: str) -> tuple[int, str]:
    node, path = _pair(text, "ID=FILE (e.g. 5=eds/toe_sensor.eds)")
    return _node_id(node), path


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return value


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "dump",
        help="candump-style view of a bus or a log, with CANopen and DBC meaning",
        description="Show CAN frames like candump, each with its CANopen meaning (service, node, NMT, "
                    "EMCY, SDO with EDS names, PDO signals from the DBC), and a per-node summary "
                    "with the bus load.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("source", nargs="?", help="log file, or - for stdin (default: the live bus)")
    add_bus_arguments(p, fd=True,
                      channel_help="python-can channel, e.g. vcan0, or candump's vcan0,123:7FF,... with filters",
                      bitrate_help="bit rate: given to a live bus, and the bus load's (default 500000)")
    bus = p.add_argument_group("live bus: when to stop")
    bus.add_argument("-T", dest="idle_ms", type=positive_int, metavar="MSECS",
                     help="stop after MSECS without a frame (as candump -T)")
    bus.add_argument("--duration", type=_positive_float, metavar="SECONDS", help="stop after SECONDS")
    view = p.add_argument_group("view (candump's options)")
    view.add_argument("-F", "--filter", action="append", default=[], metavar="FILTERS",
                      help="candump filters: ID:MASK, ID~MASK, #ERRMASK, j (comma-separated; repeatable)")
    view.add_argument("-t", dest="timestamps", choices=("a", "d", "z", "A"),
                      help="timestamps: (a)bsolute, (d)elta, (z)ero, (A)bsolute with date")
    view.add_argument("-a", dest="ascii", action="store_true", help="add the payload as ASCII")
    view.add_argument("-L", dest="log_format", action="store_true",
                      help="candump's log form only (for canplayer, cantools, python-can)")
    view.add_argument("-n", dest="count", type=positive_int, metavar="COUNT", help="stop after COUNT frames")
    view.add_argument("--color", choices=("auto", "always", "never"), default="auto",
                      help="colour the meaning (auto: on a terminal only)")
    meaning = p.add_argument_group("meaning")
    meaning.add_argument("--no-decode", dest="decode", action="store_false",
                         help="frames only: no meaning, no summary (fastest)")
    meaning.add_argument("--json", action="store_true", help="one JSON object per frame")
    meaning.add_argument("--dbc", action="append", metavar="FILE",
                         help="DBC file for PDOs and other frames (repeatable; default: the project's dbc/toecan.dbc)")
    meaning.add_argument("--eds", action="append", type=_eds, default=[], metavar="ID=FILE",
                         help="EDS for a node's SDO object names (repeatable; wheels and master have defaults)")
    meaning.add_argument("--node", action="append", type=_node_name, default=[], metavar="NAME=ID",
                         help="name a node, e.g. FL=5 (repeatable; default FL=1 FR=2 RL=3 RR=4 master=16)")
    meaning.add_argument("--no-canopen", dest="canopen", action="store_false",
                         help="decode by the DBC only (a bus that is not CANopen)")
    summ = p.add_argument_group("summary")
    summ.add_argument("--summary", action="store_true", help="print only the summary (at the end, or on Ctrl-C)")
    summ.add_argument("--no-summary", action="store_true", help="no summary after a file")
    summ.add_argument("--stuffing", choices=("worst", "none"), default="worst",
                      help="bit stuffing the load headline assumes (default worst, as canbusload)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from toecan.dump.tool import Dump, DumpError, DumpOptions

    channel, filters = args.channel, list(args.filter)
    if channel and "," in channel:  # candump's own "vcan0,123:7FF,400:700"
        channel, _, more = channel.partition(",")
        filters.append(more)
    if args.summary and args.no_summary:
        return fail("dump", "--summary and --no-summary exclude each other", EXIT_USAGE)
    try:
        check_interface(args.interface, "interface")
        bus_config = bus_kwargs_from_args(args, bitrate=False)  # the bit rate goes on its own (the bus load's too)
    except UsageError as exc:
        return fail("dump", str(exc), EXIT_USAGE)
    options = DumpOptions(
        source=args.source,
        interface=args.interface,
        channel=channel,
        bitrate=args.bitrate,
        bus_config=bus_config,
        filters=filters,
        log_format=args.log_format,
        timestamps=args.timestamps,
        count=args.count,
        ascii=args.ascii,
        color=args.color,
        decode=args.decode,
        json=args.json,
        summary="only" if args.summary else ("none" if args.no_summary else "end"),
        stuffing=args.stuffing,
        dbc=args.dbc,
        eds=dict(args.eds),
        node_names=dict(args.node),
        canopen=args.canopen,
        idle_timeout=args.idle_ms / 1000.0 if args.idle_ms else None,
        duration=args.duration,
    )
    try:
        dump = Dump(options)
    except (DumpError, ValueError) as exc:  # options that do not fit, a bad filter, an unreadable DBC/EDS
        return fail("dump", str(exc), EXIT_USAGE)
    # like candump: SIGTERM ends a live dump as Ctrl-C does (the summary is still printed)
    signals = (signal.SIGTERM,) if options.source is None else ()
    with stop_on_signals(signals, _keyboard_interrupt):
        return dump.run()  # 0, 1 runtime failure, 130 interrupted


def _keyboard_interrupt(signame: str) -> None:
    raise KeyboardInterrupt(signame)
