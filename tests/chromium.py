"""Headless Chromium driven over the DevTools protocol (for the web viewer test).

Debian's `chromium`, started with an empty profile and no background
networking, on a DevTools port it picks itself (read back from
`DevToolsActivePort`), one page, JSON-RPC over its websocket.
"""

from __future__ import annotations

import base64
import contextlib
import itertools
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

from websockets.sync.client import connect

FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         # WebGL on SwiftShader, asked for (the silent fallback is deprecated)
         "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
         # a hidden or occluded page is not to be throttled: nobody looks at a headless one
         "--disable-background-timer-throttling", "--disable-renderer-backgrounding",
         "--disable-backgrounding-occluded-windows",
         # the viewer's 49 MB of wasm compiled up front, not function by function on the page's
         # one thread the first time each runs (stalls of tens of seconds on a busy machine)
         "--js-flags=--no-wasm-lazy-compilation")


class Chromium:
    """`with Chromium() as page: page.navigate(url); page.evaluate("1 + 1")`."""

    def __init__(self, width: int = 1600, height: int = 1000) -> None:
        exe = shutil.which("chromium")
        if exe is None:
            raise RuntimeError("chromium is not installed: `make test-browser` installs it")
        self._profile = tempfile.TemporaryDirectory(prefix="dwd-chromium-")
        self._log = open(Path(self._profile.name) / "chromium.log", "wb")  # noqa: SIM115
        self._proc = subprocess.Popen(
            [exe, *FLAGS, f"--user-data-dir={self._profile.name}", "--remote-debugging-port=0",
             f"--window-size={width},{height}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=self._log, stdin=subprocess.DEVNULL,
            start_new_session=True)  # its renderer, GPU and zygote processes: one group
        port = self._devtools_port()
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json") as r:
            page = next(t for t in json.load(r) if t["type"] == "page")
        self._stack = contextlib.ExitStack()
        self._ws = self._stack.enter_context(connect(page["webSocketDebuggerUrl"], max_size=None))
        self._ids = itertools.count(1)
        self.call("Page.enable")
        # no Runtime events: the viewer logs thousands of debug lines to the console, each of
        # which would be sent here and dropped
        self.call("Emulation.setDeviceMetricsOverride", width=width, height=height,
                  deviceScaleFactor=1, mobile=False)

    def _devtools_port(self) -> int:
        active = Path(self._profile.name) / "DevToolsActivePort"
        for _ in range(600):
            if self._proc.poll() is not None:
                raise RuntimeError(f"chromium exited with code {self._proc.returncode}")
            if active.exists() and len(active.read_text().split()) == 2:
                return int(active.read_text().split()[0])
            time.sleep(0.1)
        raise RuntimeError("chromium did not open its DevTools port in 60 s")

    def call(self, method: str, **params: Any) -> dict:
        i = next(self._ids)
        self._ws.send(json.dumps({"id": i, "method": method, "params": params}))
        while True:
            msg = json.loads(self._ws.recv())
            if msg.get("id") == i:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg["result"]

    def navigate(self, url: str) -> None:
        self.call("Page.navigate", url=url)

    def evaluate(self, expression: str) -> Any:
        """The value of a JS expression (promises awaited); a JS exception raises."""
        r = self.call("Runtime.evaluate", expression=expression, returnByValue=True,
                      awaitPromise=True)
        if "exceptionDetails" in r:
            details = r["exceptionDetails"]
            raise RuntimeError(details.get("exception", {}).get("description") or str(details))
        return r["result"].get("value")

    def screenshot_png(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def screenshot(self, path: Path) -> None:
        path.write_bytes(self.screenshot_png())

    def close(self) -> None:
        try:
            self._stack.close()
        finally:
            self._proc.terminate()
            try:
                self._proc.wait(10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
            # its helper processes may still be writing the profile: end the whole group
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self._proc.pid, signal.SIGKILL)
            self._log.close()
            for _ in range(50):
                try:
                    self._profile.cleanup()
                    break
                except OSError:  # a helper's last write between the kill and the removal
                    time.sleep(0.1)

    def __enter__(self) -> Chromium:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
