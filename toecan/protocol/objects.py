"""This project's v1 contract: node ids, scalings, object indices, sub-indices, bits, codes.

Each name here is checked against ``eds/`` and ``dbc/toecan.dbc`` by
tests/test_protocol.py and tests/test_eds_dbc_agree.py; the contract grows
only additively.
"""

from __future__ import annotations

import enum

__all__ = [
    "WHEELS",
    "DEFAULT_NODE_IDS",
    "NODE_WHEELS",
    "MASTER_NODE_ID",
    "BITRATE",
    "EULER_DEG_PER_LSB",
    "ACCEL_G_PER_LSB",
    "POSE_DEG_PER_LSB",
    "FULLRES_DEG_PER_LSB",
    "FULLRES_G_PER_LSB",
    "FULLRES_MAX_SAMPLES",
    "FullResSub",
    "FullResCommand",
    "FullResState",
    "STATIONARITY_DEG_PER_LSB",
    "RESULT_DEG_PER_LSB",
    "NOT_AVAILABLE",
    "NOT_AVAILABLE_DEG",
    "NUM_POSES",
    "SensorObject",
    "MasterObject",
    "SimObject",
    "EulerSub",
    "AccelSub",
    "CalibrationSub",
    "PoseSub",
    "CalResultSub",
    "IntrinsicSub",
    "INTRINSIC_VALUE_SUBS",
    "IntrinsicProcedureSub",
    "IntrinsicCommand",
    "IntrinsicState",
    "SimSupportSub",
    "MasterTotalsSub",
    "MASTER_WHEEL_SUB",
    "UncertaintySub",
    "FrontWheelSub",
    "CrossSub",
    "ToeOutOnTurnsSub",
    "SteeringUncertaintySub",
    "SteeringValidityFlag",
    "SweepSub",
    "SweepPhase",
    "SweepMethod",
    "ProcedureSub",
    "PromptSub",
    "BusStatisticsSub",
    "ServiceSub",
    "BusState",
    "PlcState",
    "SimActionSub",
    "WheelTruthSub",
    "TrueMisalignmentSub",
    "PlatformSub",
    "SteeringSub",
    "SteeringTruthSub",
    "LiveAdjustSub",
    "pose_index",
    "StatusFlag",
    "ValidityFlag",
    "WheelStatusFlag",
    "ProcedureCommand",
    "ProcedureState",
    "ProcedureStep",
    "PromptCode",
    "MasterErrorCode",
    "CalibrationCommand",
    "CalibrationState",
    "SimAction",
    "SimActionState",
    "Placement",
    "EmcyCode",
    "EMCY_CODE_TEXT",
]


# --------------------------------------------------------------------- nodes
WHEELS: tuple[str, ...] = ("FL", "FR", "RL", "RR")
DEFAULT_NODE_IDS: dict[str, int] = {"FL": 1, "FR": 2, "RL": 3, "RR": 4}
NODE_WHEELS: dict[int, str] = {v: k for k, v in DEFAULT_NODE_IDS.items()}
MASTER_NODE_ID = 0x10
BITRATE = 500_000  # bit/s on a real bus; irrelevant on vcan

# ------------------------------------------------------------------- scaling
EULER_DEG_PER_LSB = 180 / 32768  # 0x2000: INTEGER16 Euler angles
ACCEL_G_PER_LSB = 16 / 32768  # 0x2001: INTEGER16 acceleration
POSE_DEG_PER_LSB = 1e-4  # 0x2110..0x2117: INTEGER32/UNSIGNED32 pose angles
FULLRES_DEG_PER_LSB = 1e-5  # 0x2220 sub6-8, 12: INTEGER32/UNSIGNED32 full-resolution window means
FULLRES_G_PER_LSB = 1e-6  # 0x2220 sub9-11, 13: INTEGER32/UNSIGNED32 full-resolution acceleration
FULLRES_MAX_SAMPLES = 1000  # 0x2220 sub2's upper limit (the node's buffer: 10 s at 100 Hz)
STATIONARITY_DEG_PER_LSB = 1e-3  # 0x2100 sub5
RESULT_DEG_PER_LSB = 1e-3  # master results 0x2000..0x2002, 0x2010, 0x2011
NOT_AVAILABLE = -32768  # INTEGER16 master result "not available" (0x8000)
NOT_AVAILABLE_DEG = NOT_AVAILABLE * RESULT_DEG_PER_LSB  # what a decoded "not available" result reads: -32.768
NUM_POSES = 8


