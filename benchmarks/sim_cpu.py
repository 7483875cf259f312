"""CPU a ``toecan sim`` process takes for its simulated wheel sensors, and its SDO round trip under a busy CPU.

Runs ``toecan sim`` (four sensors by default) as a child process on
python-can's ``udp_multicast`` interface (it crosses processes without
kernel CAN), and from this process puts them OPERATIONAL (NMT start) and
produces SYNC at ``--sync-hz`` (0: none, the sensors stay idle in
PRE-OPERATIONAL). Over a window of ``--seconds`` after a warm-up it reads the
child's user + system CPU time from ``/proc/<pid>/stat`` and counts the
TPDOs it sent (proof that it answered every SYNC). The multicast group is
a private one (``--group``), so parallel tests on the default group do not
disturb it.

Then, SYNC still running, ``--busy`` processes spin (``while True: pass``,
what issue 14's ``while :; do :; done`` did) and this process reads 0x1000
by SDO from the sensors in turn for ``--sdo-seconds``: it prints the SDO
round trips' median, p99 and maximum (a request that gets no answer within
``--sdo-timeout`` counts as that long, and is counted).

    .venv/bin/python benchmarks/sim_cpu.py [--seconds 20] [--sync-hz 100] [--rate-hz 100] [--wheels FL,FR,RL,RR]
                                           [--busy 1] [--sdo-seconds 20]

``--against TREE`` compares instead: a ``toecan sim`` of the tree at TREE (a
directory holding a ``toecan`` package, e.g. ``git archive <commit> toecan eds
dbc | tar -x -C TREE``) and one of this tree run at the same time, on two
groups that this process gives SYNC alike, for ``--rounds`` rounds with the
groups swapped each round. The machine's state changes from minute to minute
(the same tree measured 10 and 21 ms per second per sensor an hour apart), so
only a ratio measured in one window says what a change did; the two groups'
SYNCs go out in turn, so each tree takes each place equally often.

Figures, not a test: nothing here passes or fails.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time

import can
import canopen
import numpy as np

from toecan.canbus import open_bus

CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process (all its threads) so far."""
    return sum(cpu_split_s(pid))


def cpu_split_s(pid: int) -> tuple[float, float]:
    """User and system CPU seconds of a process (all its threads) so far (the system part is mostly the kernel
    delivering each udp_multicast datagram to the host's sockets)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return int(fields[11]) / CLK_TCK, int(fields[12]) / CLK_TCK


def own_cost_us(n_syncs: int = 3000, rate_hz: float = 100.0, sync_hz: float = 100.0, n_nodes: int = 1,
                cold: bool = False) -> float:
    """The simulator's own CPU per SYNC and sensor (µs): ``n_nodes`` simulated nodes in OPERATIONAL on a fake
    clock, each SYNC reading the samples due (an IMU model sample, eq. (1)), updating each node and encoding
    its two TPDOs; sending is a no-op, so the bus interface's cost is not in it (it is in the figure above).

    ``cold``: the caches evicted before each SYNC (a 32 MB array summed, a dictionary built), as in the
    real process, which sleeps 10 ms between SYNCs while the machine runs other things: the median over
    those SYNCs, what the process's own CPU is made of (a hot loop flatters Python by two to three times)."""
    from toecan.simnode import SimulatedSensorNode

    network = canopen.Network(can.Bus(interface="virtual", channel=f"sim-cpu-own-{os.getpid()}"))
    nodes = [SimulatedSensorNode(i + 1, ("FL", "FR", "RL", "RR")[i], rate_hz=rate_hz, sample_thread=False)
             for i in range(n_nodes)]
    for node in nodes:
        network.add_node(node)
    network.connect()
    network.send_message = lambda *a, **k: None  # type: ignore[method-assign]
    clock = [0.0]

    def sync() -> None:
        clock[0] += 1.0 / sync_hz
        for node in nodes:
            node._on_sync(0x80, bytearray(), 0.0)

    try:
        for node in nodes:
            node.source_time_s = lambda: clock[0]  # type: ignore[method-assign]
            node.start()
            node._on_nmt(0, bytearray([1, 0]), 0.0)  # OPERATIONAL
        for _ in range(200):
            sync()
        if cold:
            big, keys = np.ones(4_000_000), [str(i) for i in range(50_000)]
            times = []
            for _ in range(min(n_syncs, 400)):
                big.sum()
                _ = {k: len(k) for k in keys}
                c0 = time.perf_counter()
                sync()
                times.append(time.perf_counter() - c0)
            return 1e6 * float(np.median(times)) / n_nodes
        best = float("inf")
        for _ in range(3):
            c0 = time.process_time()
            for _ in range(n_syncs):
                sync()
            best = min(best, (time.process_time() - c0) / n_syncs)
        return 1e6 * best / n_nodes
    finally:
        for node in nodes:
            node.stop()
        network.disconnect()


