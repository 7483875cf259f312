"""The protocol package's rooms: one WHEELS, one set of LSB constants, and a protocol free of math."""

from __future__ import annotations

import subprocess
import sys

from toecan import alignment, protocol
from toecan.protocol import cia301, codec, files, objects
from toecan.sim import motion, samples


def test_one_wheels_tuple_shared_by_protocol_alignment_and_sim() -> None:
    assert protocol.WHEELS == ("FL", "FR", "RL", "RR")
    assert alignment.WHEELS is objects.WHEELS
    assert motion.WHEELS is objects.WHEELS
    assert protocol.WHEELS is objects.WHEELS


def test_sim_quantises_with_the_protocols_lsb_constants() -> None:
    assert samples.EULER_LSB_DEG is protocol.EULER_DEG_PER_LSB
    assert samples.ACCEL_LSB_G is protocol.ACCEL_G_PER_LSB
    # one LSB above zero comes back as exactly one protocol LSB
    assert samples.quantize_euler_deg([0.6 * protocol.EULER_DEG_PER_LSB])[0] == protocol.EULER_DEG_PER_LSB
    assert samples.quantize_accel_g([0.6 * protocol.ACCEL_G_PER_LSB])[0] == protocol.ACCEL_G_PER_LSB


def test_package_reexports_every_room_name() -> None:
    for room in (files, cia301, objects, codec):
        for name in room.__all__:
            assert getattr(protocol, name) is getattr(room, name), f"{room.__name__}.{name}"
            assert name in protocol.__all__
    assert len(protocol.__all__) == len(set(protocol.__all__))
    assert set(protocol.__all__) == {n for r in (files, cia301, objects, codec) for n in r.__all__}


def test_protocol_imports_no_math_and_no_can_library() -> None:
    code = ("import sys, toecan.protocol; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('numpy', 'can', 'canopen', 'cantools') or (m.startswith('toecan.') and not m.startswith('toecan.protocol') and m != 'toecan.errors')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "[]"