# ----------------------------------------------------------- object indices
class SensorObject(enum.IntEnum):
    """Manufacturer objects of the wheel sensor (eds/toe_sensor.eds)."""

    EULER = 0x2000
    ACCEL = 0x2001
    STATUS = 0x2002
    COUNTER = 0x2003
    CALIBRATION = 0x2100
    POSE_0 = 0x2110  # .. 0x2117, see pose_index()
    CAL_RESULT = 0x2200
    INTRINSIC = 0x2210  # IntrinsicSub: the intrinsic IMU calibration (toecan.intrinsic)
    INTRINSIC_SIGMA = 0x2211  # 1σ of INTRINSIC sub1-18, same subs
    INTRINSIC_PROCEDURE = 0x2212  # IntrinsicProcedureSub: the node records the faces and fits 0x2210/0x2211
    FULLRES = 0x2220  # FullResSub: the node's full-resolution window, latched by SDO


class MasterObject(enum.IntEnum):
    """Result and procedure-control objects of the alignment master (eds/toe_master.eds).

    Reserved: 0x2012..0x201F further results, 0x3008..0x301F and 0x3028..0x30FF further procedure objects.
    """

    TOE = 0x2000
    CAMBER = 0x2001
    TOTALS = 0x2002
    VALIDITY = 0x2003
    RESULT_COUNTER = 0x2004
    UNCERTAINTY = 0x2010
    FRONT_TOE_THRUST = 0x2011
    PROCEDURE = 0x3000
    PROMPT = 0x3001
    WHEEL_STATUS = 0x3002  # sub = MASTER_WHEEL_SUB[wheel], WheelStatusFlag
    WHEEL_NMT_STATE = 0x3003  # sub = MASTER_WHEEL_SUB[wheel]
    WHEEL_LOST_FRAMES = 0x3004  # sub = MASTER_WHEEL_SUB[wheel]
    WHEEL_MALFORMED = 0x3005  # sub = MASTER_WHEEL_SUB[wheel]
    BUS_STATISTICS = 0x3006
    SERVICE = 0x3007  # ServiceSub: bus state, reconnections, lift controller, NMT requests
    # the steering sweep's results (issue 15); TPDO4 0x490 carries CASTER and SAI
    CASTER = 0x3020  # FrontWheelSub
    SAI = 0x3021  # FrontWheelSub
    INCLUDED_ANGLE = 0x3022  # FrontWheelSub
    CROSS = 0x3023  # CrossSub
    TOE_OUT_ON_TURNS = 0x3024  # ToeOutOnTurnsSub
    STEERING_UNCERTAINTY = 0x3025  # SteeringUncertaintySub
    STEERING_VALIDITY = 0x3026  # SteeringValidityFlag
    SWEEP = 0x3027  # SweepSub: the caster sweep's phase, target and live steer angles


class SimObject(enum.IntEnum):
    """Simulation-only objects of the simulated sensor (eds/toe_sensor_sim.eds, 0x5F00–0x5FFF)."""

    ACTION = 0x5F00
    WHEEL_TRUTH = 0x5F01
    TRUE_MISALIGNMENT = 0x5F02
    PLATFORM = 0x5F03
    SUPPORT = 0x5F04  # SimSupportSub: what the TIP action (SimAction 10) lays the sensor on
    STEERING = 0x5F06  # SteeringSub: the front wheel's steering axis, the steered wheel of STEER
    STEERING_TRUTH = 0x5F07  # SteeringTruthSub: how far this wheel is steered (read-only, tests)
    LIVE_ADJUST = 0x5F08  # LiveAdjustSub: the mounted wheel's true toe as action 16 changes it


class EulerSub(enum.IntEnum):
    YAW = 1
    PITCH = 2
    ROLL = 3


class AccelSub(enum.IntEnum):
    X = 1
    Y = 2
    Z = 3


