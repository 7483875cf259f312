"""Live camber of still wheels after the procedure, across a moment in transition (issue 14: never a wrong
valid result; issue 15's observation: a still rear wheel's camber stepped by its runout).

One end-to-end run on the virtual bus: the whole procedure (runout included), then a still stretch with a
gap in the samples in the middle (the master's SYNC paused for a second, as a stalled process or a lost
stretch of frames leaves it). Every wheel's window then cannot say "still" for a moment: its readings are
invalid, and their numbers keep the runout removed; once settled again they are valid and agree with the
truth (0x5F01) and with the final measurement within their stated σ.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

from test_master_rig import Rig, fast_config
from toecan.alignment import WHEELS
from toecan.master import LiveReading
from toecan.protocol import SimObject, WheelTruthSub
from toecan.sim import GRADES

pytestmark = pytest.mark.slow

#: How many stated σ a valid live camber may be from the truth.
K_SIGMA = 4.0
#: Numbers of a reading in transition (invalid) may lose the full-resolution mean (half an accelerometer
#: count of rounding, ≤ 0.014° of camber), never the runout (0.06–0.20° of camber on the demo vehicle).
TRANSITION_TOL_DEG = 0.025


def _record(rig: Rig, seconds: float, into: list[LiveReading]) -> None:
    end = time.monotonic() + seconds
    with rig.master.readings(maxsize=1000) as it:
        while time.monotonic() < end:
            try:
                into.append(it.get(timeout_s=0.5))
            except TimeoutError:
                continue


def test_live_camber_of_still_wheels_stays_on_the_truth_through_a_gap(tmp_path: Path) -> None:
    # the sensors' datasheet figures, noise included: without a noise figure the PDO means' quantisation
    # floor is judged per window, right on average but with poor coverage (``WindowEstimate.mean_error_about_deg``),
    # and after the gap the readings are of the PDOs until the next latch of the full-resolution window
    g = GRADES["navigation"]
    config = fast_config(arw_deg_per_rt_h=g.arw_deg_per_rt_h, bias_prior_deg_per_h=g.turn_on_bias_deg_per_h,
                         euler_noise_deg=g.euler_noise_deg, accel_noise_g=g.accel_noise_g)
    rig = Rig(tmp_path, observed=False, grade="navigation", config=config)
    try:
        m = rig.master
        proc = m.run_procedure()
        truth = {w: float(m.sdo_read(w, SimObject.WHEEL_TRUTH, WheelTruthSub.CAMBER, "f")) for w in WHEELS}
        camber_runout = {w: proc.runout[w].camber_runout_deg for w in WHEELS}
        assert min(abs(v) for v in camber_runout.values()) > 2 * TRANSITION_TOL_DEG  # the step would show
        final = proc.result
        readings: list[LiveReading] = []
        _record(rig, 1.5, readings)
        m.produce_sync(False)  # no SYNC, no samples: a gap of a second in every wheel's stream
        time.sleep(1.0)
        m.produce_sync(True)
        _record(rig, 6.0, readings)
    finally:
        rig.close()

    for w in WHEELS:
        lives = [r.wheels[w] for r in readings]
        valid = [lw for lw in lives if lw.valid]
        in_transition = [lw for lw in lives if not lw.valid and math.isfinite(lw.reading.camber_deg)]
        assert len(valid) >= 3, (w, [lw.reasons for lw in lives])
        # the gap made the windows unable to say "still" for a moment: readings with numbers, marked invalid
        assert in_transition, (w, sorted({lw.reasons for lw in lives}))
        for lw in valid:
            c, s = lw.reading.camber_deg, lw.reading.camber_sigma_deg
            assert lw.runout_compensated and math.isfinite(s) and s > 0
            assert abs(c - truth[w]) <= K_SIGMA * s, (w, c, truth[w], s)
            f, fs = final.camber_deg[w], final.sigma["camber_deg"][w]
            assert abs(c - f) <= K_SIGMA * math.hypot(s, fs), (w, c, f, s, fs)
        for lw in in_transition:
            assert abs(lw.reading.camber_deg - truth[w]) <= TRANSITION_TOL_DEG, (
                w, lw.reading.camber_deg, truth[w], camber_runout[w], lw.reasons)
