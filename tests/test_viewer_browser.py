"""`dwd view --web` in a real browser: headless Chromium loads the recording and its blueprint.

Run by `make test-browser` (it installs Debian's chromium when missing), not
by `make test`. The demo's own recording (`dwd demo --record`: the paper's
whole scenario, four modules, 500 Hz, as a lab gets it) is recorded into
logs/, served with `dwd view --web`, and opened in Chromium over the DevTools
protocol; the test waits until the viewer holds every row of every entity of
the file, prints how long that took (a figure, not a pass mark: timings on
a shared machine are noisy), reads the blueprint the viewer is showing
(`save_blueprint()` of the page's viewer handle), saves a screenshot to
logs/, and fails if the recording or any of the blueprint's views is
missing, or the page is blank.
"""

from __future__ import annotations

import base64
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from PIL import Image

from tests.chromium import Chromium
from tests.conftest import ROOT
from tests.rrd_read import EXPECTED_VIEWS, blueprint_views, read_rows

pytestmark = [pytest.mark.browser, pytest.mark.filterwarnings("ignore:RRD file has no footer")]

LOAD_TIMEOUT_S = 600  # the software rasteriser on a shared 2-core machine is slow
SAVE = """(() => {{
  let b;
  try {{ b = window._handle.{0}(); }} catch (e) {{ return null; }}
  let s = '';
  for (let i = 0; i < b.length; i += 32768)
    s += String.fromCharCode.apply(null, b.subarray(i, i + 32768));
  return btoa(s);
}})()"""


def listening_addresses(port: int) -> set[str]:
    """Local addresses (hex, as in /proc/net/tcp*) of sockets listening on `port`."""
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, hex_port = local.split(":")
            if state == "0A" and int(hex_port, 16) == port:
                out.add(addr)
    return out


def saved(page: Chromium, what: str, path: Path) -> Path | None:
    data = page.evaluate(SAVE.format(what))
    if data is None:
        return None
    path.write_bytes(base64.b64decode(data))
    return path


def test_the_web_viewer_shows_the_recording_and_its_blueprint(generated, tmp_path):
    logs = ROOT / "logs"
    logs.mkdir(exist_ok=True)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    rrd = logs / f"demo-{stamp}.rrd"
    dwd = Path(sys.executable).parent / "dwd"
    ran = subprocess.run([str(dwd), "demo", "--record", str(rrd), "--generated",
                          str(generated)], cwd=ROOT, capture_output=True, text=True,
                         timeout=1800)
    assert ran.returncode == 0, ran.stdout[-2000:] + ran.stderr
    in_file = read_rows(rrd)
    entities = [p for p in in_file if not p.startswith("/__")]
    print(f"{rrd.name}: {rrd.stat().st_size / 1e6:.1f} MB, {len(entities)} entities")
    server = subprocess.Popen([str(dwd), "view", str(rrd), "--web", "--web-port", "0",
                               "--grpc-port", "0"], stdout=subprocess.PIPE, text=True)
    try:
        line = server.stdout.readline()
        found = re.search(r"http://127\.0\.0\.1:(\d+)/\?url=\S+%3A(\d+)%2Fproxy", line)
        assert found, line
        url, ports = found.group(0), (int(found.group(1)), int(found.group(2)))
        for port in ports:  # both servers on the loopback interface only
            assert listening_addresses(port) == {"0100007F"}, port
        with Chromium() as page:
            started = time.monotonic()
            page.navigate(url)
            deadline = started + LOAD_TIMEOUT_S
            rows: dict[str, int] = {}
            while time.monotonic() < deadline:
                got = saved(page, "save_recording", tmp_path / "in_viewer.rrd")
                try:
                    rows = read_rows(got) if got else {}
                except ValueError:  # no recording store in it yet
                    rows = {}
                if all(rows.get(p) == in_file[p] for p in entities):
                    break
                time.sleep(2)
            loaded_s = time.monotonic() - started
            short = {p: rows.get(p, 0) for p in entities if rows.get(p) != in_file[p]}
            assert not short, f"the viewer shows no or part of the recording: {short}"
            print(f"every entity in the viewer after {loaded_s:.0f} s (polled every 2 s, "
                  "each poll saves the viewer's recording)")
            bp = saved(page, "save_blueprint", tmp_path / "in_viewer.rbl")
            assert bp is not None, "the viewer has no blueprint"
            views = blueprint_views(bp)
            assert views >= EXPECTED_VIEWS, f"views missing in the viewer: {EXPECTED_VIEWS - views}"
            time.sleep(10)  # let the software rasteriser draw the loaded plots
            shot = logs / f"viewer-{stamp}.png"
            page.screenshot(shot)
        with Image.open(shot) as img:
            colours = img.convert("RGB").getcolors(maxcolors=1 << 20)
        assert colours is None or len(colours) > 500, "the screenshot is (nearly) blank"
    finally:
        server.send_signal(signal.SIGINT)
        assert server.wait(30) == 0
    assert all(not listening_addresses(port) for port in ports)
