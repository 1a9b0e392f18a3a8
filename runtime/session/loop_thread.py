"""The real-time loop's hold on the interpreter: the loop thread first among its own threads.

The loop thread takes the interpreter from the session's other threads (recorder
glue, truth reader, console) within `GIL_SWITCH_S` instead of Python's 5 ms, more
than two periods at 500 Hz, and the heap made at start-up is frozen so the
collector does not walk the loaded modules mid-tick. The processor itself is the
operator's to give: on the robot, `chrt` and CPU isolation (docs/robot.md). The
loop does not claim SCHED_FIFO by itself: a real-time thread that overruns never
sleeps, and on a shared machine the kernel's real-time throttling then freezes
every real-time task for tens of milliseconds (measured: 50-100 ms stalls at 800 Hz
on the 2-core development machine under load). Lock-step never sleeps, so it never
asks.
"""

from __future__ import annotations

import gc
import sys

GIL_SWITCH_S = 2e-4


def ready_loop_thread() -> None:
    """Ready the calling (loop) thread for real time (call it from that thread)."""
    sys.setswitchinterval(GIL_SWITCH_S)
    # no gc.collect() first: the motors are armed (their canTimeout runs) by now, and in a
    # large process (a test run) a full collection took long enough for it to fire
    gc.freeze()  # the loaded modules and the session are never walked by the collector again
