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
from pathlib import Path

from runtime.core.errors import ConfigError
from runtime.core.exits import run_verb
from runtime.operator.console import run_console
from runtime.operator.script import run_script
from runtime.session.opening import add_run_arguments, options_from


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

    def body() -> int:
        opts = options_from(args)
        if args.script is not None and not args.script.is_file():
            raise ConfigError(f"--script {args.script}: no such file")
        if args.script is not None:
            return run_script(opts, args.script)
        return run_console(opts)

    return run_verb("dwd run", body, robot=True)