class CalibrationSub(enum.IntEnum):
    """Sub-indices of 0x2100."""

    COMMAND = 1
    STATE = 2
    POSE_COUNT = 3
    SAMPLES_PER_CAPTURE = 4
    STATIONARITY_LIMIT = 5  # 0.001 deg


class PoseSub(enum.IntEnum):
    """Sub-indices of a captured pose 0x2110 + n."""

    YAW = 1  # 1e-4 deg
    PITCH = 2
    ROLL = 3
    STD_DEV = 4  # 1e-4 deg
    SAMPLES = 5


class CalResultSub(enum.IntEnum):
    """Sub-indices of 0x2200: housing axes k (z) and i_S (x) in gyro coordinates G."""

    Z_X = 1
    Z_Y = 2
    Z_Z = 3
    X_X = 4
    X_Y = 5
    X_Z = 6
    UNCERTAINTY = 7  # deg, 1 sigma
    VALID = 8


class IntrinsicSub(enum.IntEnum):
    """Sub-indices of 0x2210 (and, for ACCEL_MATRIX..GYRO_YZ, of its 1σ in 0x2211)."""

    ACCEL_MATRIX = 1  # .. 9: C_a row-major
    ACCEL_BIAS_X = 10
    ACCEL_BIAS_Y = 11
    ACCEL_BIAS_Z = 12
    GYRO_XX = 13  # C_g, symmetric: xx yy zz xy xz yz
    GYRO_YY = 14
    GYRO_ZZ = 15
    GYRO_XY = 16
    GYRO_XZ = 17
    GYRO_YZ = 18
    DATE = 19  # YYYYMMDD
    VALID = 20


class IntrinsicProcedureSub(enum.IntEnum):
    """Sub-indices of 0x2212: the intrinsic calibration procedure run on the node (``IntrinsicCommand``)."""

    COMMAND = 1  # IntrinsicCommand, rw
    STATE = 2  # IntrinsicState
    POSE_COUNT = 3  # still poses recorded since START
    SAMPLES_PER_POSE = 4  # rw, samples averaged per still pose
    RECORDED_S = 5  # s recorded since START
    SPREAD = 6  # REAL32: smallest eigenvalue of the poses' gravity-direction scatter (1/3 even, ≥ 0.05 needed)
    CLOSURES = 7  # returns to an earlier pose found (closures of the fit)
    CHI2 = 8  # REAL32: χ²/dof of the last fit
    RMS_NORM = 9  # REAL32 g: RMS of |a'| − 1 g over the poses
    RMS_DIRECTION = 10  # REAL32 deg: RMS of the gravity-direction residuals
    DATE = 11  # rw YYYYMMDD the master gives the result (0: the node's own clock)


class IntrinsicCommand(enum.IntEnum):
    """0x2212 sub1."""

    NONE = 0
    START = 1  # a new recording: clears the poses (0x2210/0x2211 unchanged)
    POSE = 2  # average the next sub4 samples as a still pose (the samples since the last one: the motion)
    FIT = 3  # fit in the background (PRE-OPERATIONAL only); poll sub2
    CANCEL = 4  # end the recording, nothing written


class IntrinsicState(enum.IntEnum):
    """0x2212 sub2; values >= 0x80 are errors (nothing written to 0x2210/0x2211)."""

    IDLE = 0x00
    RECORDING = 0x01  # ready for the next POSE
    CAPTURING = 0x02
    FITTING = 0x03
    DONE = 0x04  # 0x2210/0x2211 hold the fit and it is applied (0x1010 stores it)
    NOT_STILL = 0x81  # that pose was not still and is not kept; the recording goes on (POSE again)
    POOR_COVERAGE = 0x82  # too few poses, or their gravity directions do not span the axes: add poses, FIT again
    FIT_FAILED = 0x83  # no convergence, a parameter not observable, or a result out of range: the recording is kept
    IMU_FAULT = 0x84  # the IMU failed during the recording: START again
    RECORDING_FULL = 0x85  # longer or more poses than the node holds: START again
    INTERRUPTED = 0x86  # the node left PRE-OPERATIONAL during the fit: its result was dropped; FIT again

    @property
    def is_error(self) -> bool:
        return self >= 0x80
