"""The console's one writer: every line goes out above the prompt, once, with the typed line kept.

Notes, progress, replies and warnings from any thread go through `Screen.line`:
while readline waits for a line, the prompt's line is cleared, the message
written on its own line and readline redraws the prompt with what was typed so
far (its own `rl_forced_update_display`, so the cursor stays where it was).
While `watch` shows a block, messages go above it and the block is redrawn.
The `Printer` thread turns notes and log records into such lines; warnings that
repeat are summarised by the session's `Repeats` (shown now and then, with a
count).
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import queue
import shutil
import threading
import time
from collections.abc import Callable, Iterator
from typing import TextIO

from runtime.core.notes import Level, Note, for_the_screen
from runtime.robot.states import State
from runtime.session.session import Session

PROGRESS_S = 2.0  # a line per busy module this often while it attaches, calibrates, moves
_NOTHING = object()

try:
    import readline
except ImportError:  # no readline (some platforms): a plain prompt
    readline = None  # type: ignore[assignment]


def _readline_c() -> tuple[Callable[[], int], ctypes.c_int] | None:
    """GNU readline's forced redisplay and its `rl_done` (a line was accepted), if there."""
    if readline is None or "GNU" not in (readline.__doc__ or ""):
        return None
    try:
        lib = ctypes.CDLL(readline.__file__)  # the extension, and the libreadline it links
        return lib.rl_forced_update_display, ctypes.c_int.in_dll(lib, "rl_done")
    except (OSError, AttributeError, ValueError):
        return None


class Screen:
    """Writes whole lines to a terminal that readline or `watch` may be drawing on."""

    prompt = "dwd> "

    def __init__(self, out: TextIO, tty: bool) -> None:
        self.out, self.tty = out, tty
        self._lock = threading.RLock()
        self._prompting = False  # readline shows the prompt and reads a line
        self._block: list[str] | None = None  # what `watch` shows below the messages
        self._drawn = 0  # lines of the block on the screen now
        self._rl = _readline_c() if tty else None

    def line(self, text: str) -> None:
        """One message (a reply may hold several lines), on lines of its own."""
        with self._lock:
            if self._block is not None:
                self._erase_block()
                self.out.write(text + "\n")
                self._draw_block()
            elif self._prompting and self.tty and not self._accepted():
                self.out.write("\r\x1b[K" + text.replace("\n", "\r\n\x1b[K") + "\r\n")
                self.out.flush()
                self._redisplay()
            else:
                self.out.write(text + "\n")
            self.out.flush()

    def _accepted(self) -> bool:
        return self._rl is not None and self._rl[1].value != 0

    def _redisplay(self) -> None:
        if self._rl is not None:
            self._rl[0]()
        else:  # no GNU readline to ask: the prompt and the line, cursor at its end
            buffer = readline.get_line_buffer() if readline is not None else ""
            self.out.write(self.prompt + buffer)

    @contextlib.contextmanager
    def reading(self) -> Iterator[None]:
        """Around `input()`: from the moment readline has drawn the prompt until it returns."""
        if readline is not None:
            readline.set_pre_input_hook(self._prompt_shown)
        else:
            self._prompt_shown()
        try:
            yield
        finally:
            with self._lock:
                self._prompting = False

    def _prompt_shown(self) -> None:
        with self._lock:
            self._prompting = True

    # ------------------------------------------------------------------ watch's block

    def show_block(self, lines: list[str]) -> None:
        """Draw (or redraw in place) the block `watch` keeps under the messages."""
        width = shutil.get_terminal_size((100, 24)).columns - 1
        with self._lock:
            self._erase_block()
            self._block = [ln[:width] for ln in lines]  # a wrapped line would break the count
            self._draw_block()
            self.out.flush()

    def end_block(self) -> None:
        """Leave the last block on the screen as it is, and lines go below it again."""
        with self._lock:
            self._block, self._drawn = None, 0

    def _erase_block(self) -> None:
        if self._drawn:
            self.out.write(f"\r\x1b[{self._drawn}A\x1b[J")
            self._drawn = 0

    def _draw_block(self) -> None:
        if self._block:
            self.out.write("".join(ln + "\x1b[K\n" for ln in self._block))
            self._drawn = len(self._block)


