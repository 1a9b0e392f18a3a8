"""Multi-turn position from the wrapped angle of type-2 feedback.

The RS00 reports its angle inside ±4π, i.e. it wraps every 8π rad (four shaft
revolutions), while a wire drive winds ten turns or more. The host therefore
counts wraps: between two samples the shaft moves much less than half a wrap
period (at the RS00's 33 rad/s, 4π takes 0.38 s; one tick at 500 Hz is 2 ms),
so a jump of more than 4π between consecutive samples can only be a wrap.
This holds for any number of wraps in either direction, and across missed
replies as long as the gap stays below 0.38 s at full speed.

The wrap count can be seeded at start-up, but the RS00 powers up knowing its
angle within one shaft turn only: the count is relative to the power-up pose,
not absolute. That is why every module is calibrated after ATTACH — the
calibration finds each wire's offset l0, which absorbs the unknown turns.
"""

from __future__ import annotations

import numpy as np

from runtime.motors.ranges import POSITION_LIMIT_RAD

#: One wrap of the reported angle: from -4π to +4π.
WRAP_PERIOD_RAD = 2.0 * POSITION_LIMIT_RAD
_HALF = POSITION_LIMIT_RAD


class TurnCounter:
    """Counts wraps of one motor's reported angle; `update` returns the continuous position."""

    __slots__ = ("_last_angle_rad", "_wraps")

    def __init__(self) -> None:
        self._wraps = 0
        self._last_angle_rad: float | None = None

    @property
    def wraps(self) -> int:
        """Whole wrap periods (8π each) added to the reported angle."""
        return self._wraps

    @property
    def position_rad(self) -> float | None:
        """The last continuous position, None before the first sample."""
        if self._last_angle_rad is None:
            return None
        return self._last_angle_rad + self._wraps * WRAP_PERIOD_RAD

    def seed(self, angle_rad: float, reference_rad: float) -> float:
        """Start from `angle_rad`, choosing the wrap count that lands nearest `reference_rad`.

        `reference_rad` is a multi-turn position from another source (the motor's
        `mechPos`); the returned position is the reported angle plus whole wraps.
        """
        self._wraps = round((reference_rad - angle_rad) / WRAP_PERIOD_RAD)
        self._last_angle_rad = angle_rad
        return angle_rad + self._wraps * WRAP_PERIOD_RAD

    def update(self, angle_rad: float) -> float:
        """Feed the next reported angle; returns the continuous multi-turn position."""
        last = self._last_angle_rad
        if last is not None:
            delta = angle_rad - last
            if delta > _HALF:
                self._wraps -= 1
            elif delta < -_HALF:
                self._wraps += 1
        self._last_angle_rad = angle_rad
        return angle_rad + self._wraps * WRAP_PERIOD_RAD

    def reset(self) -> None:
        """Forget everything, e.g. after the motor's zero was moved (type 6)."""
        self._wraps = 0
        self._last_angle_rad = None


def wrap_angle(position_rad: float) -> float:
    """A multi-turn position folded into [-4π, 4π), as the motor reports it."""
    return (position_rad + _HALF) % WRAP_PERIOD_RAD - _HALF


def unwrap(angles_rad: np.ndarray) -> np.ndarray:
    """Offline counterpart of `TurnCounter` for a recorded series (e.g. a CAN log)."""
    return np.unwrap(np.asarray(angles_rad, dtype=float), period=WRAP_PERIOD_RAD)