class FullResSub(enum.IntEnum):
    """Sub-indices of 0x2220: the mean of the node's last N samples at full resolution (not the PDO's
    INTEGER16 counts), latched by LATCH so every sub read afterwards belongs to the same window."""

    COMMAND = 1  # FullResCommand
    SAMPLES = 2  # N to average, 2..FULLRES_MAX_SAMPLES
    STATE = 3  # FullResState
    COUNTER = 4  # the 0x2003 sample counter at the latch (the last TPDO sent before it)
    COUNT = 5  # samples averaged
    YAW = 6  # FULLRES_DEG_PER_LSB, as TPDO1's Euler angles (after ZERO and the intrinsic calibration)
    PITCH = 7
    ROLL = 8
    ACCEL_X = 9  # FULLRES_G_PER_LSB, as TPDO2's acceleration
    ACCEL_Y = 10
    ACCEL_Z = 11
    STD_DEV = 12  # per-sample std dev of the Euler angles (RMS of the three), FULLRES_DEG_PER_LSB
    ACCEL_STD_DEV = 13  # per-sample std dev of the acceleration (RMS of the three), FULLRES_G_PER_LSB


class FullResCommand(enum.IntEnum):
    """Values of 0x2220 sub1."""

    NONE = 0
    LATCH = 1  # average the last SAMPLES samples now


class FullResState(enum.IntEnum):
    """Values of 0x2220 sub3."""

    EMPTY = 0  # nothing latched since boot
    LATCHED = 1  # the means are of SAMPLES samples, none flagged
    SHORT = 0x81  # fewer samples than SAMPLES were held (COUNT says how many); the means are of those
    FAULT = 0x82  # a flagged (IMU fault) sample lies in the window; the means are not to be used


#: Sub-indices of 0x2210 holding the 18 fitted values (and of 0x2211 their 1σ), in toecan.intrinsic's order.
INTRINSIC_VALUE_SUBS = tuple(range(1, 19))


class MasterTotalsSub(enum.IntEnum):
    """Sub-indices of the master's 0x2002."""

    TOTAL_TOE_FRONT = 1
    TOTAL_TOE_REAR = 2
    THRUST_ANGLE = 3


# Sub-index of a wheel in the master's 0x2000 (toe) and 0x2001 (camber).
MASTER_WHEEL_SUB: dict[str, int] = {w: i for i, w in enumerate(WHEELS, start=1)}


class UncertaintySub(enum.IntEnum):
    """Sub-indices of the master's 0x2010 (1-sigma, 0.001 deg)."""

    TOE_FL = 1
    TOE_FR = 2
    TOE_RL = 3
    TOE_RR = 4
    CAMBER_FL = 5
    CAMBER_FR = 6
    CAMBER_RL = 7
    CAMBER_RR = 8
    TOTAL_TOE_FRONT = 9
    TOTAL_TOE_REAR = 10
    THRUST_ANGLE = 11


class FrontWheelSub(enum.IntEnum):
    """Sub-indices of the master's 0x3020 (caster), 0x3021 (SAI), 0x3022 (included angle): the front wheels."""

    FL = 1
    FR = 2


class CrossSub(enum.IntEnum):
    """Sub-indices of the master's 0x3023 (left minus right)."""

    CASTER = 1
    SAI = 2


class ToeOutOnTurnsSub(enum.IntEnum):
    """Sub-indices of the master's 0x3024: the outer wheel's steer angle with the inner one at INNER."""

    LEFT_TURN = 1  # FR outer, FL inner
    RIGHT_TURN = 2  # FL outer, FR inner
    INNER = 3  # the inner wheel's measured angle


class SteeringUncertaintySub(enum.IntEnum):
    """Sub-indices of the master's 0x3025 (1-sigma, 0.001 deg)."""

    CASTER_FL = 1
    CASTER_FR = 2
    SAI_FL = 3
    SAI_FR = 4
    INCLUDED_ANGLE_FL = 5
    INCLUDED_ANGLE_FR = 6
    CROSS_CASTER = 7
    CROSS_SAI = 8
    TOE_OUT_ON_TURNS_LEFT = 9
    TOE_OUT_ON_TURNS_RIGHT = 10


