"""A CAN frame's bit time: stuffing and CRC checked against the rules they follow, not
against the code's own numbers, and the rate one bus carries."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from runtime.motors import bus_time as bt
from runtime.motors.ranges import ranges_for


def _destuff(bits: list[int]) -> list[int]:
    out, run, last, skip = [], 0, -1, False
    for b in bits:
        if skip:  # the stuff bit: the complement of the five before it
            assert b != last
            skip, last, run = False, b, 1
            continue
        out.append(b)
        run = run + 1 if b == last else 1
        last = b
        if run == 5:
            skip = True
    return out


@given(arb=st.integers(0, (1 << 29) - 1), data=st.binary(min_size=0, max_size=8))
def test_the_stuffed_frame_destuffs_to_the_frame_and_never_runs_six(arb, data):
    raw = bt.frame_head(arb, data)
    stuffed = bt.stuff(raw)
    assert _destuff(stuffed) == raw
    runs = "".join(map(str, stuffed))
    assert "000000" not in runs and "111111" not in runs
    assert bt.frame_bits(arb, data) == len(stuffed) + 13
    assert bt.frame_bits(arb, data) <= bt.worst_frame_bits(len(data))


@given(arb=st.integers(0, (1 << 29) - 1), data=st.binary(min_size=0, max_size=8))
def test_the_crc_leaves_no_remainder(arb, data):
    """A CRC without final XOR: the message followed by its CRC divides by the polynomial."""
    head = bt.frame_head(arb, data)[:-15]
    assert bt.crc15(head + bt.frame_head(arb, data)[-15:]) == 0


def test_an_eight_byte_frame_takes_131_to_160_bits():
    assert bt.worst_frame_bits(8) == 160
    assert bt.frame_bits(0x1FFFFFFF, bytes(8)) >= 131
    assert bt.frame_bits(0x0AAAAAAA, bytes([0x55] * 8)) < bt.frame_bits(0, bytes(8))


def test_four_rs00_motors_on_one_megabit_bus():
    r = ranges_for("RS00")
    typical, worst = bt.max_rate_hz([(i, r) for i in (1, 2, 3, 4)], 0xFD)
    assert worst == 1e6 / (4 * 2 * 160)  # 781 Hz
    assert 800 < typical < 1000  # 800 Hz carried, 1 kHz not
