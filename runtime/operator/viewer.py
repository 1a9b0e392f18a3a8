"""`dwd view FILE.rrd [--web]`: open a recording in the rerun viewer, with its blueprint.

The recorder sends the default blueprint into every `.rrd`, so the viewer
opens on it. Native: the rerun viewer window (needs a display). `--web`:
rerun serves the recording and its web viewer on 127.0.0.1 only (never
another interface: the recording is the lab's); the URL to open is printed,
and the servers run until Ctrl-C.

Memory: rerun drops a recording's oldest data when it reaches its memory
limit, silently. So `dwd view` gives the viewer (and, with `--web`, the
server that holds the file for the page) a limit sized for the file,
`--memory-limit` (default: room for the file, at least 2 GiB, at most 75 % of
this machine's memory), and says so, before it starts, when the file needs
more than that.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import TextIO
from urllib.parse import quote

from runtime.core.errors import ConfigError
from runtime.recording.paths import first_blueprint_file

PROG = "dwd view"
HOST = "127.0.0.1"
#: what every .rrd starts with (the stream header's magic, any version)
RRD_MAGIC = b"RRF"
#: the viewer's memory per byte of file, as assumed: the chunks decompressed plus the
#: indexes and caches the viewer builds over them
MEMORY_PER_FILE_BYTE = 3
MIN_LIMIT_BYTES = 2 << 30
MAX_SHARE = 0.75  # of this machine's memory
_UNITS = {"b": 1, "kb": 10**3, "mb": 10**6, "gb": 10**9, "kib": 1 << 10, "mib": 1 << 20,
          "gib": 1 << 30}


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("file", type=Path, help="a recording (.rrd), e.g. from logs/")
    ap.add_argument("--memory-limit", metavar="SIZE",
                    help="the viewer's (and --web's server's) memory limit, e.g. 8GiB or 50%% "
                         "(default: room for the file, at least 2 GiB, at most 75%% of memory)")
    ap.add_argument("--web", action="store_true",
                    help="serve the web viewer on 127.0.0.1 and print its URL")
    ap.add_argument("--web-port", type=int, default=9090,
                    help="web viewer HTTP port (default 9090; 0: any free port)")
    ap.add_argument("--grpc-port", type=int, default=9876,
                    help="port the recording is served on (default 9876; 0: any free port)")


#: where `rerun --serve-web` serves the recording to the page (rerun 0.47 calls it `relay`;
#: earlier releases `proxy`, which it no longer answers: the page then shows its welcome
#: screen). tests/test_viewer.py compares it with the URL rerun itself prints.
RELAY_PATH = "relay"


def web_url(web_port: int, grpc_port: int) -> str:
    relay = f"rerun+http://{HOST}:{grpc_port}/{RELAY_PATH}"
    return f"http://{HOST}:{web_port}/?url=" + quote(relay, safe="")


def _rerun() -> list[str]:
    """The rerun binary of the installed rerun-sdk (the version that wrote the file).

    Run directly, not through `python -m rerun_cli`: that wrapper would leave
    the binary running when it is stopped.
    """
    spec = importlib.util.find_spec("rerun_cli")
    exe = Path(spec.origin).parent / "rerun" if spec and spec.origin else None
    if exe is None or not exe.is_file():
        raise ConfigError("the rerun viewer is not installed; `pip install rerun-sdk`")
    return [str(exe)]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return s.getsockname()[1]


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex((HOST, port)) == 0


def check_recording(path: Path) -> str | None:
    """Why `path` cannot be viewed, or None."""
    if not path.is_file():
        return f"{path}: no such file"
    try:
        with path.open("rb") as f:
            head = f.read(4)
    except OSError as e:
        return f"{path}: cannot read it ({e.strerror})"
    if not head.startswith(RRD_MAGIC):
        return f"{path}: not a rerun recording (.rrd); record one with `dwd run`"
    return None


def cut_short_blueprint(path: Path) -> tuple[Path, ...]:
    """The first blueprint beside a recording whose writer did not finish it (a finished
    file holds its own and the spare is gone), said so; () otherwise."""
    spare = first_blueprint_file(path)
    if not spare.is_file():
        return ()
    print(f"{PROG}: {path} was not finished by its writer (no blueprint of its own): "
          f"opening it with its first layout, {spare}", file=sys.stderr)
    return (spare,)


def total_memory_bytes() -> int:
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def parse_size(text: str, total_bytes: int) -> int:
    """Bytes of `8GiB`, `512MB`, `50%` (of `total_bytes`); ValueError naming what is wrong."""
    t = text.strip().lower()
    try:
        if t.endswith("%"):
            share = float(t[:-1])
            if not 0 < share <= 100:
                raise ValueError
            return int(total_bytes * share / 100)
        unit = next(u for u in sorted(_UNITS, key=len, reverse=True) if t.endswith(u))
        value = float(t[: -len(unit)])
    except (ValueError, StopIteration):
        raise ValueError(f"--memory-limit {text!r}: give a size such as 8GiB, 512MB or "
                         "50%") from None
    if value <= 0:
        raise ValueError(f"--memory-limit {text!r}: must be more than 0")
    return int(value * _UNITS[unit])


def memory_limit(file_bytes: int, asked: str | None, total_bytes: int) -> tuple[int, str | None]:
    """The limit to give rerun, and what to tell the user when the file needs more."""
    need = MEMORY_PER_FILE_BYTE * file_bytes
    if asked is not None:
        limit = parse_size(asked, total_bytes)
    else:
        limit = int(min(max(MIN_LIMIT_BYTES, need), MAX_SHARE * total_bytes))
    if need <= limit:
        return limit, None
    return limit, (f"the file is {file_bytes / 1e6:.0f} MB; the viewer needs about "
                   f"{need / 1e9:.1f} GB for it, more than its memory limit of "
                   f"{limit / 1e9:.1f} GB: it will drop the oldest data. Pass a larger "
                   "--memory-limit, or record at a lower --record-hz")


def _mib(n: int) -> str:
    return f"{max(1, n >> 20)}MiB"


def _exit_on_sigterm(signum: int, frame: object) -> None:
    raise SystemExit(0)


def serve_web(path: Path, web_port: int, grpc_port: int, out: TextIO | None = None,
              limit_bytes: int | None = None, extra: tuple[Path, ...] = ()) -> int:
    out = out or sys.stdout
    web_port = web_port or _free_port()
    grpc_port = grpc_port or _free_port()
    for port in (web_port, grpc_port):
        if _listening(port):
            print(f"{PROG}: port {port} on {HOST} is in use; pass --web-port/--grpc-port "
                  "(0: any free port)", file=sys.stderr)
            return 2
    signal.signal(signal.SIGTERM, _exit_on_sigterm)  # so the finally below stops rerun too
    env = {**os.environ, "RUST_LOG": os.environ.get("RUST_LOG", "warn")}
    limit = [] if limit_bytes is None else ["--server-memory-limit", _mib(limit_bytes)]
    proc = subprocess.Popen(
        [*_rerun(), str(path), *map(str, extra), "--serve-web", "--bind", HOST, "--port",
         str(grpc_port), "--web-viewer-port", str(web_port), *limit], env=env,
        stdin=subprocess.DEVNULL)
    try:
        while not (_listening(web_port) and _listening(grpc_port)):
            if proc.poll() is not None:
                print(f"{PROG}: the rerun server stopped (exit code {proc.returncode}); its "
                      "message is above", file=sys.stderr)
                return 2
            time.sleep(0.1)
        print(f"{PROG}: serving {path} at {web_url(web_port, grpc_port)} (Ctrl-C to stop)",
              file=out, flush=True)
        return 0 if proc.wait() == 0 else 1
    except KeyboardInterrupt:
        return 0
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def view_native(path: Path, limit_bytes: int | None = None, extra: tuple[Path, ...] = ()
                ) -> int:
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print(f"{PROG}: no display here (DISPLAY and WAYLAND_DISPLAY are unset); use "
              f"`dwd view {path} --web` and open the URL it prints", file=sys.stderr)
        return 2
    try:
        limit = [] if limit_bytes is None else ["--memory-limit", _mib(limit_bytes)]
        return subprocess.call([*_rerun(), str(path), *map(str, extra), *limit])
    except KeyboardInterrupt:
        return 0


def run(args: argparse.Namespace) -> int:
    problem = check_recording(args.file)
    if problem is None and not all(0 <= p < 65536 for p in (args.web_port, args.grpc_port)):
        problem = "--web-port and --grpc-port must be 0..65535"
    limit = None
    if problem is None:
        try:
            limit, warning = memory_limit(args.file.stat().st_size, args.memory_limit,
                                          total_memory_bytes())
        except ValueError as e:
            problem = str(e)
        else:
            print(f"{PROG}: {args.file}: {args.file.stat().st_size / 1e6:.1f} MB, memory "
                  f"limit {limit / 1e9:.1f} GB", file=sys.stderr)
            if warning:
                print(f"{PROG}: {warning}", file=sys.stderr)
    if problem:
        print(f"{PROG}: {problem}", file=sys.stderr)
        return 2
    extra = cut_short_blueprint(args.file)
    try:
        if args.web:
            return serve_web(args.file, args.web_port, args.grpc_port, limit_bytes=limit,
                             extra=extra)
        return view_native(args.file, limit, extra)
    except ConfigError as e:
        print(f"{PROG}: {e}", file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    add_arguments(ap)
    return run(ap.parse_args(argv))
