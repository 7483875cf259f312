"""toecan.master.ingest: frames → samples → sample sets per SYNC epoch, and the counters (no bus needed)."""

from __future__ import annotations

import struct

import can
import pytest

from toecan.master.ingest import Ingest, Sample, SampleSet
from toecan.protocol import sensor_codecs

IDS = {"FL": 1, "FR": 2, "RL": 3, "RR": 4}


def euler_frame(node: int, yaw: float, pitch: float, roll: float, counter: int, stationary: int = 1) -> can.Message:
    codec = sensor_codecs(node)[0]
    data = codec.encode([yaw, pitch, roll, stationary, 0, 0, 0, 0, counter])
    return can.Message(arbitration_id=0x180 + node, data=data, is_extended_id=False)


def accel_frame(node: int, ax: float, ay: float, az: float, counter: int, fault: int = 0) -> can.Message:
    codec = sensor_codecs(node)[1]
    data = codec.encode([ax, ay, az, 1, 0, 0, fault, 0, counter])
    return can.Message(arbitration_id=0x280 + node, data=data, is_extended_id=False)


def sync(t: float = 0.0) -> can.Message:
    return can.Message(arbitration_id=0x80, data=b"", is_extended_id=False, timestamp=t)


class Sink:
    def __init__(self) -> None:
        self.sets: list[SampleSet] = []
        self.heartbeats: list[tuple[str, int]] = []

    def __call__(self, s: SampleSet) -> None:
        self.sets.append(s)


def make(mode: str = "observed", wheels: tuple[str, ...] = ("FL", "FR", "RL", "RR")) -> tuple[Ingest, Sink]:
    sink = Sink()
    ing = Ingest(IDS, on_sample_set=sink, on_heartbeat=lambda w, s, t: sink.heartbeats.append((w, s)), mode=mode)
    for w in wheels:
        ing.set_active(w, True)
    return ing, sink


def both(ing: Ingest, node: int, counter: int, yaw: float = 0.0) -> None:
    ing.on_message_received(euler_frame(node, yaw, 0.5, -0.25, counter))
    ing.on_message_received(accel_frame(node, 0.01, -0.02, 1.0, counter))


def test_one_set_per_sync_epoch_with_decoded_values() -> None:
    ing, sink = make()
    ing.on_message_received(sync(100.0))
    for node in (1, 2, 3, 4):
        both(ing, node, counter=7, yaw=10.0 * node)
    assert len(sink.sets) == 1
    s = sink.sets[0]
    assert s.epoch == 1 and s.t_s == 100.0 and s.missing == ()
    assert set(s.samples) == {"FL", "FR", "RL", "RR"}
    fl = s.samples["FL"]
    # INTEGER16 at 180/32768 °/LSB: 10° → round(10/0.0054931640625) = 1820 counts = 9.99755859375°
    assert fl.euler_deg == pytest.approx((1820 * 180 / 32768, 91 * 180 / 32768, -46 * 180 / 32768))
    assert fl.accel_g == pytest.approx((20 * 16 / 32768, -41 * 16 / 32768, 2048 * 16 / 32768))
    assert fl.counter == 7 and fl.status & 0x01  # stationary bit
    assert s.samples["RR"].euler_deg[0] == pytest.approx(round(40 / (180 / 32768)) * 180 / 32768)


def test_a_set_waits_for_active_wheels_then_goes_incomplete_after_the_reorder_window() -> None:
    ing, sink = make()
    ing.on_message_received(sync(1.0))
    for node in (1, 2, 3):
        both(ing, node, counter=1)
    assert sink.sets == []  # RR is active: the set waits
    for k in (2, 3):  # two more SYNCs (reorder window 2) without RR
        ing.on_message_received(sync(float(k)))
    assert len(sink.sets) == 1
    assert sink.sets[0].missing == ("RR",) and set(sink.sets[0].samples) == {"FL", "FR", "RL"}
    assert ing.stats().incomplete_sets == 1


def test_counter_gaps_count_lost_frames() -> None:
    ing, sink = make(wheels=("FL",))
    ing.on_message_received(sync())
    both(ing, 1, counter=10)
    for c in (11, 14):  # sample sets 12 and 13 lost on the wire: 4 frames
        ing.on_message_received(sync())
        if c == 14:
            ing.on_message_received(sync())
            ing.on_message_received(sync())
        both(ing, 1, counter=c)
    assert ing.stats().wheels["FL"].lost_frames == 4
    assert [s.epoch for s in sink.sets] == [1, 2, 5]


