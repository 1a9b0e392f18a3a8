"""A running robot: bus, driver, robot, loop, and the queue that feeds operator requests in.

The tick owns the buffers: the console and scripts never touch a module
directly; they hand a function to `at_boundary`, which the loop runs between
two ticks (real time: on the loop thread; lock-step script: right here, since
no tick is running). Reading (`status`, `wait` conditions) also happens at a
boundary, so nothing reads half a tick.

Two ways to drive the loop: `start_thread()` (real time, or a free-running
lock-step console) or synchronously from a script in lock-step (`advance`,
`wait_until` run the ticks themselves: deterministic for a seed).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from runtime.core.errors import DwdError
from runtime.core.interpreter import ready_for_real_time
from runtime.core.notes import Level, Note, NoteSink, Repeats
from runtime.model.catalog import Catalog
from runtime.model.module import CompiledModule
from runtime.motors.driver import MotorUnitDriver
from runtime.robot import identification
from runtime.robot.identification import Identification
from runtime.robot.robot import Robot
from runtime.robot.safety import SafetyMonitor
from runtime.robot.states import Request, State
from runtime.session.loop import ControlLoop

log = logging.getLogger(__name__)
T = TypeVar("T")


class Session:
    """Everything `dwd run` runs, with one safe way in (`at_boundary`) and one way out (`close`)."""

    def __init__(self, bus: Any, driver: MotorUnitDriver, robot: Robot, catalog: Catalog,
                 sinks: list[NoteSink], *, rate_hz: float, realtime: bool, seed: int = 0,
                 identified: Path = Path("identified")) -> None:
        self.bus, self.driver, self.robot, self.catalog = bus, driver, robot, catalog
        self.identified = identified  # the folder of identified module instances
        self.world = getattr(bus, "world", None)  # the simulated world's hands, if simulated
        self.sinks = sinks
        self.loop = ControlLoop(driver, robot, rate_hz, realtime=realtime, notes=self.note,
                                safety=SafetyMonitor(robot, self.note))
        self.rng = np.random.default_rng(seed)  # `target random`: deterministic for a seed
        self._queue: queue.SimpleQueue[tuple[Callable[[], Any], Future]] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.failure: BaseException | None = None
        self.recording: Any = None  # the SessionRecorder, when the session is recorded
        #: warnings that repeat, counted for `status` (the console shows each one now and then)
        self.repeats = Repeats()
        self._closed = False

    # ------------------------------------------------------------------ notes

    def note(self, n: Note) -> None:
        for sink in self.sinks:
            try:
                sink(n)
            except Exception:  # a broken sink must not stop the loop
                log.exception("note sink failed")

    def say(self, module: str, kind: str, text: str, level: Level = Level.INFO) -> None:
        self.note(Note(self.loop.t_s, module, kind, text, level))

    def record_properties(self, name: str, values: dict[str, Any]) -> None:
        """A property of the session's recording (when it is recorded), e.g. an identification."""
        if self.recording is not None:
            self.recording.rec.properties(name, values)

    # ------------------------------------------------------------------ running the loop

    @property
    def threaded(self) -> bool:
        return self._thread is not None

    def start_thread(self) -> None:
        """Run the loop on its own thread (real time paces it; lock-step runs free)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="dwd-loop", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        if self.loop.realtime:
            ready_for_real_time()
        try:
            while not self._stop.is_set():
                self._drain()
                self.loop.tick()
                self.loop.pace()
        except BaseException as exc:
            self._died(exc)
        finally:
            self._drain(cancel=True)

    def _drain(self, cancel: bool = False) -> None:
        while True:
            try:
                fn, fut = self._queue.get_nowait()
            except queue.Empty:
                return
            if cancel:
                fut.set_exception(DwdError("the control loop has stopped"))
                continue
            try:
                fut.set_result(fn())
            except BaseException as exc:
                fut.set_exception(exc)

    def at_boundary(self, fn: Callable[[], T], timeout_s: float = 5.0) -> T:
        """Run `fn` between two ticks and return its result (its exception is raised here)."""
        if self._thread is None:
            return fn()
        if self.failure is not None or not self._thread.is_alive():
            raise DwdError(f"the control loop has stopped ({self.failure})")
        fut: Future = Future()
        self._queue.put((fn, fut))
        return fut.result(timeout=timeout_s)

    def soon(self, fn: Callable[[], Any]) -> None:
        """Run `fn` at the next tick boundary without waiting for it (from any thread)."""
        if self._thread is None:
            fn()
        else:
            self._queue.put((fn, Future()))

    def advance(self, seconds: float) -> None:
        """Let `seconds` of loop time pass (ticks here in lock-step, sleeps when threaded)."""
        self.wait_until(lambda: False, seconds, "")

    def wait_until(self, condition: Callable[[], bool], timeout_s: float, what: str) -> bool:
        """Run (or wait for) ticks until `condition()` holds at a boundary; False on timeout."""
        end = self.loop.t_s + timeout_s
        if self._thread is None:
            while True:
                if condition():
                    return True
                if self.loop.t_s >= end - 1e-9:
                    return False
                self._tick_here()
        start = time.monotonic()
        while True:
            if self.at_boundary(condition):
                return True
            if self.at_boundary(lambda: self.loop.t_s) >= end or (
                    time.monotonic() - start > 3 * timeout_s + 5.0):
                return False
            time.sleep(min(0.01, max(timeout_s / 100, 0.001)))

    def _tick_here(self) -> None:
        """One tick on the caller's thread (lock-step). A tick that raises leaves the robot
        safe, as on the loop thread: every module FREE, `failure` set, and no further tick
        (close sends zero torque and stop through the driver)."""
        try:
            self.loop.tick()
        except Exception as exc:
            self._died(exc)
            raise

    def _died(self, exc: BaseException) -> None:
        """The loop raised (on its thread or here): log it once — with its traceback unless it
        is an operator's error (a `DwdError`: one line) — and make the robot safe (every
        module FREE); `failure` keeps it for the operator's one line. It is set last: a
        thread waiting on it (the script, the console) then closes the session only after the
        FREE notes went to every sink (the recording's text log among them)."""
        said = f"control loop stopped: {exc}" if isinstance(exc, DwdError) else (
            f"control loop stopped: {exc!r}")
        if isinstance(exc, DwdError):  # the operator's: the FREE notes and the CLI say it
            log.info("%s", said)
        else:
            log.error("%s", said, exc_info=exc)
        self._emergency(said)
        # the loop's own line too: modules already FREE (or none attached) get no FREE note,
        # and the recording must still say why the loop ended
        self.say("loop", "loop_stopped", said, Level.ERROR)
        self.failure = exc

    def wait_ticks(self, n: int = 1) -> None:
        """Let `n` whole ticks go out (e.g. so zero torque has been sent)."""
        target = self.at_boundary(lambda: self.loop.ticks) + n
        if self._thread is None:
            for _ in range(n):
                self._tick_here()
            return
        while self.at_boundary(lambda: self.loop.ticks) < target:
            time.sleep(self.loop.period_s)

    # ------------------------------------------------------------------ attach and detach

    def attach(self, name: str, instance: str | None = None) -> str:
        """Load `name` now, put it on the robot (and in the simulated world) and start ATTACH.

        `instance`: the physical module's id; its identification (`identify`), when stored,
        goes into the estimator before it calibrates."""
        attached = self.at_boundary(lambda: next(
            (m for m in self.robot.modules if m.name == name), None))
        if attached is not None:  # on already: a new ATTACH from FREE (e.g. after a timeout)
            self.at_boundary(lambda: attached.request(Request.ATTACH, self.loop.t_s, self.note))
            return f"{name}: ATTACH again"
        module = self.catalog.load(name)  # file I/O and dlopen: not at a tick boundary
        try:
            ident = None if instance is None else self._identification(module, instance)
            self.at_boundary(lambda: self.robot.check_attach(module))
            if self.world is not None:
                self.world.attach(name)  # the operator's hands push it on
            try:
                self.at_boundary(lambda: self._insert(module, ident))
            except BaseException:
                if self.world is not None:
                    self.world.detach(name)
                raise
        except BaseException:
            module.close()
            raise
        said = "" if instance is None else (
            f"; identification {instance} used" if ident is not None else
            f"; no identification of {instance} yet (the description's values)")
        return f"{name}: attached ({module.kind}){said}; ATTACH: turning its motors to engage"

    def _identification(self, module: CompiledModule, instance: str) -> Identification | None:
        path = identification.stored_path(self.identified, module.name, instance)
        if not path.is_file():
            return None
        return Identification.load(path, module.body, module.name)

    def _insert(self, module: CompiledModule, ident: Identification | None = None) -> None:
        m = self.robot.attach(module)
        self.say(m.name, "attached", f"{m.name}: loaded {module.manifest['library']} "
                 f"(motors {', '.join(m.motor_names)})")
        if ident is not None:
            identification.apply(m.control, ident)
            self.say(m.name, "identified", f"{m.name}: using identification {ident.instance} "
                     f"(EA {', '.join(f'{w.name} {w.ea_n:.0f} N' for w in ident.wires)})")
            self.record_properties(f"identification_{m.name}", ident.properties())
        m.request(Request.ATTACH, self.loop.t_s, self.note)

    def detach(self, name: str) -> str:
        """FREE (zero tension), then off the robot, then unload once zeros have gone out."""
        def take_off():
            m = self.robot.check_detach(name)
            if m.state is not State.FREE:
                m.request(Request.FREE, self.loop.t_s, self.note, reason="detach")
            return self.robot.remove(name)

        m = self.at_boundary(take_off)
        self.wait_ticks(2)
        if self.world is not None:
            self.world.detach(name)
        m.module.close()
        self.say(name, "detached", f"{name}: detached and unloaded")
        return f"{name}: detached"

    # ------------------------------------------------------------------ shut-down

    def _emergency(self, reason: str) -> None:
        try:
            self.robot.free_all(self.loop.t_s, self.note, reason)
        except Exception:
            log.exception("freeing the modules failed")

    def stop_thread(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)

    def close(self, reason: str = "shut-down") -> None:
        """Every module FREE, zero torque then stop to every motor, libraries unloaded."""
        if self._closed:
            return
        self._closed = True
        self.stop_thread()
        self._thread = None
        self._emergency(reason)
        try:
            if self.failure is None:
                self.loop.tick()  # one tick of zero torque through the normal path
        except Exception:
            log.exception("final zero-torque tick failed")
        finally:
            self.driver.close()  # zero torque, then stop, to every motor
            for m in self.robot.modules:
                m.module.close()