class Printer:
    """A thread of its own that puts notes, log records and progress on the screen."""

    def __init__(self, screen: Screen) -> None:
        self.screen = screen
        self.session: Session | None = None
        self._items: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="dwd-console", daemon=True)
        self._overruns = 0

    def __call__(self, note: Note) -> None:
        """The session's note sink: what the operator did not type goes to the screen."""
        if for_the_screen(note):
            self._items.put(note)

    def drain(self, timeout_s: float = 0.5) -> None:
        """Wait until what is queued now is on the screen (so a reply comes after the notes
        its command made)."""
        done = threading.Event()
        self._items.put(done)
        done.wait(timeout_s)

    @contextlib.contextmanager
    def running(self, session: Session) -> Iterator[None]:
        """Print for `session`; the process's warnings (logging) come here too meanwhile."""
        self.session = session
        handler = _ToPrinter(self._items.put)
        root = logging.getLogger()
        root.addHandler(handler)
        self._thread.start()
        try:
            yield
        finally:
            root.removeHandler(handler)
            self._items.put(None)
            self._thread.join(timeout=1.0)

    def _run(self) -> None:
        next_progress = time.monotonic() + PROGRESS_S
        while True:
            try:
                item = self._items.get(timeout=max(0.05, next_progress - time.monotonic()))
            except queue.Empty:
                item = _NOTHING  # nothing came: time for progress
            if item is None:
                return
            if item is not _NOTHING:
                self._show(item)
            if time.monotonic() >= next_progress:
                next_progress = time.monotonic() + PROGRESS_S
                self._progress()

    def _show(self, item: Note | logging.LogRecord) -> None:
        assert self.session is not None
        if isinstance(item, threading.Event):
            item.set()
            return
        if isinstance(item, logging.LogRecord):
            key, text = f"log {item.name} {item.msg}", item.getMessage()
            level = Level.ERROR if item.levelno >= logging.ERROR else Level.WARN
            s = self.session  # every one in the text log, with the notes
            s.soon(lambda: s.say(item.name, "log", text, level))
        elif item.level is Level.WARN:
            key, text = f"{item.module} {item.kind}", item.text
        else:
            self.screen.line(item.line())
            return
        self._warn(self.session.repeats.seen(key, text))

    def _warn(self, shown: str | None) -> None:
        """A warning (or its summary) with the loop's time now, as notes show theirs."""
        if shown is not None and self.session is not None:
            self.screen.line(f"[{self.session.loop.t_s:8.3f} s] {shown}")

    def _progress(self) -> None:
        s = self.session
        if s is None:
            return
        for text in s.repeats.due():
            self._warn(text)
        overruns = s.loop.overruns  # an int the loop thread counts: read as it is
        if s.loop.realtime and overruns > self._overruns:
            self._warn(s.repeats.seen("loop overruns", "loop: a tick started late (an "
                                      "overrun: the machine is busy)", overruns - self._overruns))
        self._overruns = overruns
        try:
            lines = s.at_boundary(lambda: [m.status() for m in s.robot.modules if busy(m)], 1.0)
        except Exception:  # the loop stopped: nothing to report
            return
        for line in lines:
            self.screen.line("  … " + line)


def busy(m) -> bool:
    return (m.state is State.ATTACH and not m.engaged) or (
        m.state is State.CALIBRATE and not m.calibrated) or m.move is not None


class _ToPrinter(logging.Handler):
    def __init__(self, put: Callable[[logging.LogRecord], None]) -> None:
        super().__init__(logging.WARNING)
        self._put = put

    def emit(self, record: logging.LogRecord) -> None:
        self._put(record)