class SweepSub(enum.IntEnum):
    """Sub-indices of the master's 0x3027 (the caster sweep)."""

    PHASE = 1  # SweepPhase
    TARGET = 2  # REAL32 deg, + = to the left
    STEER_FL = 3  # REAL32 deg, live
    STEER_FR = 4  # REAL32 deg, live
    AT_TARGET = 5  # 1: stop, you are there
    SWEEP_ANGLE = 6  # rw, deg each way
    METHOD = 7  # SweepMethod
    COUNTER = 8  # +1 per completed sweep


class SweepPhase(enum.IntEnum):
    """Master 0x3027 sub1."""

    IDLE = 0x00
    PREPARING = 0x01  # brake lock, head lock
    TURNING = 0x02  # to 0x3027 sub2
    HOLDING = 0x03  # still: the pose is captured
    DONE = 0x04
    FAILED = 0x80


class SweepMethod(enum.IntEnum):
    """Master 0x3027 sub7: which estimator gives 0x3020/0x3021."""

    DIRECT_AXIS = 1
    CAMBER_CHANGE = 2


class ProcedureSub(enum.IntEnum):
    """Sub-indices of the master's 0x3000 (procedure control)."""

    COMMAND = 1  # ProcedureCommand, rw
    WHEEL = 2  # wheel selector: 0 all, else MASTER_WHEEL_SUB
    STATE = 3  # ProcedureState
    STEP = 4  # ProcedureStep
    PROGRESS = 5  # percent
    ERROR_CODE = 6  # MasterErrorCode
    ERROR_WHEEL = 7  # 0 none, else MASTER_WHEEL_SUB
    ERROR_DETAIL = 8  # SDO abort code of a sensor for MasterErrorCode.SDO
    ERROR_TEXT = 9  # VISIBLE_STRING
    PROGRESS_TEXT = 10  # VISIBLE_STRING


class PromptSub(enum.IntEnum):
    """Sub-indices of the master's 0x3001 (technician prompt)."""

    CODE = 1  # PromptCode
    WHEELS = 2  # bit (MASTER_WHEEL_SUB - 1) per wheel
    ANGLE = 3  # REAL32, deg
    SEQUENCE = 4  # +1 per prompt
    ACKNOWLEDGE = 5  # write the sequence number completed
    TEXT = 6  # VISIBLE_STRING
    TIMEOUT = 7  # s, 0 = forever


class ServiceSub(enum.IntEnum):
    """Sub-indices of the master's 0x3007 (the master as a service on a lift)."""

    BUS_STATE = 1  # BusState
    RECONNECTIONS = 2  # times the bus was reopened after a loss
    PLC_STATE = 3  # PlcState
    NMT_REQUEST_PRE_OPERATIONAL = 4  # managed: wheel bits the master needs in PRE-OPERATIONAL (set them)
    NMT_REQUEST_OPERATIONAL = 5  # managed: wheel bits the master has configured and would start


class BusState(enum.IntEnum):
    """Master 0x3007 sub1."""

    OK = 0
    RECONNECTING = 1  # the bus is gone and being reopened (over CAN only readable once it is back: see sub2)


class PlcState(enum.IntEnum):
    """Master 0x3007 sub3: the lift controller's heartbeat as the master consumes it (0x1016 sub5)."""

    NOT_SUPERVISED = 0
    NOT_HEARD = 1  # supervised, no heartbeat yet
    ALIVE = 2
    LOST = 3


class BusStatisticsSub(enum.IntEnum):
    """Sub-indices of the master's 0x3006 (frame counters; from 9 on the bad input refused)."""

    FRAMES = 1
    SYNCS = 2
    SAMPLE_SETS = 3
    INCOMPLETE_SETS = 4
    MALFORMED = 5
    UNKNOWN = 6
    LOST = 7
    LISTENER_ERRORS = 8
    # bad input refused by the master (issue 14): samples per wheel, then per reason over all wheels
    INVALID_FL = 9
    INVALID_FR = 10
    INVALID_RL = 11
    INVALID_RR = 12
    OUT_OF_RANGE = 13
    NOT_AVAILABLE = 14
    IMU_FAULT = 15
    SATURATED = 16
    BAD_STATUS = 17
    CONFLICTS = 18  # frames (the ingest's count), not samples
    JUMPS = 19