def test_a_half_sample_set_counts_one_lost_frame() -> None:
    ing, sink = make(wheels=("FL",))
    ing.on_message_received(sync())
    both(ing, 1, counter=1)
    ing.on_message_received(sync())
    ing.on_message_received(euler_frame(1, 0.0, 0.0, 0.0, 2))  # its TPDO2 is lost
    ing.on_message_received(sync())
    both(ing, 1, counter=3)
    st = ing.stats().wheels["FL"]
    assert st.lost_frames == 1 and st.samples == 2
    assert [s.epoch for s in sink.sets] == [1, 3]


def test_counter_wraps_at_256_without_loss() -> None:
    ing, sink = make(wheels=("FL",))
    for c in (254, 255, 0, 1):
        ing.on_message_received(sync())
        both(ing, 1, counter=c)
    assert ing.stats().wheels["FL"].lost_frames == 0
    assert [s.samples["FL"].counter for s in sink.sets] == [254, 255, 0, 1]


def test_marked_mode_places_a_late_frame_in_the_epoch_of_its_counter() -> None:
    ing, sink = make(mode="marked", wheels=("FL", "FR"))
    ing.mark_sync(1.0)
    both(ing, 1, counter=5)
    both(ing, 2, counter=9)  # epoch 1 complete
    ing.mark_sync(2.0)
    both(ing, 1, counter=6)  # FL answers SYNC 2
    ing.mark_sync(3.0)  # the next SYNC is marked before FR's answer to SYNC 2 is processed
    both(ing, 2, counter=10)
    both(ing, 1, counter=7)
    both(ing, 2, counter=11)
    assert [(s.epoch, s.t_s) for s in sink.sets] == [(1, 1.0), (2, 2.0), (3, 3.0)]
    assert all(s.missing == () for s in sink.sets)
    assert sink.sets[1].samples["FR"].counter == 10


def test_epoch_starts_are_reported_in_both_modes() -> None:
    for mode in ("observed", "marked"):
        epochs: list[tuple[int, float]] = []
        ing = Ingest(IDS, on_sample_set=lambda s: None, on_epoch=lambda e, t: epochs.append((e, t)), mode=mode)
        for t in (1.0, 2.0):
            if mode == "observed":
                ing.on_message_received(sync(t))
            else:
                ing.mark_sync(t)
        assert epochs == [(1, 1.0), (2, 2.0)]


def test_marked_mode_counts_seen_syncs_as_foreign_and_ignores_them() -> None:
    ing, sink = make(mode="marked", wheels=("FL",))
    ing.mark_sync(1.0)
    ing.on_message_received(sync(1.5))
    both(ing, 1, counter=1)
    st = ing.stats()
    assert st.foreign_syncs == 1 and st.epoch == 1 and len(sink.sets) == 1


def test_wrong_lengths_unknown_ids_remote_and_extended_frames_are_counted_and_ignored() -> None:
    ing, sink = make(wheels=("FL",))
    ing.on_message_received(sync())
    ing.on_message_received(can.Message(arbitration_id=0x181, data=b"\x01\x02\x03", is_extended_id=False))
    ing.on_message_received(can.Message(arbitration_id=0x281, data=bytes(7), is_extended_id=False))
    ing.on_message_received(can.Message(arbitration_id=0x123, data=b"\xff", is_extended_id=False))
    ing.on_message_received(can.Message(arbitration_id=0x123, data=b"", is_extended_id=False))
    ing.on_message_received(can.Message(arbitration_id=0x181, is_remote_frame=True, dlc=8, is_extended_id=False))
    ing.on_message_received(can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=True))
    ing.on_message_received(can.Message(arbitration_id=0x701, data=b"\x05\x00", is_extended_id=False))
    ing.on_message_received(can.Message(arbitration_id=0x385, data=bytes(8), is_extended_id=False))
    both(ing, 1, counter=1)  # and the stream goes on
    st = ing.stats()
    assert dict(st.malformed_ids) == {0x181: 2, 0x281: 1, 0x701: 1}
    # an extended (29-bit) 0x181 is not the FL TPDO1; 0x385 (a TPDO3 of node 5) is not in the contract
    assert dict(st.unknown_ids) == {0x123: 2, 0x181: 1, 0x385: 1}
    assert st.wheels["FL"].malformed == 4
    assert st.errors == 0
    assert len(sink.sets) == 1 and sink.sets[0].samples["FL"].counter == 1
    assert sink.heartbeats == []  # the two-byte "heartbeat" was not passed on


def test_expected_frames_of_the_contract_are_not_unknown() -> None:
    ing, _ = make()
    for cob in (0x000, 0x100, 0x581, 0x601, 0x190, 0x290, 0x390, 0x710, 0x590, 0x610, 0x7E4):
        ing.on_message_received(can.Message(arbitration_id=cob, data=bytes(8), is_extended_id=False))
    assert ing.stats().unknown == 0 and ing.stats().malformed == 0


