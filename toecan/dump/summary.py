"""What a dump learned about the bus: per node NMT state, heartbeat period and
age, PDO rates and lost frames (sample-counter gaps), EMCY history, SDO aborts;
and the bus load at a bit rate, computed as can-utils' canbusload does.

Bus load = bits × 100 / (bit rate × seconds). A frame's bits (canbusload's
default, worst-case bit stuffing, from Linux ``can/length.h``): 55 + 10·n for a
standard data frame of n bytes, 80 + 10·n for an extended one; without
stuffing (``canbusload -i``) 47 + 8·n and 67 + 8·n. Both include the 3-bit
interframe space. Remote frames carry no data bits; CAN FD frames are counted
but not priced (canbusload does not either).

Memory stays bounded: per node and COB-ID counters, and the last few EMCYs
and aborts of each node.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

from toecan.dump.candump import EXTENDED, FD, REMOTE, ts_micros

__all__ = ["frame_bits", "BusLoad", "PdoStats", "NodeSummary", "Summary", "STUFFING_NOTE"]

_KEEP_EVENTS = 8  # EMCYs / aborts kept per node (the counts are kept in full)
# NMT states in which a node sends no PDOs (CiA 301): its counters jump, nothing is lost
_NO_PDO_STATES = ("stopped", "pre-operational")

STUFFING_NOTE = {
    "worst": "worst-case bit stuffing: 55+10n bits per standard frame, 80+10n extended (canbusload default)",
    "none": "no bit stuffing: 47+8n bits per standard frame, 67+8n extended (canbusload -i)",
}


def frame_bits(n: int, extended: bool = False, remote: bool = False, stuffing: str = "worst") -> int:
    """Bits one classic CAN frame of ``n`` data bytes occupies on the bus."""
    if remote:
        n = 0
    if stuffing == "worst":
        return (80 if extended else 55) + 10 * n
    if stuffing == "none":
        return (67 if extended else 47) + 8 * n
    raise ValueError(f"stuffing must be 'worst' or 'none', got {stuffing!r}")


class BusLoad:
    """Bits on the bus, in total and per one-second window, for both stuffing assumptions.

    Frames are counted by class (data length and flags); bits follow from the
    counts, so the per-frame work is one increment (see :meth:`adder`). The
    busiest second is found from the totals at each new second of the timestamps.
    """

    def __init__(self, bitrate: int = 500_000) -> None:
        if isinstance(bitrate, bool) or not isinstance(bitrate, int) or bitrate <= 0:
            raise ValueError(f"bit rate must be a positive integer (bit/s), got {bitrate!r}")
        self.bitrate = bitrate
        self._hist = [0] * 9  # standard data frames by data length
        self._other: dict[tuple[int, int], int] = {}  # (length, flags) -> frames, the rest
        self.first_ts: str | None = None
        self.last_ts: str | None = None
        self._window: str | None = None  # seconds text of the current window
        self._window_start_bits = 0
        self.peak_bits = 0  # worst-case bits in the busiest second
        self.peak_window: str | None = None
        self._add = self.adder()

    def _bits(self, stuffing: str) -> int:
        total = sum(count * frame_bits(n, False, False, stuffing) for n, count in enumerate(self._hist))
        for (n, flags), count in self._other.items():
            if not flags & FD:
                total += count * frame_bits(n, bool(flags & EXTENDED), bool(flags & REMOTE), stuffing)
        return total

    @property
    def bits_worst(self) -> int:
        return self._bits("worst")

    @property
    def bits_none(self) -> int:
        return self._bits("none")

    @property
    def frames(self) -> int:
        return sum(self._hist) + sum(self._other.values())

    @property
    def fd_frames(self) -> int:
        return sum(count for (n, flags), count in self._other.items() if flags & FD)

    def _count_other(self, n: int, flags: int) -> None:
        key = (n, flags & (EXTENDED | REMOTE | FD))
        self._other[key] = self._other.get(key, 0) + 1

    def _next_window(self, ts: str) -> str | None:
        """A frame whose seconds text differs from the window's: maybe a new second."""
        if self.first_ts is None:
            self.first_ts = ts
        second = ts.partition(".")[0]
        if second != self._window:
            bits = self.bits_worst
            if self._window is not None and bits - self._window_start_bits > self.peak_bits:
                self.peak_bits, self.peak_window = bits - self._window_start_bits, self._window
            self._window = second
            self._window_start_bits = bits  # adder() counts this frame after the call
        return ts[:-7] if ts[-7:-6] == "." else None

    def adder(self) -> Callable[[str | None, int, int], None]:
        """``add(ts, n, flags)`` for one frame of ``n`` data bytes with candump flags, at ``ts``."""
        hist = self._hist
        count_other = self._count_other
        next_window = self._next_window
        key: str | None = None  # ts[:-7] of the current window (for six-decimal timestamps)

        def add(ts: str | None, n: int, flags: int) -> None:
            nonlocal key
            if ts is not None:
                if ts[:-7] != key:
                    key = next_window(ts)
                self.last_ts = ts
            if flags or n > 8:
                count_other(n, flags)
            else:
                hist[n] += 1
        return add

    def add(self, ts: str | None, n: int, flags: int) -> None:
        self._add(ts, n, flags)

    @property
    def first(self) -> float | None:
        return None if self.first_ts is None else float(self.first_ts)

    @property
    def last(self) -> float | None:
        return None if self.last_ts is None else float(self.last_ts)

    @property
    def duration(self) -> float | None:
        """Seconds from the first to the last frame, from the exact microseconds of the texts."""
        if self.first_ts is None or self.last_ts is None:
            return None
        span = ts_micros(self.last_ts) - ts_micros(self.first_ts)
        return span / 1e6 if span > 0 else None

    def percent(self, stuffing: str = "worst") -> float | None:
        """Mean load over the log in %, or None without a time span."""
        duration = self.duration
        if duration is None:
            return None
        return self._bits(stuffing) * 100.0 / (self.bitrate * duration)

    def peak_percent(self) -> float | None:
        """Worst-case load of the busiest second in % (None for a log shorter than 2 s)."""
        duration = self.duration
        if duration is None or duration < 2.0:
            return None
        peak = max(self.peak_bits, self.bits_worst - self._window_start_bits)
        return peak * 100.0 / self.bitrate

    def as_dict(self) -> dict[str, Any]:
        return {"bitrate": self.bitrate, "frames": self.frames, "fd_frames": self.fd_frames,
                "bits_worst_case": self.bits_worst, "bits_no_stuffing": self.bits_none,
                "duration_s": self.duration, "load_percent_worst_case": self.percent("worst"),
                "load_percent_no_stuffing": self.percent("none"), "peak_1s_percent_worst_case": self.peak_percent()}