class SimActionSub(enum.IntEnum):
    """Sub-indices of 0x5F00 (technician action)."""

    ACTION = 1
    ANGLE = 2  # deg
    DURATION = 3  # s
    STATE = 4
    WOBBLE = 5  # deg
    PLACEMENT = 6


class WheelTruthSub(enum.IntEnum):
    """Sub-indices of 0x5F01 (wheel truth used by the MOUNT action)."""

    WHEEL = 1  # 1 FL, 2 FR, 3 RL, 4 RR
    TOE = 2  # deg
    CAMBER = 3  # deg
    RUNOUT = 4  # deg
    VEHICLE_YAW = 5  # deg


class TrueMisalignmentSub(enum.IntEnum):
    """Sub-indices of 0x5F02 (the true housing frame in G, read-only)."""

    Z_X = 1
    Z_Y = 2
    Z_Z = 3
    X_X = 4
    X_Y = 5
    X_Z = 6
    ANGLE = 7  # deg between gyro z and housing z


class PlatformSub(enum.IntEnum):
    """Sub-indices of 0x5F03."""

    TILT = 1  # deg
    TILT_AZIMUTH = 2  # deg, direction the normal tilts towards


class SimSupportSub(enum.IntEnum):
    """Sub-indices of 0x5F04: the support of the TIP action, a rotation vector (deg) from lying on the base."""

    X = 1
    Y = 2
    Z = 3
class SteeringSub(enum.IntEnum):
    """Sub-indices of 0x5F06 (steering geometry used by MOUNT, the steered wheel of STEER)."""

    CASTER = 1  # deg, top rearward positive
    SAI = 2  # deg, top inboard positive
    TOE_OUT_ON_TURNS = 3  # deg at an inner 20°
    SCRUB_OFFSET = 4  # mm
    STEERED_WHEEL = 5  # 1 FL, 2 FR


class SteeringTruthSub(enum.IntEnum):
    """Sub-indices of 0x5F07 (the true steering of this wheel, read-only)."""

    STEER_ANGLE = 1  # deg, left positive
    KNUCKLE_ANGLE = 2  # deg
    HEAD_LOCKED = 3  # 0/1


class LiveAdjustSub(enum.IntEnum):
    """Sub-indices of 0x5F08 (the truth of a live toe adjustment, action 16)."""

    TRUE_TOE = 1  # deg, toe-in positive, at the sensor's current sample time
    ADJUSTED = 2  # deg, the sum of the toe changes since mounting
    TRUE_CAMBER = 3  # deg, top outward positive, at the sensor's current sample time (changes with toe by caster)


def pose_index(pose: int) -> int:
    """Object index of captured pose ``pose`` (0..7)."""
    if isinstance(pose, bool) or not isinstance(pose, int) or not 0 <= pose < NUM_POSES:
        raise ValueError(f"pose number must be 0..{NUM_POSES - 1}, got {pose!r}")
    return SensorObject.POSE_0 + pose


# --------------------------------------------------------- bits and states
class StatusFlag(enum.IntFlag):
    """Sensor status 0x2002 (also the status bits of TPDO1/TPDO2)."""

    STATIONARY = 0x01
    CALIBRATION_VALID = 0x02
    CAPTURE_BUSY = 0x04
    IMU_FAULT = 0x08
    SATURATED = 0x10


class ValidityFlag(enum.IntFlag):
    """Master result validity 0x2003 (TPDO3 byte 6)."""

    FL = 0x01  # toe and camber of the wheel valid
    FR = 0x02
    RL = 0x04
    RR = 0x08
    TOTAL_TOE_FRONT = 0x10
    TOTAL_TOE_REAR = 0x20
    THRUST_ANGLE = 0x40
    MEASURING = 0x80  # the master is in its measuring step: results are live


class SteeringValidityFlag(enum.IntFlag):
    """Master steering validity 0x3026."""

    CASTER_FL = 0x001
    CASTER_FR = 0x002
    SAI_FL = 0x004
    SAI_FR = 0x008
    INCLUDED_ANGLE_FL = 0x010
    INCLUDED_ANGLE_FR = 0x020
    CROSS_CASTER = 0x040
    CROSS_SAI = 0x080
    TOE_OUT_ON_TURNS_LEFT = 0x100
    TOE_OUT_ON_TURNS_RIGHT = 0x200


