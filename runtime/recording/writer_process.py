"""Starting the recorder's writer process and waiting until it holds the `.rrd`.

`python -m runtime.recording.writer` in a fresh interpreter (so it imports
rerun and nothing the control process happens to have loaded, such as the
simulator), in a session of its own (a Ctrl-C at the terminal reaches the
loop, which then closes the recorder; the writer finishes the file), with
the command pipe's read end, the return pipe's write end and the slot file
passed by descriptor.
"""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import runtime
from runtime.core.errors import ConfigError, DwdError
from runtime.recording import transport as tp


class RecorderError(DwdError):
    """The recorder could not start (its writer process did not come up)."""


@dataclass(frozen=True, slots=True)
class WriterProcess:
    proc: subprocess.Popen
    cmd_fd: int  # write end of the command pipe
    ret_fd: int  # read end of the return pipe (non-blocking)


def start_writer(path: Path, *, application_id: str, recording_name: str, timeline: str,
                 shared: tp.SlotFile | None, start_timeout_s: float,
                 optimize: bool = True) -> WriterProcess:
    """The writer, started and ready (it has opened `path`); RecorderError if it is not."""
    cmd_r, cmd_w = os.pipe()
    ret_r, ret_w = os.pipe()
    fds = [cmd_r, ret_w] + ([shared.fd] if shared else [])
    argv = [sys.executable, "-m", "runtime.recording.writer", "--path", str(path),
            "--cmd-fd", str(cmd_r), "--ret-fd", str(ret_w),
            "--application-id", application_id, "--timeline", timeline,
            "--recording-name", recording_name]
    if not optimize:
        argv.append("--no-optimize")
    if shared:
        argv += ["--shm-fd", str(shared.fd), "--slots", str(shared.slots), "--rows",
                 str(shared.rows), "--columns", str(shared.columns)]
    env = dict(os.environ)
    root = str(Path(runtime.__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    proc = None
    try:
        proc = subprocess.Popen(argv, pass_fds=fds, env=env, start_new_session=True,
                                stdin=subprocess.DEVNULL)
        os.close(cmd_r)
        os.close(ret_w)
        cmd_r = ret_w = -1
        _await_ready(proc, ret_r, path, start_timeout_s)
    except BaseException:
        for fd in (cmd_r, ret_w, cmd_w, ret_r):
            if fd >= 0:
                os.close(fd)
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        raise
    os.set_blocking(ret_r, False)
    return WriterProcess(proc, cmd_w, ret_r)


def timestamped_path(folder: str | Path = "logs", stem: str = "session") -> Path:
    """A new recording's name: `logs/session-20261213-213024.rrd` (`-2`, `-3`… if taken)."""
    folder = Path(folder)
    base = f"{stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    path, n = folder / f"{base}.rrd", 1
    while path.exists():
        n += 1
        path = folder / f"{base}-{n}.rrd"
    return path


def check_new_rrd(path: Path) -> None:
    if path.suffix != ".rrd":
        raise ConfigError(f"recording {path}: the file name must end in .rrd")
    if path.exists():
        raise ConfigError(f"recording {path}: the file exists; choose another name "
                          "(a recording is never overwritten)")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"recording {path}: cannot create its folder: {e.strerror}") from None
    if not os.access(path.parent, os.W_OK):
        raise ConfigError(f"recording {path}: folder {path.parent} is not writable")


def _await_ready(proc: subprocess.Popen, ret_fd: int, path: Path, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            raise RecorderError(f"recording {path}: the writer did not start in {timeout_s:.0f} s")
        ready, _, _ = select.select([ret_fd], [], [], min(left, 0.5))
        if ready:
            got = os.read(ret_fd, 1)
            if got == bytes([tp.READY]):
                return
            code = proc.wait()
            raise RecorderError(f"recording {path}: the writer stopped at start (exit code "
                                f"{code}); its message is above")
        if proc.poll() is not None:
            raise RecorderError(f"recording {path}: the writer stopped at start (exit code "
                                f"{proc.returncode}); its message is above")
