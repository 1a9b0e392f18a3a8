"""`dwd sim serve`: the simulated robot (firmware, MuJoCo plant, the bus) in its own process.

The host reaches it as the `dwd-sim` python-can interface (`dwd_sim.client`)
over one AF_UNIX socket (`dwd_sim.sim_wire`), so the operator's process holds
only what the robot computer runs, and neither side's work or GIL stalls the
other's. `--bus sim` and `sim-realtime` start it as a child process.

Clocks, as the in-process `dwd-sim-inproc` bus (`dwd_sim.can_interface`):
lock-step answers each host message at once with every frame then due and
advances the plant one tick once every motor has been commanded; real time
advances the plant every `tick_s` of wall-clock time on a clock thread.

The bus takes its time (real time): each frame holds the simulated bus for its
bits with stuffing at `--bitrate` (`runtime.motors.bus_time`), one frame after
another from when the host sent it; a tick's commands go first (type 1
outranks type 2 in arbitration), so the replies follow them. A frame already
on the bus is never pre-empted. Each reply goes to the host stamped with when
its last bit is through, and the host's end hands it out then. In lock-step,
simulated time moves with the ticks only: `--rate` is checked against the
bus's capacity before a session starts instead.

The host dying (its connection closing without a goodbye) is what the robot
sees when the host computer crashes: no more commands. The motors' canTimeout
then drops them to reset mode by themselves; the server reports when, and exits.
"""

from __future__ import annotations

import contextlib
import heapq
import itertools
import json
import math
import os
import socket
import sys
import threading
import time
from collections import deque
from typing import Any

from dwd_sim import sim_wire as w
from dwd_sim.sim_unit import CLOCKS, SimUnit, plant_factory_named
from dwd_sim.world import SimWorld
from runtime.core.interpreter import ready_for_real_time
from runtime.motors import protocol as p
from runtime.motors.bus_time import BITRATE, frame_bits

ACCEPT_TIMEOUT_S = 60.0
HOST_GONE_WAIT_S = 3.0  # how long the motors get to time out alone after the host died
WARN_EVERY_S = 10.0  # the plant's lag behind the wall clock: said at most this often
STALL_TICKS = 2  # the clock held up longer than this: the host will miss replies
PRIORITY_FIFO = 10  # real time: SCHED_FIFO, above every ordinary process (root or CAP_SYS_NICE)
PRIORITY_NICE = -10  # else: ahead of ordinary processes by niceness


def _answer_first() -> None:
    """Real time: the motors answer within microseconds on the robot, whatever else the
    computer does. Ask the scheduler to run this process before ordinary ones (SCHED_FIFO,
    inherited by the threads started after it; the host's loop too is a real-time task on
    the robot: docs/robot.md), let the bus thread take the interpreter from the clock thread
    within 0.2 ms (`runtime.core.interpreter`; Python's default is 5 ms, more than two
    periods), and keep the collector from walking the plant's objects mid-tick. Without
    the right to a real-time class, a negative niceness; without either, ordinary priority,
    said once."""
    ready_for_real_time(collect_first=True)  # the plant and the firmware: never scanned again
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(PRIORITY_FIFO))
        return
    except (OSError, AttributeError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, PRIORITY_NICE)
    except OSError as e:
        say(f"runs at ordinary priority ({e}); replies may come late on a busy machine")


def say(line: str) -> None:
    """One line for the operator (the host forwards it); nobody to tell once the host died."""
    with contextlib.suppress(OSError):
        print(f"dwd sim serve: {line}", file=sys.stderr, flush=True)


