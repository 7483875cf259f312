"""A wheel sensor as a CiA 301 CANopen device: canopen's ``LocalNode`` fed by a sample source.

The object dictionary is ``eds/toe_sensor.eds`` (or the simulated sensor's
superset); ``WheelSensorNode`` serves it by SDO and adds what canopen's
``LocalNode`` leaves to the application (it never sends a TPDO by itself, on
SYNC or by timer, and its SDO server is replaced by toecan's own). The CiA 301 services
it shares with the master device live once each in their own modules:
``toecan.nmt`` (NMT slave), ``toecan.heartbeat`` (producer),
``toecan.sdoserver`` (the SDO server, block transfer included),
``toecan.emcy`` (EMCY and 0x1003), ``toecan.commparams`` (which COB-IDs may
be configured, every n-th SYNC), ``toecan.storerestore`` (0x1010/0x1011
signatures); this class keeps what is the sensor's own:
sampling, the process image, capture and calibration, its objects and
non-volatile memory (``toecan.nvm``).

- NMT: boot-up message, PRE-OPERATIONAL / OPERATIONAL / STOPPED, reset node
  (application and communication objects back to their power-on values from
  non-volatile memory, poses cleared, the software ZERO undone) and reset
  communication (0x1000–0x1FFF only); producer heartbeat from 0x1017. SDO is
  served in PRE-OPERATIONAL and OPERATIONAL, not in STOPPED; PDOs go out only
  in OPERATIONAL; EMCY not in STOPPED (CiA 301).
- SYNC (COB-ID from 0x1005): TPDO1/TPDO2 are built from their mapping
  (0x1A00/0x1A01) and communication parameters (0x1800/0x1801: COB-ID, bit 31
  = not valid; transmission type n = 1..240 = every n-th SYNC since entering
  OPERATIONAL). The TPDOs of one SYNC carry the same sample set and the same
  counter 0x2003, which goes up by one per transmitted sample set (the first
  after a reset carries 1). The values are the node's current process image,
  the same numbers SDO reads of 0x2000–0x2003 return at that moment.
- Errors: 0x1001 error register and 0x1003 history (newest first, at most 8,
  writing 0 to sub0 clears it); an EMCY when a condition appears and an EMCY
  "error reset" (0x0000, with the register still set by other conditions)
  when it clears. Conditions:

  ====================  ======  ==============  =========================================
  condition             code    0x1001 bits     manufacturer byte 0
  ====================  ======  ==============  =========================================
  IMU fault             0x5000  generic         1 IMU reports a fault, 2 no samples for
                                                0.5 s, 3 the source failed or sent
                                                unusable values
  acceleration clipped  0xFF00  generic, manuf  0
  calibration lost      0xFF01  generic, manuf  1 state file unreadable, previous
                                                generation restored, 2 nothing readable:
                                                defaults. Cleared by the next 0x1010 save.
  ====================  ======  ==============  =========================================

- Calibration (0x2100, 0x2110..0x2117): ZERO re-references in software: the
  new G0 is the gyro frame now — the mean orientation of the last 0.5 s
  (``geometry.mean_rotation``) when the stationary bit is set, so the
  reference carries no single-sample noise, else the latest sample — and
  every later sample is reported as ``R_zero^T · R_raw`` (eq. 1 both ways,
  ``toecan.geometry``). It clears the poses. CAPTURE answers at once with state 1 and averages the
  next ``sub4`` samples at the IMU rate; if the peak-to-peak spread of any
  Euler angle over them exceeds ``sub5`` (or an IMU fault flag shows up among
  them) it ends in state 0x81 and stores nothing, else the pose (circular
  mean, ``geometry.mean_euler``; largest per-angle standard deviation) goes
  into the next free slot (0x82 when all 8 are used). A CAPTURE while one is
  running, any other command during a capture, or a CAPTURE while the IMU
  fault is on is refused with 0x08000022.
- 0x2200 (the calibration result) is writable only in PRE-OPERATIONAL
  (0x08000022); each value is range checked (0x06090030); writing any of sub1–7
  clears sub8 (valid), and setting sub8 = 1 checks that the z and x axes are
  unit vectors and orthogonal within 1e-4 — so a master writes sub1..7, then
  sub8. Status bit1 mirrors sub8.
- 0x2210/0x2211 (the intrinsic IMU calibration, ``toecan.intrinsic``): the
  same rules (PRE-OPERATIONAL only; writing a value clears sub20; sub20 = 1
  checks the matrices are finite and within 0.2 of the identity). While
  sub20 is 1 the node applies it to its raw samples before eq. (1):
  accelerations ``C_a·(raw − b_a)``, orientations re-integrated through C_g
  from the first sample after it became valid (at boot: from power-on).
- 0x2212 (the intrinsic procedure, ``toecan.intrinsicrun``): START records
  the raw samples, POSE averages the next sub4 as a still pose (0x81 if it
  moved: not kept, the recording goes on), FIT (PRE-OPERATIONAL only, else
  0x08000022) fits in a worker thread and, if the fit passes, writes
  0x2210/0x2211 with sub20 = 1 (applied at once; 0x1010 stores them);
  state 0x82–0x86 say why not, and nothing is written. A command while a
  pose or the fit runs, or START/POSE while the IMU fault is on, aborts
  0x08000022; a reset drops the recording.
- 0x2220 (the full-resolution window): the node keeps its last
  ``FULLRES_MAX_SAMPLES`` output samples (Euler set as TPDO1 sends it, after
  ZERO and the intrinsic calibration; acceleration as TPDO2) before they are
  rounded to INTEGER16 counts. Writing sub1 = 1 (LATCH) averages the last
  sub2 of them (circular mean, ``geometry.mean_euler``) into sub5–13 at
  1e-5° / 1e-6 g, with the sample counter then (sub4) and the state (sub3:
  1, 0x81 fewer samples held, 0x82 a flagged sample among them); the subs read
  afterwards all belong to that window. ZERO empties the buffer (its samples
  are of the old G0). What the master reads for the reference, the runout
  captures and the final reading, so a reading's floor is the sensor's noise,
  not the PDO's step.
- Non-volatile memory (``toecan.nvm``): 0x1010 sub1 "save" stores 0x1017,
  0x1800/0x1801 sub1-3,5, 0x2100 sub4-5, 0x2200 and 0x2210/0x2211; 0x1011 sub1 "load" erases
  them (the defaults apply after the next reset, CiA 301). Both are restored
  on boot and on reset node; reset communication re-applies the stored
  communication parameters. A wrong signature aborts 0x08000020, a failing
  write 0x06060000.
- Range checks: every written number is checked against the EDS LowLimit /
  HighLimit (0x06090030); REAL32 values must be finite.

Threading. canopen and python-can call back on the Notifier thread (SDO, NMT,
SYNC): those handlers never block and never raise into python-can. A sample
thread per node pulls the source at the IMU rate (``read_until`` with the
node's clock), updates the process image, stationarity, saturation and fault
flags and feeds captures. One lock guards the node's state; frames are sent
outside it. A node made with ``sample_thread=False`` has no thread of its
own: its owner calls ``tick()`` (the sample thread's step) regularly — the
simulated sensors' runner drives all its nodes from one thread, at a lower
rate — and every SYNC (in OPERATIONAL) and every SDO request to 0x2000–0x2003
or 0x2100, and every download to 0x2220 (the LATCH), first reads the samples due by then, so TPDOs and those SDO answers
carry the latest sample, ZERO takes the latest window, and a capture gets the
same samples as with a thread of its own (it takes the first ``sub4`` samples
stamped after the command, however they are read). Other SDO requests (the
technician objects a master polls, say) read nothing, so they cost no more.

A sample source is anything with ``rate_hz``, ``read_until(t_s)`` returning a
block with ``t_s (n,)``, ``euler_deg (n, 3)``, ``accel_g (n, 3)`` and
``fault (n,)`` arrays (``toecan.sim.SampleBlock`` is one), and ``close()``:
the IMU simulator (``toecan.simnode``) or a hardware driver.
"""

from __future__ import annotations

import datetime
import logging
import math
import operator
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Protocol, Sequence, runtime_checkable

import canopen
import numpy as np
from canopen import LocalNode, objectdictionary
from canopen.sdo import SdoAbortedError
from numpy.typing import NDArray

from toecan import storerestore
from toecan.commparams import check_sync_cob_id, check_tpdo_cob_id, count_sync
from toecan.emcy import EmcyProducer
from toecan.geometry import euler_to_matrix, matrix_to_euler, mean_euler, mean_rotation, relative_euler_deg, wrap_deg
from toecan.heartbeat import HeartbeatProducer
from toecan.nmt import SDO_STATES, NmtSlave
from toecan.nvm import NodeNvm, NvmError, NvmLoad, NvmStatus
from toecan.protocol import (
    ACCEL_G_PER_LSB,
    EULER_DEG_PER_LSB,
    FULLRES_DEG_PER_LSB,
    FULLRES_G_PER_LSB,
    FULLRES_MAX_SAMPLES,
    NUM_POSES,
    POSE_DEG_PER_LSB,
    STATIONARITY_DEG_PER_LSB,
    CalibrationCommand,
    CalibrationState,
    CalibrationSub,
    CalResultSub,
    EmcyCode,
    IntrinsicCommand,
    IntrinsicProcedureSub,
    IntrinsicState,
    FullResCommand,
    FullResState,
    FullResSub,
    IntrinsicSub,
    ErrorRegister,
    FunctionCode,
    NmtState,
    PoseSub,
    SdoAbortCode,
    SensorObject,
    StatusFlag,
    StdObject,
    sensor_od,
)
from toecan.intrinsic import IntrinsicCalibration, OrientationCorrector
from toecan.intrinsicrun import ImuFigures, IntrinsicRun
from toecan.sdoserver import SdoServer, decode_number, od_entry

__all__ = [
    "Samples",
    "SampleRow",
    "SampleSource",
    "Pose",
    "ImuFaultReason",
    "NvmProblem",
    "STORED_PARAMETERS",
    "UNIT_TOLERANCE",
    "WheelSensorNode",
]

log = logging.getLogger("toecan.node")

Array = NDArray[np.float64]

