"""The interactive console of `dwd run`: a prompt with history and completion of commands.

The loop runs on its own thread; the prompt only queues requests. Notes
(engagement, calibration, faults, grasps) and, while something long is
under way (ATTACH, CALIBRATE, a move), a progress line every two seconds are
printed by a printer thread above the prompt, so the prompt stays usable.
"""

from __future__ import annotations

import contextlib
import os
import queue
import sys
import threading
from pathlib import Path

from runtime.core.errors import DwdError
from runtime.core.notes import Note
from runtime.operator.commands import COMMANDS, Quit, execute
from runtime.robot.states import State
from runtime.session.opening import RunOptions, open_session, recording_lines
from runtime.session.session import Session

PROMPT = "dwd> "
HISTORY = Path(os.environ.get("DWD_HISTORY", Path.home() / ".dwd_history"))
PROGRESS_S = 2.0

try:
    import readline
except ImportError:  # no readline (some platforms): a plain prompt
    readline = None  # type: ignore[assignment]


class Printer:
    """Prints notes and progress from a thread of its own, above the prompt line."""

    def __init__(self, session_ref: list[Session]) -> None:
        self.notes: queue.SimpleQueue[Note | None] = queue.SimpleQueue()
        self._session = session_ref
        self._thread = threading.Thread(target=self._run, name="dwd-console", daemon=True)
        self._stop = threading.Event()

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self.notes.put(None)
        self._thread.join(timeout=1.0)

    def __call__(self, note: Note) -> None:
        if note.kind != "command":  # the operator typed it: it is for the session's log
            self.notes.put(note)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                note = self.notes.get(timeout=PROGRESS_S)
            except queue.Empty:
                self._progress()
                continue
            if note is not None:
                show(note.line())

    def _progress(self) -> None:
        if not self._session:
            return
        s = self._session[0]
        try:
            lines = s.at_boundary(lambda: [m.status() for m in s.robot.modules if busy(m)], 1.0)
        except Exception:  # the loop stopped: nothing to report
            return
        for line in lines:
            show("  … " + line)


def busy(m) -> bool:
    return (m.state is State.ATTACH and not m.engaged) or (
        m.state is State.CALIBRATE and not m.calibrated) or m.move is not None


def show(text: str) -> None:
    """Print above the prompt and redraw what the operator was typing."""
    if readline is not None and sys.stdin.isatty():
        buffer = readline.get_line_buffer()
        sys.stdout.write(f"\r\x1b[K{text}\n{PROMPT}{buffer}")
    else:
        sys.stdout.write(text + "\n")
    sys.stdout.flush()


def _completer(session: Session):
    def complete(text: str, index: int) -> str | None:
        line = readline.get_line_buffer()
        words = line.split()
        first = not words or (len(words) == 1 and not line.endswith(" "))
        if first:
            options = [c for c in COMMANDS if c.startswith(text)]
        else:
            cmd = COMMANDS.get(words[0])
            options = []
            if cmd is not None and cmd.completes == "module":
                names = set(session.catalog.names()) - {"motor_unit"}
                options = sorted(n for n in names if n.startswith(text))
                if words[0] == "wait" and (len(words) == 1 or (len(words) == 2 and text)):
                    options = [w for w in ("engaged", "settled", "state") if w.startswith(text)]
        return (options[index] + " ") if index < len(options) else None

    return complete


def run_console(opts: RunOptions) -> int:
    try:
        return _console(opts)
    finally:
        said = recording_lines(opts, done=True)
        if said and opts.record is not None and opts.record.exists():
            print(said, flush=True)


def _console(opts: RunOptions) -> int:
    holder: list[Session] = []
    printer = Printer(holder)
    with open_session(opts, [printer]) as session:
        holder.append(session)
        printer.start()
        if readline is not None:
            with contextlib.suppress(OSError):
                readline.read_history_file(HISTORY)
            readline.set_completer(_completer(session))
            readline.set_completer_delims(" ")
            readline.parse_and_bind("tab: complete")
        session.start_thread()
        default = " (the default: no hardware named)" if opts.bus == "sim-realtime" else ""
        print(f"dwd run: bus {opts.bus}{default}, {opts.rate_hz:g} Hz. Type help; quit or "
              "Ctrl-C to stop (every module FREE, motors stopped).", flush=True)
        said = recording_lines(opts, done=False)
        if said:
            print(said, flush=True)
        try:
            while True:
                try:
                    line = input(PROMPT)
                except EOFError:
                    break
                if session.failure is not None:
                    print(f"dwd run: the control loop failed: {session.failure}")
                    return 1
                try:
                    reply = execute(session, line)
                except Quit:
                    break
                except DwdError as exc:
                    print(f"refused: {exc}", flush=True)
                    continue
                if reply:
                    print(reply, flush=True)
        finally:
            printer.stop()
            if readline is not None:
                with contextlib.suppress(OSError):
                    readline.write_history_file(HISTORY)
    return 0
