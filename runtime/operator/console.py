"""The interactive console of `dwd run`: a prompt with history and completion of commands.

The loop runs on its own thread; the prompt only queues requests. Notes
(engagement, calibration, faults, grasps), warnings and, while something
long is under way (ATTACH, CALIBRATE, a move), a progress line every two
seconds are printed by a printer thread above the prompt, each once, with
the line being typed redrawn after it (`runtime.operator.console_screen`). The
history is kept in the user's home (~/.dwd_history, or $DWD_HISTORY), as
shells keep theirs.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from pathlib import Path

from runtime.core.errors import DwdError
from runtime.operator.commands import COMMANDS, Quit, Watch, attachable_now, execute
from runtime.operator.commands_wait import CONDITIONS
from runtime.operator.console_screen import Printer, Screen, readline
from runtime.operator.console_watch import watch
from runtime.session.opening import RunOptions, open_session, recording_lines
from runtime.session.session import Session

HISTORY_LINES = 2000


def history_path() -> Path:
    return Path(os.environ.get("DWD_HISTORY") or Path.home() / ".dwd_history")


def _completer(session: Session):
    def options(line: str, text: str) -> list[str]:
        words = line.split()
        if not words or (len(words) == 1 and not line.endswith(" ")):
            return list(COMMANDS)
        cmd, typed = words[0], len(words) - (0 if line.endswith(" ") else 1)
        if cmd == "help" and typed == 1:
            return list(COMMANDS)
        if cmd == "attach" and typed == 1:
            return attachable_now(session)
        if cmd == "wait" and typed == 1:
            return list(CONDITIONS)
        c = COMMANDS.get(cmd)
        if c is None or c.completes != "module" or typed > (2 if cmd == "wait" else 1):
            return []
        return session.at_boundary(lambda: [m.name for m in session.robot.modules], 1.0)

    def complete(text: str, index: int) -> str | None:
        try:
            found = [o for o in options(readline.get_line_buffer(), text) if o.startswith(text)]
        except Exception:  # the loop stopped: nothing to offer
            return None
        return (found[index] + " ") if index < len(found) else None

    return complete


@contextlib.contextmanager
def _readline(session: Session) -> Iterator[None]:
    """Completion and the history file, saved whatever ends the session."""
    if readline is None:
        yield
        return
    path = history_path()
    with contextlib.suppress(OSError):
        readline.read_history_file(path)
    readline.set_history_length(HISTORY_LINES)
    readline.set_completer(_completer(session))
    readline.set_completer_delims(" ")
    readline.parse_and_bind("tab: complete")
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            readline.write_history_file(path)


def run_console(opts: RunOptions) -> int:
    try:
        return _console(opts)
    finally:
        said = recording_lines(opts, done=True)
        if said and opts.record is not None and opts.record.exists():
            print(said, flush=True)


def _console(opts: RunOptions) -> int:
    screen = Screen(sys.stdout, sys.stdin.isatty() and sys.stdout.isatty())
    printer = Printer(screen)
    with (open_session(opts, [printer]) as session, printer.running(session),
          _readline(session)):
        session.start_thread()
        default = " (the default: no hardware named)" if opts.bus == "sim-realtime" else ""
        screen.line(f"dwd run: bus {opts.bus}{default}, {opts.rate_hz:g} Hz. Type help; quit "
                    "or Ctrl-C to stop (every module FREE, motors stopped).")
        said = recording_lines(opts, done=False)
        if said:
            screen.line(said)
        while True:
            try:
                with screen.reading():
                    line = input(screen.prompt)
            except EOFError:  # Ctrl-D: the shell's prompt on a line of its own
                screen.line("")
                break
            except KeyboardInterrupt:
                screen.line("")
                raise
            if session.failure is not None:
                screen.line(f"dwd run: the control loop failed: {session.failure}")
                return 1
            try:
                reply = execute(session, line)
                printer.drain()
                if reply:
                    screen.line(reply)
            except Quit:
                break
            except Watch as w:
                try:
                    screen.line(watch(screen, session, w.module, sys.stdin.fileno()))
                except DwdError as exc:
                    screen.line(f"refused: {exc}")
            except DwdError as exc:
                printer.drain()
                screen.line(f"refused: {exc}")
    return 0
