"""`dwd view --web` in a real browser: headless Chromium loads the recording and its blueprint.

Run by `make test-browser` (it installs Debian's chromium when missing), not
by `make test`. The demo's own recording (`dwd demo --record`: the paper's
whole scenario, four modules, 500 Hz, as a lab gets it) is recorded into
logs/ (or `DWD_BROWSER_RRD` names one already recorded), served with
`dwd view --web`, and opened in Chromium over the DevTools protocol at
1600x1000. Every 2 s a screenshot is taken: the plots are populated when the
plot area of the first tab (the joints, tensions and lengths; the state
timelines are below it) holds lines in the estimate's blue, the truth's orange
and the measurements' green. Then the test waits until the viewer holds every
row of every entity of the file (`save_recording()` of the page's viewer
handle), reads the blueprint the viewer shows (`save_blueprint()`), and saves
the last screenshot to logs/. It prints both times (figures, not pass marks:
timings on a shared machine are noisy) and fails if the plots stay empty,
the recording or any of the blueprint's views is missing.
"""

from __future__ import annotations

import base64
import io
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from runtime.recording.style import ESTIMATE, MEASURED, TRUTH
from tests.chromium import Chromium
from tests.conftest import ROOT
from tests.rrd_read import EXPECTED_VIEWS, blueprint_views, read_rows

pytestmark = [pytest.mark.browser, pytest.mark.filterwarnings("ignore:RRD file has no footer")]

LOAD_TIMEOUT_S = 600  # the software rasteriser on a shared 2-core machine is slow
#: the first tab's plots (joints, tensions, wire lengths), as shares of the 1600x1000 page:
#: left of the 3D view, above the text log and the state timelines
PLOT_AREA = (0.0, 0.04, 0.55, 0.62)  # left, top, right, bottom
LINE_PIXELS = 150  # of each colour: a drawn line, not an icon or a legend's dot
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


def line_pixels(png: bytes) -> dict[str, int]:
    """Pixels of the plot area within a few levels of each role's colour (style.py)."""
    with Image.open(io.BytesIO(png)) as img:
        a = np.asarray(img.convert("RGB"), dtype=np.int16)
    h, w = a.shape[:2]
    left, top, right, bottom = PLOT_AREA
    a = a[int(top * h):int(bottom * h), int(left * w):int(right * w)]
    return {name: int((np.abs(a - np.array(rgb)).max(axis=2) <= 12).sum())
            for name, rgb in (("estimate", ESTIMATE), ("truth", TRUTH), ("measured", MEASURED))}


def populated(png: bytes) -> bool:
    return all(n >= LINE_PIXELS for n in line_pixels(png).values())


def test_the_plot_check_tells_empty_plots_from_drawn_ones():
    """The populated-plots check itself: a blank page and one with a single colour are empty."""
    blank = Image.new("RGB", (1600, 1000), (250, 250, 250))
    buf = io.BytesIO()
    blank.save(buf, "PNG")
    assert not populated(buf.getvalue())
    for k, rgb in enumerate((ESTIMATE, TRUTH, MEASURED)):
        blank.paste(rgb, (100, 100 + 40 * k, 700, 104 + 40 * k))
        buf = io.BytesIO()
        blank.save(buf, "PNG")
        assert populated(buf.getvalue()) == (k == 2)


def test_the_web_viewer_shows_the_recording_and_its_blueprint(generated, tmp_path):
    logs = ROOT / "logs"
    logs.mkdir(exist_ok=True)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    dwd = Path(sys.executable).parent / "dwd"
    if os.environ.get("DWD_BROWSER_RRD"):
        rrd = Path(os.environ["DWD_BROWSER_RRD"])
    else:
        rrd = logs / f"demo-{stamp}.rrd"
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
        found = re.search(r"http://127\.0\.0\.1:(\d+)/\?url=\S+%3A(\d+)%2Frelay", line)
        assert found, line
        url, ports = found.group(0), (int(found.group(1)), int(found.group(2)))
        for port in ports:  # both servers on the loopback interface only
            assert listening_addresses(port) == {"0100007F"}, port
        with Chromium() as page:
            started = time.monotonic()
            page.navigate(url)
            deadline = started + LOAD_TIMEOUT_S
            png, drawn_s = b"", None
            while time.monotonic() < deadline:
                try:
                    png = page.screenshot_png()
                except RuntimeError as e:  # the page between renderers while it navigates
                    if "Not attached" not in str(e):
                        raise
                    time.sleep(0.5)
                    continue
                if populated(png):
                    drawn_s = time.monotonic() - started
                    break
                time.sleep(2)
            if drawn_s is None and png:
                (logs / f"viewer-{stamp}-empty.png").write_bytes(png)
            assert drawn_s is not None, (f"the plots are still empty after {LOAD_TIMEOUT_S} s: "
                                         f"{line_pixels(png) if png else 'no'} line pixels "
                                         f"(the last screenshot: logs/viewer-{stamp}-empty.png)")
            print(f"plots populated after {drawn_s:.0f} s (a screenshot every 2 s)")
            rows: dict[str, int] = {}
            while time.monotonic() < deadline:
                got = saved(page, "save_recording", tmp_path / "in_viewer.rrd")
                try:
                    rows = read_rows(got) if got else {}
                except ValueError:  # no recording store in it yet
                    rows = {}
                if all(rows.get(p) == in_file[p] for p in entities):
                    break
                time.sleep(5)
            loaded_s = time.monotonic() - started
            short = {p: rows.get(p, 0) for p in entities if rows.get(p) != in_file[p]}
            assert not short, f"the viewer shows no or part of the recording: {short}"
            print(f"every row of every entity in the viewer after {loaded_s:.0f} s")
            bp = saved(page, "save_blueprint", tmp_path / "in_viewer.rbl")
            assert bp is not None, "the viewer has no blueprint"
            views = blueprint_views(bp)
            assert views >= EXPECTED_VIEWS, f"views missing in the viewer: {EXPECTED_VIEWS - views}"
            time.sleep(5)  # the last rows drawn
            shot = logs / f"viewer-{stamp}.png"
            shot.write_bytes(page.screenshot_png())
            assert populated(shot.read_bytes()), line_pixels(shot.read_bytes())
        with Image.open(shot) as img:
            colours = img.convert("RGB").getcolors(maxcolors=1 << 20)
        assert colours is None or len(colours) > 500, "the screenshot is (nearly) blank"
    finally:
        server.send_signal(signal.SIGINT)
        assert server.wait(30) == 0
    assert all(not listening_addresses(port) for port in ports)
