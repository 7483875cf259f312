"""The intrinsic calibration step end to end: four simulated sensors and the master on the virtual bus.

``AlignmentMaster.intrinsic_calibrate`` with ``SimOperator`` (0.5 s motions):
the nodes record their faces and fit on themselves (0x2212); the figures are
the step's wall time, the median 1σ the nodes state and the error of their
fit against the simulator's truth in σ (|z|, over the 18 matrix and bias
parameters of the four sensors; about 95 % within 1.96 for honest σ).

    python benchmarks/intrinsic_step.py [--grade industrial] [--plan quick|recommended] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import can
import numpy as np

from toecan.alignment import WHEELS
from toecan.intrinsic import gauge_truth
from toecan.master import AlignmentMaster, IntrinsicPlan, MasterConfig, SimOperator
from toecan.sim import GRADES
from toecan.simnode import SimulatedSensors


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grade", default="industrial", choices=sorted(GRADES))
    ap.add_argument("--plan", default="quick", choices=("quick", "recommended"))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    channel = f"bench-intrinsic-{os.getpid()}"
    plan = IntrinsicPlan.quick() if args.plan == "quick" else IntrinsicPlan()
    buses = [can.Bus(interface="virtual", channel=channel) for _ in WHEELS]
    master_bus = can.Bus(interface="virtual", channel=channel)
    with tempfile.TemporaryDirectory() as state:
        sims = [SimulatedSensors(bus, wheels=[w], grade=args.grade, seed=args.seed, state_dir=state).start()
                for bus, w in zip(buses, WHEELS)]
        # a loaded machine stalls whole processes: 10 heartbeat periods before a wheel counts as lost
        master = AlignmentMaster(master_bus, config=MasterConfig(lost_after_periods=10.0))
        try:
            master.operator = SimOperator(master, turn_s=0.5, transfer_s=0.5, tip_s=0.5)
            master.start()
            t0 = time.monotonic()
            results = master.intrinsic_calibrate(plan=plan)
            dt = time.monotonic() - t0
            zs, sg, sa, sb = [], [], [], []
            for s, w in zip(sims, WHEELS):
                r, sen = results[w], s.sensor(w)
                C_g, C_a, _ = gauge_truth(sen.scale_factor_matrix, sen.accel_matrix)
                iu = np.triu_indices(3)
                zs.append(np.concatenate([((r.gyro_matrix - C_g) / r.gyro_matrix_sigma)[iu],
                                          ((r.accel_matrix - C_a) / r.accel_matrix_sigma).reshape(-1),
                                          (r.accel_bias_g - sen.accel_bias_g) / r.accel_bias_sigma_g]))
                sg.append(np.median(r.gyro_matrix_sigma))
                sa.append(np.median(r.accel_matrix_sigma))
                sb.append(np.median(r.accel_bias_sigma_g))
        finally:
            master.close()
            for s in sims:
                s.stop()
            for bus in [*buses, master_bus]:
                bus.shutdown()
    z = np.abs(np.array(zs))
    print(f"command: {' '.join(['python', 'benchmarks/intrinsic_step.py'] + (sys.argv[1:] if argv is None else argv))}")
    print("| grade | plan | step s | gyro C_g σ ppm | accel C_a σ ppm | accel bias σ mg | |z| < 1.96 | max |z| |")
    print("|---|---|---|---|---|---|---|---|")
    print(f"| {args.grade} | {args.plan} ({results['FL'].poses} poses, {plan.samples_per_pose} samples) | {dt:.0f} "
          f"| {np.median(sg) * 1e6:.0f} | {np.median(sa) * 1e6:.0f} | {np.median(sb) * 1e3:.3f} "
          f"| {np.mean(z < 1.96):.2f} | {z.max():.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
