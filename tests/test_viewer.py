"""`dwd view`: refuses what it cannot show; `--web` serves on 127.0.0.1 only and stops on Ctrl-C.

The page itself is checked in a real browser by tests/test_viewer_browser.py (`make
test-browser`).
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
from pathlib import Path

from runtime.cli import main
from runtime.recording import Recorder
from tests.test_viewer_browser import listening_addresses


def test_dwd_view_refuses_what_it_cannot_show(tmp_path, capsys):
    assert main(["view", str(tmp_path / "none.rrd")]) == 2
    (tmp_path / "x.rrd").write_text("not a recording")
    assert main(["view", str(tmp_path / "x.rrd"), "--web"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"dwd view: {tmp_path / 'none.rrd'}: no such file",
                   f"dwd view: {tmp_path / 'x.rrd'}: not a rerun recording (.rrd); record one "
                   "with `dwd run`"]


def test_dwd_view_web_serves_on_the_loopback_only_until_ctrl_c(tmp_path):
    path = tmp_path / "small.rrd"
    with Recorder.open(path) as rec:
        b = rec.scalars("x", ["v"])
        for k in range(10):
            b.row[0] = k
            rec.end_tick(k * 1e-3)
    dwd = Path(sys.executable).parent / "dwd"
    server = subprocess.Popen([str(dwd), "view", str(path), "--web", "--web-port", "0",
                               "--grpc-port", "0"], stdout=subprocess.PIPE, text=True)
    try:
        line = server.stdout.readline()
        found = re.search(r"http://127\.0\.0\.1:(\d+)/\?url=rerun%2Bhttp%3A%2F%2F127\.0\.0\.1"
                          r"%3A(\d+)%2Frelay", line)
        assert found, line
        ports = int(found.group(1)), int(found.group(2))
        assert [listening_addresses(p) for p in ports] == [{"0100007F"}] * 2
    finally:
        server.send_signal(signal.SIGINT)
        assert server.wait(30) == 0
    assert all(not listening_addresses(p) for p in ports)


def test_dwd_view_sizes_the_viewers_memory_for_the_file_and_says_when_it_is_too_small(
        tmp_path, capsys, monkeypatch):
    from runtime.operator.viewer import MEMORY_PER_FILE_BYTE, memory_limit, parse_size

    total = 24 << 30
    assert parse_size("8GiB", total) == 8 << 30 and parse_size("50%", total) == 12 << 30
    assert parse_size("512MB", total) == 512 * 10**6
    small, warning = memory_limit(10**6, None, total)
    assert small == 2 << 30 and warning is None  # at least 2 GiB
    big, warning = memory_limit(4 * 10**9, None, total)
    assert big == MEMORY_PER_FILE_BYTE * 4 * 10**9 and warning is None  # room for the file
    capped, warning = memory_limit(10 * 10**9, None, total)
    assert capped == int(0.75 * total) and "drop the oldest data" in warning
    path = tmp_path / "small.rrd"
    with Recorder.open(path) as rec:
        b = rec.scalars("x", ["v"])
        for k in range(10):
            b.row[0] = k
            rec.end_tick(k * 1e-3)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["view", str(path), "--memory-limit", "1kB"]) == 2  # no display here
    err = capsys.readouterr().err
    assert "memory limit 0.0 GB" in err and "it will drop the oldest data" in err
    assert main(["view", str(path), "--memory-limit", "lots"]) == 2
    assert "--memory-limit 'lots': give a size such as 8GiB" in capsys.readouterr().err


def test_the_pages_url_names_the_endpoint_rerun_itself_advertises(tmp_path):
    """rerun renamed the endpoint the page reads the recording from once (`proxy` →
    `relay`); a page pointed at the old one shows its welcome screen and no error. So the
    URL `dwd view --web` prints is compared with the one rerun's own server logs."""
    from urllib.parse import parse_qs, unquote, urlparse

    from runtime.operator.viewer import RELAY_PATH, _free_port, _rerun

    path = tmp_path / "small.rrd"
    with Recorder.open(path) as rec:
        rec.end_tick(0.0)
    ports = [str(_free_port()), str(_free_port())]
    server = subprocess.Popen([*_rerun(), str(path), "--serve-web", "--bind", "127.0.0.1",
                               "--port", ports[0], "--web-viewer-port", ports[1]],
                              stderr=subprocess.PIPE, text=True, env={"RUST_LOG": "info"})
    try:
        advertised = None
        for line in server.stderr:
            found = re.search(r"connect at (http://\S+)", line)
            if found:
                advertised = found.group(1)
                break
    finally:
        server.terminate()
        server.wait(30)
    assert advertised, "rerun --serve-web printed no URL to connect at"
    inner = urlparse(unquote(parse_qs(urlparse(advertised).query)["url"][0]))
    assert inner.scheme == "rerun+http" and inner.path == f"/{RELAY_PATH}", advertised


def test_a_recording_cut_short_opens_with_its_first_blueprint(tmp_path, capsys):
    from runtime.operator.viewer import cut_short_blueprint
    from runtime.recording.paths import first_blueprint_file

    path = tmp_path / "cut.rrd"
    assert cut_short_blueprint(path) == ()
    first_blueprint_file(path).write_bytes(b"")
    assert cut_short_blueprint(path) == (tmp_path / "cut.rbl",)
    assert "was not finished by its writer" in capsys.readouterr().err
