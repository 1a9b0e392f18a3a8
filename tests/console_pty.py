"""`dwd run` on a pseudo-terminal, as an operator's terminal runs it, its screen emulated by pyte.

The console is a child process on the slave side of a pty (so readline, the
prompt's redisplay and `watch`'s cbreak mode all run for real); the test
writes keys to the master side and reads what a terminal would show: the raw
bytes (`text`, to count messages) and the screen they draw (`lines`, `cursor`).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import pty
import re
import select
import signal
import struct
import sys
import termios
import time
from pathlib import Path

import pyte

ROOT = Path(__file__).resolve().parent.parent
COLS, ROWS = 160, 300  # tall: nothing the test looks for scrolls off


class Console:
    def __init__(self, args: list[str], home: Path) -> None:
        env = {**os.environ, "TERM": "xterm", "HOME": str(home), "COLUMNS": str(COLS),
               "LINES": str(ROWS), "PYTHONUNBUFFERED": "1"}
        env.pop("DWD_HISTORY", None)
        pid, fd = pty.fork()
        if pid == 0:  # the child: the console, on the pty's slave side
            os.chdir(ROOT)
            os.execve(sys.executable, [sys.executable, "-m", "runtime", "run", *args], env)
        self.pid, self.fd = pid, fd
        fcntl.ioctl(fd, termios.TIOCSWINSZ, struct.pack("HHHH", ROWS, COLS, 0, 0))
        self.screen = pyte.Screen(COLS, ROWS)
        self.stream = pyte.ByteStream(self.screen)
        self.raw = bytearray()
        self.code: int | None = None

    # ------------------------------------------------------------------ reading

    def pump(self, seconds: float = 0.05) -> None:
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            ready, _, _ = select.select([self.fd], [], [], max(left, 0.0))
            if not ready:
                if left <= 0:
                    return
                continue
            try:
                data = os.read(self.fd, 65536)
            except OSError:  # the child has gone: its side of the pty is closed
                return
            if not data:
                return
            self.raw += data
            self.stream.feed(data)

    @property
    def text(self) -> str:
        """Everything written so far, escape sequences removed (for counting messages)."""
        return re.sub(r"\x1b\[[0-9;?]*[A-Za-z]|\r", "", self.raw.decode(errors="replace"))

    def expect(self, pattern: str, timeout_s: float = 60.0, after: int = 0) -> re.Match:
        """Wait until `pattern` (a regex) is in the text from character `after` on."""
        end = time.monotonic() + timeout_s
        while True:
            found = re.compile(pattern).search(self.text, after)
            if found:
                return found
            if time.monotonic() > end:
                raise AssertionError(f"{pattern!r} not shown within {timeout_s:g} s; the "
                                     f"screen:\n" + "\n".join(self.lines()[-40:]))
            self.pump(0.1)

    def lines(self) -> list[str]:
        """The screen's lines as drawn, trailing blanks dropped."""
        out = [ln.rstrip() for ln in self.screen.display]
        while out and not out[-1]:
            out.pop()
        return out

    @property
    def cursor(self) -> tuple[int, int]:
        return self.screen.cursor.y, self.screen.cursor.x

    def prompt(self, timeout_s: float = 30.0) -> None:
        """Wait for a fresh prompt at the bottom of the screen."""
        end = time.monotonic() + timeout_s
        while not (self.lines() and self.lines()[-1] == "dwd>"):
            if time.monotonic() > end:
                raise AssertionError("no prompt; the screen:\n" + "\n".join(self.lines()[-30:]))
            self.pump(0.1)

    # ------------------------------------------------------------------ writing

    def send(self, keys: str) -> None:
        os.write(self.fd, keys.encode())
        self.pump(0.1)

    def line(self, text: str) -> int:
        """Type a line and Enter; returns where its output starts in `text`."""
        mark = len(self.text)
        self.send(text + "\r")
        return mark

    def close(self, timeout_s: float = 30.0) -> int:
        """quit (if still running) and the exit code."""
        if self.code is None:
            with contextlib.suppress(OSError):  # it may be on its way out already
                self.send("quit\r")
            end = time.monotonic() + timeout_s
            while True:
                self.pump(0.1)
                pid, status = os.waitpid(self.pid, os.WNOHANG)
                if pid:
                    break
                if time.monotonic() > end:
                    os.kill(self.pid, signal.SIGKILL)
                    _, status = os.waitpid(self.pid, 0)
                    break
            self.code = os.waitstatus_to_exitcode(status)
            os.close(self.fd)
        return self.code
