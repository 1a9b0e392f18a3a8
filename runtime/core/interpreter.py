"""A real-time thread's hold on the interpreter: first among its process's own threads.

The thread that must answer in time (`dwd run`'s loop, `dwd sim serve`'s bus) takes the
interpreter from the process's other threads (recorder glue, truth reader, console; the
simulator's clock) within `GIL_SWITCH_S` instead of Python's 5 ms, more than two periods
at 500 Hz, and the heap made at start-up is frozen so the collector does not walk the
loaded modules (or the plant) mid-tick. The processor itself is the operator's to give:
on the robot, `chrt` and CPU isolation (docs/robot.md). The loop does not claim
SCHED_FIFO by itself (the simulator's server does, where it may): a real-time thread
that overruns never sleeps, and on a shared machine the kernel's real-time throttling
then freezes every real-time task for tens of milliseconds (measured: 50-100 ms stalls
at 800 Hz on the 2-core development machine under load). Lock-step never sleeps, so it
never asks.
"""

from __future__ import annotations

import gc
import sys

GIL_SWITCH_S = 2e-4


def ready_for_real_time(collect_first: bool = False) -> None:
    """Ready this process's interpreter for its real-time thread. `collect_first`: a full
    collection before the freeze, for a process with nothing armed yet (the loop's motors
    are armed by the time it runs, and in a large process, a test run, a full collection
    took long enough for their canTimeout to fire)."""
    sys.setswitchinterval(GIL_SWITCH_S)
    if collect_first:
        gc.collect()
    gc.freeze()  # the loaded modules and the session are never walked by the collector again