def test_heartbeats_and_emcy_are_passed_on() -> None:
    emcys: list[tuple[str, bytes]] = []
    sink = Sink()
    ing = Ingest(IDS, on_sample_set=sink, on_heartbeat=lambda w, s, t: sink.heartbeats.append((w, s)),
                 on_emcy=lambda w, d, t: emcys.append((w, d)))
    ing.on_message_received(can.Message(arbitration_id=0x702, data=b"\x7f", is_extended_id=False))
    ing.on_message_received(can.Message(arbitration_id=0x083, data=bytes.fromhex("0050010100000000"),
                                        is_extended_id=False))
    ing.on_message_received(can.Message(arbitration_id=0x083, data=b"\x00\x50", is_extended_id=False))
    assert sink.heartbeats == [("FR", 0x7F)]
    assert emcys == [("RL", bytes.fromhex("0050010100000000"))]
    assert ing.stats().malformed_ids == {0x083: 1}


def test_a_failing_consumer_never_reaches_the_notifier_thread() -> None:
    def boom(s: SampleSet) -> None:
        raise RuntimeError("consumer bug")

    ing = Ingest(IDS, on_sample_set=boom)
    ing.set_active("FL", True)
    ing.on_message_received(sync())
    both(ing, 1, counter=1)  # must not raise
    assert ing.stats().errors == 1


def test_a_reanchored_wheel_starts_counting_afresh() -> None:
    ing, sink = make(wheels=("FL",))
    ing.on_message_received(sync())
    both(ing, 1, counter=200)
    ing.reanchor("FL")  # e.g. after a reboot: its counter restarts
    ing.on_message_received(sync())
    both(ing, 1, counter=1)
    assert ing.stats().wheels["FL"].lost_frames == 0
    assert [s.epoch for s in sink.sets] == [1, 2]


def test_a_frame_held_up_past_the_reorder_window_is_late_and_keeps_its_counters_place() -> None:
    # Its counter says it answered SYNC 2; SYNCs 3 and 4 came first (a sensor held up before sending, or
    # the receive path behind the SYNC thread): late, not re-stamped with SYNC 4's time.
    ing, sink = make(wheels=("FL",))
    ing.on_message_received(sync(1.0))
    both(ing, 1, counter=1, yaw=1.0)
    for t in (2.0, 3.0, 4.0):
        ing.on_message_received(sync(t))
    both(ing, 1, counter=2, yaw=2.0)  # answers SYNC 2
    both(ing, 1, counter=3, yaw=3.0)  # SYNC 3: within the reorder window, in its own set
    both(ing, 1, counter=4, yaw=4.0)  # SYNC 4
    st = ing.stats().wheels["FL"]
    assert [(s.epoch, s.t_s) for s in sink.sets] == [(1, 1.0), (3, 3.0), (4, 4.0)]
    assert [s.samples["FL"].counter for s in sink.sets] == [1, 3, 4]
    assert st.late == 1 and st.reanchors == 0 and st.lost_frames == 0


def test_a_counter_that_stays_behind_the_syncs_is_reanchored_after_one_late_sample() -> None:
    # A sensor that skipped SYNCs 2..5 without counting them: its counter stays four behind the epochs.
    ing, sink = make(wheels=("FL",))
    ing.on_message_received(sync(1.0))
    both(ing, 1, counter=1)
    for t in (2.0, 3.0, 4.0, 5.0, 6.0):
        ing.on_message_received(sync(t))
    both(ing, 1, counter=2)  # placed at epoch 2 by its counter: late (behind by 4)
    for c, t in ((3, 7.0), (4, 8.0)):
        ing.on_message_received(sync(t))
        both(ing, 1, counter=c)  # still 4 behind: not catching up, re-anchored; then in step
    st = ing.stats().wheels["FL"]
    assert [s.epoch for s in sink.sets] == [1, 7, 8] and st.late == 1 and st.reanchors == 1


# ------------------------------------------------------------------ the contract's limits (issue 14)
def raw_euler(node: int, yaw: int, pitch: int, roll: int, status: int, counter: int) -> can.Message:
    """TPDO1 from raw INTEGER16 counts (what a broken sensor may send; the codec would refuse to encode it)."""
    return can.Message(arbitration_id=0x180 + node, data=struct.pack("<hhhBB", yaw, pitch, roll, status, counter),
                       is_extended_id=False)


def raw_accel(node: int, x: int, y: int, z: int, status: int, counter: int) -> can.Message:
    return can.Message(arbitration_id=0x280 + node, data=struct.pack("<hhhBB", x, y, z, status, counter),
                       is_extended_id=False)