@dataclass
class PdoStats:
    """One COB-ID of a node (a PDO): rate, and the gaps in its sample counter.

    Updated per frame by the interpreter's compiled handler (attribute stores
    only); ``last_ts`` stays text until the rate is asked for.
    """

    service: str
    message: str | None
    count: int = 0
    first: float | None = None
    last_ts: str | None = None
    counter_bits: int = 0
    last_counter: int | None = None
    lost: int = 0  # frames missing according to the counter
    gaps: int = 0  # places where the counter jumped
    duplicates: int = 0  # the counter did not advance

    @property
    def last(self) -> float | None:
        return None if self.last_ts is None else float(self.last_ts)

    def rate_hz(self) -> float | None:
        last = self.last
        if self.count < 2 or self.first is None or last is None or last <= self.first:
            return None
        return (self.count - 1) / (last - self.first)

    def jump(self, previous: int, value: int) -> int:
        """The counter went from ``previous`` to ``value`` (not +1): returns the frames lost."""
        delta = (value - previous) & ((1 << self.counter_bits) - 1)
        if delta == 0:
            self.duplicates += 1
            return 0
        self.gaps += 1
        self.lost += delta - 1
        return delta - 1

    def counter(self, value: int) -> int:
        """Feed the sample counter of one frame; returns the frames lost before it (0 if none)."""
        previous = self.last_counter
        self.last_counter = value
        if previous is None or value == (previous + 1) & ((1 << self.counter_bits) - 1):
            return 0
        return self.jump(previous, value)


