"""How a `dwd` verb ends: the one place where what stopped it becomes its exit code.

An operator's error (`DwdError`: a bad file, flag or value, a refused request) is
one line on stderr that names the verb, exit code 2. Ctrl-C exits 130 and SIGTERM
143, after the verb's own `with` blocks have made the robot safe on the way out.
Anything else (a `MisuseError`, any other bug) is not caught here: it keeps its
traceback, because it is the program's fault and its reader is a developer.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from collections.abc import Callable, Iterator

from runtime.core.errors import DwdError


class Terminated(Exception):
    """The process was asked to stop (SIGTERM)."""


@contextlib.contextmanager
def terminate_on_sigterm() -> Iterator[None]:
    """SIGTERM raises `Terminated` in the main thread, so the same clean-up as Ctrl-C runs."""
    def handler(signum: int, frame: object) -> None:
        raise Terminated

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_verb(prog: str, body: Callable[[], int], *, robot: bool = False) -> int:
    """`body()`'s exit code, or the one what it raised maps to (see above).

    `robot`: the verb drives the robot (`dwd run`, `dwd demo`): SIGTERM cleans up as
    Ctrl-C does, and both say that every module is FREE and the motors stopped.
    """
    tail = "; every module FREE, motors stopped" if robot else ""
    try:
        with terminate_on_sigterm() if robot else contextlib.nullcontext():
            return body()
    except Terminated:
        print(f"{prog}: terminated{tail}", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print(f"{prog}: interrupted{tail}", file=sys.stderr)
        return 130
    except DwdError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
