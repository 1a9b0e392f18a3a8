"""CALIBRATE: hold the YAML's per-wire tensions until the module has settled, then record θ0.

The module is pulled against its joint limits (or left to hang by gravity)
at the declared tensions. Settled means every one of its motors has been
slower than `speed_rad_s` for the YAML's `settle_s`; then θ0 is recorded and
`l0 = −r·sign·θ0 − H(q0)` makes the wire lengths absolute (the RS00's encoder
is single-turn absolute: only this calibration makes lengths absolute across
power cycles). A module that does not settle within `timeout_s` is an error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class CalibrateSettings:
    speed_rad_s: float = 0.02  # motor speed below which a path counts as still (0.3 mm/s of wire)
    ignore_s: float = 0.2  # tensions take a moment to build up
    timeout_s: float = 10.0


class Calibrating:
    """Watches one module's motor speeds until it has settled for `settle_s`."""

    def __init__(self, t0_s: float, settle_s: float, settings: CalibrateSettings) -> None:
        self.t0_s = t0_s
        self.settle_s = settle_s
        self.settings = settings
        self._still_since: float | None = None
        self.done_at_s: float | None = None

    @property
    def done(self) -> bool:
        return self.done_at_s is not None

    def timed_out(self, t_s: float) -> bool:
        return not self.done and t_s - self.t0_s > self.settings.timeout_s

    def update(self, t_s: float, omega: np.ndarray) -> bool:
        """Feed this tick's speeds; True exactly once, on the tick the module has settled."""
        if self.done or t_s - self.t0_s < self.settings.ignore_s:
            return False
        if float(np.max(np.abs(omega))) < self.settings.speed_rad_s:
            if self._still_since is None:
                self._still_since = t_s
            elif t_s - self._still_since >= self.settle_s:
                self.done_at_s = t_s
                return True
        else:
            self._still_since = None
        return False
