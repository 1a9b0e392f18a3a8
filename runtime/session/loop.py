"""The fixed-rate control loop: read every motor, run each module's step, send every command.

The tick's compute time is the loop thread's own CPU time (`time.thread_time`):
the host's side of a tick — driver, steps, bookkeeping — without the time it
waits for replies or for the GIL, and without the simulated motors' own work
when a simulator answers inside `send` on this thread (it reports that time).

One loop, two clocks. Lock-step: the simulated robot advances by one period
per exchange, so the loop never sleeps and loop time is `ticks × period`.
Real time: the loop sleeps until the next period on the monotonic clock;
a tick that starts late counts as an overrun and the schedule restarts from
now (never a burst of catch-up ticks). The loop measures itself: achieved
rate, period jitter, tick compute time (median, p99, max) and overruns.

The driver's tick sends the commands computed from the previous feedback and
collects this tick's replies (one tick of delay, as on hardware); the robot
then computes the next commands. Observers (recorder, safety) see each tick
after it; one-shot `after_tick` callbacks run once the next tick has been
sent (a detach unloads its library only after zero torque went out).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from runtime.core.errors import BusFault, ConfigError
from runtime.core.notes import NoteSink
from runtime.motors.driver import MotorUnitDriver
from runtime.motors.events import TickResult
from runtime.robot.robot import Robot
from runtime.robot.safety import SafetyMonitor

STATS_WINDOW = 4096  # ticks kept for the timing figures (8 s at 500 Hz)

TickObserver = Callable[[float, TickResult], None]


@dataclass(frozen=True, slots=True)
class LoopFigures:
    """What `status` and `dwd bench loop` report."""

    rate_hz: float
    achieved_hz: float
    ticks: int
    overruns: int
    tick_us_median: float
    tick_us_p99: float
    tick_us_max: float
    period_jitter_us: float  # standard deviation of the tick-to-tick period
    wall_us_median: float = 0.0  # the tick's wall time: compute plus waiting for replies


class ControlLoop:
    """Runs ticks; the caller decides when (a thread in real time, a script in lock-step)."""

    def __init__(self, driver: MotorUnitDriver, robot: Robot, rate_hz: float, *,
                 realtime: bool, notes: NoteSink, safety: SafetyMonitor) -> None:
        if not 1.0 <= rate_hz <= 2000.0:
            raise ConfigError(f"control rate {rate_hz:g} Hz: use 1..2000 Hz (500 is the default)")
        self.driver, self.robot, self.notes, self.safety = driver, robot, notes, safety
        self.rate_hz = float(rate_hz)
        self.period_s = 1.0 / self.rate_hz
        self.realtime = realtime
        self.ticks = 0
        self.t_s = 0.0
        self.overruns = 0
        self.last: TickResult | None = None
        self.observers: list[TickObserver] = []
        self._after: list[Callable[[], None]] = []
        self._compute_us = np.zeros(STATS_WINDOW)  # this thread's CPU time per tick
        self._wall_us = np.zeros(STATS_WINDOW)  # wall time per tick (waits on the bus too)
        self._start_s = np.zeros(STATS_WINDOW)
        self._t0: float | None = None
        self._window0 = 0
        self.last_tick_us = 0.0  # CPU time of the latest tick before its observers ran
        self.last_period_us = 0.0
        self._next_s = 0.0

    def after_tick(self, fn: Callable[[], None]) -> None:
        """Run `fn` once, right after the next tick has been sent."""
        self._after.append(fn)

    def tick(self) -> TickResult:
        """One exchange with the motors and one step of every module."""
        clock = time.perf_counter
        started = clock()
        cpu0 = time.thread_time()
        bus = self.driver.bus
        sim0 = getattr(bus, "sim_cpu_s", None)
        if self._t0 is None:
            self._t0 = started
        result = self.driver.tick(self.robot.commands)
        if result.events and getattr(bus, "gone", None):  # a simulated robot that died
            raise BusFault(bus.gone)
        self.t_s = t_s = (started - self._t0) if self.realtime else self.ticks * self.period_s
        self.safety.check_feedback(t_s, result)
        self.robot.tick(t_s, self.period_s, result.feedback, self.notes)
        self.safety.check_modules(t_s, result)
        self.last = result
        prev = self._start_s[(self.ticks - 1) % STATS_WINDOW] if self.ticks else started
        self.last_period_us = (started - prev) * 1e6
        for observe in self.observers:  # the recorder sees the previous tick's CPU time
            observe(self.t_s, result)
        cpu = time.thread_time() - cpu0  # observers included: recording is the host's work
        if sim0 is not None:  # a simulated robot answered on this thread: its work, not ours
            cpu -= bus.sim_cpu_s - sim0
        self.last_tick_us = cpu * 1e6
        k = self.ticks % STATS_WINDOW
        self._compute_us[k] = self.last_tick_us
        self._wall_us[k] = (clock() - started) * 1e6
        self._start_s[k] = started
        self.ticks += 1
        if self._after:
            pending, self._after = self._after, []
            for fn in pending:
                fn()
        return result

    def pace(self) -> None:
        """Real time: sleep until the next period; a late tick is an overrun, not a burst."""
        if not self.realtime:
            return
        now = time.perf_counter()
        if self._next_s == 0.0:
            self._next_s = now + self.period_s
            return
        wait = self._next_s - now
        if wait > 0.0:
            time.sleep(wait)
            self._next_s += self.period_s
        else:
            self.overruns += 1
            self._next_s = now + self.period_s

    def reset_figures(self) -> None:
        """Start the timing figures afresh (e.g. after set-up, before a measured window)."""
        self._window0 = self.ticks
        self.overruns = 0

    def figures(self) -> LoopFigures:
        counted = self.ticks - self._window0
        n = min(counted, STATS_WINDOW)
        if n < 2:
            return LoopFigures(self.rate_hz, 0.0, counted, self.overruns, 0.0, 0.0, 0.0, 0.0)
        last = (self.ticks - 1 - np.arange(n)[::-1]) % STATS_WINDOW  # the n latest, in order
        starts = self._start_s[last]
        periods = np.diff(starts)
        compute = self._compute_us[last]
        achieved = (n - 1) / (starts[-1] - starts[0]) if starts[-1] > starts[0] else 0.0
        return LoopFigures(
            self.rate_hz, float(achieved), counted, self.overruns,
            float(np.median(compute)), float(np.percentile(compute, 99)), float(compute.max()),
            float(np.std(periods) * 1e6), float(np.median(self._wall_us[last])))
