"""What the running robot tells the operator: one typed line per event.

Modules and the loop produce `Note`s (engagement, calibration, refusals,
faults, grasps); the console prints them, scripts check them, the recorder
writes them into the text log. A note is data, made at a tick boundary, never
a print from inside the control path.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum


class Level(StrEnum):
    INFO = "INFO"
    WARN = "WARN"
    ERROR = "ERROR"


@dataclass(frozen=True, slots=True)
class Note:
    t_s: float  # loop time
    module: str  # module name, or "robot" / "loop" / "bus" for the whole system
    kind: str  # engaged, attach_timeout, calibrated, state, fault, grasp, refused, command, ...
    text: str
    level: Level = Level.INFO

    def line(self) -> str:
        return f"[{self.t_s:8.3f} s] {self.text}"


NoteSink = Callable[[Note], None]