class WheelStatusFlag(enum.IntFlag):
    """Master wheel status 0x3002 sub1..4."""

    ALIVE = 0x01  # heartbeat present
    CONFIGURED = 0x02  # configured and started after its boot-up
    CALIBRATED = 0x04  # a valid z-axis calibration is stored in the sensor
    ZEROED = 0x08
    MOUNTED = 0x10
    RUNOUT_COMPENSATED = 0x20
    SETTLED = 0x40  # at rest for a whole averaging window
    VALID = 0x80  # its reading is valid


class ProcedureCommand(enum.IntEnum):
    """Master 0x3000 sub1: what the lift controller asks for."""

    NONE = 0x00
    CALIBRATE = 0x01  # wheels from sub2
    ZERO = 0x02  # wheels from sub2
    MOUNT = 0x03  # wheels from sub2
    RUNOUT = 0x04  # wheels from sub2
    MEASURE = 0x05  # all four
    FULL = 0x06  # calibrate where no calibration is stored, zero, mount, runout, measure
    FULL_WITH_CALIBRATION = 0x07  # calibrate all four, zero, mount, runout, measure
    INTRINSIC = 0x08  # intrinsic IMU calibration of the wheels from sub2 on their faces (voids their z-axis)
    CASTER = 0x09  # the steering sweep of the front wheels (0x3027), results 0x3020..0x3026
    ABORT = 0x10
    RESET = 0x11
    RETRY = 0x12  # while a redo is offered (0x3001 sub1 = RETRY_OFFERED): redo that pose/step, keep what is done


class ProcedureState(enum.IntEnum):
    """Master 0x3000 sub3."""

    IDLE = 0x00
    BUSY = 0x01
    WAITING = 0x02  # for the technician: a prompt in 0x3001
    DONE = 0x03
    ERROR = 0x80  # error code in sub6; RESET before the next command


class ProcedureStep(enum.IntEnum):
    """Master 0x3000 sub4."""

    NONE = 0
    CALIBRATE = 1
    ZERO = 2
    MOUNT = 3
    RUNOUT = 4
    MEASURE = 5
    INTRINSIC = 6
    CASTER = 7


class PromptCode(enum.IntEnum):
    """Master 0x3001 sub1: what the technician is asked to do (a prompt named like a SimAction has its number)."""

    NONE = 0
    PLACE_ON_PLATFORM = 1
    TURN = 2  # by 0x3001 sub3 deg, + = counter-clockwise seen from above
    PLACE_IN_FIXTURE = 3
    MOUNT = 4
    ROLL_WHEEL = 5  # by 0x3001 sub3 deg
    TIP = 10  # tip the sensors over on the platform onto the face sub6 names (the same number as SimAction.TIP)
    STEER = 13  # turn the steering until the wheel of sub2 is at sub3 deg (+ = left)
    LOCK_HEAD = 14  # the sensor heads locked to their clamps for the caster sweep
    UNLOCK_HEAD = 15  # the heads free again (pendulum)
    ADJUST_TOE = 16  # turn the tie rod of the wheel in sub2 until its live toe is in the band (sub3: deg to go; sub6 the band)
    LOCK_BRAKE = 0x18  # the brake pedal depressor (no simulated action: the simulated wheels do not roll)
    RETRY_OFFERED = 0x80  # not an action: a recoverable slip (text in sub6); RETRY (0x3000 sub1 = 0x12) redoes it


class MasterErrorCode(enum.IntEnum):
    """Master 0x3000 sub6: why the last command failed."""

    NONE = 0x0000
    ABORTED = 0x0001
    PROMPT_TIMEOUT = 0x0002
    OPERATOR = 0x0003
    PROCEDURE = 0x0100
    TURN_TOO_SMALL = 0x0101
    SENSOR_MOVED = 0x0102
    PLATFORM_NOT_LEVEL = 0x0103
    CAPTURE_NOT_STILL = 0x0104
    POSE_TABLE_FULL = 0x0105
    NOT_CALIBRATED = 0x0106
    STEP_ORDER = 0x0107
    NOT_STILL = 0x0108
    MEASUREMENT = 0x0109
    IMU_FAULT = 0x010A
    NOT_CENTRED = 0x0110  # the steering sweep did not return to its centre pose
    NODE_LOST = 0x0201
    NODE_NOT_FOUND = 0x0202
    BUS_LOST = 0x0203  # the CAN bus went away (the master reconnects by itself)
    PLC_LOST = 0x0204  # the lift controller's heartbeat (0x1016 sub5) stopped during the command
    NMT_NOT_GRANTED = 0x0205  # managed (0x1F80 bit 0 = 0): the NMT master did not set a sensor's state in time
    SDO = 0x0300
    CONFIG = 0x0400
    INTERNAL = 0x0F00


