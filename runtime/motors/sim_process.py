"""The simulated robot as a child process: `dwd sim serve`, started and ended with the bus.

`open_bus("sim")` starts `python -m dwd_sim serve` (the runtime never imports
the simulator: it runs it, and then reaches it as the `dwd-sim` CAN interface
over a socket in a fresh private folder). The child runs in its own session,
so the operator's Ctrl-C reaches only the host, which then stops the motors
over the bus as it would on the robot; the child ends when the bus closes.
What the child prints on stderr is the operator's too (one line each, already
prefixed `dwd sim serve:`); a child that fails to start is one error line here.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import IO, Any

from runtime.core.errors import BusFault, ConfigError

READY_TIMEOUT_S = 120.0  # building the MuJoCo plant on a loaded machine
END_TIMEOUT_S = 3.0
#: options of the simulated robot, as `dwd sim serve` flags
FLAGS = {"clock": "--clock", "tick_s": "--tick-s", "seed": "--seed", "motor_ids": "--motor-ids",
         "host_id": "--host-id", "plant": "--plant", "generated": "--generated",
         "sim_config": "--sim-config", "bitrate": "--bitrate"}


class SimProcess:
    """A running `dwd sim serve`; `socket` is where its `dwd-sim` interface connects."""

    def __init__(self, proc: subprocess.Popen, folder: Path, info: dict[str, Any],
                 errors: list[str], forwarder: threading.Thread) -> None:
        self.proc, self.folder, self._errors, self._forwarder = proc, folder, errors, forwarder
        self.socket = str(info["ready"])
        self.clock = str(info["clock"])
        self.world = bool(info["world"])

    @classmethod
    def start(cls, **options: Any) -> SimProcess:
        unknown = sorted(set(options) - set(FLAGS))
        if unknown:
            raise ConfigError(f"simulator options {unknown} are not options of dwd sim serve "
                              f"({', '.join(sorted(FLAGS))})")
        folder = Path(tempfile.mkdtemp(prefix="dwd-sim-"))
        argv = [sys.executable, "-m", "dwd_sim", "serve", "--socket", str(folder / "bus")]
        for key, value in options.items():
            if value is None:
                continue
            if key == "motor_ids":
                value = ",".join(str(int(i)) for i in value)
            argv += [FLAGS[key], str(value)]
        proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
        errors: list[str] = []
        live = threading.Event()  # its lines reach the operator once it runs; before, an
        assert proc.stderr is not None and proc.stdout is not None  # error is our one line
        forwarder = threading.Thread(target=_forward, args=(proc.stderr, errors, live),
                                     daemon=True, name="dwd-sim-stderr")
        forwarder.start()
        try:
            info = _ready(proc, proc.stdout)
        except BaseException:
            _end(proc)
            _close(proc, forwarder)
            shutil.rmtree(folder, ignore_errors=True)
            raise
        if info is None:
            code = _end(proc)
            _close(proc, forwarder)  # the forwarder has read the last lines: the pipe closed
            shutil.rmtree(folder, ignore_errors=True)
            last = next((e for e in reversed(errors) if e.strip()), "")
            why = last.removeprefix("dwd sim serve: ") or f"exit code {code}"
            if code == 2:
                raise ConfigError(f"the simulated robot did not start: {why}")
            raise BusFault(f"the simulated robot (dwd sim serve) did not start: {why}")
        live.set()
        return cls(proc, folder, info, errors, forwarder)

    def describe(self) -> str:
        """Who it is and, once it has ended, how."""
        code = self.proc.poll()
        if code is None:
            try:
                code = self.proc.wait(0.2)
            except subprocess.TimeoutExpired:
                return f"the simulated robot (dwd sim serve, pid {self.proc.pid})"
        how = f"killed by signal {-code}" if code < 0 else f"exit code {code}"
        return f"the simulated robot (dwd sim serve, pid {self.proc.pid}, {how})"

    def end(self) -> int:
        """Wait for the child to finish (it does once the bus said goodbye), else end it."""
        code = _end(self.proc)
        _close(self.proc, self._forwarder)
        shutil.rmtree(self.folder, ignore_errors=True)
        return code


def _ready(proc: subprocess.Popen, stdout: IO[str]) -> dict[str, Any] | None:
    """The child's ready line, or None if it ended first."""
    deadline = time.monotonic() + READY_TIMEOUT_S
    line = ""
    reader = threading.Thread(target=lambda: _read_line(stdout, out), daemon=True)
    out: list[str] = []
    reader.start()
    while time.monotonic() < deadline:
        reader.join(0.05)
        if out:
            line = out[0]
            break
        if proc.poll() is not None and not reader.is_alive():
            return None
    if not line:
        if proc.poll() is not None:
            return None
        raise BusFault(f"the simulated robot did not start within {READY_TIMEOUT_S:g} s")
    try:
        return json.loads(line)
    except json.JSONDecodeError:
        raise BusFault(f"the simulated robot said {line.strip()!r}, not that it is ready") from None


def _read_line(stream: IO[str], out: list[str]) -> None:
    line = stream.readline()
    if line:
        out.append(line)


def _forward(stream: IO[str], seen: list[str], live: threading.Event) -> None:
    shown = 0
    for line in stream:
        seen.append(line.rstrip("\n"))
        if live.is_set():
            for earlier in seen[shown:]:
                print(earlier, file=sys.stderr, flush=True)
            shown = len(seen)


def _close(proc: subprocess.Popen, forwarder: threading.Thread) -> None:
    """The child's pipes, once it has ended and its last lines are through."""
    forwarder.join(1.0)
    if proc.stdout is not None:
        proc.stdout.close()
    if proc.stderr is not None and not forwarder.is_alive():  # else it closes with the thread
        proc.stderr.close()


def _end(proc: subprocess.Popen) -> int:
    try:
        return proc.wait(END_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.terminate()
        try:
            return proc.wait(1.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            return proc.wait()
