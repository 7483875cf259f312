"""The CiA 301 SDO server both of toecan's devices run (sensor node and master device).

The wheel sensor (``toecan.node``) and the master device
(``toecan.master.device``) serve their object dictionaries from the EDS files
on canopen's ``LocalNode``. canopen 2.4.1's own ``SdoServer`` is a sketch: it
answers a block upload with a segmented one, refuses block download with an
ERROR log line, keeps a transfer's state after an abort, and accepts a
segment with no transfer open. ``SdoServer`` here replaces it on both
devices, one state machine for:

- expedited and segmented upload and download (CiA 301 7.2.4.3.3–8); an
  expedited download without size indicated (0x22) takes the object's own
  length;
- block upload and download (7.2.4.3.9–16) with CRC-16-CCITT (polynomial
  0x1021, initial value 0) when the client asks for it, the client's block
  size (1..127), and the protocol switch threshold of a block upload (0: stay
  in block mode; otherwise an object of at most that many bytes goes by the
  expedited/segmented protocol);
- sequence: a segment with no transfer open, or of another transfer type,
  aborts 0x05040001; a toggle error 0x05030000; either ends the transfer (no
  stale state). A new initiate replaces an open transfer; an abort from the
  client ends it.

The application's checks come before a request is answered: ``od_entry``
(object and sub-index exist; a sub-index other than 0 on a VAR object is
0x06090011) and ``decode_number`` (download length, finite and within the
EDS's limits). Everything a client can cause (aborts, malformed or
out-of-sequence requests) is counted in ``faults`` and logged rate-limited;
only an exception in the device's own code is logged at ERROR.
"""

from __future__ import annotations

import logging
import math
import struct
import threading
from typing import Any

from canopen import objectdictionary
from canopen.sdo import SdoAbortedError
from canopen.sdo import SdoServer as _CanopenSdoServer

from toecan.buslog import BusFaults
from toecan.errors import ToecanError
from toecan.protocol import SdoAbortCode

__all__ = ["od_entry", "decode_number", "crc16_ccitt", "SdoServer", "MAX_TRANSFER_BYTES"]

log = logging.getLogger("toecan.sdoserver")

#: The largest segmented or block download accepted (bytes); more aborts 0x05040005.
MAX_TRANSFER_BYTES = 4096
#: The block size the server asks a block-download client for (segments per block).
SERVER_BLOCK_SIZE = 127

_HEAD = struct.Struct("<BHB")
_ABORT = struct.Struct("<BHBL")


def od_entry(od: objectdictionary.ObjectDictionary, index: int, subindex: int) -> objectdictionary.ODVariable:
    """The object ``index``:``subindex``; NO_OBJECT or NO_SUB_INDEX when the EDS has none.

    A VAR object has only sub-index 0 (CiA 301: any other is "sub-index does
    not exist"); canopen's ODArray invents any sub-index 1..255 on access,
    only the EDS's ones exist here.
    """
    if index not in od:
        raise SdoAbortedError(SdoAbortCode.NO_OBJECT)
    obj = od[index]
    if isinstance(obj, objectdictionary.ODVariable):
        if subindex != 0:
            raise SdoAbortedError(SdoAbortCode.NO_SUB_INDEX)
        return obj
    if subindex not in obj.subindices:
        raise SdoAbortedError(SdoAbortCode.NO_SUB_INDEX)
    return obj.subindices[subindex]


def decode_number(obj: objectdictionary.ODVariable, data: bytes) -> int | float:
    """A download to a numeric object: LENGTH_MISMATCH unless the size is the type's, VALUE_RANGE when
    the value is not finite or outside the EDS's LowLimit/HighLimit."""
    if 8 * len(data) != len(obj):
        raise SdoAbortedError(SdoAbortCode.LENGTH_MISMATCH)
    value = obj.decode_raw(bytes(data))
    assert isinstance(value, (int, float)), "decode_number takes numeric objects only"
    if isinstance(value, float) and not math.isfinite(value):
        raise SdoAbortedError(SdoAbortCode.VALUE_RANGE)
    if (obj.min is not None and value < obj.min) or (obj.max is not None and value > obj.max):
        raise SdoAbortedError(SdoAbortCode.VALUE_RANGE)
    return value


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16_ccitt(data: bytes | bytearray, crc: int = 0) -> int:
    """CRC-16-CCITT of CiA 301 block transfer: polynomial 0x1021, initial value 0, no reflection."""
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]
    return crc