class CalibrationCommand(enum.IntEnum):
    """0x2100 sub1."""

    NONE = 0
    ZERO = 1  # new G0 = gyro frame now, clears the poses
    CAPTURE = 2
    CLEAR = 3


class CalibrationState(enum.IntEnum):
    """0x2100 sub2; values >= 0x80 are errors."""

    IDLE = 0x00
    CAPTURING = 0x01
    CAPTURED = 0x02
    NOT_STATIONARY = 0x81
    POSE_TABLE_FULL = 0x82

    @property
    def is_error(self) -> bool:
        return self >= 0x80


class SimAction(enum.IntEnum):
    """0x5F00 sub1: what the simulated technician does (parameters in sub2, sub3, sub5)."""

    NONE = 0
    PLACE_ON_PLATFORM = 1  # heading = Angle, tilt = 0x5F03
    TURN = 2  # by Angle, + = counter-clockwise seen from above, Wobble
    PLACE_IN_FIXTURE = 3
    MOUNT = 4  # on the wheel of 0x5F01
    ROLL_WHEEL = 5  # by Angle
    BUMP = 6  # magnitude = Angle
    INJECT_FAULT = 7
    CLEAR_FAULT = 8
    POWER_CYCLE = 9
    TIP = 10  # onto the support of 0x5F04 (a face or a 45° wedge), over Duration; 11-12 reserved (intrinsic)
    STEER = 13  # the wheel of 0x5F06 sub5 to Angle from straight ahead (+ = left), over Motion duration
    LOCK_HEAD = 14  # lock the pendulum head to its clamp (for the caster sweep)
    UNLOCK_HEAD = 15
    ADJUST_TOE = 16  # a tie-rod turn: the mounted wheel's toe by Angle (toe-in +) at a steady rate over Motion duration


class SimActionState(enum.IntEnum):
    """0x5F00 sub4."""

    IDLE = 0x00
    MOVING = 0x01
    NOT_POSSIBLE = 0x80  # the action makes no sense where the sensor is
    BAD_PARAMETER = 0x81

    @property
    def is_error(self) -> bool:
        return self >= 0x80


class Placement(enum.IntEnum):
    """0x5F00 sub6: where the simulated sensor is."""

    IN_HAND = 0
    PLATFORM = 1
    FIXTURE = 2
    WHEEL = 3


# ------------------------------------------------------------------ EMCY
class EmcyCode(enum.IntEnum):
    """Emergency error codes toecan devices send (texts as in the DBC value table)."""

    NO_ERROR = 0x0000  # error reset
    GENERIC = 0x1000
    IMU_FAULT = 0x5000
    SOFTWARE = 0x6100
    CAN_OVERRUN = 0x8110
    CAN_ERROR_PASSIVE = 0x8120
    HEARTBEAT = 0x8130  # master: a sensor's heartbeat was lost (manufacturer byte 0 = its node id)
    BUS_OFF_RECOVERED = 0x8140
    PDO_LENGTH = 0x8210
    SATURATED = 0xFF00
    CALIBRATION_LOST = 0xFF01  # stored calibration unreadable at boot


EMCY_CODE_TEXT: dict[int, str] = {
    0x0000: "error reset or no error",
    0x1000: "generic error",
    0x5000: "device hardware: IMU fault",
    0x6100: "internal software",
    0x8110: "CAN overrun, objects lost",
    0x8120: "CAN error passive",
    0x8130: "heartbeat or life guard error",
    0x8140: "recovered from bus off",
    0x8210: "PDO not processed: length error",
    0xFF00: "toecan: IMU value saturated",
    0xFF01: "toecan: stored calibration lost",
}