def _start_sim(group: str, wheels: str, tree: str | None, rate_hz: float | None) -> subprocess.Popen[str]:
    """``toecan sim`` of the package in ``tree`` (None: this repository's), run from there: ``python -m`` looks
    in its working directory first, before PYTHONPATH and the installed package."""
    root = tree or os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    argv = [sys.executable, "-m", "toecan", "sim", "-i", "udp_multicast", "-c", group, "--wheels", wheels]
    child = subprocess.Popen(argv + (["--rate-hz", str(rate_hz)] if rate_hz else []),
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=root,
                             env=dict(os.environ, PYTHONPATH=root))
    assert child.stdout is not None
    ready = child.stdout.readline()
    if "up on" not in ready:
        child.kill()
        raise RuntimeError(f"toecan sim ({tree or 'this tree'}) did not start: {ready}{child.stdout.read()}")
    threading.Thread(target=lambda: [None for _ in child.stdout], daemon=True).start()  # type: ignore[union-attr]
    return child


def paired(args: argparse.Namespace) -> int:
    """``--against``: both trees' simulators at once, per round the CPU of each and the ratio this / that."""
    import ipaddress

    if args.sync_hz <= 0:
        print("--against needs SYNC (--sync-hz > 0)", file=sys.stderr)
        return 2
    n_wheels = len(args.wheels.split(","))
    first = ipaddress.ip_address(args.group)
    groups = (args.group, str(first + 1 if first + 1 in ipaddress.ip_network("ff00::/8" if first.version == 6
                                                                          else "224.0.0.0/4") else first - 1))
    networks = [canopen.Network(open_bus(interface="udp_multicast", channel=g)) for g in groups]
    ratios: list[list[float]] = [[], []]
    print(f"toecan sim --wheels {args.wheels}, SYNC {args.sync_hz:g} Hz, {args.seconds:g} s windows: "
          f"{args.against} (that) against this tree (this), at the same time")
    try:
        for n in networks:
            n.connect()
        for r in range(args.rounds):
            place = r % 2  # the group of this tree: swapped each round
            trees = [os.path.abspath(args.against), None] if place else [None, os.path.abspath(args.against)]
            children: list[subprocess.Popen[str]] = []
            try:
                children += [_start_sim(g, args.wheels, t, args.rate_hz) for g, t in zip(groups, trees)]
                for n in networks:
                    n.send_message(0x000, b"\x01\x00")
                    n.sync.start(1.0 / args.sync_hz)
                time.sleep(args.warmup)
                c0 = [cpu_s(c.pid) for c in children]
                time.sleep(args.seconds)
                c1 = [cpu_s(c.pid) for c in children]
                for n in networks:
                    n.sync.stop()
            finally:
                for c in children:
                    c.send_signal(signal.SIGTERM)
                for c in children:
                    try:
                        c.wait(timeout=30)
                    except subprocess.TimeoutExpired:
                        c.kill()
                        c.wait()
            per = [1e3 * (b - a) / args.seconds / n_wheels for a, b in zip(c0, c1)]
            this, that = per[place], per[1 - place]
            ratios[place].append(this / that)
            print(f"  round {r + 1}: that {that:.2f}, this {this:.2f} ms per second per sensor, this / that "
                  f"{this / that:.2f} (this on group {place + 1})", flush=True)
    finally:
        for n in networks:
            n.disconnect()
    both = [float(np.median(x)) for x in ratios if x]
    print(f"  this / that: median {float(np.median(ratios[0] + ratios[1])):.2f}; per group "
          f"{', '.join(f'{x:.2f}' for x in both)}, their geometric mean {float(np.exp(np.mean(np.log(both)))):.2f}")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="measurement window (s)")
    ap.add_argument("--warmup", type=float, default=3.0, help="seconds after the readiness line before measuring")
    ap.add_argument("--sync-hz", type=float, default=100.0, help="SYNC rate; 0 = no SYNC, sensors idle")
    ap.add_argument("--rate-hz", type=float, default=None, help="IMU rate passed to toecan sim (default the grade's)")
    ap.add_argument("--wheels", default="FL,FR,RL,RR")
    ap.add_argument("--group", default="239.74.163.91", help="udp_multicast group of this run")
    ap.add_argument("--busy", type=int, default=1, help="busy processes during the SDO measurement")
    ap.add_argument("--sdo-seconds", type=float, default=20.0, help="SDO measurement window (s); 0: none")
    ap.add_argument("--sdo-timeout", type=float, default=2.0, help="SDO response timeout (s)")
    ap.add_argument("--against", metavar="TREE", help="compare with the toecan package in TREE, run at the same time")
    ap.add_argument("--rounds", type=int, default=6, help="rounds of --against (groups swapped each round)")
    args = ap.parse_args()
    if args.against:
        return paired(args)

    try:
        child = _start_sim(args.group, args.wheels, None, args.rate_hz)
    except RuntimeError as exc:
        print(exc, file=sys.stderr)
        return 1
    counts = {"tpdo": 0}
    n_wheels = len(args.wheels.split(","))
    node_ids = list(range(1, n_wheels + 1))  # toecan sim's default ids FL=1 FR=2 RL=3 RR=4
    # group-isolated (toecan.canbus): a plain python-can bus hears every group joined on its port on this host,
    # other runs' traffic included
    network = canopen.Network(open_bus(interface="udp_multicast", channel=args.group))
    busy: list[subprocess.Popen[bytes]] = []
    rtts: list[float] = []
    timeouts = 0
    failures: dict[str, int] = {}

    def count(msg: can.Message) -> None:
        if 0x181 <= msg.arbitration_id <= 0x2FF:
            counts["tpdo"] += 1

    network.listeners.append(count)  # type: ignore[arg-type]
    network.connect()
    try:
        if args.sync_hz > 0:
            network.send_message(0x000, b"\x01\x00")  # NMT start all
            network.sync.start(1.0 / args.sync_hz)
        time.sleep(args.warmup)
        (u0, s0), n0, t0 = cpu_split_s(child.pid), counts["tpdo"], time.monotonic()
        time.sleep(args.seconds)
        (u1, s1), n1, t1 = cpu_split_s(child.pid), counts["tpdo"], time.monotonic()
        c0, c1 = u0 + s0, u1 + s1
        if args.sdo_seconds > 0:
            remotes = [network.add_node(canopen.RemoteNode(i, canopen.ObjectDictionary())) for i in node_ids]
            for r in remotes:
                r.sdo.RESPONSE_TIMEOUT = args.sdo_timeout
                r.sdo.MAX_RETRIES = 1  # one attempt (canopen: 0 retries forever)
            busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.busy)]
            time.sleep(1.0)
            end = time.monotonic() + args.sdo_seconds
            while time.monotonic() < end:
                for r in remotes:
                    a = time.monotonic()
                    try:
                        r.sdo.upload(0x1000, 0)
                    except canopen.SdoCommunicationError as exc:
                        timeouts += 1
                        failures[str(exc)] = failures.get(str(exc), 0) + 1
                    rtts.append(time.monotonic() - a)
                    time.sleep(0.02)
        if args.sync_hz > 0:
            network.sync.stop()
    finally:
        for b in busy:
            b.kill()
            b.wait()
        try:
            network.disconnect()
        finally:  # the simulator ends whatever happened here (a failure above left it running before)
            child.send_signal(signal.SIGTERM)
            child.wait(timeout=30)
    wall = t1 - t0
    syncs = args.sync_hz * wall
    print(f"toecan sim --wheels {args.wheels} --rate-hz {args.rate_hz or 'default'}, SYNC {args.sync_hz:g} Hz, "
          f"{wall:.1f} s window")
    print(f"  CPU {c1 - c0:.2f} s = {100 * (c1 - c0) / wall:.1f} % of one core "
          f"({1e3 * (c1 - c0) / wall / n_wheels:.2f} ms per second per sensor; user {1e3 * (u1 - u0) / wall / n_wheels:.2f}, "
          f"system {1e3 * (s1 - s0) / wall / n_wheels:.2f})")
    if syncs:
        print(f"  TPDOs received {n1 - n0} of {2 * n_wheels * syncs:.0f} expected "
              f"({(n1 - n0) / (2 * n_wheels * syncs):.1%}; udp_multicast may drop some)")
    own = own_cost_us(rate_hz=args.rate_hz or 100.0, sync_hz=args.sync_hz or 100.0)
    cold = own_cost_us(rate_hz=args.rate_hz or 100.0, sync_hz=args.sync_hz or 100.0, n_nodes=n_wheels, cold=True)
    print(f"  the simulator's own cost (sample, eq. (1), node update, two TPDOs encoded; no bus): {own:.0f} µs "
          f"per SYNC and sensor hot = {own * (args.sync_hz or 100.0) / 1e3:.1f} ms per second per sensor at "
          f"{args.sync_hz or 100.0:g} Hz SYNC; {cold:.0f} µs with the caches evicted before each SYNC "
          f"({n_wheels} sensors, as in the process)")
    if rtts:
        ms = 1e3 * np.array(rtts)
        print(f"  SDO round trip with {args.busy} busy process(es) beside it, {len(ms)} uploads of 0x1000: "
              f"median {np.median(ms):.1f} ms, p99 {np.percentile(ms, 99):.1f} ms, max {ms.max():.1f} ms, "
              f"{timeouts} failed {failures or ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
