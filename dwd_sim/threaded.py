"""The simulated motor-unit answering on python-can's `virtual` bus from its own thread.

`dwd-sim` answers inside the caller's `send`; this puts the same `SimUnit` on
the far end of a `virtual` channel, served by another thread, so the driver is
also exercised against a peer that answers concurrently and on its own
schedule, as a real motor does:

    with ThreadedFirmware("bench") as fw, can.Bus(interface="virtual", channel="bench") as bus:
        ...  # fw.unit.motors[1].faults.stop_replying = True, etc.

Replies leave after their delay in wall-clock time. The plant advances in
lock-step with the commands (clock="lockstep", the default: deterministic
physics whatever the thread timing) or every `tick_s` of wall-clock time
(clock="realtime").
"""

from __future__ import annotations

import heapq
import itertools
import logging
import threading
import time
from collections.abc import Iterable

import can

from dwd_sim.plant import PlantFactory
from dwd_sim.sim_unit import CLOCKS, SimUnit
from runtime.motors import protocol as p

log = logging.getLogger(__name__)

_IDLE_POLL_S = 0.01


class ThreadedFirmware:
    """A context manager: `start()` opens the virtual channel and the thread, `stop()` ends both."""

    def __init__(
        self,
        channel: str,
        *,
        clock: str = "lockstep",
        seed: int = 0,
        tick_s: float = 0.002,
        motor_ids: Iterable[int] = (1, 2, 3, 4),
        host_id: int = 0xFD,
        model: str = "RS00",
        plant_factory: PlantFactory | None = None,
        velocity_noise_rad_s: float = 0.002,
    ) -> None:
        if clock not in CLOCKS:
            raise ValueError(f"clock must be one of {CLOCKS}, got {clock!r}")
        self.channel = channel
        self.clock = clock
        self._lock = threading.Lock()
        self._queue: list[tuple[float, int, p.Frame]] = []
        self._seq = itertools.count()
        self.unit = SimUnit(
            motor_ids,
            host_id=host_id,
            model=model,
            seed=seed,
            tick_s=tick_s,
            plant_factory=plant_factory,
            lockstep=clock == "lockstep",
            velocity_noise_rad_s=velocity_noise_rad_s,
            emit=self._schedule,
        )
        self._stop = threading.Event()
        self._bus: can.BusABC | None = None
        self._thread: threading.Thread | None = None

    def __enter__(self) -> ThreadedFirmware:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    def start(self) -> ThreadedFirmware:
        """Join the channel now (so nothing the host sends from here on is lost), then serve."""
        if self._thread is not None:
            return self
        self._bus = can.Bus(interface="virtual", channel=self.channel, ignore_config=True)
        self._thread = threading.Thread(
            target=self._run, name=f"dwd-sim-{self.channel}", daemon=True
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        """End the thread and leave the channel; safe to call twice."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    def _schedule(self, delay_s: float, frame: p.Frame) -> None:
        with self._lock:
            heapq.heappush(self._queue, (time.monotonic() + delay_s, next(self._seq), frame))

    def _run(self) -> None:
        bus = self._bus
        assert bus is not None
        tick_s = self.unit.tick_s
        next_tick_s = time.monotonic() + tick_s
        while not self._stop.is_set():
            try:
                self._send_due(bus)
                now = time.monotonic()
                wait = _IDLE_POLL_S
                with self._lock:
                    if self._queue:
                        wait = min(wait, self._queue[0][0] - now)
                if self.clock == "realtime":
                    wait = min(wait, next_tick_s - now)
                msg = bus.recv(max(wait, 0.0))
                if msg is not None and msg.is_extended_id and not msg.is_remote_frame:
                    self.unit.receive(p.Frame(msg.arbitration_id, bytes(msg.data)))
                    self._send_due(bus)
                if self.clock == "realtime" and time.monotonic() >= next_tick_s:
                    self.unit.advance(tick_s)
                    next_tick_s += tick_s
            except Exception:
                log.exception("simulated firmware on %r failed to serve a frame", self.channel)

    def _send_due(self, bus: can.BusABC) -> None:
        now = time.monotonic()
        while True:
            with self._lock:
                if not self._queue or self._queue[0][0] > now:
                    return
                frame = heapq.heappop(self._queue)[2]
            bus.send(
                can.Message(
                    arbitration_id=frame.arbitration_id,
                    data=frame.data,
                    is_extended_id=True,
                    check=False,
                )
            )
