"""How long a CAN frame holds the bus: its bits with stuffing, at the bus's bitrate.

A classic extended data frame is SOF, the 11-bit base id, SRR, IDE, the 18-bit
id extension, RTR, r1, r0, the 4-bit DLC, the data and the 15-bit CRC — the
stuffed part, where the transmitter inserts a complement bit after five equal
bits — then the CRC delimiter, ACK slot and delimiter, 7 bits of EOF and the
3-bit intermission, unstuffed. An 8-byte frame is 131 bits before stuffing,
at most 160 after. Every tick the driver sends each motor one command and the
motor answers once, so the bus carries two such frames per motor per tick:
about 279 bits typically (the data's stuffing varies), 320 at worst. That,
not the host's compute, caps the control rate of one bus.
"""

from __future__ import annotations

from runtime.motors import protocol as p
from runtime.motors.ranges import ModelRanges

#: The RobStride bus rate.
BITRATE = 1_000_000
_UNSTUFFED_TAIL_BITS = 1 + 2 + 7 + 3  # CRC delimiter, ACK slot + delimiter, EOF, intermission


def crc15(bits: list[int]) -> int:
    """CAN's CRC-15 (x^15 + x^14 + x^10 + x^8 + x^7 + x^4 + x^3 + 1) of a bit string."""
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def _bits(value: int, width: int) -> list[int]:
    return [(value >> (width - 1 - k)) & 1 for k in range(width)]


def frame_head(arbitration_id: int, data: bytes) -> list[int]:
    """The stuffed part of an extended data frame, SOF through CRC, before stuffing."""
    base, ext = (arbitration_id >> 18) & 0x7FF, arbitration_id & 0x3FFFF
    head = [0, *_bits(base, 11), 1, 1, *_bits(ext, 18), 0, 0, 0, *_bits(len(data), 4)]
    for byte in data:
        head += _bits(byte, 8)
    return head + _bits(crc15(head), 15)


def stuff(bits: list[int]) -> list[int]:
    """A complement bit after every five equal bits (it starts the next run itself)."""
    out, run, last = [], 0, -1
    for b in bits:
        out.append(b)
        run = run + 1 if b == last else 1
        last = b
        if run == 5:
            out.append(1 - b)
            last, run = 1 - b, 1
    return out


def frame_bits(arbitration_id: int, data: bytes) -> int:
    """Bits an extended data frame holds the bus for, stuffing included (exact, not a bound)."""
    return len(stuff(frame_head(arbitration_id, data))) + _UNSTUFFED_TAIL_BITS


def worst_frame_bits(n_data: int = 8) -> int:
    """The most an extended frame with `n_data` bytes can take (every stuff bit possible)."""
    stuffable = 1 + 11 + 1 + 1 + 18 + 1 + 2 + 4 + 8 * n_data + 15
    return stuffable + (stuffable - 1) // 4 + _UNSTUFFED_TAIL_BITS


def exchange_bits(can_id: int, host_id: int, ranges: ModelRanges) -> int:
    """A type-1 command at rest and its type-2 reply at rest: one motor's share of a tick."""
    command = p.operation_control(can_id, ranges)
    reply = p.feedback(can_id, host_id, ranges, angle_rad=0.0, velocity_rad_s=0.0,
                       torque_nm=0.0, temperature_c=25.0, mode=p.MotorMode.RUN)
    return (frame_bits(command.arbitration_id, command.data)
            + frame_bits(reply.arbitration_id, reply.data))


def max_rate_hz(motors: list[tuple[int, ModelRanges]], host_id: int,
                bitrate: int = BITRATE) -> tuple[float, float]:
    """(typical, worst-case) ticks a second one bus carries for these (can_id, ranges) motors."""
    typical = sum(exchange_bits(cid, host_id, r) for cid, r in motors)
    worst = 2 * worst_frame_bits() * len(motors)
    return bitrate / typical, bitrate / worst
