"""`dwd run`: open a session and run the operator's console or a script on it.

Everything that holds a resource is closed in reverse order whatever happens
(`runtime.session.opening`): on `quit`, Ctrl-C, SIGTERM, a refused script line
or an exception in the loop, every module goes FREE, every motor gets zero
torque and then stop, and the CAN log is closed whole. Exit codes: 0 quit or a
finished script, 2 a refused or malformed script line (or bad arguments), 130
Ctrl-C, 143 SIGTERM, 1 the control loop failed.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
from collections.abc import Iterator
from pathlib import Path

from runtime.core.errors import ConfigError, DwdError
from runtime.operator.console import run_console
from runtime.operator.script import run_script
from runtime.session.opening import add_run_arguments, options_from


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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="dwd run",
        description="The operator's program: attach modules, calibrate, control, detach. "
                    "Without --script, an interactive console (type help).",
        epilog="example: dwd run --bus sim-realtime, then: attach rigid_arm; wait engaged "
               "rigid_arm; calibrate rigid_arm; wait settled rigid_arm; control rigid_arm; "
               "target 0.3 0.2")
    add_run_arguments(ap)
    ap.add_argument("--script", type=Path, metavar="FILE",
                    help="run these commands (one a line, # comments) instead of the console")
    args = ap.parse_args(argv)
    try:
        opts = options_from(args)
        if args.script is not None and not args.script.is_file():
            raise ConfigError(f"--script {args.script}: no such file")
        with terminate_on_sigterm():
            if args.script is not None:
                return run_script(opts, args.script)
            return run_console(opts)
    except Terminated:
        print("dwd run: terminated; every module FREE, motors stopped", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("dwd run: interrupted; every module FREE, motors stopped", file=sys.stderr)
        return 130
    except DwdError as exc:
        print(f"dwd run: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # the loop raised: the session has freed and stopped everything
        print(f"dwd run: the control loop failed: {exc!r}; every module FREE, motors stopped",
              file=sys.stderr)
        return 1