@dataclass
class NodeSummary:
    node: int
    name: str
    state: str | None = None  # NMT state of the last heartbeat
    heartbeats: int = 0
    hb_first: float | None = None
    hb_last: float | None = None
    hb_max_gap: float | None = None
    bootups: int = 0
    pdos: dict[int, PdoStats] = field(default_factory=dict)
    emcy_count: int = 0
    emcys: list[tuple[float | None, int, int, str]] = field(default_factory=list)  # (t, code, register, text)
    sdo_requests: int = 0
    sdo_responses: int = 0
    abort_count: int = 0
    aborts: list[tuple[float | None, int, int, int, str]] = field(default_factory=list)  # (t, index, sub, code, text)
    nmt_commands: list[tuple[float | None, str]] = field(default_factory=list)

    def heartbeat_period_ms(self) -> float | None:
        if self.heartbeats < 2 or self.hb_first is None or self.hb_last is None:
            return None
        return (self.hb_last - self.hb_first) * 1000.0 / (self.heartbeats - 1)


class Summary:
    """Collects what the interpreter reports and what every frame costs the bus."""

    def __init__(self, bitrate: int = 500_000, stuffing: str = "worst") -> None:
        if stuffing not in STUFFING_NOTE:
            raise ValueError(f"stuffing must be 'worst' or 'none', got {stuffing!r}")
        self.load = BusLoad(bitrate)
        self.stuffing = stuffing
        self.nodes: dict[int, NodeSummary] = {}
        self.sync_count = 0
        self.sync_first: float | None = None
        self.sync_last: float | None = None
        self.error_frames = 0
        self.malformed_lines = 0
        self.unknown_ids: dict[int, int] = {}  # frames with no meaning, by id (bounded)
        self.end_time: float | None = None  # "now" for a live bus; the last frame for a file

    # -- feeding ---------------------------------------------------------------------------

    def node(self, node: int, name: str) -> NodeSummary:
        ns = self.nodes.get(node)
        if ns is None:
            ns = self.nodes[node] = NodeSummary(node, name)
        return ns

    def pdos_paused(self, node: int | None) -> None:
        """The node (None: every node) entered a state without PDOs (stopped,
        pre-operational, a reset): its counters start afresh, the jump is no loss."""
        for ns in (self.nodes.values() if node is None else [self.nodes.get(node)]):
            if ns is not None:
                for pdo in ns.pdos.values():
                    pdo.last_counter = None

    def heartbeat(self, node: int, name: str, t: float | None, state: str, bootup: bool) -> None:
        ns = self.node(node, name)
        ns.state = state
        if bootup or state in _NO_PDO_STATES:
            self.pdos_paused(node)  # a rebooted, stopped or pre-operational node sends no PDOs
        if bootup:
            ns.bootups += 1
            return
        ns.heartbeats += 1
        if t is not None:
            if ns.hb_last is not None:
                gap = t - ns.hb_last
                if ns.hb_max_gap is None or gap > ns.hb_max_gap:
                    ns.hb_max_gap = gap
            if ns.hb_first is None:
                ns.hb_first = t
            ns.hb_last = t

    def pdo(self, node: int, name: str, cob_id: int, service: str, message: str | None,
            counter_bits: int) -> PdoStats:
        """The statistics object of one PDO (the caller updates it per frame: cheap)."""
        ns = self.node(node, name)
        stats = ns.pdos.get(cob_id)
        if stats is None:
            stats = ns.pdos[cob_id] = PdoStats(service, message, counter_bits=counter_bits)
        return stats

    def emcy(self, node: int, name: str, t: float | None, code: int, register: int, text: str) -> None:
        ns = self.node(node, name)
        ns.emcy_count += 1
        ns.emcys.append((t, code, register, text))
        if len(ns.emcys) > _KEEP_EVENTS:
            del ns.emcys[0]

    def sdo(self, node: int, name: str, request: bool) -> None:
        ns = self.node(node, name)
        if request:
            ns.sdo_requests += 1
        else:
            ns.sdo_responses += 1

    def sdo_abort(self, node: int, name: str, t: float | None, index: int, sub: int, code: int,
                  text: str) -> None:
        ns = self.node(node, name)
        ns.abort_count += 1
        ns.aborts.append((t, index, sub, code, text))
        if len(ns.aborts) > _KEEP_EVENTS:
            del ns.aborts[0]

    def nmt(self, node: int, name: str, t: float | None, command: str) -> None:
        ns = self.node(node, name)
        ns.nmt_commands.append((t, command))
        if len(ns.nmt_commands) > _KEEP_EVENTS:
            del ns.nmt_commands[0]

    def sync(self, t: float | None) -> None:
        self.sync_count += 1
        if t is not None:
            if self.sync_first is None:
                self.sync_first = t
            self.sync_last = t

    def unknown(self, can_id: int) -> None:
        if can_id in self.unknown_ids or len(self.unknown_ids) < 256:
            self.unknown_ids[can_id] = self.unknown_ids.get(can_id, 0) + 1

    # -- reading -----------------------------------------------------------------------------

    def _end(self) -> float | None:
        return self.end_time if self.end_time is not None else self.load.last

    def sync_rate_hz(self) -> float | None:
        if self.sync_count < 2 or self.sync_first is None or self.sync_last is None \
                or self.sync_last <= self.sync_first:
            return None
        return (self.sync_count - 1) / (self.sync_last - self.sync_first)

    def _rel(self, t: float | None) -> str:
        if t is None or self.load.first is None:
            return "?"
        return f"+{t - self.load.first:.3f} s"

    def render(self) -> str:
        """The summary as text, one block per node."""
        load = self.load
        lines = []
        span = f", {load.duration:.3f} s" if load.duration is not None else ""
        lines.append(f"== summary: {load.frames} frames{span}"
                     + (f", {self.malformed_lines} malformed lines skipped" if self.malformed_lines else "")
                     + " ==")
        worst, none, peak = load.percent("worst"), load.percent("none"), load.peak_percent()
        if worst is None:
            lines.append(f"bus load @ {load.bitrate} bit/s: n/a (no time span)")
        else:
            main, other = (worst, none) if self.stuffing == "worst" else (none, worst)
            other_name = "without stuffing" if self.stuffing == "worst" else "worst-case stuffing"
            text = f"bus load @ {load.bitrate} bit/s: {main:.1f} % mean"
            if peak is not None and self.stuffing == "worst":
                text += f", {peak:.1f} % in the busiest second"
            text += f" ({other_name}: {other:.1f} %)"
            lines.append(text)
        lines.append(f"  assuming {STUFFING_NOTE[self.stuffing]}"
                     + (f"; {load.fd_frames} CAN FD frames not priced" if load.fd_frames else ""))
        sync_rate = self.sync_rate_hz()
        if self.sync_count:
            lines.append(f"SYNC: {self.sync_count} frames" + (f", {sync_rate:.1f} Hz" if sync_rate else ""))
        if self.error_frames:
            lines.append(f"error frames: {self.error_frames}")
        end = self._end()
        for node in sorted(self.nodes):
            ns = self.nodes[node]
            head = f"node {node} ({ns.name}): " if ns.name != f"node {node}" else f"node {node}: "
            head += ns.state or "no heartbeat seen"
            details = []
            period = ns.heartbeat_period_ms()
            if period is not None:
                details.append(f"heartbeat every {period:.1f} ms")
                if ns.hb_max_gap is not None and period > 0 and ns.hb_max_gap > 1.5 * period / 1000.0:
                    details.append(f"longest gap {ns.hb_max_gap * 1000.0:.0f} ms")
            if ns.hb_last is not None and end is not None:
                details.append(f"last {end - ns.hb_last:.3f} s before the end")
            if ns.bootups:
                details.append(f"{ns.bootups} boot-up{'s' if ns.bootups > 1 else ''}")
            if details:
                head += f" ({', '.join(details)})"
            lines.append(head)
            for cob in sorted(ns.pdos):
                p = ns.pdos[cob]
                rate = p.rate_hz()
                text = f"  {p.service:<6}{cob:03X} {p.message or '':<16} {p.count:>8} frames"
                text += f" {rate:7.1f} Hz" if rate is not None else "       - Hz"
                if p.counter_bits:
                    if p.gaps or p.duplicates:
                        text += f"  counter: {p.lost} lost in {p.gaps} gap{'s' if p.gaps != 1 else ''}"
                        if p.duplicates:
                            text += f", {p.duplicates} repeated"
                    else:
                        text += "  counter: no gaps"
                lines.append(text)
            if ns.emcy_count:
                shown = "; ".join(f"{self._rel(t)} 0x{code:04X} {text} (register 0x{reg:02X})"
                                  for t, code, reg, text in ns.emcys)
                more = f" (last {len(ns.emcys)})" if ns.emcy_count > len(ns.emcys) else ""
                lines.append(f"  EMCY  {ns.emcy_count}{more}: {shown}")
            if ns.sdo_requests or ns.sdo_responses or ns.abort_count:
                text = f"  SDO   {ns.sdo_requests} requests, {ns.sdo_responses} responses, {ns.abort_count} aborts"
                if ns.aborts:  # the same abort again and again is one entry with a count
                    groups: dict[tuple[int, int, int, str], list[float | None]] = {}
                    for t, index, sub, code, why in ns.aborts:
                        groups.setdefault((index, sub, code, why), []).append(t)
                    text += ": " + "; ".join(
                        f"{index:04X}:{sub:02X} 0x{code:08X} {why}"
                        + (f" \u00d7{len(times)}, last {self._rel(times[-1])}" if len(times) > 1
                           else f" at {self._rel(times[-1])}")
                        for (index, sub, code, why), times in groups.items())
                lines.append(text)
            if ns.nmt_commands:
                lines.append("  NMT   " + "; ".join(f"{self._rel(t)} {c}" for t, c in ns.nmt_commands))
        if self.unknown_ids:
            top = sorted(self.unknown_ids.items(), key=lambda kv: -kv[1])[:8]
            lines.append("other ids: " + ", ".join(f"{i:03X} ×{n}" for i, n in top))
        return "\n".join(lines)

    def as_dict(self) -> dict[str, Any]:
        end = self._end()
        nodes = {}
        for node in sorted(self.nodes):
            ns = self.nodes[node]
            nodes[str(node)] = {
                "name": ns.name, "nmt_state": ns.state, "heartbeats": ns.heartbeats,
                "heartbeat_period_ms": ns.heartbeat_period_ms(),
                "heartbeat_age_s": (end - ns.hb_last) if (end is not None and ns.hb_last is not None) else None,
                "heartbeat_max_gap_s": ns.hb_max_gap, "bootups": ns.bootups,
                "pdos": {f"{cob:03X}": {"service": p.service, "message": p.message, "frames": p.count,
                                        "rate_hz": p.rate_hz(), "lost": p.lost, "gaps": p.gaps,
                                        "duplicates": p.duplicates, "has_counter": bool(p.counter_bits)}
                         for cob, p in sorted(ns.pdos.items())},
                "emcy_count": ns.emcy_count,
                "emcy": [{"t": t, "code": code, "register": reg, "text": text} for t, code, reg, text in ns.emcys],
                "sdo_requests": ns.sdo_requests, "sdo_responses": ns.sdo_responses,
                "sdo_abort_count": ns.abort_count,
                "sdo_aborts": [{"t": t, "index": i, "subindex": s, "code": c, "text": x}
                               for t, i, s, c, x in ns.aborts],
                "nmt_commands": [{"t": t, "command": c} for t, c in ns.nmt_commands],
            }
        return {"bus": self.load.as_dict(), "stuffing": STUFFING_NOTE[self.stuffing],
                "sync_frames": self.sync_count, "sync_rate_hz": self.sync_rate_hz(),
                "error_frames": self.error_frames, "malformed_lines": self.malformed_lines,
                "nodes": nodes, "other_ids": {f"{i:03X}": n for i, n in self.unknown_ids.items()}}
