"""What a recording says about the run it holds: the recording properties (control side).

A file opened weeks later must say how it was made: the seed, the control
rate, the bus, the simulator's settings and their hash, the hash of every
generated library the session loaded, dwd's version and the checkout's
`git describe`. Values are plain strings and numbers (rerun's AnyValues).
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from collections.abc import Iterable, Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

import runtime

ROOT = Path(runtime.__file__).resolve().parent.parent


def git_describe(folder: Path = ROOT) -> str:
    """`git describe --always --dirty --tags` of the checkout dwd runs from, or why not."""
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty", "--tags"], cwd=folder,
                             capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"unknown ({e.__class__.__name__})"
    return out.stdout.strip() if out.returncode == 0 else "unknown (not a git checkout)"


def dwd_version() -> str:
    try:
        return metadata.version("dwd")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def run_properties(*, seed: int, rate_hz: float, bus: str, realtime: bool,
                   sim_config_file: str | None = None, record_every: int = 1
                   ) -> dict[str, Any]:
    """The `dwd` property: how the session was started (and how often it is recorded)."""
    return {"seed": int(seed), "rate_hz": float(rate_hz), "bus": str(bus),
            "realtime": bool(realtime), "sim_config_file": sim_config_file or "",
            "record_every_ticks": int(record_every),
            "dwd_version": dwd_version(), "git_describe": git_describe()}


def sim_properties(config: Mapping[str, Any]) -> dict[str, Any]:
    """The `sim` property: the simulator's effective settings as JSON, and their sha256."""
    text = json.dumps(config, sort_keys=True, default=str)
    return {"config_json": text, "config_sha256": hashlib.sha256(text.encode()).hexdigest()}


def library_properties(modules: Iterable[Any]) -> dict[str, str]:
    """The `libraries` property: per module loaded, its library's sha256 (the manifest's,
    checked against the file when it was loaded) and its generator's."""
    out = {}
    for m in modules:
        manifest = m.manifest
        out[f"{m.name}_library_sha256"] = str(manifest.get("library_sha256", ""))
        out[f"{m.name}_generator_sha256"] = str(manifest.get("generator_sha256", ""))
    return out
