"""`dwd run --script FILE`: the console's commands from a file, one a line, `#` comments.

In lock-step (`--bus sim`) the script drives the loop itself: a `wait` runs
the ticks, so a run is deterministic for a seed and as fast as the machine
allows. In real time the loop runs on its own thread and the script waits on
the wall clock. A refused or malformed line stops the script with
`FILE:LINE: reason`, frees every module and exits with code 2.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

from runtime.core.errors import DwdError
from runtime.core.notes import Note, NoteSink, for_the_screen
from runtime.operator.commands import Quit, Watch, execute
from runtime.session.opening import RunOptions, open_session, recording_lines
from runtime.session.session import Session


class ScriptFailed(DwdError):
    """A script line was refused or malformed; the message starts with FILE:LINE."""


def read_script(path: Path) -> list[tuple[int, str]]:
    """(line number, command) for every line that is not blank or a comment."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ScriptFailed(f"{path}: cannot read the script: {exc}") from None
    out = []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if line:
            out.append((number, line))
    return out


def run_lines(session: Session, path: Path, lines: list[tuple[int, str]],
              echo: Callable[[str], None] = print,
              after_line: Callable[[int, str, str | None], None] | None = None) -> bool:
    """Run the lines; False if the script said quit. Raises ScriptFailed with FILE:LINE."""
    for number, line in lines:
        echo(f"{path.name}:{number}> {line}")
        try:
            reply = execute(session, line)
        except Quit:
            return False
        except Watch:
            raise ScriptFailed(f"{path}:{number}: watch is for the console; a script uses "
                               "status (or wait)") from None
        except DwdError as exc:
            raise ScriptFailed(f"{path}:{number}: {exc}") from None
        if reply:
            echo(reply)
        if after_line is not None:
            after_line(number, line, reply)
    return True


def print_note(n: Note) -> None:
    """A note on stdout, except the script's own lines and refusals: those are echoed as
    `FILE:LINE> command` and `FILE:LINE: reason` (the text log keeps the notes)."""
    if for_the_screen(n):
        print(n.line(), flush=True)


def _loop_failed(failure: BaseException) -> int:
    """The loop died (the session logged it once, with a traceback if it was a bug, and made
    the robot safe): one line, exit 1. An operator's error says its line; a bug its repr."""
    said = str(failure) if isinstance(failure, DwdError) else repr(failure)
    print(f"dwd run: the control loop failed: {said}; every module FREE, motors stopped",
          file=sys.stderr)
    return 1


def run_script(opts: RunOptions, path: Path, sinks: list[NoteSink] | None = None) -> int:
    lines = read_script(path)
    try:
        return _run(opts, path, lines, sinks)
    finally:
        said = recording_lines(opts, done=True)
        if said and opts.record is not None and opts.record.exists():
            print(said, flush=True)


def _run(opts: RunOptions, path: Path, lines: list[tuple[int, str]],
         sinks: list[NoteSink] | None) -> int:
    said = recording_lines(opts, done=False)
    if said:
        print(said, flush=True)
    try:
        with open_session(opts, [print_note, *(sinks or [])]) as session:
            if opts.bus != "sim":
                session.start_thread()
            try:
                run_lines(session, path, lines, echo=lambda s: print(s, flush=True))
            except ScriptFailed as exc:
                session.close(reason="script failed")
                if session.failure is not None:  # the line failed because the loop had died
                    return _loop_failed(session.failure)
                print(exc, file=sys.stderr)
                return 2
            except Exception as exc:
                if exc is not session.failure:
                    raise  # a bug outside the loop: its traceback
                session.close(reason="control loop failed")  # lock-step: it raised here
                return _loop_failed(exc)
            if session.failure is not None:
                return _loop_failed(session.failure)
    except ScriptFailed as exc:
        print(exc, file=sys.stderr)
        return 2
    return 0
