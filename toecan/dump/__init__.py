"""``toecan dump``: a candump-style diagnostics tool that understands CANopen and the project's DBC.

Modules, in the order data flows: ``sources`` (files, stdin, a live bus),
``candump`` (candump's line formats), ``blockscan`` (blocks of the canonical
log line checked with numpy), ``filters`` (candump's filters), ``decoder``
(fast DBC decoding), ``sdo`` (SDO protocol), ``interpret`` (CANopen meaning),
``summary`` (per node, bus load), ``cursor`` (the reading loop: lines,
blocks or frames), ``writers`` (one per output mode), ``tool`` (the API that
ties them), ``buslog`` (a realistic generated log for tests and benchmarks).
"""

from toecan.dump.candump import Frame, LineError, format_log, format_view, parse_line, parse_log_line, parse_view_line
from toecan.dump.tool import Dump, DumpError, DumpOptions, run_dump

__all__ = [
    "Dump",
    "DumpError",
    "DumpOptions",
    "run_dump",
    "Frame",
    "LineError",
    "parse_line",
    "parse_log_line",
    "parse_view_line",
    "format_log",
    "format_view",
]
