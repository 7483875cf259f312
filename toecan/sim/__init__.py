"""The IMU simulator: the truth of a wheel sensor's motion and what its IMU reports.

- ``grades``: named IMU error figures (``ImuGrade``, ``GRADES``) with sources;
- ``motion``: places (platform, fixture, wheel) and the smooth motions between them;
- ``knuckle``: a front wheel turning about its steering axis (caster, SAI), the pendulum head free or
  locked, the Ackermann relation (``rotate_about_steering_axis`` serves any motion about the axis);
- ``world``: where a sensor's housing is and the technician's actions that move it (``World``);
- ``imu``: the IMU's error model (``ImuModel``: misalignment, biases, ARW, scale factor, accelerometer,
  quantisation, faults);
- ``sensor``: ``SimulatedSensor``, a world and an IMU on one clock (``read``/``read_until``/``advance``);
- ``technician``: a scripted procedure (the intrinsic calibration's faces) recorded sample by sample;
- ``samples``: ``Sample``/``SampleBlock`` and the bus quantisation;
- ``vehicle``: the ``Vehicle`` truth and its JSON vehicle file.

Pure numpy; nothing here knows about CAN.
"""

from toecan.sim.grades import GRADES, ImuGrade, get_grade
from toecan.sim.imu import EARTH_RATE_DEG_PER_H
from toecan.sim.motion import WHEELS, PlatformPlace, WheelPlace
from toecan.sim.samples import ACCEL_LSB_G, EULER_LSB_DEG, Sample, SampleBlock, quantize_accel_g, quantize_euler_deg
from toecan.sim.sensor import SimulatedSensor
from toecan.sim.vehicle import Vehicle, VehicleFileError
from toecan.sim.world import SimStateError, WheelTruth

__all__ = [
    "GRADES",
    "ImuGrade",
    "get_grade",
    "ACCEL_LSB_G",
    "EARTH_RATE_DEG_PER_H",
    "EULER_LSB_DEG",
    "Sample",
    "SampleBlock",
    "SimStateError",
    "SimulatedSensor",
    "WheelTruth",
    "quantize_accel_g",
    "quantize_euler_deg",
    "WHEELS",
    "PlatformPlace",
    "WheelPlace",
    "Vehicle",
    "VehicleFileError",
]
