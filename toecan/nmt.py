"""CiA 301 NMT slave: the node's NMT state, the commands on COB-ID 0x000, and what each state allows.

Both of toecan's devices (the wheel sensor ``toecan.node`` and the master
device ``toecan.master.device``) are NMT slaves of this kind; the master's
NMT master function (commanding the sensors) is ``toecan.master.supervision``.
canopen's own ``NmtSlave`` only sets a state number on a reset; here a reset
calls the device back (application and communication objects to their
power-on values, boot-up), and the services a state rules out are known in
one place (CiA 301 NMT state table):

============  ====  ====  ===================  ===============
state         SDO   EMCY  SYNC (producer)      PDO
============  ====  ====  ===================  ===============
PRE-OP        yes   yes   yes                  no
OPERATIONAL   yes   yes   yes                  yes
STOPPED       no    no    no                   no
============  ====  ====  ===================  ===============

Heartbeat and NMT work in every state. Commands for another node are
ignored; an unknown command or a frame of the wrong length is a bus-caused
condition (counted, logged rate-limited).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from toecan.buslog import BusFaults
from toecan.protocol import NmtCommand, NmtState

__all__ = ["NmtSlave", "SDO_STATES", "EMCY_STATES", "SYNC_STATES", "PDO_STATES"]

log = logging.getLogger("toecan.nmt")

SDO_STATES = frozenset((NmtState.PRE_OPERATIONAL, NmtState.OPERATIONAL))
EMCY_STATES = SDO_STATES
SYNC_STATES = SDO_STATES
PDO_STATES = frozenset((NmtState.OPERATIONAL,))

_STATE_OF = {
    NmtCommand.START: NmtState.OPERATIONAL,
    NmtCommand.STOP: NmtState.STOPPED,
    NmtCommand.ENTER_PRE_OPERATIONAL: NmtState.PRE_OPERATIONAL,
}


class NmtSlave:
    """The NMT state of node ``node_id`` and its command handler (subscribe ``on_command`` to COB-ID 0).

    ``on_state_change(old, new)`` runs under ``lock`` after every change
    (the heartbeat, the PDO counters, a SYNC producer follow it);
    ``on_reset_node`` / ``on_reset_communication`` run without it (they take
    it themselves, then boot). ``active()`` False: the device is off, frames
    are ignored.
    """

    def __init__(
        self,
        name: str,
        node_id: int,
        lock: threading.RLock,
        *,
        on_state_change: Callable[[NmtState, NmtState], None],
        on_reset_node: Callable[[], None],
        on_reset_communication: Callable[[], None],
        active: Callable[[], bool],
    ) -> None:
        self.name = name
        self.node_id = node_id
        self._lock = lock
        self._on_state_change = on_state_change
        self._on_reset_node = on_reset_node
        self._on_reset_communication = on_reset_communication
        self._active = active
        self._state = NmtState.BOOT_UP
        self.faults = BusFaults(log, name)

    @property
    def state(self) -> NmtState:
        return self._state

    @property
    def sdo_allowed(self) -> bool:
        return self._state in SDO_STATES

    @property
    def emcy_allowed(self) -> bool:
        return self._state in EMCY_STATES

    @property
    def sync_allowed(self) -> bool:
        return self._state in SYNC_STATES

    @property
    def pdo_allowed(self) -> bool:
        return self._state in PDO_STATES

    def set_state(self, state: NmtState) -> None:
        """Enter ``state`` (the caller holds the lock); nothing when already there."""
        old = self._state
        if state == old:
            return
        log.debug("%s: NMT %s -> %s", self.name, old.label, state.label)
        self._state = state
        self._on_state_change(old, state)

    def on_command(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """An NMT frame (Notifier thread): never raises into python-can."""
        try:
            if not self._active():
                return
            if len(data) != 2:
                self.faults.note("length", "NMT frame of %d bytes ignored (CiA 301: 2)", len(data))
                return
            command, target = data[0], data[1]
            if target not in (0, self.node_id):
                return
            if command in _STATE_OF:
                with self._lock:
                    self.set_state(_STATE_OF[NmtCommand(command)])
            elif command == NmtCommand.RESET_NODE:
                self._on_reset_node()
            elif command == NmtCommand.RESET_COMMUNICATION:
                self._on_reset_communication()
            else:
                self.faults.note("unknown command", "unknown NMT command 0x%02X ignored", command)
        except Exception:
            log.exception("%s: NMT command %s failed", self.name, bytes(data).hex())