def one_sample(*frames: can.Message) -> Sample:
    ing, sink = make(wheels=("FR",))
    ing.on_message_received(sync(1.0))
    for f in frames:
        ing.on_message_received(f)
    (s,) = sink.sets
    sample = s.samples["FR"]
    assert ing.stats().wheels["FR"].invalid == (1 if sample.problem else 0)
    return sample


G = 2048  # 1 g in counts (16/32768 g per LSB)


@pytest.mark.parametrize("euler, accel, status, kind, detail", [
    ((-32768, 0x7FFF, -32768), (0, 0, G), 0x03, "value not available", "TPDO1 Yaw"),  # the stream
    ((0, 0x7FFF, 0), (0, 0, G), 0x03, "value out of range", "Pitch 32767 counts outside the EDS limits -16384..16384"),
    ((0, 16385, 0), (0, 0, G), 0x03, "value out of range", "Pitch 16385"),  # one count beyond 90°
    ((0, -16385, 0), (0, 0, G), 0x03, "value out of range", "Pitch -16385"),
    ((0, 0, -32768), (0, 0, G), 0x03, "value not available", "TPDO1 Roll"),
    ((0, 0, 0), (0, -32768, G), 0x03, "value not available", "TPDO2 AccelY"),
    ((0, 0, 0), (0, 0, G), 0x03 | 0x08, "IMU fault", "status 0x0B"),
    ((0, 0, 0), (0, 0, G), 0x03 | 0x10, "saturated", "status 0x13"),
    ((0, 0, 0), (0, 0, G), 0x03 | 0x80, "bad status", "reserved bits"),
])
def test_a_value_outside_the_contract_or_a_bad_status_marks_the_sample(
        euler: tuple[int, int, int], accel: tuple[int, int, int], status: int, kind: str, detail: str) -> None:
    s = one_sample(raw_euler(2, *euler, status, 9), raw_accel(2, *accel, status, 9))
    got_kind, _, got_detail = s.problem.partition(": ")
    assert got_kind == kind and detail.replace("-", "−") in got_detail.replace("-", "−"), s.problem
    assert s.counter == 9 and s.epoch == 1  # still handed on (epochs and counters stay right), marked


def test_limits_hold_exactly_at_the_eds_bounds() -> None:
    s = one_sample(raw_euler(2, -32767, 16384, 32767, 0x03, 1), raw_accel(2, -32767, 32767, G, 0x03, 1))
    assert s.problem == "" and s.euler_deg[1] == 90.0
    s = one_sample(raw_euler(2, 0, -16384, 0, 0x07, 1), raw_accel(2, 0, 0, G, 0x07, 1))
    assert s.problem == "" and s.euler_deg[1] == -90.0


def test_tpdo1_and_tpdo2_of_one_sample_must_say_the_same_status() -> None:
    s = one_sample(raw_euler(2, 0, 0, 0, 0x03, 4), raw_accel(2, 0, 0, G, 0x01, 4))
    assert s.problem.startswith("bad status: ") and "differ" in s.problem


def test_a_second_producer_with_the_same_counter_marks_the_next_sample() -> None:
    ing, sink = make(wheels=("FR",))
    ing.on_message_received(sync(1.0))
    ing.on_message_received(raw_euler(2, 100, 0, 0, 0x03, 5))
    ing.on_message_received(raw_accel(2, 0, 0, G, 0x03, 5))
    ing.on_message_received(raw_euler(2, -200, 0, 0, 0x03, 5))  # the fake, after the real one
    ing.on_message_received(raw_euler(2, 100, 0, 0, 0x03, 5))  # a plain repeat: a duplicate, no conflict
    ing.on_message_received(sync(1.01))
    ing.on_message_received(raw_euler(2, 100, 0, 0, 0x03, 6))
    ing.on_message_received(raw_euler(2, 300, 0, 0, 0x03, 6))  # the fake while the real one waits for TPDO2
    ing.on_message_received(raw_accel(2, 0, 0, G, 0x03, 6))
    ing.on_message_received(sync(1.02))
    ing.on_message_received(raw_euler(2, 100, 0, 0, 0x03, 7))
    ing.on_message_received(raw_accel(2, 0, 0, G, 0x03, 7))
    first, second, third = (s.samples["FR"] for s in sink.sets)
    assert first.problem == ""  # the conflict came after it was handed on ...
    assert second.problem.startswith("conflicting frames: ")  # ... so the next one carries it, as does its own
    assert third.problem == ""
    c = ing.stats().wheels["FR"]
    assert c.conflicts == 2 and c.duplicates == 1 and c.invalid == 1
