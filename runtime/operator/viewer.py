"""`dwd view FILE.rrd [--web]`: open a recording in the rerun viewer, with its blueprint.

The recorder sends the default blueprint into every `.rrd`, so the viewer
opens on it. Native: the rerun viewer window (needs a display). `--web`:
rerun serves the recording and its web viewer on 127.0.0.1 only (never
another interface: the recording is the lab's); the URL to open is printed,
and the servers run until Ctrl-C.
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

PROG = "dwd view"
HOST = "127.0.0.1"
#: what every .rrd starts with (the stream header's magic, any version)
RRD_MAGIC = b"RRF"


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("file", type=Path, help="a recording (.rrd), e.g. from logs/")
    ap.add_argument("--web", action="store_true",
                    help="serve the web viewer on 127.0.0.1 and print its URL")
    ap.add_argument("--web-port", type=int, default=9090,
                    help="web viewer HTTP port (default 9090; 0: any free port)")
    ap.add_argument("--grpc-port", type=int, default=9876,
                    help="port the recording is served on (default 9876; 0: any free port)")


def web_url(web_port: int, grpc_port: int) -> str:
    return f"http://{HOST}:{web_port}/?url=" + quote(f"rerun+http://{HOST}:{grpc_port}/proxy",
                                                     safe="")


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


def _exit_on_sigterm(signum: int, frame: object) -> None:
    raise SystemExit(0)


def serve_web(path: Path, web_port: int, grpc_port: int, out: TextIO | None = None) -> int:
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
    proc = subprocess.Popen(
        [*_rerun(), str(path), "--serve-web", "--bind", HOST, "--port", str(grpc_port),
         "--web-viewer-port", str(web_port)], env=env, stdin=subprocess.DEVNULL)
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


def view_native(path: Path) -> int:
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print(f"{PROG}: no display here (DISPLAY and WAYLAND_DISPLAY are unset); use "
              f"`dwd view {path} --web` and open the URL it prints", file=sys.stderr)
        return 2
    try:
        return subprocess.call([*_rerun(), str(path)])
    except KeyboardInterrupt:
        return 0


def run(args: argparse.Namespace) -> int:
    problem = check_recording(args.file)
    if problem is None and not all(0 <= p < 65536 for p in (args.web_port, args.grpc_port)):
        problem = "--web-port and --grpc-port must be 0..65535"
    if problem:
        print(f"{PROG}: {problem}", file=sys.stderr)
        return 2
    try:
        if args.web:
            return serve_web(args.file, args.web_port, args.grpc_port)
        return view_native(args.file)
    except ConfigError as e:
        print(f"{PROG}: {e}", file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    add_arguments(ap)
    return run(ap.parse_args(argv))