#: What 0x1010 "save" puts in non-volatile memory, as (index, subindex).
STORED_PARAMETERS: tuple[tuple[int, int], ...] = (
    (StdObject.PRODUCER_HEARTBEAT, 0),
    *((StdObject.TPDO1_COMM, s) for s in (1, 2, 3, 5)),
    *((StdObject.TPDO2_COMM, s) for s in (1, 2, 3, 5)),
    (SensorObject.CALIBRATION, CalibrationSub.SAMPLES_PER_CAPTURE),
    (SensorObject.CALIBRATION, CalibrationSub.STATIONARITY_LIMIT),
    *((SensorObject.CAL_RESULT, s) for s in CalResultSub),
    *((SensorObject.INTRINSIC, s) for s in range(1, IntrinsicSub.VALID)),  # sub1-19 (sub2-9 have no enum name)
    *((SensorObject.INTRINSIC_SIGMA, s) for s in range(1, 19)),
    (SensorObject.INTRINSIC, IntrinsicSub.VALID),  # last: restored once the values it vouches for are
)

#: How far from the identity a valid intrinsic calibration's matrices may be (a 20 % scale error is a broken unit).
INTRINSIC_MAX_DEVIATION = 0.2

#: Tolerance of the unit length and orthogonality of the 0x2200 axes when sub8 is set to 1.
UNIT_TOLERANCE = 1e-4

#: No sample for this long (s; or 20 sample periods if longer) is an IMU fault.
NO_DATA_TIMEOUT_S = 0.5
#: Window (s) of the stationary status bit: peak-to-peak spread within 0x2100 sub5.
STATIONARY_WINDOW_S = 0.5
#: The sample thread wakes at most this often (Hz); a faster IMU is read in batches.
MAX_TICK_HZ = 100.0

_COB_INVALID = 0x80000000


@runtime_checkable
class Samples(Protocol):
    """A block of IMU samples (``toecan.sim.SampleBlock`` is one); the node only reads them."""

    @property
    def t_s(self) -> Any: ...  # (n,) seconds on the source's clock
    @property
    def euler_deg(self) -> Any: ...  # (n, 3) yaw, pitch, roll of G relative to the IMU's own G0 (eq. 1)
    @property
    def accel_g(self) -> Any: ...  # (n, 3) specific force in G, g (+1 g upward when still)
    @property
    def fault(self) -> Any: ...  # (n,) bool: the IMU flags the sample as bad


#: One sample in plain floats: (t_s, yaw, pitch, roll, ax, ay, az, fault), units as in ``Samples``.
SampleRow = tuple[float, float, float, float, float, float, float, bool]


@runtime_checkable
class SampleSource(Protocol):
    """What feeds a node: the IMU simulator or a hardware driver.

    A source may also offer ``read_rows_until(t_s) -> list[SampleRow]``, the
    same samples as plain rows; the node then uses it. At the SYNC rate a
    read is mostly one sample, and numpy's cost per call on a (1, 3) array
    was most of what the node spent per SYNC.
    """

    rate_hz: float

    def read_until(self, t_s: float) -> Samples:
        """The samples not yet returned with time ≤ ``t_s`` (s since the node started; may be empty)."""
        ...

    def close(self) -> None:
        """Release the device (called once by ``WheelSensorNode.stop``)."""
        ...


@dataclass(frozen=True)
class Pose:
    """A captured pose: circular mean Euler set (deg), largest per-angle std dev (deg), samples."""

    euler_deg: tuple[float, float, float]
    std_dev_deg: float
    samples: int


class ImuFaultReason:
    """Manufacturer byte 0 of the IMU-fault EMCY (0x5000)."""

    FLAGGED = 1
    NO_DATA = 2
    SOURCE_ERROR = 3


class NvmProblem:
    """Manufacturer byte 0 of the calibration-lost EMCY (0xFF01)."""

    BACKUP_USED = 1
    DEFAULTS = 2


@dataclass
class _Condition:
    code: int
    register: int
    info: int  # manufacturer byte 0


_EULER_INDEX, _ACCEL_INDEX, _COUNTER_INDEX = int(SensorObject.EULER), int(SensorObject.ACCEL), int(SensorObject.COUNTER)
_STATUS_INDEX = int(SensorObject.STATUS)
#: The process image as ``_answer_sync`` hands it to a TPDO: (yaw, pitch, roll, ax, ay, az, counter, status).
_LIVE_SLOTS = {(_EULER_INDEX, 1): 0, (_EULER_INDEX, 2): 1, (_EULER_INDEX, 3): 2,
               (_ACCEL_INDEX, 1): 3, (_ACCEL_INDEX, 2): 4, (_ACCEL_INDEX, 3): 5,
               (_COUNTER_INDEX, 0): 6, (_STATUS_INDEX, 0): 7}


@dataclass
class _Tpdo:
    """A TPDO as its communication and mapping parameters define it (rebuilt when one of them changes)."""

    number: int  # 1, 2
    cob_raw: int  # 0x1800+n-1 sub1 as written (bits 31/30 included)
    transmission_type: int
    mapping: list[objectdictionary.ODVariable]
    sync_count: int = 0
    hooked: frozenset[int] = frozenset()  # object indices served by hooks (their values are not the process image's)
    pack: struct.Struct | None = None  # all mapped values at once (None: a type struct cannot pack)
    # Where every mapped value sits in the process image tuple (``_LIVE_SLOTS``), when all of them do
    # and struct packs them: the payload is then one itemgetter and one pack per SYNC.
    live: Callable[[tuple[int, ...]], tuple[int, ...]] | None = None
    needs_status: bool = False
    valid: bool = field(init=False)
    cob_id: int = field(init=False)

    def __post_init__(self) -> None:
        self.valid = not self.cob_raw & _COB_INVALID
        self.cob_id = self.cob_raw & 0x7FF
        types = objectdictionary.ODVariable.STRUCT_TYPES
        if self.mapping and all(v.data_type in types for v in self.mapping):
            # data_type is Optional to mypy; the all() above found each one in types
            self.pack = struct.Struct("<" + "".join(types[v.data_type].format.lstrip("<")  # type: ignore[index]
                                                    for v in self.mapping))
        slots = [_LIVE_SLOTS.get((v.index, v.subindex)) for v in self.mapping if v.index not in self.hooked]
        if self.pack is not None and len(slots) == len(self.mapping) >= 2 and None not in slots:
            self.live = operator.itemgetter(*slots)
        self.needs_status = any(v.index == _STATUS_INDEX for v in self.mapping)


@dataclass
class _Capture:
    t_command_s: float
    needed: int
    limit_deg: float
    euler: list[Array]
    fault: bool = False

    @property
    def count(self) -> int:
        return sum(len(e) for e in self.euler)


class _Window:
    """The last ``size`` Euler sets, and whether their spread is within a limit (the stationary bit).

    The rows are a ring of plain tuples. ``within`` answers exactly what a
    full pass (``_spread_deg``) would, but at the SYNC rate mostly from two
    cheap facts: the running bounds of every row since the last full pass (a
    superset of the window: within them, the window is within), and the
    newest row against the oldest (further apart than the limit, the window
    is not). Only when neither decides is the window passed over, and the
    bounds start again from it. (Numpy's cost per call on a (1, 3) array, and
    then a queue of extremes, were most of the node's time per SYNC.)
    """

    def __init__(self, size: int, bounds: bool = True) -> None:
        self.size = size
        self._track = bounds
        self.clear()

    def __len__(self) -> int:
        return len(self._rows)

    @property
    def full(self) -> bool:
        return len(self._rows) == self.size

    def clear(self) -> None:
        self._rows: list[Sequence[float]] = []
        self._next = 0  # where the next row goes once the ring is full (then also the oldest row)
        inf = math.inf
        self._bounds = [-inf, inf, -inf, inf, -inf, inf]  # hi, lo of each angle since the last full pass

    def extend(self, rows: Array) -> None:
        for row in rows[-self.size:].tolist():
            self.append(row)

    def append(self, row: Sequence[float]) -> None:
        """One Euler set (plain floats)."""
        rows = self._rows
        if len(rows) < self.size:
            rows.append(row)
        else:
            rows[self._next] = row
            self._next = (self._next + 1) % self.size
        if not self._track:
            return
        b = self._bounds
        if len(rows) == 1:
            b[:] = [row[0], row[0], row[1], row[1], row[2], row[2]]
            return
        y, p, r = row[0], row[1], row[2]
        if y > b[0]:
            b[0] = y
        elif y < b[1]:
            b[1] = y
        if p > b[2]:
            b[2] = p
        elif p < b[3]:
            b[3] = p
        if r > b[4]:
            b[4] = r
        elif r < b[5]:
            b[5] = r

    def within(self, limit_deg: float, ref: Sequence[float] | Array) -> bool:
        """``all(_spread_deg(self.array(), ref) <= limit_deg)`` (``ref`` one of the rows, the newest)."""
        if not self._rows:
            return True
        b = self._bounds
        if b[0] - b[1] <= limit_deg and b[2] - b[3] <= limit_deg and b[4] - b[5] <= limit_deg and limit_deg < 180.0:
            return True  # (a raw spread under 180° is the spread across the seam too)
        new, old = self._rows[self._next - 1], self._rows[self._next if self.full else 0]
        for k in (0, 1, 2):
            d = abs(new[k] - old[k]) % 360.0
            if min(d, 360.0 - d) > limit_deg:
                return False  # two rows further apart than the limit, across the seam or not
        a = self.array()
        hi, lo = a.max(axis=0), a.min(axis=0)
        self._bounds = [float(hi[0]), float(lo[0]), float(hi[1]), float(lo[1]), float(hi[2]), float(lo[2])]
        if float((hi - lo).max()) < 180.0:
            return float((hi - lo).max()) <= limit_deg
        return bool(np.all(_spread_deg(a, np.asarray(ref, dtype=float)) <= limit_deg))

    def array(self) -> Array:
        """The rows held (n, 3), in no particular order (what the window is used for does not depend on it)."""
        return np.array(self._rows, dtype=float).reshape(-1, 3)


# the status bits as plain ints: IntFlag arithmetic costs microseconds per operation, at the SYNC rate
_ST_STATIONARY, _ST_CAL_VALID, _ST_CAPTURE_BUSY, _ST_IMU_FAULT, _ST_SATURATED = (
    int(StatusFlag.STATIONARY), int(StatusFlag.CALIBRATION_VALID), int(StatusFlag.CAPTURE_BUSY),
    int(StatusFlag.IMU_FAULT), int(StatusFlag.SATURATED))

