"""The tick's frames, precompiled: one motor's type-1 encoder with its ranges looked up once.

`protocol.operation_control` is the reference (and what every other request uses); this
is the same arithmetic without the per-call look-ups, for the four frames of every tick.
"""

from __future__ import annotations

from runtime.motors.frame import CommType
from runtime.motors.protocol import _U16, float_to_uint
from runtime.motors.ranges import ModelRanges


class CommandEncoder:
    """Type-1 frames for one motor with the ranges looked up once: the tick's hot path.

    Position and Kp are always 0 on this robot (the host closes every position loop), so
    their fields are constant; velocity, Kd and torque use `float_to_uint`'s arithmetic
    exactly, so the frames are `operation_control`'s bit for bit. Finite inputs only (the
    driver screens NaN before anything is sent).
    """

    __slots__ = ("_id", "_kd_hi", "_p_u", "_t_hi", "_v_hi")

    def __init__(self, motor_id: int, ranges: ModelRanges) -> None:
        r = ranges
        self._id = (int(CommType.OPERATION_CONTROL) << 24) | (motor_id & 0xFF)
        self._v_hi, self._kd_hi, self._t_hi = r.velocity_rad_s, r.kd_max, r.torque_nm
        self._p_u = float_to_uint(0.0, -r.position_rad, r.position_rad)

    def encode(self, velocity_rad_s: float, kd: float, torque_nm: float) -> tuple[int, bytes]:
        """(arbitration id, data) of `operation_control(velocity, kd, torque)`."""
        v_hi, kd_hi, t_hi = self._v_hi, self._kd_hi, self._t_hi
        v = -v_hi if velocity_rad_s < -v_hi else v_hi if velocity_rad_s > v_hi else velocity_rad_s
        k = 0.0 if kd < 0.0 else kd_hi if kd > kd_hi else kd
        t = -t_hi if torque_nm < -t_hi else t_hi if torque_nm > t_hi else torque_nm
        v_u = min(int((v + v_hi) * 65535.0 / (v_hi + v_hi)), 0xFFFF)
        k_u = min(int(k * 65535.0 / kd_hi), 0xFFFF)
        t_u = min(int((t + t_hi) * 65535.0 / (t_hi + t_hi)), 0xFFFF)
        return self._id | (t_u << 8), _U16.pack(self._p_u, v_u, 0, k_u)