class SimServer:
    """One simulated motor-unit served on one socket, to one host."""

    def __init__(self, path: str, *, clock: str = "lockstep", bitrate: int = BITRATE,
                 plant: str | None = "mujoco", generated: str = "generated",
                 sim_config: str | None = None, as_built: int | str | None = None,
                 **unit: Any) -> None:
        if clock not in CLOCKS:
            raise ValueError(f"clock must be one of {CLOCKS}, got {clock!r}")
        self.path, self.clock, self.bitrate = path, clock, int(bitrate)
        self.lockstep = clock == "lockstep"
        self._cond = threading.Condition()
        self._ready: deque[p.Frame] = deque()
        self._queue: list[tuple[float, int, p.Frame]] = []
        self._seq = itertools.count()
        self._base_s: float | None = None  # real time: when the command being handled arrived
        self._bus_free_s = 0.0
        self._outbox: list[tuple[float, int, bytes]] = []  # real time: made, not yet sent
        self._bus_sock: socket.socket | None = None
        self.bus_busy_s = 0.0  # simulated bus time carried so far
        self._stop = threading.Event()
        self._quit = False
        factory = plant_factory_named(plant, sim_config, generated, as_built=as_built,
                                      seed=unit.get("seed"))
        self.unit = SimUnit(plant_factory=factory, lockstep=self.lockstep, emit=self._emit,
                            **unit)
        self.world = SimWorld(self.unit) if hasattr(self.unit.plant, "attach") else None
        self._last_frame_s = time.monotonic()
        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self._listener.bind(path)
        self._listener.listen(2)

    # ------------------------------------------------------------------ the bus's timing

    def _slot(self, ready_s: float, arb: int, data: bytes) -> float:
        """Put a frame on the bus no earlier than `ready_s`; when its last bit is through."""
        bus_s = frame_bits(arb, data) / self.bitrate
        self.bus_busy_s += bus_s
        end = max(ready_s, self._bus_free_s) + bus_s
        self._bus_free_s = end
        return end

    def _emit(self, delay_s: float, frame: p.Frame) -> None:
        """The motors send a frame (called under the unit's lock)."""
        with self._cond:
            if self.lockstep:
                if delay_s == 0.0 and not self._queue:
                    self._ready.append(frame)
                else:
                    heapq.heappush(self._queue, (self.unit.time_s + delay_s, next(self._seq),
                                                 frame))
                return
            base = time.monotonic() if self._base_s is None else self._base_s
            due = self._slot(base + delay_s, frame.arbitration_id, frame.data)
            self._outbox.append((due, frame.arbitration_id, frame.data))

    def _send_outbox(self) -> None:
        """Real time: what the motors just sent, each frame stamped with when it is through."""
        with self._cond:
            out, self._outbox = self._outbox, []
        if out and self._bus_sock is not None:
            with contextlib.suppress(OSError):  # the host has gone: the bus loop sees it
                self._bus_sock.send(w.pack_frames(out))

    def _due_lockstep(self) -> list[tuple[float, int, bytes]]:
        out = [(0.0, f.arbitration_id, f.data) for f in self._ready]
        self._ready.clear()
        q, now = self._queue, self.unit.time_s
        while q and q[0][0] <= now:
            f = heapq.heappop(q)[2]
            out.append((0.0, f.arbitration_id, f.data))
        return out

    # ------------------------------------------------------------------ serving

    def serve(self) -> int:
        """Accept the host's two connections, serve until it says goodbye or goes away."""
        if not self.lockstep:
            _answer_first()
        print(json.dumps({"ready": self.path, "pid": os.getpid(), "clock": self.clock,
                          "world": self.world is not None, "tick_s": self.unit.tick_s,
                          "bitrate": self.bitrate}), flush=True)
        conns = self._accept()
        if conns is None:
            return 1
        bus, hands = conns
        self._bus_sock = bus
        threading.Thread(target=self._serve_hands, args=(hands,), name="hands",
                         daemon=True).start()
        if not self.lockstep:
            threading.Thread(target=self._pace, name="clock", daemon=True).start()
        try:
            self._serve_bus(bus)
        finally:
            self._stop.set()
            with self._cond:
                self._cond.notify_all()
        if self._quit:
            return 0
        return self._host_gone()

    def _accept(self) -> tuple[socket.socket, socket.socket] | None:
        self._listener.settimeout(ACCEPT_TIMEOUT_S)
        roles: dict[bytes, socket.socket] = {}
        try:
            while len(roles) < 2:
                conn, _ = self._listener.accept()
                conn.settimeout(None)
                roles[conn.recv(1)] = conn
        except TimeoutError:
            say(f"no host connected within {ACCEPT_TIMEOUT_S:g} s; exiting")
            return None
        finally:
            self._listener.close()
            os.unlink(self.path)
        if set(roles) != {w.ROLE_BUS, w.ROLE_HANDS}:
            say(f"a host connected with roles {sorted(roles)}; exiting")
            return None
        return roles[w.ROLE_BUS], roles[w.ROLE_HANDS]

    def _serve_bus(self, sock: socket.socket) -> None:
        buf = bytearray(w.MAX_MESSAGE)
        unit = self.unit
        while True:
            try:
                n = sock.recv_into(buf)
            except OSError:
                n = 0
            if n == 0:
                return
            self._last_frame_s = time.monotonic()
            frames = w.unpack_frames(buf, n)
            if self.lockstep:
                with unit.lock:
                    for _, arb, data in frames:
                        unit.receive(p.Frame(arb, data))
                    with self._cond:
                        out = self._due_lockstep()
                try:
                    sock.send(w.pack_frames(out))
                except OSError:
                    return
                continue
            with unit.lock:  # real time: every command after the one before it on the bus
                with self._cond:
                    # a frame is on the bus from when the host sent it, however late this
                    # process got to it (the same monotonic clock: one machine)
                    ends = [self._slot(sent or self._last_frame_s, arb, data)
                            for sent, arb, data in frames]
                for (_, arb, data), end in zip(frames, ends, strict=True):
                    self._base_s = end
                    unit.receive(p.Frame(arb, data))
                self._base_s = None
            self._send_outbox()

    def _pace(self) -> None:
        """The real-time clock: one `tick_s` advance per `tick_s` of wall-clock time.

        A clock held up by this machine for more than `STALL_TICKS` ticks (another process,
        the hypervisor) is a stall the robot's motors never have: replies then miss the
        host's deadline. Said at most every `WARN_EVERY_S`, so that a missing-reply FREE on a
        busy machine is read as the machine's, not the robot's."""
        tick_s = self.unit.tick_s
        next_s = time.monotonic() + tick_s
        dropped_s, said_s = 0.0, -math.inf
        stalls, worst_s = 0, 0.0
        while not self._stop.is_set():
            delay = next_s - time.monotonic()
            if delay > 0.0 and self._stop.wait(delay):
                break
            late_s = time.monotonic() - next_s
            if late_s > STALL_TICKS * tick_s:
                stalls, worst_s = stalls + 1, max(worst_s, late_s)
            self.unit.advance(tick_s)
            self._send_outbox()
            next_s += tick_s
            now = time.monotonic()
            behind = now - next_s
            if behind > 0.1:
                dropped_s += behind
                next_s = now + tick_s
            if (stalls or dropped_s) and now - said_s > WARN_EVERY_S:
                said_s = now
                say(f"this machine held the simulated motor-unit up {stalls} times for more "
                    f"than {STALL_TICKS} ticks (worst {worst_s * 1e3:.1f} ms; {dropped_s:.1f} s "
                    "of simulated time dropped so far): replies then come late, so a missing-reply "
                    "FREE now is the machine's, not the robot's (a loaded machine? --bus sim "
                    "runs lock-step)")
                stalls, worst_s = 0, 0.0

    def _serve_hands(self, sock: socket.socket) -> None:
        while True:
            try:
                data = sock.recv(w.MAX_CALL)
            except OSError:
                return
            if not data:
                return
            target, name, args = w.pickle.loads(data)
            try:
                value = self._call(target, name, args)
            except Exception as exc:
                w.answer(sock, False, exc)
            else:
                w.answer(sock, True, value)
            if not self.lockstep:
                self._send_outbox()  # a hand may have made a motor send (a power cycle)

    def _call(self, target: str, name: str, args: tuple) -> Any:
        if target == "world" and self.world is not None and not name.startswith("_"):
            return getattr(self.world, name)(*args)
        unit = self.unit
        if target == "server":
            if name == "quit":
                self._quit = True
                return None
            if name == "info":
                return {"tick_s": unit.tick_s, "time_s": unit.time_s, "ticks": unit.ticks,
                        "bus_busy_s": self.bus_busy_s, "motor_ids": unit.motor_ids}
        if target == "unit" and name in ("power_cycle", "advance", "run_for"):
            return getattr(unit, name)(*args)
        if target == "motor":
            cid, *rest = args
            with unit.lock:
                m = unit.motors[cid]
                if name == "law_terms":
                    return m.law_terms()
                if name == "mode":
                    return m.mode
                if name == "set_fault":
                    setattr(m.faults, rest[0], rest[1])
                    return None
                if name == "fault_call" and not rest[0].startswith("_"):
                    return getattr(m.faults, rest[0])(*rest[1:])
        raise ValueError(f"dwd sim serve: no such call {target}.{name}")

    def _host_gone(self) -> int:
        """The host went away without a goodbye: the motors are left to their canTimeout."""
        unit = self.unit
        say("the host's connection closed without a goodbye (it died?): no more commands; "
            "the motors are left to their canTimeout")
        # the clock thread has stopped: time passes here, in the unit's ticks (real time: at
        # the wall clock's pace), from the host's last frame on
        waited = time.monotonic() - self._last_frame_s if not self.lockstep else 0.0
        while True:
            with unit.lock:
                reset = all(m.mode is p.MotorMode.RESET and not any(m.law_terms()[:3])
                            for m in unit.motors.values())
            if reset:
                say(f"every motor in reset mode {waited:.3f} s after the host's last frame")
                return 0
            if waited > HOST_GONE_WAIT_S:
                say(f"motors still enabled {waited:.1f} s after the host's last frame "
                    "(canTimeout not set?)")
                return 1
            if not self.lockstep:
                time.sleep(unit.tick_s)
            unit.advance(unit.tick_s)
            self._outbox.clear()  # nobody listens any more
            waited += unit.tick_s


