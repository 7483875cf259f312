"""CiA 301 store parameters (0x1010) and restore default parameters (0x1011): the command protocol.

Writing the signature "save" (0x65766173) to 0x1010 sub1 stores, "load"
(0x64616F6C) to 0x1011 sub1 erases the stored parameters (the defaults apply
after the next reset node); any other value is refused with 0x08000020.
Read, sub1 is 1: the device stores on command only (it never stores by
itself). Which parameters a device stores and where (``toecan.nvm``) is the
device's own; only the wheel sensor has non-volatile parameters.
"""

from __future__ import annotations

from collections.abc import Callable

from canopen.sdo import SdoAbortedError

from toecan.protocol import RESTORE_SIGNATURE, STORE_SIGNATURE, SdoAbortCode, StdObject

__all__ = ["OBJECTS", "ON_COMMAND", "read", "command"]

#: The two objects.
OBJECTS = frozenset((StdObject.STORE_PARAMETERS, StdObject.RESTORE_DEFAULTS))
#: What sub1 of either reads: bit 0 set, stores/restores on command.
ON_COMMAND = 1


def read(index: int, sub: int) -> int | None:
    """The value of 0x1010/0x1011 ``sub`` the device reports (None: the EDS's, e.g. sub0)."""
    return ON_COMMAND if index in OBJECTS and sub == 1 else None


def command(index: int, value: int | float | bytes, *, store: Callable[[], None], restore: Callable[[], None]) -> None:
    """A write to 0x1010 or 0x1011 sub1: check the signature, then ``store()`` or ``restore()`` (they may abort)."""
    signature = STORE_SIGNATURE if index == StdObject.STORE_PARAMETERS else RESTORE_SIGNATURE
    if value != signature:
        raise SdoAbortedError(int(SdoAbortCode.CANNOT_STORE))
    (store if index == StdObject.STORE_PARAMETERS else restore)()