#: Objects whose SDO access reads the due samples first on a node without a sample thread.
_SAMPLED_OBJECTS = frozenset(
    (SensorObject.EULER, SensorObject.ACCEL, SensorObject.STATUS, SensorObject.COUNTER, SensorObject.CALIBRATION,
     SensorObject.INTRINSIC_PROCEDURE)
)
_FULLRES_INDEX = int(SensorObject.FULLRES)  # its downloads (the LATCH) read the due samples first, its uploads not


class _FineBuffer:
    """The node's last ``size`` output samples at full resolution (Euler set, acceleration, fault flag) in
    a ring of plain tuples: one written per sample, read only by a LATCH (0x2220)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.clear()

    def clear(self) -> None:
        self._rows: list[tuple[float, ...]] = []
        self._next = 0

    def extend(self, euler: Array, accel: Array, fault: NDArray[np.bool_]) -> None:
        n = min(euler.shape[0], self.size)
        for e, a, f in zip(euler[-n:].tolist(), accel[-n:].tolist(), fault[-n:].tolist()):
            self.append(e, a, f)

    def append(self, euler: Sequence[float], accel: Sequence[float], fault: bool) -> None:
        """One sample (plain floats)."""
        row = (euler[0], euler[1], euler[2], accel[0], accel[1], accel[2], 1.0 if fault else 0.0)
        if len(self._rows) < self.size:
            self._rows.append(row)
        else:
            self._rows[self._next] = row
            self._next = (self._next + 1) % self.size

    def last(self, n: int) -> Array:
        """The last min(n, held) rows (n, 7), oldest first."""
        rows = self._rows if len(self._rows) < self.size else self._rows[self._next:] + self._rows[:self._next]
        n = min(n, len(rows))
        return np.array(rows[len(rows) - n:], dtype=float).reshape(-1, 7)


@dataclass(frozen=True)
class _Latched:
    """A LATCH's result (0x2220 sub3–13) in counts."""

    state: int
    counter: int
    count: int
    euler: tuple[int, int, int]
    accel: tuple[int, int, int]
    std: int
    accel_std: int


def _latch(rows: Array, wanted: int, counter: int) -> _Latched:
    """0x2220's means of ``rows`` (``_FineBuffer.last``): circular mean Euler set, mean acceleration,
    per-sample standard deviations (RMS of the three axes), rounded to the object's LSBs."""
    n = rows.shape[0]
    if n == 0:
        return _Latched(int(FullResState.SHORT), counter, 0, (0, 0, 0), (0, 0, 0), 0, 0)
    e, a = rows[:, 0:3], rows[:, 3:6]
    mean = mean_euler(e)
    dev = wrap_deg(e - mean)
    a_mean = a.mean(axis=0)
    ddof = 1 if n > 1 else 0
    std = float(np.sqrt(np.mean(np.var(dev, axis=0, ddof=ddof))))
    a_std = float(np.sqrt(np.mean(np.var(a, axis=0, ddof=ddof))))
    state = FullResState.FAULT if rows[:, 6].any() else FullResState.SHORT if n < wanted else FullResState.LATCHED
    em = wrap_deg(mean)
    return _Latched(
        int(state), counter, n,
        (int(round(em[0] / FULLRES_DEG_PER_LSB)), int(round(float(mean[1]) / FULLRES_DEG_PER_LSB)),
         int(round(em[2] / FULLRES_DEG_PER_LSB))),
        (int(round(float(a_mean[0]) / FULLRES_G_PER_LSB)), int(round(float(a_mean[1]) / FULLRES_G_PER_LSB)),
         int(round(float(a_mean[2]) / FULLRES_G_PER_LSB))),
        min(0xFFFFFFFF, int(round(std / FULLRES_DEG_PER_LSB))), min(0xFFFFFFFF, int(round(a_std / FULLRES_G_PER_LSB))),
    )


_NO_T, _NO, _NO_F = np.zeros(0), np.zeros((0, 3)), np.zeros(0, dtype=bool)


def _rows_to_arrays(rows: Sequence[SampleRow]) -> tuple[Array, Array, Array, NDArray[np.bool_]]:
    """``SampleRow``s as the arrays ``_ingest`` takes: t (n,), Euler (n, 3), acceleration (n, 3), fault (n,)."""
    if not rows:
        return _NO_T, _NO, _NO, _NO_F
    a = np.array([r[:7] for r in rows], dtype=float)
    return a[:, 0], a[:, 1:4], a[:, 4:7], np.array([bool(r[7]) for r in rows])


def _sdo_index(request: bytes | bytearray) -> int | None:
    """The object index of an SDO initiate (upload, download, block) request; None for a segment or abort."""
    ccs = request[0] >> 5
    if ccs in (1, 2, 5, 6):  # initiate download, initiate upload, block upload, block download
        return request[1] | (request[2] << 8)
    return None


def _abort(code: SdoAbortCode) -> SdoAbortedError:
    return SdoAbortedError(int(code))


def _euler_counts(euler_deg: Sequence[float] | Array) -> tuple[int, int, int]:
    """INTEGER16 counts of an Euler set: yaw/roll wrap, pitch within ±16384.

    −32768 (0x8000) is "not available" on the bus, which the master refuses:
    ±180° goes out as ±32767 (the nearer of the two, half a count to one
    count off), never as −32768.
    """
    if isinstance(euler_deg, np.ndarray):
        e = euler_deg.tolist()
    elif type(euler_deg) is tuple:
        e = euler_deg  # (plain floats from the one-sample path)
    else:
        e = [float(x) for x in euler_deg]
    yaw, pitch, roll = round(e[0] / EULER_DEG_PER_LSB), round(e[1] / EULER_DEG_PER_LSB), round(e[2] / EULER_DEG_PER_LSB)
    yaw = yaw - 65536 if yaw >= 32768 else yaw
    roll = roll - 65536 if roll >= 32768 else roll
    if yaw <= -32768:
        yaw = 32767 if e[0] > 0 else -32767
    if roll <= -32768:
        roll = 32767 if e[2] > 0 else -32767
    yaw, roll = min(32767, yaw), min(32767, roll)
    return yaw, max(-16384, min(16384, pitch)), roll


def _accel_counts(accel_g: Sequence[float]) -> tuple[tuple[int, int, int], bool]:
    """INTEGER16 counts of an acceleration and whether any component is clipped at ±16 g."""
    x, y, z = (round(float(accel_g[0]) / ACCEL_G_PER_LSB), round(float(accel_g[1]) / ACCEL_G_PER_LSB),
               round(float(accel_g[2]) / ACCEL_G_PER_LSB))
    clipped = not (-32768 < x < 32767 and -32768 < y < 32767 and -32768 < z < 32767)
    if clipped:
        x, y, z = max(-32768, min(32767, x)), max(-32768, min(32767, y)), max(-32768, min(32767, z))
    return (x, y, z), clipped


def _spread_deg(euler: Array, ref: Array | None = None) -> Array:
    """Peak-to-peak spread of each angle (deg) of an (n, 3) block, across the ±180° seam (around ``ref``,
    one of the rows; default the last)."""
    d = wrap_deg(euler - (euler[-1] if ref is None else ref))
    return d.max(axis=0) - d.min(axis=0)


ReadHook = Callable[[int], "int | float | str | None"]
WriteHook = Callable[[int, "int | float | bytes"], None]