def main(argv: list[str] | None = None) -> int:
    import argparse

    from runtime.core.errors import ConfigError

    ap = argparse.ArgumentParser(prog="dwd sim serve", description=__doc__.split("\n\n")[0])
    ap.add_argument("--socket", required=True, help="the AF_UNIX socket path to listen on")
    ap.add_argument("--clock", choices=CLOCKS, default="lockstep")
    ap.add_argument("--tick-s", type=float, default=0.002, help="the plant's tick (s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--motor-ids", default="1,2,3,4", help="comma-separated CAN ids")
    ap.add_argument("--host-id", type=int, default=0xFD)
    ap.add_argument("--plant", choices=("mujoco", "simple"), default="mujoco")
    ap.add_argument("--generated", default="generated")
    ap.add_argument("--sim-config", default=None)
    ap.add_argument("--as-built", default=None, metavar="SEED|none",
                    help="the simulated robot as built: a robot seed, or none (the exact model); "
                         "default: the sim config's choice, else the --seed's robot")
    ap.add_argument("--bitrate", type=int, default=BITRATE, help="the simulated bus (bit/s)")
    args = ap.parse_args(argv)
    try:
        ids = tuple(int(i) for i in args.motor_ids.split(","))
    except ValueError:
        raise ConfigError(f"--motor-ids {args.motor_ids!r}: give CAN ids like 1,2,3,4") from None
    if args.bitrate <= 0:
        raise ConfigError(f"--bitrate {args.bitrate}: must be positive")
    as_built = args.as_built
    if as_built is not None and as_built != "none":
        try:
            as_built = int(as_built)
        except ValueError:
            raise ConfigError(f"--as-built {as_built!r}: give a robot seed or none") from None
    server = SimServer(args.socket, clock=args.clock, bitrate=args.bitrate, plant=args.plant,
                       generated=args.generated, sim_config=args.sim_config, as_built=as_built,
                       tick_s=args.tick_s, seed=args.seed, motor_ids=ids, host_id=args.host_id)
    return server.serve()
