"""One lock-step session that closed-loop tests share, its modules made ready once.

Most closed-loop tests begin with "an arm (and an end-effector) in CONTROL" and
test what comes after; making them ready (ATTACH, CALIBRATE) was most of the
suite's time. `SharedRobot.ready(arm, ee)` keeps what is already attached and in
CONTROL and swaps only what differs, so tests asking for the same modules reuse
them. The simulator's features here repeat every 30° (`dwd_lab`'s fault
config), so an ATTACH takes a second or two, not the paper's ~10 s per path.
ATTACH and CALIBRATE themselves are tested at the shipped defaults elsewhere
(tests/test_runtime_session.py). A session whose loop died, or that a test left
in a state it cannot be brought back from, is closed and a new one opened.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from dwd_lab.fault_suite import fault_sim_config
from runtime.core.notes import Note
from runtime.operator.commands import execute
from runtime.robot.states import State
from runtime.session.opening import RunOptions, open_session
from runtime.session.session import Session


def make_ready(session: Session, name: str, settle_timeout_s: float = 15.0) -> None:
    """attach → wait engaged → calibrate → wait settled → control, through the commands."""
    for line in (f"attach {name}", f"wait engaged {name} 40", f"calibrate {name}",
                 f"wait settled {name} {settle_timeout_s:g}", f"control {name}"):
        execute(session, line)
    assert session.robot.get(name).state is State.CONTROL, session.robot.get(name).status()


class SharedRobot:
    """A lock-step session on the quick-engaging simulator, reused between tests."""

    def __init__(self, generated: Path) -> None:
        self.generated = generated
        self.notes: list[Note] = []
        self._stack: contextlib.ExitStack | None = None
        self._session: Session | None = None
        self._observers: list = []  # the loop's own: a test's are taken off before the next

    def _open(self) -> Session:
        self.close()
        self.notes.clear()
        self._stack = contextlib.ExitStack()
        self._session = self._stack.enter_context(open_session(RunOptions(
            bus="sim", generated=self.generated, sim_config=fault_sim_config()),
            [self.notes.append]))
        self._observers = list(self._session.loop.observers)
        return self._session

    def ready(self, *names: str) -> Session:
        """The session with exactly `names` (an arm, then perhaps an end-effector) attached
        and in CONTROL: what is already so stays, the rest is detached and made ready."""
        s = self._session
        if s is None or s.failure is not None:
            s = self._open()
        s.loop.observers[:] = self._observers
        modules = [m.name for m in s.robot.modules]
        keep = 0
        while (keep < min(len(modules), len(names)) and modules[keep] == names[keep]
               and s.robot.get(names[keep]).state is State.CONTROL):
            keep += 1
        try:
            for name in reversed(modules[keep:]):  # the end-effector before its arm
                execute(s, f"detach {name}")
            for name in names[keep:]:
                make_ready(s, name)
        except Exception:
            self.close()  # a robot that could not be made ready is nobody's to reuse
            raise
        return s

    def close(self) -> None:
        if self._stack is not None:
            stack, self._stack, self._session = self._stack, None, None
            stack.close()
