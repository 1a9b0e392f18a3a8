"""The real-time loop's claim on the processor: ahead of ordinary work when it may be.

On the robot the loop thread is a real-time task (docs/robot.md: `chrt`, CPU
isolation). Where the process has the right (root or CAP_SYS_NICE) the loop asks
for SCHED_FIFO itself, below the simulated motors' own priority (`dwd_sim.server`),
so that a busy machine delays ordinary jobs rather than a tick; a process started
under `chrt` keeps the policy it was given. The loop thread also takes the
interpreter from the session's other threads (recorder glue, truth reader,
console) within `GIL_SWITCH_S` instead of Python's 5 ms, more than two periods at
500 Hz. Lock-step never sleeps, so it never asks: a FIFO thread that never sleeps
would hold a core.
"""

from __future__ import annotations

import gc
import os
import sys

LOOP_FIFO_PRIORITY = 5  # under the simulated motor-unit's 10: the motors answer first
GIL_SWITCH_S = 2e-4


def claim_realtime() -> str | None:
    """Make the calling thread a real-time one; None, or why it stays ordinary."""
    sys.setswitchinterval(GIL_SWITCH_S)
    gc.collect()
    gc.freeze()  # the loaded modules and the session are never walked by the collector again
    try:
        if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
            return None  # started under `chrt` (the robot's way): keep what was given
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(LOOP_FIFO_PRIORITY))
    except (OSError, AttributeError) as e:
        return (f"the control loop runs at ordinary priority ({e}); on a busy machine ticks "
                "may run late (give the process CAP_SYS_NICE, or run it under chrt)")
    return None
