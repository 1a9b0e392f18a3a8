"""`python -m dwd_sim bench bus|sim …`: the simulator's own commands.

`dwd bench bus`, `dwd bench sim` (and later `dwd sim …`) run this in a
subprocess, so the robot's runtime never imports the simulator.
"""

from __future__ import annotations

import sys

from runtime.core.exits import run_verb

USAGE = "usage: python -m dwd_sim {bench bus,bench sim,characterise,serve} [options]"


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    verb = args[:2] if args[:1] == ["bench"] else args[:1]
    if verb == ["bench", "bus"]:
        from dwd_sim.bench_bus import main as run
    elif verb == ["bench", "sim"]:
        from dwd_sim.bench_sim import main as run
    elif verb == ["characterise"]:
        from dwd_sim.characterise import main as run
    elif verb == ["serve"]:
        from dwd_sim.server import main as run
    else:
        print(USAGE, file=sys.stderr)
        return 2
    shown = "dwd " + ("sim " if verb in (["characterise"], ["serve"]) else "") + " ".join(verb)
    return run_verb(shown, lambda: run(args[len(verb):]))


if __name__ == "__main__":
    raise SystemExit(main())