class WheelSensorNode(LocalNode):
    """The wheel sensor (node ``node_id``) on a canopen ``Network``, fed by ``source``.

    ``state_dir``: where the non-volatile memory file lives (None: memory
    only). ``simulated``: serve the simulated sensor's EDS (0x5F00–0x5FFF;
    their behaviour comes from hooks, see ``add_object_hooks``). The node
    owns ``source`` and closes it in ``stop``. ``clock``: monotonic seconds.
    ``sample_thread=False``: no sample thread; the owner calls ``tick()``
    (see the module docstring).

    Typical use::

        network = canopen.Network(bus).connect()   # or share an existing one
        node = WheelSensorNode(1, source, state_dir="state")
        node.start(network)                          # boot-up, PRE-OPERATIONAL, heartbeat
        ...
        node.stop()
    """

    # Typed here for mypy: canopen types a node's id Optional (this one always has
    # one) and its sdo as canopen's server; _init_application_state sets the rest.
    id: int
    sdo: SdoServer
    _counter: int
    _have_sample: bool
    _zero: Array | None
    _window: _Window
    _capture: _Capture | None
    _fine: _FineBuffer
    _fine_command: int
    _fine_latched: "_Latched | None"

    def __init__(
        self,
        node_id: int,
        source: SampleSource,
        *,
        state_dir: str | Path | None = None,
        simulated: bool = False,
        od: canopen.ObjectDictionary | None = None,
        serial_number: int = 0,
        name: str | None = None,
        clock: Callable[[], float] = time.monotonic,
        sample_thread: bool = True,
    ) -> None:
        super().__init__(node_id, od if od is not None else sensor_od(node_id, simulated=simulated))
        self.name = name or f"node {node_id}"
        self.sdo = SdoServer(0x600 + node_id, 0x580 + node_id, self, name=f"{self.name} SDO server")
        rate = getattr(source, "rate_hz", None)
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not math.isfinite(rate) or rate <= 0:
            raise ValueError(f"sample source must have a positive rate_hz, got {rate!r}")
        if not 0 <= int(serial_number) <= 0xFFFFFFFF:
            raise ValueError(f"serial number must fit UNSIGNED32, got {serial_number!r}")
        self.source = source
        self._read_rows: Callable[[float], list[SampleRow]] | None = getattr(source, "read_rows_until", None)
        self.serial_number = int(serial_number)
        self.nvm = NodeNvm(node_id, state_dir)
        self._clock = clock
        self._rate_hz = float(rate)
        self._no_data_timeout_s = max(NO_DATA_TIMEOUT_S, 20.0 / self._rate_hz)
        self.sample_thread = bool(sample_thread)
        #: Sends the node's own frames (TPDOs, EMCY) in one call when set (``toecan.udpsend.UdpFrameSender.send``,
        #: set by the owner of the bus); None: canopen's ``network.send_message`` per frame.
        self.frame_sender: Callable[[Sequence[tuple[int, bytes]]], None] | None = None
        # (index, sub) → (the data_store bytes it was decoded from, the value): parameters read at the SYNC rate
        self._param_cache: dict[tuple[int, int], tuple[bytes | None, Any]] = {}
        self._lock = threading.RLock()
        self._read_lock = threading.Lock()  # one reader of the source at a time, blocks ingested in order
        self._read_s = -math.inf  # node clock of the last read of the source
        self._source_failed = False
        self._nmt = NmtSlave(
            self.name, node_id, self._lock, on_state_change=self._nmt_changed,
            on_reset_node=self.reset_node, on_reset_communication=self.reset_communication,
            active=lambda: self._running,
        )
        self._running = False
        self._stop_event = threading.Event()
        self._thread: threading.Thread | None = None
        self._deferred: deque[Callable[[], None]] = deque()
        self._t0 = 0.0
        self._boot_s = 0.0
        self._heartbeat = HeartbeatProducer(self.name)
        self._sync_cob: int | None = None
        self._read_hooks: dict[int, ReadHook] = {}
        self._write_hooks: dict[int, WriteHook] = {}
        self._nvm_cache: dict[tuple[int, int], int | float] = {}
        self._tpdos: list[_Tpdo] = []
        self.last_nvm_load: NvmLoad | None = None
        """What the last boot or reset node found in non-volatile memory."""
        self._intrinsic: tuple[Array, Array, OrientationCorrector] | None = None  # (C_a, b_a, corrector) while 0x2210 is valid
        figures = getattr(source, "imu_figures", None)
        self._intrinsic_run = IntrinsicRun(self._rate_hz, figures if isinstance(figures, ImuFigures) else None)
        self._init_application_state()

    # ================================================================ lifecycle
    def associate_network(self, network: canopen.Network) -> None:
        super().associate_network(network)
        # Replace canopen's NMT slave (it only sets a state number on reset) and guard the SDO server.
        network.unsubscribe(0, self.nmt.on_command)
        network.unsubscribe(self.sdo.rx_cobid, self.sdo.on_request)
        network.subscribe(0, self._on_nmt)
        network.subscribe(self.sdo.rx_cobid, self._on_sdo_request)

    def remove_network(self) -> None:
        if not self.has_network():
            return
        network = self.network
        for cob, cb in ((0, self._on_nmt), (self.sdo.rx_cobid, self._on_sdo_request)):
            try:
                network.unsubscribe(cob, cb)
            except (KeyError, ValueError):
                pass
        self._unsubscribe_sync()
        # LocalNode.remove_network unsubscribes what it subscribed; re-add them so it finds them.
        network.subscribe(self.sdo.rx_cobid, self.sdo.on_request)
        network.subscribe(0, self.nmt.on_command)
        super().remove_network()

    def start(self, network: canopen.Network | None = None) -> "WheelSensorNode":
        """Power on: join ``network`` (if given), start the sample thread, boot (boot-up, PRE-OPERATIONAL)."""
        if network is not None and not self.has_network():
            network.add_node(self)
        if not self.has_network():
            raise RuntimeError(f"{self.name}: no network: pass one to start() or add the node to a network first")
        if self._running:
            raise RuntimeError(f"{self.name} is already running")
        self._running = True
        self._stop_event.clear()
        self._t0 = self._clock()
        self._source_failed = False
        self.reset_node()
        if self.sample_thread:
            self._thread = threading.Thread(target=self._run, name=f"toecan-node-{self.id}", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Power off: stop the heartbeat and the sample thread, close the source. The node stays on the network."""
        if not self._running:
            return
        self._running = False
        self._stop_event.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)
        self._thread = None
        with self._lock:
            self._heartbeat.stop()
            self._set_state(NmtState.BOOT_UP)
        try:
            self.source.close()
        except Exception:
            log.exception("%s: closing the sample source failed", self.name)

    def __enter__(self) -> "WheelSensorNode":
        """``with node:`` runs it, as the master and its device do: ``start()`` (add it to a network first)."""
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._running

    @property
    def nmt_state(self) -> NmtState:
        return self._nmt.state

    def source_time_s(self) -> float:
        """The node's clock as the source sees it: seconds since ``start``."""
        return self._clock() - self._t0

    def call_soon(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` on the sample thread before its next read (e.g. a power cycle after an SDO answer)."""
        self._deferred.append(fn)

    def add_object_hooks(self, index: int, read: ReadHook | None = None, write: WriteHook | None = None) -> None:
        """Serve object ``index`` through ``read(sub) -> value | None`` (None: stored/default value) and
        ``write(sub, value)`` (may raise ``SdoAbortedError``; the value is stored after it returns).

        Hooks run under the node's lock on the Notifier thread; they must be quick.
        """
        if index not in self.object_dictionary:
            raise KeyError(f"0x{index:04X} is not in {self.name}'s object dictionary")
        if read is not None:
            self._read_hooks[index] = read
        if write is not None:
            self._write_hooks[index] = write
        if read is not None and self._tpdos:
            with self._lock:
                self._refresh_comm()  # a TPDO mapping ``index`` reads it through the hook from now on

    # ================================================================== NMT
    def reset_node(self) -> None:
        """NMT reset node: application and communication objects to their power-on values, then boot."""
        with self._lock:
            log.info("%s: reset node", self.name)
            self._init_application_state()
            self._load_nvm()
        self._boot()

    def reset_communication(self) -> None:
        """NMT reset communication: 0x1000–0x1FFF to their power-on values, boot-up, PRE-OPERATIONAL."""
        log.info("%s: reset communication", self.name)
        self._boot()

    def _boot(self) -> None:
        frames: list[tuple[int, bytes]] = []
        with self._lock:
            self._heartbeat.stop()
            self._set_state(NmtState.BOOT_UP)
            for index in (StdObject.COB_ID_SYNC, StdObject.PRODUCER_HEARTBEAT, StdObject.TPDO1_COMM, StdObject.TPDO2_COMM):
                self.data_store.pop(index, None)
            for key, value in self._nvm_cache.items():
                if key[0] < 0x2000:
                    self._store_value(*key, value)
            self._refresh_comm()
            self._send([(FunctionCode.HEARTBEAT + self.id, b"\x00")])  # boot-up, before any heartbeat
            self._set_state(NmtState.PRE_OPERATIONAL)
            self._boot_s = self.source_time_s()
            self._start_heartbeat()
            for cond in self._conditions.values():  # present since the reset: say so again
                frames.append(self._emcy_frame(cond.code, cond.info))
        self._send(frames)
        log.info("%s: boot-up, PRE-OPERATIONAL", self.name)

    def _set_state(self, state: NmtState) -> None:
        self._nmt.set_state(state)

    def _nmt_changed(self, old: NmtState, new: NmtState) -> None:
        """The NMT state changed (under the lock): canopen's view, the heartbeat, the TPDO counters."""
        self.nmt._state = int(new)  # keep canopen's view (node.nmt.state) in step
        self._heartbeat.update(int(new))
        if new == NmtState.OPERATIONAL:
            for pdo in self._tpdos:
                pdo.sync_count = 0  # every n-th SYNC counted from entering OPERATIONAL
        if new not in SDO_STATES:
            self.sdo.reset()  # a transfer open when the node stopped or reset is gone

    def _start_heartbeat(self) -> None:
        period_ms = int(self._param(StdObject.PRODUCER_HEARTBEAT, 0)) if self._running else 0
        self._heartbeat.start(self.network, self.id, period_ms, int(self._nmt.state))

    # ================================================================= SYNC → TPDO
    def _refresh_comm(self) -> None:
        """Subscribe SYNC and rebuild the TPDO table from 0x1005, 0x1800/0x1801, 0x1A00/0x1A01."""
        sync_cob = int(self._param(StdObject.COB_ID_SYNC, 0)) & 0x7FF
        if sync_cob != self._sync_cob:
            self._unsubscribe_sync()
            if self.has_network():
                self.network.subscribe(sync_cob, self._on_sync)
            self._sync_cob = sync_cob
        old = {p.number: p.sync_count for p in self._tpdos}
        tpdos = []
        for n in (1, 2):
            comm, mapping = StdObject.TPDO1_COMM + n - 1, StdObject.TPDO1_MAPPING + n - 1
            if comm not in self.object_dictionary:
                continue
            tpdos.append(_Tpdo(n, int(self._param(comm, 1)), int(self._param(comm, 2)), self._mapping(mapping),
                               old.get(n, 0), frozenset(self._read_hooks)))
        self._tpdos = tpdos

    def _unsubscribe_sync(self) -> None:
        if self._sync_cob is not None and self.has_network():
            try:
                self.network.unsubscribe(self._sync_cob, self._on_sync)
            except (KeyError, ValueError):
                pass
        self._sync_cob = None

    def _mapping(self, index: int) -> list[objectdictionary.ODVariable]:
        count = int(self._param(index, 0))
        variables, bits = [], 0
        for sub in range(1, count + 1):
            entry = int(self._param(index, sub))
            obj_index, obj_sub, length = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
            var = self._find_object(obj_index, obj_sub)
            if len(var) != length or length % 8:
                raise ValueError(f"0x{index:04X} sub{sub}: mapping 0x{entry:08X} does not match {var.name} ({len(var)} bits)")
            variables.append(var)
            bits += length
        if bits > 64:
            raise ValueError(f"0x{index:04X}: mapping of {bits} bits exceeds 8 bytes")
        return variables

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if not self.sample_thread and self._running and self._nmt.pdo_allowed:
            self._sample()  # the TPDOs carry the latest sample (never raises)
        self._answer_sync()

    def _answer_sync(self) -> None:
        """The TPDOs one SYNC makes due, from the process image as it is (never raises)."""
        try:
            frames: list[tuple[int, bytes]] = []
            with self._lock:
                if not self._nmt.pdo_allowed or not self._have_sample:
                    return
                due = []
                for pdo in self._tpdos:
                    if not pdo.valid:
                        continue
                    pdo.sync_count, now = count_sync(pdo.sync_count, pdo.transmission_type)
                    if now:
                        due.append(pdo)
                if not due:
                    return
                self._counter = (self._counter + 1) & 0xFF
                status = self._status() if any(pdo.needs_status for pdo in due) else 0
                image = (*self._euler, *self._accel, self._counter, status)
                for pdo in due:
                    frames.append((pdo.cob_id, self._tpdo_payload(pdo, image)))
            self._send(frames)
        except Exception:
            log.exception("%s: SYNC handling failed", self.name)

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """An NMT command (COB-ID 0): to the NMT slave (a subclass may first finish what came before it)."""
        self._nmt.on_command(can_id, data, timestamp)

    # =================================================================== SDO
    def _on_sdo_request(self, can_id: int, data: bytearray, timestamp: float) -> None:
        try:
            if not self._nmt.sdo_allowed or not self._running:
                return
            if (not self.sample_thread and len(data) == 8 and not self.sdo.expects_block_segment
                    and ((index := _sdo_index(data)) in _SAMPLED_OBJECTS
                         or (index == _FULLRES_INDEX and data[0] >> 5 == 1))):
                self._sample()  # live values, stationarity, capture state and ZERO as of now
            self.sdo.on_request(can_id, data, timestamp)  # never raises: every failure is an abort
        except Exception:
            log.exception("%s: SDO request %s failed", self.name, bytes(data).hex())

    def _find_object(self, index: int, subindex: int) -> objectdictionary.ODVariable:
        return od_entry(self.object_dictionary, index, subindex)

    def get_data(self, index: int, subindex: int, check_readable: bool = False) -> bytes:
        obj = self._find_object(index, subindex)
        if check_readable and not obj.readable:
            raise _abort(SdoAbortCode.WRITE_ONLY)
        with self._lock:
            value = self._read_value(index, subindex)
        if value is not None:
            return obj.encode_raw(value)
        return super().get_data(index, subindex, check_readable)

    def set_data(self, index: int, subindex: int, data: bytes, check_writable: bool = False) -> None:
        obj = self._find_object(index, subindex)
        if check_writable and not obj.writable:
            raise _abort(SdoAbortCode.READ_ONLY)
        data = bytes(data)
        value: int | float | bytes = data
        if obj.data_type in objectdictionary.NUMBER_TYPES:
            value = decode_number(obj, data)
        frames: list[tuple[int, bytes]] = []
        with self._lock:
            store = self._write_value(index, subindex, value, frames)
            if store:
                self.data_store.setdefault(index, {})[subindex] = data
                self._after_write(index, subindex)
        self._send(frames)

    def _read_value(self, index: int, sub: int) -> int | float | str | None:
        """Values the application owns (None: stored or EDS default)."""
        if index in self._read_hooks:
            value = self._read_hooks[index](sub)
            if value is not None:
                return value
        if index in (SensorObject.EULER, SensorObject.ACCEL, SensorObject.STATUS, SensorObject.COUNTER):
            return self._live_value(index, sub)
        if index == StdObject.ERROR_REGISTER:
            return self._error_register()
        if index == StdObject.ERROR_FIELD:
            return self._emcy.read_error_field(sub)
        if index == StdObject.IDENTITY and sub == 4:
            return self.serial_number
        if index in storerestore.OBJECTS:
            return storerestore.read(index, sub)  # CiA 301: stores / restores on command only
        if index == SensorObject.CALIBRATION:
            if sub == CalibrationSub.COMMAND:
                return self._cal_command
            if sub == CalibrationSub.STATE:
                return int(self._cal_state)
            if sub == CalibrationSub.POSE_COUNT:
                return len(self._poses)
        if index == SensorObject.INTRINSIC_PROCEDURE:
            return self._intrinsic_value(sub)
        if index == SensorObject.FULLRES and sub != 0:
            return self._fullres_value(sub)
        if SensorObject.POSE_0 <= index < SensorObject.POSE_0 + NUM_POSES and sub != 0:
            n = index - SensorObject.POSE_0
            if n >= len(self._poses):
                return 0
            pose = self._poses[n]
            if sub in (PoseSub.YAW, PoseSub.PITCH, PoseSub.ROLL):
                return int(round(pose.euler_deg[sub - 1] / POSE_DEG_PER_LSB))
            if sub == PoseSub.STD_DEV:
                return min(0xFFFFFFFF, int(round(pose.std_dev_deg / POSE_DEG_PER_LSB)))
            if sub == PoseSub.SAMPLES:
                return pose.samples
        return None

    def _fullres_value(self, sub: int) -> int | None:
        """0x2220 sub1, 3–13 (sub2 is a stored parameter: None)."""
        if sub == FullResSub.COMMAND:
            return self._fine_command
        if sub == FullResSub.SAMPLES:
            return None
        f = self._fine_latched
        if f is None:
            return int(FullResState.EMPTY) if sub == FullResSub.STATE else 0
        if FullResSub.YAW <= sub <= FullResSub.ROLL:
            return f.euler[sub - FullResSub.YAW]
        if FullResSub.ACCEL_X <= sub <= FullResSub.ACCEL_Z:
            return f.accel[sub - FullResSub.ACCEL_X]
        values: dict[int, int] = {FullResSub.STATE: f.state, FullResSub.COUNTER: f.counter, FullResSub.COUNT: f.count,
                                  FullResSub.STD_DEV: f.std, FullResSub.ACCEL_STD_DEV: f.accel_std}
        return values.get(sub)

    def _tpdo_payload(self, pdo: _Tpdo, image: tuple[int, ...]) -> bytes:
        """The bytes of a TPDO: every mapped value packed by one struct (this runs at the SYNC rate).

        The live objects come from ``image`` (``_LIVE_SLOTS``: what ``_read_value`` would return, the
        status computed once for the SYNC's TPDOs); any other object is read as an SDO upload would.
        """
        if pdo.live is not None:
            return pdo.pack.pack(*pdo.live(image))  # type: ignore[union-attr]  # live implies pack
        values: list[Any] = []
        for v in pdo.mapping:
            slot = _LIVE_SLOTS.get((v.index, v.subindex))
            values.append(image[slot] if slot is not None and v.index not in pdo.hooked else self._pdo_value(v))
        if pdo.pack is not None:
            try:
                return pdo.pack.pack(*values)
            except struct.error:
                pass  # e.g. a float in an integer object: let canopen convert (or refuse) it
        return b"".join(v.encode_raw(value) for v, value in zip(pdo.mapping, values))

    def _pdo_value(self, var: objectdictionary.ODVariable) -> int | float | str:
        value = self._read_value(var.index, var.subindex)
        return self._param(var.index, var.subindex) if value is None else value

    def _live_value(self, index: int, sub: int) -> int:
        if index == SensorObject.EULER:
            return self._euler[sub - 1] if 1 <= sub <= 3 else 3
        if index == SensorObject.ACCEL:
            return self._accel[sub - 1] if 1 <= sub <= 3 else 3
        if index == SensorObject.STATUS:
            return int(self._status())
        if index == SensorObject.COUNTER:
            return self._counter
        raise KeyError(index)

    def _write_value(self, index: int, sub: int, value: int | float | bytes, frames: list[tuple[int, bytes]]) -> bool:
        """Apply an SDO write (range already checked); raise SdoAbortedError to refuse; True = store it."""
        if index in self._write_hooks:
            self._write_hooks[index](sub, value)
            return True
        if index == StdObject.ERROR_FIELD:
            self._emcy.write_error_field(sub, value)
            return False
        if index == StdObject.COB_ID_SYNC:
            assert isinstance(value, int)
            check_sync_cob_id(value, self._cob_ids_in_use(exclude=index))  # no SYNC producer here
            return True
        if index in storerestore.OBJECTS:
            storerestore.command(index, value, store=lambda: self._store_nvm(frames), restore=self._erase_nvm)
            return False
        if index in (StdObject.TPDO1_COMM, StdObject.TPDO2_COMM) and sub == 1:
            assert isinstance(value, int)
            check_tpdo_cob_id(value, int(self._param(index, 1)), self._cob_ids_in_use(exclude=index))
            return True
        if index == SensorObject.CALIBRATION and sub == CalibrationSub.COMMAND:
            assert isinstance(value, int)
            self._calibration_command(value)
            return True
        if index == SensorObject.INTRINSIC_PROCEDURE and sub == IntrinsicProcedureSub.COMMAND:
            assert isinstance(value, int)
            self._intrinsic_command(value)
            return False
        if index == SensorObject.FULLRES and sub == FullResSub.COMMAND:
            assert isinstance(value, int)
            self._fine_command = value
            if value == FullResCommand.LATCH:
                wanted = int(self._param(SensorObject.FULLRES, FullResSub.SAMPLES))
                self._fine_latched = _latch(self._fine.last(wanted), wanted, self._counter)
            return False
        if index in (SensorObject.INTRINSIC, SensorObject.INTRINSIC_SIGMA):
            if self._nmt.state != NmtState.PRE_OPERATIONAL:
                raise _abort(SdoAbortCode.DEVICE_STATE)
            if index == SensorObject.INTRINSIC and sub == IntrinsicSub.VALID:
                if value == 1:
                    self._check_intrinsic()
                return True
            if index == SensorObject.INTRINSIC and int(self._param(index, IntrinsicSub.VALID)) != 0:
                # a new value voids the old calibration until the master vouches for the new set
                self._store_value(index, IntrinsicSub.VALID, 0)
                self._refresh_intrinsic()
            return True
        if index == SensorObject.CAL_RESULT:
            if self._nmt.state != NmtState.PRE_OPERATIONAL:
                raise _abort(SdoAbortCode.DEVICE_STATE)
            if sub == CalResultSub.VALID:
                if value == 1:
                    self._check_axes()
                return True
            if int(self._param(index, CalResultSub.VALID)) != 0:
                self.data_store.setdefault(index, {})[CalResultSub.VALID] = self._find_object(index, CalResultSub.VALID).encode_raw(0)
            return True
        return True

    def _cob_ids_in_use(self, exclude: int) -> dict[int, str]:
        """The CAN-IDs this node's configurable objects use now, but ``exclude``'s (id → what)."""
        used = {FunctionCode.EMCY + self.id: "EMCY COB-ID (0x1014)"}
        if exclude != StdObject.COB_ID_SYNC:
            used[int(self._param(StdObject.COB_ID_SYNC, 0)) & 0x7FF] = "SYNC COB-ID (0x1005)"
        for comm in (StdObject.TPDO1_COMM, StdObject.TPDO2_COMM):
            if comm != exclude and comm in self.object_dictionary:
                cob = int(self._param(comm, 1))
                if not cob & _COB_INVALID:
                    used[cob & 0x7FF] = f"TPDO COB-ID (0x{comm:04X})"
        return used

    def _after_write(self, index: int, sub: int) -> None:
        if index == SensorObject.INTRINSIC:
            self._refresh_intrinsic()
        elif index == StdObject.PRODUCER_HEARTBEAT:
            self._start_heartbeat()
        elif index in (StdObject.COB_ID_SYNC, StdObject.TPDO1_COMM, StdObject.TPDO2_COMM):
            self._refresh_comm()

    def _check_axes(self) -> None:
        z = np.array([float(self._param(SensorObject.CAL_RESULT, s)) for s in (1, 2, 3)])
        x = np.array([float(self._param(SensorObject.CAL_RESULT, s)) for s in (4, 5, 6)])
        if (
            abs(np.linalg.norm(z) - 1.0) > UNIT_TOLERANCE
            or abs(np.linalg.norm(x) - 1.0) > UNIT_TOLERANCE
            or abs(float(z @ x)) > UNIT_TOLERANCE
        ):
            log.info("%s: 0x2200 refused as valid: |z|=%.6f |x|=%.6f z·x=%.2e", self.name, np.linalg.norm(z), np.linalg.norm(x), z @ x)
            raise _abort(SdoAbortCode.VALUE_RANGE)

    def _intrinsic_values(self) -> tuple[Array, Array, Array]:
        p = [float(self._param(SensorObject.INTRINSIC, s)) for s in range(1, 19)]
        C_a = np.array(p[0:9]).reshape(3, 3)
        C_g = np.array([[p[12], p[15], p[16]], [p[15], p[13], p[17]], [p[16], p[17], p[14]]])
        return C_a, np.array(p[9:12]), C_g

    def _check_intrinsic(self) -> None:
        C_a, b_a, C_g = self._intrinsic_values()
        dev = max(float(np.abs(C_a - np.eye(3)).max()), float(np.abs(C_g - np.eye(3)).max()))
        if not (np.isfinite(C_a).all() and np.isfinite(C_g).all() and np.isfinite(b_a).all()) or dev > INTRINSIC_MAX_DEVIATION:
            log.info("%s: 0x2210 refused as valid: matrices %.3f from the identity", self.name, dev)
            raise _abort(SdoAbortCode.VALUE_RANGE)

    def _refresh_intrinsic(self) -> None:
        """Apply 0x2210 to the raw samples from now on while sub20 is 1 (a fresh corrector: increments from here)."""
        if int(self._param(SensorObject.INTRINSIC, IntrinsicSub.VALID)) != 1:
            if self._intrinsic is not None:
                log.info("%s: intrinsic calibration no longer applied", self.name)
            self._intrinsic = None
            return
        C_a, b_a, C_g = self._intrinsic_values()
        self._intrinsic = (C_a, b_a, OrientationCorrector(C_g))
        log.info("%s: intrinsic calibration of %s applied to the raw samples", self.name,
                 int(self._param(SensorObject.INTRINSIC, IntrinsicSub.DATE)))

    # ============================================================ intrinsic procedure (0x2212)
    def _intrinsic_value(self, sub: int) -> int | float | None:
        run = self._intrinsic_run
        last = run.last
        values: dict[int, int | float] = {
            IntrinsicProcedureSub.COMMAND: int(run.command),
            IntrinsicProcedureSub.STATE: int(run.state),
            IntrinsicProcedureSub.POSE_COUNT: run.poses,
            IntrinsicProcedureSub.RECORDED_S: min(0xFFFF, int(run.recorded_s)),
            IntrinsicProcedureSub.SPREAD: run.spread,
            IntrinsicProcedureSub.CLOSURES: min(0xFF, len(run.closures)),
            IntrinsicProcedureSub.CHI2: 0.0 if last is None else last.chi2_per_dof,
            IntrinsicProcedureSub.RMS_NORM: 0.0 if last is None else last.rms_norm_g,
            IntrinsicProcedureSub.RMS_DIRECTION: 0.0 if last is None else last.rms_direction_deg,
        }
        return values.get(sub)

    def _intrinsic_command(self, command: int) -> None:
        """0x2212 sub1 (see ``toecan.intrinsicrun``): refused with 0x08000022 while busy, faulted or in the wrong state."""
        run = self._intrinsic_run
        cmd = IntrinsicCommand(command)
        if cmd == IntrinsicCommand.CANCEL:
            run.cancel()
        elif cmd != IntrinsicCommand.NONE:
            if run.busy:
                log.info("%s: intrinsic %s refused: a pose or the fit is running", self.name, cmd.name)
                raise _abort(SdoAbortCode.DEVICE_STATE)
            if cmd in (IntrinsicCommand.START, IntrinsicCommand.POSE) and "imu" in self._conditions:
                log.info("%s: intrinsic %s refused: IMU fault", self.name, cmd.name)
                raise _abort(SdoAbortCode.DEVICE_STATE)
            if cmd != IntrinsicCommand.START and not run.recording:
                log.info("%s: intrinsic %s refused: no recording (START first)", self.name, cmd.name)
                raise _abort(SdoAbortCode.DEVICE_STATE)
            if cmd == IntrinsicCommand.FIT and self._nmt.state != NmtState.PRE_OPERATIONAL:
                log.info("%s: intrinsic FIT refused: not PRE-OPERATIONAL", self.name)
                raise _abort(SdoAbortCode.DEVICE_STATE)
            if cmd == IntrinsicCommand.START:
                run.start()
            elif cmd == IntrinsicCommand.POSE:
                samples = int(self._param(SensorObject.INTRINSIC_PROCEDURE, IntrinsicProcedureSub.SAMPLES_PER_POSE))
                limit = self._stationarity_limit_deg()
                run.pose(self.source_time_s(), samples, limit)
            else:
                day = int(self._param(SensorObject.INTRINSIC_PROCEDURE, IntrinsicProcedureSub.DATE))
                date = (f"{day // 10000:04d}-{day // 100 % 100:02d}-{day % 100:02d}" if day
                        else datetime.date.today().isoformat())
                run.fit(date, self._intrinsic_fitted)
        run.command = cmd

    def _intrinsic_fitted(self, cal: IntrinsicCalibration | None, generation: int, error: str) -> None:
        """The fit's worker is done (its thread, no lock held): write 0x2210/0x2211 if it passed and still may."""
        with self._lock:
            run = self._intrinsic_run
            if cal is None:
                coverage = "span" in error or "observable" in error
                run.finish(generation, None, error,
                           IntrinsicState.POOR_COVERAGE if coverage else IntrinsicState.FIT_FAILED)
                return
            if self._nmt.state != NmtState.PRE_OPERATIONAL:
                run.finish(generation, cal, "the node left PRE-OPERATIONAL during the fit", IntrinsicState.INTERRUPTED)
                return
            values = [(SensorObject.INTRINSIC, s, float(v)) for s, v in zip(range(1, 19), cal.values())]
            values += [(SensorObject.INTRINSIC_SIGMA, s, float(v)) for s, v in zip(range(1, 19), cal.sigmas()[:18])]
            values.append((SensorObject.INTRINSIC, IntrinsicSub.DATE, int(cal.date.replace("-", ""))))
            bad = [f"0x{i:04X} sub{s}" for i, s, v in values if not self._valid_stored(i, s, v)]
            if bad:
                run.finish(generation, cal, f"the fit is out of the objects' range ({', '.join(bad)})",
                           IntrinsicState.FIT_FAILED)
                return
            if not run.finish(generation, cal, "", IntrinsicState.DONE):
                return  # START, CANCEL or a reset since: that recording is gone
            for i, s, v in values:
                self._store_value(i, s, v)
            self._store_value(SensorObject.INTRINSIC, IntrinsicSub.VALID, 1)
            self._refresh_intrinsic()
            log.info("%s: intrinsic calibration fitted from %d poses (χ²/dof %.2f) and applied; 0x1010 stores it",
                     self.name, cal.poses, cal.chi2_per_dof)

    # ============================================================ parameters
    def _param(self, index: int, sub: int) -> int | float | str:
        raw = self.data_store.get(index, {}).get(sub)
        cached = self._param_cache.get((index, sub))
        if cached is not None and cached[0] == raw:  # the same stored bytes (or still none): the same value
            return cached[1]
        obj = self._find_object(index, sub)
        if raw is not None:
            value = obj.decode_raw(raw)
            assert not isinstance(value, (bytes, bytearray)), "parameters are numbers or text"
        elif obj.value is not None:
            value = obj.value
        else:
            assert obj.default is not None, f"0x{index:04X}:{sub} has no default in the EDS"
            value = obj.default
        self._param_cache[(index, sub)] = (None if raw is None else bytes(raw), value)
        return value

    def _store_value(self, index: int, sub: int, value: int | float) -> None:
        obj = self._find_object(index, sub)
        self.data_store.setdefault(index, {})[sub] = obj.encode_raw(value)

    def _valid_stored(self, index: int, sub: int, value: int | float) -> bool:
        try:
            obj = self._find_object(index, sub)
        except SdoAbortedError:
            return False
        if obj.data_type in objectdictionary.INTEGER_TYPES and not float(value).is_integer():
            return False
        if (obj.min is not None and value < obj.min) or (obj.max is not None and value > obj.max):
            return False
        try:
            obj.encode_raw(value)
        except (ValueError, TypeError, struct.error):
            return False
        return True

    def _load_nvm(self) -> None:
        """Read non-volatile memory into the parameters (caller holds the lock)."""
        for index in (SensorObject.CALIBRATION, SensorObject.CAL_RESULT, SensorObject.INTRINSIC,
                      SensorObject.INTRINSIC_SIGMA):
            self.data_store.pop(index, None)
        try:
            loaded = self.nvm.load()
        except Exception as exc:  # never let a broken file stop a boot
            log.exception("%s: reading non-volatile memory failed", self.name)
            loaded = NvmLoad({}, NvmStatus.LOST, 0, (str(exc),))
        self.last_nvm_load = loaded
        accepted: dict[tuple[int, int], int | float] = {}
        problems = list(loaded.problems)
        for key, value in loaded.parameters.items():
            if key in STORED_PARAMETERS and self._valid_stored(*key, value):
                accepted[key] = value
            else:
                problems.append(f"ignored stored value {value!r} for 0x{key[0]:04X} sub{key[1]}")
        self._nvm_cache = accepted
        for key, value in accepted.items():
            if key[0] >= 0x2000:
                self._store_value(*key, value)
        if int(self._param(SensorObject.CAL_RESULT, CalResultSub.VALID)) == 1:
            try:
                self._check_axes()
            except SdoAbortedError:
                self._store_value(SensorObject.CAL_RESULT, CalResultSub.VALID, 0)
                problems.append("the stored calibration is not orthonormal: marked not valid")
        if int(self._param(SensorObject.INTRINSIC, IntrinsicSub.VALID)) == 1:
            try:
                self._check_intrinsic()
            except SdoAbortedError:
                self._store_value(SensorObject.INTRINSIC, IntrinsicSub.VALID, 0)
                problems.append("the stored intrinsic calibration is out of range: marked not valid")
        self._refresh_intrinsic()
        status = loaded.status
        if status is NvmStatus.BACKUP:
            self._raise_condition("nvm", EmcyCode.CALIBRATION_LOST, ErrorRegister.MANUFACTURER, NvmProblem.BACKUP_USED, send=False)
        elif status is NvmStatus.LOST:
            self._raise_condition("nvm", EmcyCode.CALIBRATION_LOST, ErrorRegister.MANUFACTURER, NvmProblem.DEFAULTS, send=False)
        for p in problems[len(loaded.problems):]:
            log.warning("%s: %s", self.name, p)
        if accepted:
            log.info(
                "%s: restored %d stored parameters (generation %d, calibration %s)",
                self.name,
                len(accepted),
                loaded.generation,
                "valid" if int(self._param(SensorObject.CAL_RESULT, CalResultSub.VALID)) == 1 else "not valid",
            )

    def _erase_nvm(self) -> None:
        try:
            self.nvm.erase()
        except NvmError as exc:
            log.error("%s: %s", self.name, exc)
            raise _abort(SdoAbortCode.HARDWARE_ERROR) from None
        self._nvm_cache = {}
        log.info("%s: stored parameters erased; the defaults apply after the next reset", self.name)

    def _store_nvm(self, frames: list[tuple[int, bytes]]) -> None:
        params: dict[tuple[int, int], int | float] = {}
        for index, sub in STORED_PARAMETERS:
            if index in self.object_dictionary:
                value = self._param(index, sub)
                assert isinstance(value, (int, float))
                params[(index, sub)] = value
        try:
            self.nvm.store(params)
        except NvmError as exc:
            log.error("%s: %s", self.name, exc)
            raise _abort(SdoAbortCode.HARDWARE_ERROR) from None
        self._nvm_cache = params
        self._clear_condition("nvm", frames)

    # ============================================================ calibration
    def _calibration_command(self, command: int) -> None:
        if self._capture is not None and command != CalibrationCommand.NONE:
            raise _abort(SdoAbortCode.DEVICE_STATE)  # a capture is running
        self._cal_command = command
        if command == CalibrationCommand.ZERO:
            self._zero = self._reference_now()
            self._poses.clear()
            self._cal_state = CalibrationState.IDLE
            self._window.clear()
            self._fine.clear()
            self._stationary = False
            if self._last_raw is not None:
                self._publish_euler(relative_euler_deg(self._zero, *self._last_raw))
            log.info("%s: ZERO (new G0), poses cleared", self.name)
        elif command == CalibrationCommand.CLEAR:
            self._poses.clear()
            self._cal_state = CalibrationState.IDLE
            log.info("%s: poses cleared", self.name)
        elif command == CalibrationCommand.CAPTURE:
            if "imu" in self._conditions:
                raise _abort(SdoAbortCode.DEVICE_STATE)
            if len(self._poses) >= NUM_POSES:
                self._cal_state = CalibrationState.POSE_TABLE_FULL
                log.info("%s: CAPTURE refused: pose table full", self.name)
                return
            needed = int(self._param(SensorObject.CALIBRATION, CalibrationSub.SAMPLES_PER_CAPTURE))
            limit = self._stationarity_limit_deg()
            self._capture = _Capture(self.source_time_s(), needed, limit, [])
            self._cal_state = CalibrationState.CAPTURING
            log.info("%s: CAPTURE pose %d (%d samples, limit %.3f°)", self.name, len(self._poses), needed, limit)

    def _reference_now(self) -> Array | None:
        """The gyro frame now for ZERO: the mean of the stationarity window when still, else the latest sample."""
        if self._stationary and self._raw_window.full:
            raw = self._raw_window.array()
            return mean_rotation(euler_to_matrix(raw[:, 0], raw[:, 1], raw[:, 2]))
        if self._last_raw is None:
            return None
        return euler_to_matrix(*self._last_raw)

    def _feed_capture(self, t: Array, euler: Array, fault: NDArray[np.bool_]) -> None:
        cap = self._capture
        if cap is None:
            return
        take = t > cap.t_command_s
        if not take.any():
            return
        room = cap.needed - cap.count
        e = euler[take][:room]
        cap.euler.append(e)
        cap.fault |= bool(fault[take][:room].any())
        if cap.count >= cap.needed:
            self._finish_capture()

    def _finish_capture(self, reason: str | None = None) -> None:
        cap = self._capture
        assert cap is not None
        self._capture = None
        samples = np.concatenate(cap.euler) if cap.euler else np.zeros((0, 3))
        if reason is None and cap.fault:
            reason = "IMU fault during the capture"
        if reason is None:
            spread = _spread_deg(samples)
            if np.any(spread > cap.limit_deg):
                reason = f"not stationary: spread {', '.join(f'{s:.4f}' for s in spread)}° > {cap.limit_deg:.3f}°"
        if reason is not None:
            self._cal_state = CalibrationState.NOT_STATIONARY
            log.info("%s: capture failed (state 0x81): %s", self.name, reason)
            return
        mean = mean_euler(samples)
        dev = wrap_deg(samples - mean)
        std = float(np.max(np.std(dev, axis=0, ddof=1)))
        pose = Pose((float(mean[0]), float(mean[1]), float(mean[2])), std, len(samples))
        self._poses.append(pose)
        self._cal_state = CalibrationState.CAPTURED
        log.info(
            "%s: pose %d captured: (%.4f, %.4f, %.4f)° ± %.4f° over %d samples",
            self.name, len(self._poses) - 1, *pose.euler_deg, std, len(samples),
        )

    @property
    def poses(self) -> list[Pose]:
        """The pose table (copy)."""
        with self._lock:
            return list(self._poses)

    # ================================================================ errors
    def _error_register(self) -> int:
        reg = 0
        for cond in self._conditions.values():
            reg |= cond.register
        return int(reg | ErrorRegister.GENERIC) if self._conditions else 0

    def _emcy_frame(self, code: int, info: int) -> tuple[int, bytes]:
        return self._emcy.frame(code, self._error_register(), info)

    def _raise_condition(
        self, name: str, code: int, register: int, info: int, frames: list[tuple[int, bytes]] | None = None, send: bool = True
    ) -> None:
        current = self._conditions.get(name)
        if current is not None and current.code == code and current.info == info:
            return
        self._conditions[name] = _Condition(int(code), int(register), int(info))
        if name == "imu" and self._intrinsic_run.recording:
            self._intrinsic_run.fail(IntrinsicState.IMU_FAULT, "IMU fault during the recording (EMCY 0x5000)")
        self._emcy.record(code, info)
        log.warning("%s: error 0x%04X (%s, info %d)", self.name, code, EmcyCode(code).name if code in EmcyCode._value2member_map_ else "?", info)
        if send and frames is not None and self._nmt.emcy_allowed:
            frames.append(self._emcy_frame(code, info))

    def _clear_condition(self, name: str, frames: list[tuple[int, bytes]]) -> None:
        if self._conditions.pop(name, None) is None:
            return
        log.info("%s: error %s cleared", self.name, name)
        if self._nmt.emcy_allowed:
            frames.append(self._emcy_frame(EmcyCode.NO_ERROR, 0))

    def _stationarity_limit_deg(self) -> float:
        """0x2100 sub5 in degrees: the spread a still window (and a capture) may have."""
        return int(self._param(SensorObject.CALIBRATION, CalibrationSub.STATIONARITY_LIMIT)) * STATIONARITY_DEG_PER_LSB

    def _status(self) -> int:
        s = 0
        if self._stationary:
            s |= _ST_STATIONARY
        if int(self._param(SensorObject.CAL_RESULT, CalResultSub.VALID)) == 1:
            s |= _ST_CAL_VALID
        if self._capture is not None:
            s |= _ST_CAPTURE_BUSY
        if "imu" in self._conditions:
            s |= _ST_IMU_FAULT
        if self._saturated:
            s |= _ST_SATURATED
        return s

    @property
    def error_register(self) -> int:
        with self._lock:
            return self._error_register()

    @property
    def error_history(self) -> list[int]:
        """0x1003 entries, newest first."""
        with self._lock:
            return self._emcy.history

    # =========================================================== samples
    def _init_application_state(self) -> None:
        """Power-on values of the application (caller holds the lock or is the constructor)."""
        self._euler = (0, 0, 0)
        self._accel = (0, 0, 0)
        self._counter = 0
        self._have_sample = False
        self._stationary = False
        self._saturated = False
        self._zero = None
        self._intrinsic = None
        self._intrinsic_run.cancel()  # a fit still running is dropped when it ends
        self._last_raw: tuple[float, float, float] | None = None  # the last raw Euler set (deg)
        self._last_sample_t: float | None = None
        window = max(2, int(round(STATIONARY_WINDOW_S * self._rate_hz)))
        self._window = _Window(window)  # output Euler sets, for the stationary bit
        self._raw_window = _Window(window, bounds=False)  # the IMU's own, for ZERO
        self._fine = _FineBuffer(FULLRES_MAX_SAMPLES)  # the outputs before rounding, for 0x2220
        self._fine_command = 0
        self._fine_latched = None
        self._cal_command = 0
        self._cal_state = CalibrationState.IDLE
        self._poses: list[Pose] = []
        self._capture = None
        self._conditions: dict[str, _Condition] = {}
        self._emcy = EmcyProducer(self.id)  # 0x1003 starts empty after a reset

    def _to_output(self, raw: Array) -> Array:
        """Euler sets relative to the current G0 (the IMU's own, or the one of the last ZERO)."""
        if self._zero is None:
            return raw
        R = euler_to_matrix(raw[:, 0], raw[:, 1], raw[:, 2])
        return matrix_to_euler(self._zero.T @ R)

    def _publish_euler(self, euler_deg: Sequence[float] | Array) -> None:
        self._euler = _euler_counts(euler_deg)

    def _run(self) -> None:
        period = 1.0 / min(self._rate_hz, MAX_TICK_HZ)
        next_tick = self._clock()
        while not self._stop_event.is_set():
            self.tick()
            next_tick += period
            delay = next_tick - self._clock()
            if delay < -10 * period:  # fell far behind (machine busy): do not try to catch up tick by tick
                next_tick = self._clock()
                delay = 0.0
            self._stop_event.wait(max(delay, 0.0))

    def tick(self, skip_within_s: float = 0.0) -> None:
        """One step of the sample thread: deferred actions (``call_soon``), then the samples due by now.

        A node made with ``sample_thread=False`` needs its owner to call this
        regularly: it raises the no-data fault and sends the EMCYs of
        conditions that appear while nobody sends SYNC or SDO. Never raises.
        ``skip_within_s``: read nothing if a SYNC or SDO request read the
        source less than that long ago (node clock, s): what is due then is
        read by the next tick or SYNC, so an owner ticking every ``skip_within_s``
        still bounds the delay of an EMCY by its tick period, and costs
        nothing between SYNCs at the IMU rate.
        """
        while self._deferred:
            fn = self._deferred.popleft()
            try:
                fn()
            except Exception:
                log.exception("%s: deferred action failed", self.name)
        if self._running and not (skip_within_s > 0 and self.source_time_s() - self._read_s < skip_within_s):
            self._sample()

    def _sample(self) -> None:
        """Read the source up to now, process the block, send the EMCYs it raised (never raises)."""
        frames: list[tuple[int, bytes]] = []
        try:
            with self._read_lock:
                now = self._read_s = self.source_time_s()
                rows: list[SampleRow] | None = None
                block: tuple[Array, Array, Array, NDArray[np.bool_]] | None = None
                try:
                    if self._read_rows is not None:
                        rows = self._read_rows(now)
                    else:
                        block = self._unpack(self.source.read_until(now))
                    self._source_failed = False
                except Exception as exc:
                    if not self._source_failed:
                        log.error("%s: sample source failed: %s", self.name, exc)
                    self._source_failed = True
                with self._lock:
                    if rows is None and block is None:
                        self._raise_condition("imu", EmcyCode.IMU_FAULT, 0, ImuFaultReason.SOURCE_ERROR, frames)
                        if self._capture is not None:
                            self._finish_capture("the sample source failed")
                    elif rows is not None and len(rows) == 1:
                        self._ingest_row(rows[0], frames)
                    else:
                        self._ingest(*(block if block is not None else _rows_to_arrays(rows or [])), frames)
                    last = self._last_sample_t if self._last_sample_t is not None else self._boot_s
                    if self._running and now - last > self._no_data_timeout_s and "imu" not in self._conditions:
                        self._raise_condition("imu", EmcyCode.IMU_FAULT, 0, ImuFaultReason.NO_DATA, frames)
                        if self._capture is not None:
                            self._finish_capture("no samples")
            if frames:
                self._send(frames)
        except Exception:
            log.exception("%s: processing samples failed", self.name)

    @staticmethod
    def _unpack(block: Samples) -> tuple[Array, Array, Array, NDArray[np.bool_]]:
        t = np.asarray(block.t_s, dtype=float).reshape(-1)
        n = t.shape[0]
        euler = np.asarray(block.euler_deg, dtype=float).reshape(n, 3)
        accel = np.asarray(block.accel_g, dtype=float).reshape(n, 3)
        fault = np.asarray(block.fault, dtype=bool).reshape(n)
        return t, euler, accel, fault

    def _ingest(self, t: Array, euler: Array, accel: Array, fault: NDArray[np.bool_], frames: list[tuple[int, bytes]]) -> None:
        """Samples from a source as arrays: one sample in plain floats (``_ingest_one``) where it may, else ``_ingest_block``."""
        n = t.shape[0]
        if n == 0:
            return
        if n == 1:
            e, a = euler[0].tolist(), accel[0].tolist()
            if self._plain(e, a):
                self._ingest_one(float(t[0]), e, a, bool(fault[0]), frames)
                return
        self._ingest_block(t, euler, accel, fault, frames)

    def _plain(self, euler: Sequence[float], accel: Sequence[float]) -> bool:
        """Whether one sample may take ``_ingest_one``: finite, and no intrinsic calibration at work."""
        return (self._intrinsic is None and not self._intrinsic_run.recording
                and math.isfinite(euler[0] + euler[1] + euler[2] + accel[0] + accel[1] + accel[2]))

    def _ingest_block(self, t: Array, euler: Array, accel: Array, fault: NDArray[np.bool_],
                      frames: list[tuple[int, bytes]]) -> None:
        """Samples (n ≥ 1) as arrays: unusable ones refused, the intrinsic calibration and eq. (1) applied,
        the process image, windows, conditions and capture brought up to the last."""
        n = t.shape[0]
        if n <= 8:  # one sample per SYNC (or a few) is the common case: plain floats, no array pass
            total = sum(euler.ravel().tolist()) + sum(accel.ravel().tolist())
        else:
            total = float(euler.sum()) + float(accel.sum())
        # one sum finds a NaN or ±inf anywhere (or huge values whose sum overflows: then look row by row)
        if not math.isfinite(total) and not (
                good := np.isfinite(euler).all(axis=1) & np.isfinite(accel).all(axis=1)).all():
            self._raise_condition("imu", EmcyCode.IMU_FAULT, 0, ImuFaultReason.SOURCE_ERROR, frames)
            if self._capture is not None:
                self._finish_capture("unusable samples")
            t, euler, accel, fault = t[good], euler[good], accel[good], fault[good]
            if t.shape[0] == 0:
                return
        if self._intrinsic_run.recording:  # the intrinsic procedure records the raw samples
            self._intrinsic_run.feed(t, euler, accel, fault)
        if self._intrinsic is not None:  # the intrinsic calibration acts on the raw samples, before eq. (1)
            C_a, b_a, corrector = self._intrinsic
            euler = corrector.push_euler(euler)
            accel = (accel - b_a) @ C_a.T
        n = t.shape[0]
        self._last_sample_t = float(t[-1])
        self._last_raw = tuple(euler[-1].tolist())
        out = self._to_output(euler)
        self._publish_euler(out[-1])
        self._accel, clipped = _accel_counts(accel[-1].tolist())
        # a block of several samples raises (and clears) what any of them shows, as one at a time would
        counts = np.rint(accel / ACCEL_G_PER_LSB) if n > 1 else None
        clipped_any = clipped or (counts is not None and bool(((counts >= 32767) | (counts <= -32768)).any()))
        self._have_sample = True
        self._window.extend(out)
        self._raw_window.extend(euler)
        self._fine.extend(out, accel, fault)
        limit = self._stationarity_limit_deg()
        self._stationary = self._window.full and self._window.within(limit, out[-1])
        last_fault = bool(fault[-1])
        self._update_conditions(clipped_any, clipped, last_fault or (n > 1 and bool(fault.any())), last_fault, frames)
        self._feed_capture(t, out, fault)

    def _update_conditions(self, clipped_any: bool, clipped_last: bool, fault_any: bool, fault_last: bool,
                           frames: list[tuple[int, bytes]]) -> None:
        """Saturation and the IMU's own fault flag after a read: raised if any sample showed it, cleared
        if the last one does not (as one sample at a time would)."""
        if clipped_any and not self._saturated:
            self._saturated = True
            self._raise_condition("saturation", EmcyCode.SATURATED, ErrorRegister.MANUFACTURER, 0, frames)
        if self._saturated and not clipped_last:
            self._saturated = False
            self._clear_condition("saturation", frames)
        if fault_any:
            self._raise_condition("imu", EmcyCode.IMU_FAULT, 0, ImuFaultReason.FLAGGED, frames)
        if not fault_last and "imu" in self._conditions:
            self._clear_condition("imu", frames)

    def _ingest_row(self, row: SampleRow, frames: list[tuple[int, bytes]]) -> None:
        """One sample as a source's ``read_rows_until`` gives it: in plain floats where ``_ingest_one`` may
        take it (finite, no intrinsic calibration at work), else through the arrays."""
        t, y, p, r, ax, ay, az, fault = row
        if self._plain((y, p, r), (ax, ay, az)):
            self._ingest_one(t, (y, p, r), (ax, ay, az), fault, frames)
        else:
            self._ingest_block(*_rows_to_arrays([row]), frames)

    def _ingest_one(self, t: float, raw: Sequence[float], accel: Sequence[float], fault: bool,
                    frames: list[tuple[int, bytes]]) -> None:
        """``_ingest`` of one finite sample without an intrinsic calibration, in plain floats.

        One sample per SYNC is the rule at the IMU rate, and numpy's cost per call on (1, 3) arrays
        was most of what the node spent per SYNC; the state it leaves is the same as ``_ingest``'s.
        """
        self._last_sample_t = t
        self._last_raw = raw = (raw[0], raw[1], raw[2])
        out = raw if self._zero is None else relative_euler_deg(self._zero, *raw)
        self._euler = _euler_counts(out)
        self._accel, clipped = _accel_counts(accel)
        self._have_sample = True
        self._window.append(out)
        self._raw_window.append(raw)
        self._fine.append(out, accel, fault)
        limit = self._stationarity_limit_deg()
        self._stationary = self._window.full and self._window.within(limit, out)
        if clipped or fault or self._saturated or self._conditions:
            self._update_conditions(clipped, clipped, fault, fault, frames)
        if self._capture is not None:
            self._feed_capture(np.array([t]), np.array([out]), np.array([fault]))

    # ============================================================ sending
    def _send(self, frames: Sequence[tuple[int, bytes]]) -> None:
        if not frames:
            return
        sender = self.frame_sender
        if sender is not None:
            try:
                sender(frames)
            except Exception as exc:
                log.error("%s: cannot send %s: %s", self.name, ", ".join(f"0x{c:03X}" for c, _ in frames), exc)
            return
        for cob_id, data in frames:
            try:
                self.network.send_message(cob_id, data)
            except Exception as exc:
                log.error("%s: cannot send 0x%03X: %s", self.name, cob_id, exc)
