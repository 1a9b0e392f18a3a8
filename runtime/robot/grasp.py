"""A grasp's watch: when a closing end-effector stops moving, it holds something (or is closed).

A grasp closes in tension mode (the description's tension levels); the closing has
stalled once q̂ has been still for a while after a first moment of motion, and the
operator hears what the jaws read then.
"""

from __future__ import annotations

import numpy as np


class GraspWatch:
    """Notices when a closing end-effector stops moving: it holds something (or is closed)."""

    __slots__ = ("_since", "_speed", "reported", "t0_s")

    def __init__(self, t0_s: float, speed: np.ndarray) -> None:
        self.t0_s, self._speed, self._since, self.reported = t0_s, speed, None, False

    def update(self, t_s: float, dq_hat: np.ndarray, hold_s: float) -> bool:
        """True once, when q̂ has been still for `hold_s` (after a first moment of motion)."""
        if self.reported or t_s - self.t0_s < 0.2:
            return False
        if bool(np.all(np.abs(dq_hat) < self._speed)):
            if self._since is None:
                self._since = t_s
            elif t_s - self._since >= hold_s:
                self.reported = True
                return True
        else:
            self._since = None
        return False
