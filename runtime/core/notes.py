"""What the running robot tells the operator: one typed line per event.

Modules and the loop produce `Note`s (engagement, calibration, refusals,
faults, grasps); the console prints them, scripts check them, the recorder
writes them into the text log. A note is data, made at a tick boundary, never
a print from inside the control path.
"""

from __future__ import annotations

import threading
import time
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

#: kinds for the text log only: the operator's own line (on the screen as typed, its refusal
#: printed once) and the process's log warnings (the console shows those itself, summarised)
LOG_ONLY = frozenset({"command", "refused", "log"})


def for_the_screen(n: Note) -> bool:
    """False for the notes that only repeat what the operator typed or was already told."""
    return n.kind not in LOG_ONLY


@dataclass(slots=True)
class _Repeat:
    text: str  # the latest occurrence
    total: int = 0  # since the start
    held: int = 0  # since it was last shown
    shown_s: float = 0.0  # monotonic time it was last shown
    last_s: float = 0.0  # monotonic time of the latest occurrence


class Repeats:
    """A warning that repeats (the simulator's clock behind, stray frames, overruns) is shown
    at most once every `every_s` with a count, so the screen keeps room for what is new; the
    totals are for `status`. Thread-safe: the loop, the simulator and the console feed it."""

    def __init__(self, every_s: float = 10.0, clock: Callable[[], float] | None = None) -> None:
        self.every_s = every_s
        self._clock = clock or time.monotonic
        self._lock = threading.Lock()
        self._seen: dict[str, _Repeat] = {}

    def seen(self, key: str, text: str, n: int = 1) -> str | None:
        """Count `n` occurrences; the line to show now, or None (held for the next summary)."""
        now = self._clock()
        with self._lock:
            r = self._seen.get(key)
            if r is None:
                self._seen[key] = _Repeat(text, n, 0, now, now)
                return text if n == 1 else f"{text} ({n}×)"
            r.text, r.total, r.last_s = text, r.total + n, now
            r.held += n
            if now - r.shown_s >= self.every_s:
                return self._show(r, now)
            return None

    def due(self) -> list[str]:
        """Summaries of the warnings held for longer than `every_s` (call it now and then)."""
        now = self._clock()
        with self._lock:
            return [self._show(r, now) for r in self._seen.values()
                    if r.held and now - r.shown_s >= self.every_s]

    def _show(self, r: _Repeat, now: float) -> str:
        held, span = r.held, now - r.shown_s
        r.held, r.shown_s = 0, now
        return f"{r.text} ({held}× in the last {span:.0f} s, {r.total}× in all)"

    def summary(self) -> list[str]:
        """One line per warning: its count, how long ago it was last, its latest text."""
        now = self._clock()
        with self._lock:
            return [f"{r.total}×, last {now - r.last_s:.0f} s ago: {r.text}"
                    for r in self._seen.values()]