def _fixed_length(obj: objectdictionary.ODVariable) -> int | None:
    """The object's length in bytes for a fixed-size type, None for strings and domains."""
    if obj.data_type is None:
        return None
    st = objectdictionary.ODVariable.STRUCT_TYPES.get(obj.data_type)
    return st.size if st is not None else None


class _Abort(ToecanError):
    """End the open transfer with this abort code (a client's fault: counted, not an ERROR)."""

    def __init__(self, code: int, why: str) -> None:
        super().__init__(why)
        self.code = int(code)


class SdoServer(_CanopenSdoServer):
    """One SDO server channel of ``node`` (a canopen ``LocalNode`` with toecan's ``get_data``/``set_data``).

    ``on_request`` is called on the Notifier thread; it never raises and
    never blocks beyond the node's own ``get_data``/``set_data``.
    """

    def __init__(self, rx_cobid: int, tx_cobid: int, node: Any, name: str = "SDO server") -> None:
        super().__init__(rx_cobid, tx_cobid, node)
        self.name = name
        self.faults = BusFaults(log, name, level=logging.INFO)
        self._lock = threading.RLock()
        self._clear()

    # ---------------------------------------------------------------- state
    def _clear(self) -> None:
        self._mode: str | None = None  # "upload", "download", "block-upload", "block-download"
        self._buffer = bytearray()
        self._size: int | None = None
        self._toggle = 0
        self._crc = False
        self._blksize = 0
        # block upload
        self._pos = 0  # bytes acknowledged by the client
        self._sent = 0  # segments sent in the current block
        self._ending = False  # end frame sent, waiting for the client's end
        self._started = False  # start frame (0xA3) received
        # block download
        self._seq = 0  # last segment received in sequence in the current block
        self._last_seen = False  # the segment with c = 1 was received in sequence
        self._last_data = b""

    def reset(self) -> None:
        """Forget any open transfer (NMT reset, STOPPED)."""
        with self._lock:
            self._clear()

    @property
    def transfer_open(self) -> str | None:
        """The kind of transfer open now (None: idle)."""
        return self._mode

    @property
    def expects_block_segment(self) -> bool:
        """A block download is receiving segments: the next request's first byte is a sequence number."""
        return self._mode == "block-download" and not self._last_seen

    # ---------------------------------------------------------------- entry point
    def on_request(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            try:
                self._dispatch(bytes(data))
            except _Abort as exc:
                self.faults.note(f"abort 0x{exc.code:08X}", "0x%04X sub%d: abort 0x%08X: %s",
                                 self._index or 0, self._subindex or 0, exc.code, exc)
                self._clear()
                self._send_abort(exc.code)
            except SdoAbortedError as exc:  # the application refused the access: a normal SDO answer
                self.faults.note(f"abort 0x{exc.code:08X}", "0x%04X sub%d: abort 0x%08X",
                                 self._index or 0, self._subindex or 0, exc.code)
                self._clear()
                self._send_abort(exc.code)
            except Exception:  # the device's own fault
                log.exception("%s: request %s failed", self.name, bytes(data).hex())
                self._clear()
                self._send_abort(SdoAbortCode.GENERAL)

    def _dispatch(self, data: bytes) -> None:
        if len(data) != 8:
            self._index, self._subindex = self._head(data)
            raise _Abort(SdoAbortCode.BAD_COMMAND, f"request of {len(data)} bytes (CiA 301: 8)")
        if self.expects_block_segment and data[0] != 0x80:  # 0x80: an abort (segment number 0 does not exist)
            self._block_download_segment(data)
            return
        command = data[0]
        ccs = command >> 5
        if ccs == 4:
            self._client_abort(data)
        elif ccs == 1:
            self._init_download(data)
        elif ccs == 0:
            self._download_segment(data)
        elif ccs == 2:
            self._init_upload(data)
        elif ccs == 3:
            self._upload_segment(data)
        elif ccs == 5:
            self._block_upload(data)
        elif ccs == 6:
            self._block_download(data)
        else:
            self._index, self._subindex = self._head(data)
            raise _Abort(SdoAbortCode.BAD_COMMAND, f"command specifier {ccs} does not exist")

    @staticmethod
    def _head(data: bytes) -> tuple[int, int]:
        head = bytes(data[:4]).ljust(4, b"\x00")
        return int.from_bytes(head[1:3], "little"), head[3]

    def _begin(self, data: bytes) -> objectdictionary.ODVariable:
        """A new initiate: it ends any open transfer; the addressed object must exist."""
        if self._mode is not None:
            self.faults.note("transfer replaced", "a new request replaced an open %s", self._mode)
        self._clear()
        _, self._index, self._subindex = _HEAD.unpack_from(data)
        return od_entry(self.od, self._index, self._subindex)

    # ---------------------------------------------------------------- expedited / segmented download
    def _init_download(self, data: bytes) -> None:
        command = data[0]
        obj = self._begin(data)
        if not obj.writable:
            raise SdoAbortedError(SdoAbortCode.READ_ONLY)
        if command & 0x02:  # expedited
            if command & 0x01:
                size = 4 - ((command >> 2) & 0x3)
            else:  # size not indicated: the object's own length (CiA 301)
                fixed = _fixed_length(obj)
                size = fixed if fixed is not None and fixed <= 4 else 4
            self._node.set_data(self._index, self._subindex, data[4:4 + size], check_writable=True)
        else:
            self._size = struct.unpack_from("<L", data, 4)[0] if command & 0x01 else None
            if self._size is not None and self._size > MAX_TRANSFER_BYTES:
                raise _Abort(SdoAbortCode.OUT_OF_MEMORY, f"download of {self._size} bytes")
            self._mode = "download"
        self._respond(0x60)

    def _download_segment(self, data: bytes) -> None:
        command = data[0]
        if self._mode != "download":
            raise _Abort(SdoAbortCode.BAD_COMMAND, f"download segment with {self._mode or 'no'} transfer open")
        if command & 0x10 != self._toggle:
            raise _Abort(SdoAbortCode.TOGGLE_BIT, "download segment toggle bit not alternated")
        n = 7 - ((command >> 1) & 0x7)
        self._buffer.extend(data[1:1 + n])
        if len(self._buffer) > MAX_TRANSFER_BYTES:
            raise _Abort(SdoAbortCode.OUT_OF_MEMORY, f"download of more than {MAX_TRANSFER_BYTES} bytes")
        response = bytes([0x20 | self._toggle]) + bytes(7)
        self._toggle ^= 0x10
        if command & 0x01:  # last segment
            if self._size is not None and self._size != len(self._buffer):
                raise SdoAbortedError(SdoAbortCode.LENGTH_MISMATCH)
            buffer = bytes(self._buffer)
            index, sub = self._index, self._subindex
            self._clear()
            self._node.set_data(index, sub, buffer, check_writable=True)
        self.send_response(response)

    # ---------------------------------------------------------------- expedited / segmented upload
    def _read(self, obj: objectdictionary.ODVariable) -> bytes:
        data = bytes(self._node.get_data(self._index, self._subindex, check_readable=True))
        if not data:
            raise SdoAbortedError(SdoAbortCode.NO_DATA)
        return data

    def _init_upload(self, data: bytes) -> None:
        obj = self._begin(data)
        self._answer_upload(self._read(obj))

    def _answer_upload(self, value: bytes) -> None:
        """The initiate-upload answer: expedited up to 4 bytes, else the segmented transfer opens."""
        response = bytearray(8)
        if len(value) <= 4:
            command = 0x43 | ((4 - len(value)) << 2)
            response[4:4 + len(value)] = value
        else:
            command = 0x41
            struct.pack_into("<L", response, 4, len(value))
            self._mode = "upload"
            self._buffer = bytearray(value)
            self._toggle = 0
        _HEAD.pack_into(response, 0, command, self._index, self._subindex)
        self.send_response(response)

    def _upload_segment(self, data: bytes) -> None:
        command = data[0]
        if self._mode != "upload":
            raise _Abort(SdoAbortCode.BAD_COMMAND, f"upload segment request with {self._mode or 'no'} transfer open")
        if command & 0x10 != self._toggle:
            raise _Abort(SdoAbortCode.TOGGLE_BIT, "upload segment toggle bit not alternated")
        chunk = bytes(self._buffer[:7])
        del self._buffer[:7]
        last = not self._buffer
        response = bytearray(8)
        response[0] = self._toggle | ((7 - len(chunk)) << 1) | (0x01 if last else 0)
        response[1:1 + len(chunk)] = chunk
        self._toggle ^= 0x10
        if last:
            self._clear()
        self.send_response(response)

    # ---------------------------------------------------------------- block upload
    def _block_upload(self, data: bytes) -> None:
        command = data[0]
        cs = command & 0x03
        if cs == 0:  # initiate: crc flag, blksize, protocol switch threshold
            obj = self._begin(data)
            blksize, pst = data[4], data[5]
            if not 1 <= blksize <= 127:
                raise _Abort(SdoAbortCode.BAD_BLOCK_SIZE, f"block size {blksize}")
            value = self._read(obj)
            if pst and len(value) <= pst:  # CiA 301: the server may switch to the expedited/segmented protocol
                self._answer_upload(value)
                return
            self._mode = "block-upload"
            self._buffer = bytearray(value)
            self._crc = bool(command & 0x04)
            self._blksize = blksize
            response = bytearray(8)
            _HEAD.pack_into(response, 0, 0xC6, self._index, self._subindex)  # scs 6, CRC supported, size indicated
            struct.pack_into("<L", response, 4, len(value))
            self.send_response(response)
            return
        if self._mode != "block-upload":
            raise _Abort(SdoAbortCode.BAD_COMMAND, f"block upload command {cs} with {self._mode or 'no'} transfer open")
        if cs == 3:  # start
            if self._started:
                raise _Abort(SdoAbortCode.BAD_COMMAND, "block upload started twice")
            self._started = True
            self._send_block()
        elif cs == 2:  # block acknowledged: ackseq, next blksize
            if not self._started or self._ending:
                raise _Abort(SdoAbortCode.BAD_COMMAND, "block acknowledgement out of sequence")
            ackseq, blksize = data[1], data[2]
            if ackseq > self._sent:
                raise _Abort(SdoAbortCode.BAD_SEQUENCE, f"acknowledged segment {ackseq} of {self._sent}")
            if not 1 <= blksize <= 127:
                raise _Abort(SdoAbortCode.BAD_BLOCK_SIZE, f"block size {blksize}")
            self._pos = min(self._pos + 7 * ackseq, len(self._buffer))
            self._blksize = blksize
            if self._pos >= len(self._buffer):
                self._end_block_upload()
            else:
                self._send_block()  # the next block, or the unacknowledged rest of this one again
        elif cs == 1:  # the client confirms the end
            if not self._ending:
                raise _Abort(SdoAbortCode.BAD_COMMAND, "block upload ended before its end frame")
            self._clear()
        else:
            raise _Abort(SdoAbortCode.BAD_COMMAND, f"block upload command {cs}")

    def _send_block(self) -> None:
        frames = []
        pos, seq = self._pos, 0
        while seq < self._blksize and pos < len(self._buffer):
            seq += 1
            chunk = bytes(self._buffer[pos:pos + 7])
            pos += len(chunk)
            last = pos >= len(self._buffer)
            frames.append(bytes([(0x80 if last else 0) | seq]) + chunk.ljust(7, b"\x00"))
        self._sent = seq
        for frame in frames:
            self.send_response(frame)

    def _end_block_upload(self) -> None:
        size = len(self._buffer)
        unused = (7 - size % 7) % 7
        crc = crc16_ccitt(self._buffer) if self._crc else 0
        self._ending = True
        self.send_response(struct.pack("<BH5x", 0xC1 | (unused << 2), crc))

    # ---------------------------------------------------------------- block download
    def _block_download(self, data: bytes) -> None:
        command = data[0]
        cs = command & 0x01
        if cs == 0:  # initiate
            obj = self._begin(data)
            if not obj.writable:
                raise SdoAbortedError(SdoAbortCode.READ_ONLY)
            self._size = struct.unpack_from("<L", data, 4)[0] if command & 0x02 else None
            if self._size is not None and self._size > MAX_TRANSFER_BYTES:
                raise _Abort(SdoAbortCode.OUT_OF_MEMORY, f"block download of {self._size} bytes")
            fixed = _fixed_length(obj)
            if self._size is not None and fixed is not None and self._size != fixed:
                raise SdoAbortedError(SdoAbortCode.LENGTH_MISMATCH)
            self._mode = "block-download"
            self._crc = bool(command & 0x04)
            self._blksize = SERVER_BLOCK_SIZE
            response = bytearray(8)
            _HEAD.pack_into(response, 0, 0xA4, self._index, self._subindex)  # scs 5, CRC supported
            response[4] = self._blksize
            self.send_response(response)
            return
        # cs == 1: end of the block download
        if self._mode != "block-download" or not self._last_seen:
            raise _Abort(SdoAbortCode.BAD_COMMAND, f"block download end with {self._mode or 'no'} transfer open")
        unused = (command >> 2) & 0x7
        self._buffer.extend(self._last_data[:7 - unused])
        if self._size is not None and self._size != len(self._buffer):
            raise SdoAbortedError(SdoAbortCode.LENGTH_MISMATCH)
        if self._crc:
            (crc,) = struct.unpack_from("<H", data, 1)
            if crc != crc16_ccitt(self._buffer):
                raise _Abort(SdoAbortCode.CRC_ERROR, "block download CRC does not match")
        buffer, index, sub = bytes(self._buffer), self._index, self._subindex
        self._clear()
        self._node.set_data(index, sub, buffer, check_writable=True)
        self._respond(0xA1)

    def _block_download_segment(self, data: bytes) -> None:
        seqno, last = data[0] & 0x7F, bool(data[0] & 0x80)
        if seqno == self._seq + 1:
            self._seq = seqno
            if last:
                self._last_data = data[1:8]
                self._last_seen = True
            else:
                self._buffer.extend(data[1:8])
                if len(self._buffer) > MAX_TRANSFER_BYTES:
                    raise _Abort(SdoAbortCode.OUT_OF_MEMORY, f"block download of more than {MAX_TRANSFER_BYTES} bytes")
        elif seqno == 0 or seqno > self._blksize:
            raise _Abort(SdoAbortCode.BAD_SEQUENCE, f"block segment number {seqno}")
        else:  # lost one: ignore the rest of this block, acknowledge the last good one (CiA 301)
            self.faults.note("block sequence", "block segment %d after %d: retransmission asked", seqno, self._seq)
        if seqno >= self._blksize or last:
            ack = self._seq
            self._seq = 0
            self.send_response(bytes([0xA2, ack, self._blksize]) + bytes(5))

    # ---------------------------------------------------------------- aborts
    def _client_abort(self, data: bytes) -> None:
        _, index, sub, code = _ABORT.unpack_from(data)
        self.last_received_error = code
        self.faults.note("client abort", "the client aborted 0x%04X sub%d: 0x%08X", index, sub, code)
        self._clear()

    def _respond(self, command: int) -> None:
        response = bytearray(8)
        _HEAD.pack_into(response, 0, command, self._index, self._subindex)
        self.send_response(response)

    def _send_abort(self, code: int) -> None:
        try:
            self.send_response(_ABORT.pack(0x80, self._index or 0, self._subindex or 0, int(code)))
        except Exception:
            log.exception("%s: could not send an SDO abort", self.name)

    def abort(self, abort_code: int = SdoAbortCode.GENERAL) -> None:
        """Abort the open transfer (canopen's API)."""
        with self._lock:
            self._clear()
            self._send_abort(abort_code)
