"""``AlignmentMaster``: the object an integrator embeds; it ties network, ingest, readings and procedure.

See the package docstring (``toecan.master``) for threads and data flow.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Literal

import can
import canopen

from toecan.alignment import WHEELS, AlignmentResult
from toecan.canbus import standard_frames_only
from toecan.emcy import guard_emcy_consumer
from toecan.heartbeat import guard_heartbeat_consumer
from toecan.protocol import EMCY_CODE_TEXT, NmtCommand

from .caster import CasterResult
from .config import CalibrationPlan, CasterPlan, MasterConfig
from .context import ProcedureContext
from .errors import ConfigError, NodeNotFoundError
from .events import EventKind, MasterEvent
from .ingest import Ingest, IngestStats, SampleSet
from .intrinsicstep import IntrinsicPlan, IntrinsicResult
from .operator import Operator
from .procedure import AdjustResult, CalibrationResult, Procedure, ProcedureResult, RunoutResult, ZeroResult
from .readings import LiveReading, ReadingsEngine
from .stream import Stream, Subscription
from .supervision import NodeLink, NodeSupervisor, StoredCalibration
from .sync import SyncProducer, bus_echoes_own_frames

__all__ = ["NodeInfo", "MasterStats", "AlignmentMaster", "require_link_up"]

log = logging.getLogger("toecan.master")

_STRUCT = {"B", "H", "I", "b", "h", "i", "f", "Q", "q", "d"}


def require_link_up(channel: str, sys_net: str = "/sys/class/net") -> None:
    """A SocketCAN interface must exist and be up before a reconnect counts (``OSError`` otherwise).

    Binding a CAN socket to an interface that is down succeeds, but nothing is received and every send
    fails: without this check a reconnect would be reported while the adapter is still down.
    """
    import errno
    from pathlib import Path

    flags = Path(sys_net) / channel / "flags"
    try:
        value = int(flags.read_text().strip(), 16)
    except FileNotFoundError:
        raise OSError(errno.ENODEV, f"{channel}: no such network interface") from None
    except (OSError, ValueError):
        return  # unreadable (not Linux sysfs): let the bus open decide
    if not value & 0x1:  # IFF_UP
        raise OSError(errno.ENETDOWN, f"{channel} is down")


@dataclass(frozen=True)
class NodeInfo:
    """What the master knows about one wheel sensor."""

    wheel: str
    node_id: int
    alive: bool
    configured: bool
    nmt_state: int | None
    boots: int
    bogus_boots: int
    losses: int
    calibration: StoredCalibration | None
    #: managed device: the NMT state the master asks the network's NMT master to set (0x3007 sub4/5), or None
    nmt_request: int | None = None


@dataclass(frozen=True)
class MasterStats:
    """Frame counters (ingest) and node supervision counters."""

    ingest: IngestStats
    nodes: Mapping[str, NodeInfo]
    sync_sent: int
    sample_sets_processed: int

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = self.ingest.to_dict()
        d["sync_sent"] = self.sync_sent
        d["sample_sets_processed"] = self.sample_sets_processed
        d["nodes"] = {
            w: {"node_id": n.node_id, "alive": n.alive, "configured": n.configured, "nmt_state": n.nmt_state,
                "boots": n.boots, "bogus_boots": n.bogus_boots, "losses": n.losses,
                "calibrated": bool(n.calibration and n.calibration.valid)}
            for w, n in self.nodes.items()
        }
        return d


class AlignmentMaster:
    """The alignment master on a python-can bus or an existing canopen ``Network``.

    Give either ``bus`` (the master builds a ``canopen.Network`` on it) or
    ``network`` (an integrator's network: its Notifier and listeners are
    shared, never duplicated). ``start()`` (or ``with``) hooks the ingest onto
    the Notifier, starts supervision and SYNC and, with ``wait``, returns once
    all four sensors are configured and operational. The procedure steps are
    methods; live readings come as callbacks (``on_reading``) or an iterator
    (``readings()``); events likewise (``on_event``, ``events.subscribe()``).

    ``sync_mode``: how epochs are delimited (see ``toecan.master.ingest``):
    "auto" observes the SYNC frames when the bus returns the master's own
    frames (SocketCAN, ``receive_own_messages``) or when another device
    produces SYNC (``sync_hz=0``), and marks them at send time otherwise.
    """

    def __init__(
        self,
        bus: can.BusABC | None = None,
        *,
        network: canopen.Network | None = None,
        config: MasterConfig | None = None,
        operator: Operator | None = None,
        sync_mode: Literal["auto", "observed", "marked"] = "auto",
        own_bus: bool = False,
        reopen: Callable[[], can.BusABC] | None = None,
    ) -> None:
        if (bus is None) == (network is None):
            raise ConfigError("give either a python-can bus or a canopen Network (exactly one)")
        if network is not None and network.bus is None:
            raise ConfigError("the canopen Network has no bus: connect it first (network.connect(...))")
        if sync_mode not in ("auto", "observed", "marked"):
            raise ConfigError(f"sync_mode must be 'auto', 'observed' or 'marked', got {sync_mode!r}")
        self.config = config if config is not None else MasterConfig()
        self.network: canopen.Network = network if network is not None else canopen.Network(bus)
        self.bus: can.BusABC = self.network.bus  # type: ignore[assignment]
        self._own_bus = own_bus
        #: Opens the bus again after it went away (``open`` sets it; None: a lost bus stays lost).
        self.reopen = reopen
        self.reconnections = 0
        self._bus_ok = True
        self._reconnect_wanted = threading.Event()
        self._reconnect_thread: threading.Thread | None = None
        self._sync_on = True  # the master device's NMT state allows SYNC
        self._own_notifier = False
        self.operator = operator
        if sync_mode == "auto":
            observed = self.config.sync_hz == 0 or bus_echoes_own_frames(self.bus)
            sync_mode = "observed" if observed else "marked"
        self.sync_mode = sync_mode
        self.events: Stream[MasterEvent] = Stream("master events")
        self._engine = ReadingsEngine(self.config, on_event=self._engine_event)
        self.sample_sets: Stream[SampleSet] = Stream("sample sets")
        self.syncs: Stream[tuple[int, float]] = Stream("SYNC epochs")
        self._ingest = Ingest(
            self.config.node_ids,
            on_sample_set=self._on_sample_set,
            on_heartbeat=self._on_heartbeat,
            on_emcy=self._on_emcy,
            on_epoch=lambda epoch, t: self.syncs.publish((epoch, t)),
            mode=sync_mode,
        )
        self._ingest.on_bus_lost = self._on_bus_lost
        self._links: dict[str, NodeLink] = {}
        self._supervisor: NodeSupervisor | None = None
        self._sync: SyncProducer | None = None
        self._procedure = Procedure(ProcedureContext(
            config=self.config,
            engine=self._engine,
            links=MappingProxyType(self._links),  # a live view: start() fills it
            operator=lambda: self.operator,
            epoch=lambda: self._ingest.epoch,
            emit=self._emit,
        ))
        self._started = False
        self._closed = False
        self._lock = threading.Lock()
        # wheel → the link's configured_mono whose "configured" notice was queued to the readings engine
        self._handed: dict[str, float] = {}
        self._handed_cond = threading.Condition()
        self._nmt_seen: dict[str, int] = {}  # wheel → the NMT state of its last heartbeat (told to the readings)

    @classmethod
    def open(
        cls,
        interface: str | None = None,
        channel: str | None = None,
        *,
        config: MasterConfig | None = None,
        operator: Operator | None = None,
        **bus_kwargs: Any,
    ) -> AlignmentMaster:
        """Open a python-can bus (python-can's config/environment fill what is not given) and own it.

        On ``virtual`` the bus receives its own frames, so the master
        observes its SYNC in frame order (``udp_multicast`` cannot: there the
        epochs are marked at send time).
        """
        kwargs: dict[str, Any] = dict(bus_kwargs)
        if interface is not None:
            kwargs["interface"] = interface
        if channel is not None:
            kwargs["channel"] = channel
        if interface == "virtual":
            kwargs.setdefault("receive_own_messages", True)
        from toecan.canbus import open_bus

        bus = open_bus(**kwargs)  # udp_multicast: only this channel's group (toecan.canbus)

        def reopen() -> can.BusABC:
            if kwargs.get("interface") == "socketcan" and kwargs.get("channel"):
                require_link_up(str(kwargs["channel"]))
            return open_bus(**kwargs)

        try:
            return cls(bus, config=config, operator=operator, own_bus=True, reopen=reopen)
        except Exception:
            bus.shutdown()
            raise

    # -- lifecycle ---------------------------------------------------------------

    def start(self, wait: bool = True, timeout_s: float | None = None) -> AlignmentMaster:
        """Hook onto the bus, start supervision and SYNC; with ``wait`` block until all sensors run."""
        with self._lock:
            if self._closed:
                raise ConfigError("this master was closed; make a new one")
            if not self._started:
                self._start()
                self._started = True
        if wait:
            self.wait_for_nodes(timeout_s=timeout_s)
        return self

    def _start(self) -> None:
        cfg = self.config
        for wheel in WHEELS:
            self._links[wheel] = NodeLink(wheel, cfg.node_id(wheel), self.network, cfg)
            guard_heartbeat_consumer(self.network, self._links[wheel].node)  # a 0-byte "heartbeat" is no ERROR
            guard_emcy_consumer(self.network, self._links[wheel].node)
        self._engine.start()
        if self.network.notifier is None:
            standard_frames_only(self.network)  # a 29-bit frame with the value of a COB-ID is another protocol's
            self.network.listeners.append(self._ingest)  # type: ignore[arg-type]  # canopen types it list[MessageListener]; any can.Listener serves
            self.network.connect()
            self._own_notifier = True
        else:
            self.network.notifier.add_listener(self._ingest)
        self._ingest.notifier = self.network.notifier
        self._ingest.forgive_junk()  # a junk datagram that came before the line above
        self._supervisor = NodeSupervisor(self._links, cfg, self._node_event)
        self._supervisor.start(adopt=True)
        if cfg.sync_hz:
            marker = self._ingest.mark_sync if self.sync_mode == "marked" else None
            self._sync = SyncProducer(self.bus, cfg.sync_hz, on_sync=marker)
            self._sync.start()
        if self.reopen is not None:
            self._reconnect_thread = threading.Thread(target=self._run_reconnect, name="toecan-master-reconnect",
                                                      daemon=True)
            self._reconnect_thread.start()
        log.info("alignment master started: nodes %s, SYNC %s Hz (%s epochs), %s",
                 dict(cfg.node_ids), cfg.sync_hz or "external", self.sync_mode,
                 "NMT master" if cfg.nmt_master else "managed device (another NMT master starts the nodes)")

    def wait_for_nodes(self, wheels: Iterable[str] | None = None, timeout_s: float | None = None) -> None:
        """Block until the wheels' sensors are configured and alive (``NodeNotFoundError`` on timeout).

        On return their stored calibrations are in effect: the readings worker
        has taken them (``needs_calibration()`` and the procedure see them).
        """
        assert self._supervisor is not None, "start() first"
        ws = tuple(wheels) if wheels is not None else WHEELS
        timeout = self.config.boot_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout
        self._supervisor.wait_configured(ws, timeout)

        def handed() -> bool:  # each wheel's latest configuration was queued to the readings worker
            return all(self._handed.get(w, -1.0) >= (self._links[w].configured_mono or 0.0) for w in ws)

        with self._handed_cond:
            ok = self._handed_cond.wait_for(handed, timeout=max(deadline - time.monotonic(), 0.0))
        if not ok:
            missing = [w for w in ws if self._handed.get(w, -1.0) < (self._links[w].configured_mono or 0.0)]
            raise NodeNotFoundError(f"{', '.join(missing)} configured, but not taken over within {timeout:g} s",
                                    hint="the master's readings worker is stuck; see the log")
        # a round trip through the worker's queue: the "configured" notices ahead of it are processed
        self._engine.call(lambda: None, timeout_s=max(deadline - time.monotonic(), 1.0))

    def close(self) -> None:
        """Stop SYNC, supervision and the readings worker; leave the bus to its owner (or shut it if ours)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._reconnect_wanted.set()
        if self._reconnect_thread is not None and self._reconnect_thread is not threading.current_thread():
            self._reconnect_thread.join(timeout=5)
        if self._sync is not None:
            self._sync.stop()
        if self._supervisor is not None:
            self._supervisor.stop()
        self._engine.stop()
        self.events.close()
        notifier = self.network.notifier
        if notifier is not None and not self._own_notifier:
            try:
                notifier.remove_listener(self._ingest)
            except ValueError:
                pass
        for link in self._links.values():
            if link.node_id in self.network:
                del self.network[link.node_id]
        if self._own_notifier:
            if notifier is not None:
                notifier.stop(2.0)
            self.network.notifier = None
            if self._ingest in self.network.listeners:
                self.network.listeners.remove(self._ingest)  # type: ignore[arg-type]  # see _start
        if self._own_bus:
            self.bus.shutdown()

    def __enter__(self) -> AlignmentMaster:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- nodes, NMT and SDO ---------------------------------------------------------

    def node(self, wheel: str) -> NodeInfo:
        link = self._link(wheel)
        return NodeInfo(wheel, link.node_id, link.alive, link.configured, link.last_hb_state, link.boots,
                        link.bogus_boots, link.losses, link.calibration, link.nmt_request)

    @property
    def nodes(self) -> Mapping[str, NodeInfo]:
        return MappingProxyType({w: self.node(w) for w in self._links})

    def _link(self, wheel: str) -> NodeLink:
        try:
            return self._links[wheel]
        except KeyError:
            if not self._started:
                raise ConfigError("start() the master first") from None
            raise ConfigError(f"unknown wheel {wheel!r}; wheels are {', '.join(WHEELS)}") from None

    def _nmt(self, command: NmtCommand, wheels: str | Iterable[str] | None) -> None:
        if not self.config.nmt_master:
            raise ConfigError(f"NMT {command.name}: this master is a managed device (0x1F80 bit 0 = 0); "
                              "the NMT master of the network sends NMT commands")
        ws = WHEELS if wheels is None else ((wheels,) if isinstance(wheels, str) else tuple(wheels))
        for w in ws:
            self._link(w).nmt(command)

    def nmt_start(self, wheels: str | Iterable[str] | None = None) -> None:
        """NMT start (OPERATIONAL: PDOs flow)."""
        self._nmt(NmtCommand.START, wheels)

    def nmt_stop(self, wheels: str | Iterable[str] | None = None) -> None:
        """NMT stop (STOPPED: only heartbeat)."""
        self._nmt(NmtCommand.STOP, wheels)

    def nmt_pre_operational(self, wheels: str | Iterable[str] | None = None) -> None:
        """NMT enter PRE-OPERATIONAL (SDO, no PDOs)."""
        self._nmt(NmtCommand.ENTER_PRE_OPERATIONAL, wheels)

    def nmt_reset(self, wheels: str | Iterable[str] | None = None, communication_only: bool = False) -> None:
        """NMT reset node (or reset communication); the boot-up that follows re-configures the node."""
        self._nmt(NmtCommand.RESET_COMMUNICATION if communication_only else NmtCommand.RESET_NODE, wheels)

    def produce_sync(self, on: bool) -> None:
        """Pause (False) or resume (True) the SYNC producer; the master device calls it on its NMT state
        (CiA 301: no SYNC in STOPPED). Without a producer (``sync_hz=0``) it does nothing."""
        self._sync_on = on
        sync = self._sync
        if sync is None or self._closed or not self._bus_ok:
            return
        if on:
            sync.start()
        else:
            sync.stop()

    def sdo_read(self, wheel: str, index: int, subindex: int, fmt: str) -> int | float:
        """One value by SDO (serialised with every other transfer to that node); ``fmt`` a struct code."""
        if fmt not in _STRUCT:
            raise ConfigError(f"fmt must be one of {sorted(_STRUCT)}, got {fmt!r}")
        return self._link(wheel).read(index, subindex, fmt)

    def sdo_write(self, wheel: str, index: int, subindex: int, fmt: str, value: int | float) -> None:
        if fmt not in _STRUCT:
            raise ConfigError(f"fmt must be one of {sorted(_STRUCT)}, got {fmt!r}")
        self._link(wheel).write(index, subindex, fmt, value)

    def stats(self) -> MasterStats:
        return MasterStats(
            ingest=self._ingest.stats(),
            nodes=self.nodes,
            sync_sent=self._sync.sent if self._sync is not None else 0,
            sample_sets_processed=self._engine.sets,
        )

    # -- procedure -----------------------------------------------------------------------

    @property
    def procedure(self) -> Procedure:
        return self._procedure

    def calibrate(self, wheels: str | Iterable[str] | None = None,
                  plan: CalibrationPlan | None = None) -> dict[str, CalibrationResult]:
        """Step 1: z-axis calibration of the sensors on the platform (stored in each sensor)."""
        return self._procedure.calibrate(wheels, plan)

    def intrinsic_calibrate(self, wheels: str | Iterable[str] | None = None,
                            plan: IntrinsicPlan | None = None) -> dict[str, IntrinsicResult]:
        """The intrinsic IMU calibration of the sensors on their faces (``toecan.master.intrinsicstep``):
        fitted and stored in each sensor; their z-axis calibration must be repeated after it."""
        return self._procedure.intrinsic_calibrate(wheels, plan)

    def zero(self, wheels: str | Iterable[str] | None = None) -> ZeroResult:
        """Step 2: the common heading reference in the zeroing fixture, with a drift dwell."""
        return self._procedure.zero(wheels)

    def mount(self, wheels: str | Iterable[str] | None = None) -> LiveReading:
        """Step 3: the sensors on their wheels; returns the first valid reading."""
        return self._procedure.mount(wheels)

    def runout(self, wheels: str | Iterable[str] | None = None, angle_deg: float = 180.0) -> dict[str, RunoutResult]:
        """Step 4: two-point runout compensation (the wheels rolled by ``angle_deg``)."""
        return self._procedure.runout(wheels, angle_deg)

    def measure(self, timeout_s: float | None = None) -> AlignmentResult:
        """Step 5: the alignment, once all four wheels read valid."""
        return self._procedure.measure(timeout_s)

    def caster(self, plan: CasterPlan | None = None) -> CasterResult:
        """Step 6: the caster sweep of the front wheels (caster, SAI, included angle, toe-out on turns at 20°)."""
        return self._procedure.caster(plan)
    def adjust_toe(self, wheel: str, target_deg: float, tolerance_deg: float,
                   timeout_s: float | None = None) -> AdjustResult:
        """Step 7: a live adjustment of ``wheel``'s toe into ``target_deg ± tolerance_deg`` (front: against the
        thrust line, rear: the centreline), its drift frozen meanwhile; the alignment before and after."""
        return self._procedure.adjust_toe(wheel, target_deg, tolerance_deg, timeout_s)

    def abort(self, reason: str = "aborted") -> bool:
        """Stop the running procedure step from any thread: it raises ``ProcedureAborted`` within about
        0.25 s while it waits for the sensors (see ``Procedure.abort``). False when no step is running."""
        return self._procedure.abort(reason)

    def needs_calibration(self) -> tuple[str, ...]:
        """Wheels whose sensor holds no valid stored calibration."""
        return tuple(w for w in WHEELS if self._engine.tracks[w].frame is None)

    def run_procedure(self, calibrate: bool | None = None, runout: bool = True,
                      caster: bool | CasterPlan = False) -> ProcedureResult:
        """All steps in order. ``calibrate=None`` calibrates only sensors without a stored calibration;
        ``caster`` (True or a plan) adds the caster sweep after the measurement."""
        timings: dict[str, float] = {}
        cals: dict[str, CalibrationResult] = {}
        t = time.monotonic()
        todo = WHEELS if calibrate else (self.needs_calibration() if calibrate is None else ())
        if todo:
            cals = self.calibrate(todo)
        timings["calibrate"] = time.monotonic() - t
        t = time.monotonic()
        zero = self.zero()
        timings["zero"] = time.monotonic() - t
        t = time.monotonic()
        self.mount()
        timings["mount"] = time.monotonic() - t
        t = time.monotonic()
        ro = self.runout() if runout else {}
        timings["runout"] = time.monotonic() - t
        t = time.monotonic()
        reading = self._procedure.measure_reading()
        timings["measure"] = time.monotonic() - t
        sweep = None
        if caster is not False:
            t = time.monotonic()
            sweep = self.caster(caster if isinstance(caster, CasterPlan) else None)
            timings["caster"] = time.monotonic() - t
        return ProcedureResult(MappingProxyType(cals), zero, MappingProxyType(ro), reading.result, reading,
                               MappingProxyType(timings), caster=sweep)

    # -- live readings and events ---------------------------------------------------------

    def reading(self) -> LiveReading | None:
        """The latest live reading (None before the first)."""
        return self._engine.latest

    def on_reading(self, callback: Callable[[LiveReading], None]) -> Callable[[], None]:
        """Call ``callback`` with every live reading (on the readings thread); returns a remover."""
        return self._engine.stream.add_callback(callback)

    def readings(self, maxsize: int = 100) -> Subscription[LiveReading]:
        """An iterator over the live readings from now on (``with`` closes it)."""
        return self._engine.stream.subscribe(maxsize)

    def on_sample_set(self, callback: Callable[[SampleSet], None]) -> Callable[[], None]:
        """Call ``callback`` with every sample set (one per SYNC epoch) — on the Notifier thread:
        it must only copy or enqueue, never block or make SDO requests. Returns a remover."""
        return self.sample_sets.add_callback(callback)

    def on_sync(self, callback: Callable[[int, float], None]) -> Callable[[], None]:
        """Call ``callback(epoch, t_s)`` when a SYNC epoch begins (observed: on the Notifier thread, after
        the SYNC frame; marked: on the SYNC thread just before the frame is sent, so a slow callback
        delays SYNC). Keep it short; hand work to a thread of your own. Returns a remover."""
        return self.syncs.add_callback(lambda item: callback(*item))

    def _on_sample_set(self, s: SampleSet) -> None:
        self._engine.submit(s)
        self.sample_sets.publish(s)

    def _on_bus_lost(self, exc: Exception) -> None:
        """The receive path found the bus gone (Notifier thread, once): the event; no frame can come, so the
        heartbeat supervision loses every wheel (its readings invalid) as a dead bus does. With ``reopen``
        the reconnect thread takes over."""
        with self._lock:
            if not self._bus_ok:
                return  # reported already (a send and the receive path may both find it)
            self._bus_ok = False
        again = " (reconnecting)" if self.reopen is not None else ""
        self._emit(EventKind.BUS_LOST, f"the CAN bus is gone ({exc}): no frames, every reading invalid{again}",
                   error=f"{type(exc).__name__}: {exc}")
        self._reconnect_wanted.set()

    @property
    def bus_ok(self) -> bool:
        """False from the moment the bus was found gone until it is reopened."""
        return self._bus_ok

    def bus_failed(self, exc: Exception) -> None:
        """A send found the bus gone (any thread): handled as a failing receive path is (once per loss)."""
        if self._bus_ok and not self._closed and Ingest._bus_gone(exc):
            self._on_bus_lost(exc)

    # -- reconnecting ------------------------------------------------------------------------

    def _run_reconnect(self) -> None:
        """Reconnect thread: on each loss, reopen the bus with backoff and put the master back on it."""
        while True:
            self._reconnect_wanted.wait()
            if self._closed:
                return
            self._reconnect_wanted.clear()
            if self._bus_ok:
                continue
            try:
                self._reconnect()
            except Exception:
                log.exception("reconnecting failed; the bus stays lost")

    def _reconnect(self) -> None:
        assert self.reopen is not None
        t0 = time.monotonic()
        sync = self._sync
        if sync is not None:
            sync.stop()
        old_notifier, old_bus = self.network.notifier, self.bus
        listeners = list(old_notifier.listeners) if old_notifier is not None else [self._ingest]
        if old_notifier is not None:
            old_notifier.stop(2.0)
        try:
            old_bus.shutdown()
        except Exception:
            log.debug("shutting down the lost bus failed", exc_info=True)
        delay, attempts = self.config.reconnect_min_s, 0
        while not self._closed:
            attempts += 1
            try:
                bus = self.reopen()
                break
            except Exception as exc:  # python-can raises many kinds (CanError, OSError, ValueError, …)
                log.warning("reconnect attempt %d failed (%s: %s); next in %.1f s", attempts, type(exc).__name__,
                            exc, delay)
            self._reconnect_wanted.wait(delay)
            self._reconnect_wanted.clear()
            delay = min(delay * 2.0, self.config.reconnect_max_s)
        else:
            return
        self.network.bus = bus
        self.bus = bus
        self._ingest.bus_lost = None
        self._ingest._errors_in_row = 0
        notifier = can.Notifier(bus, listeners, getattr(self.network, "NOTIFIER_CYCLE", 1.0))
        self.network.notifier = self._ingest.notifier = notifier
        self._ingest.forgive_junk()
        if self._supervisor is not None:
            self._supervisor.notifier_replaced(notifier)
        if sync is not None:
            sync.bus = bus
            if self._sync_on:
                sync.start()
        self._bus_ok = True
        self.reconnections += 1
        down = time.monotonic() - t0
        self._emit(EventKind.BUS_RESTORED, f"the CAN bus is back after {down:.1f} s ({attempts} attempts): "
                   "waiting for the sensors' heartbeats", attempts=attempts, down_s=down)

    def on_event(self, callback: Callable[[MasterEvent], None]) -> Callable[[], None]:
        return self.events.add_callback(callback)

    def emit(self, kind: EventKind, message: str, wheel: str | None = None, **data: Any) -> None:
        """Publish an event of a service beside the master (the lift controller's heartbeat, the device)."""
        self._emit(kind, message, wheel, **data)

    def _emit(self, kind: EventKind, message: str, wheel: str | None = None, **data: Any) -> None:
        nid = self.config.node_ids.get(wheel) if wheel else None
        ev = MasterEvent(kind, message, wheel=wheel, node_id=nid, data=data)
        log.info("%s", ev)
        self.events.publish(ev)

    # -- internal wiring ----------------------------------------------------------------------

    def _on_heartbeat(self, wheel: str, state: int, t_s: float) -> None:
        if self._nmt_seen.get(wheel) != state:  # Notifier thread: only enqueue
            self._nmt_seen[wheel] = state
            self._engine.notify(wheel, "nmt", state=state)
        if self._supervisor is not None:
            self._supervisor.on_heartbeat(wheel, state, t_s)

    def _on_emcy(self, wheel: str, data: bytes, t_s: float) -> None:
        code = int.from_bytes(data[0:2], "little")
        text = EMCY_CODE_TEXT.get(code, "")
        self._emit(EventKind.EMCY, f"EMCY 0x{code:04X} {text}".strip(), wheel=wheel,
                   code=code, register=data[2], manufacturer=bytes(data[3:8]).hex())

    def _node_event(self, kind: str, wheel: str, **data: Any) -> None:
        eng, ing = self._engine, self._ingest
        if kind == "boot-frame":  # Notifier thread: only mark
            eng.notify(wheel, "suspect")
            return
        if kind == "boot":
            if data.get("bogus"):
                eng.notify(wheel, "bogus")
                self._emit(EventKind.NODE_BOOT, "boot-up frame while the node stays OPERATIONAL: ignored (bogus)",
                           wheel=wheel, bogus=True)
            else:
                ing.set_active(wheel, False)
                eng.notify(wheel, "rebooted", epoch=ing.epoch)
                self._emit(EventKind.NODE_BOOT, "boot-up: configuring", wheel=wheel, bogus=False)
        elif kind == "configured":
            cal: StoredCalibration = data["calibration"]
            frame = cal.frame() if cal.valid else None
            ing.reanchor(wheel)
            ing.set_active(wheel, True)
            eng.notify(wheel, "configured", frame=frame, sigma_deg=cal.sigma_deg if cal.valid else 0.0)
            with self._handed_cond:
                self._handed[wheel] = self._links[wheel].configured_mono or 0.0
                self._handed_cond.notify_all()
            what = "stored calibration restored" if cal.valid else "no stored calibration"
            started = "started" if self.config.nmt_master else "left to the NMT master to start"
            self._emit(EventKind.NODE_CONFIGURED, f"configured and {started} ({what})", wheel=wheel,
                       calibrated=cal.valid, k=list(cal.k) if cal.valid else None)
            if data.get("reboot"):
                self._emit(EventKind.NODE_RETURNED, f"back after a reboot ({what})", wheel=wheel, reboot=True)
        elif kind == "lost":
            ing.set_active(wheel, False)
            eng.notify(wheel, "lost")
            silent = float(data.get("silent_s", 0.0))
            self._emit(EventKind.NODE_LOST, f"heartbeat missing for {silent:.2f} s: readings invalid",
                       wheel=wheel, silent_s=silent)
        elif kind == "resumed":
            ing.reanchor(wheel)
            ing.set_active(wheel, True)
            eng.notify(wheel, "alive")
            self._emit(EventKind.NODE_RETURNED, "heartbeat back (no reboot)", wheel=wheel, reboot=False)
        elif kind == "state":
            self._emit(EventKind.NODE_STATE, f"NMT state 0x{int(data.get('state') or 0):02X}", wheel=wheel,
                       state=data.get("state"))
        elif kind == "error":
            self._emit(EventKind.WARNING, str(data.get("message", "")), wheel=wheel)

    def _engine_event(self, kind: str, wheel: str, **data: Any) -> None:
        if kind == "input-invalid":
            self._emit(EventKind.INPUT_INVALID, f"bad input ({data.get('reason')}): {data.get('detail')}: "
                       "readings invalid", wheel=wheel, **data)
        if kind == "reanchored":
            self._emit(EventKind.REANCHORED,
                       "re-anchored: heading continues from its last valid value (assumes the wheel did not move)",
                       wheel=wheel, **data)

