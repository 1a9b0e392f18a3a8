"""`make test-latest`: the project on the newest release of every dependency, before the lock moves.

A throw-away copy of the working tree (without .venv, generated/ and logs)
gets a throw-away venv in which pip resolves `.[codegen,sim,dev]` afresh,
newest first within pyproject's ranges: what a user's `pip install` meets
today. There the modules are generated, the fast suite and the demo run. On a
failure the packages whose versions differ from the lock are named, since one
of them is the cause. Standard library only: it runs before any venv exists.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SKIP = {".venv", ".venv-lock", "generated", "logs", ".git", ".pytest_cache", ".ruff_cache",
        ".hypothesis", "__pycache__"}
PIN = re.compile(r"^([A-Za-z0-9_.\-]+)==([^\s;\\]+)")


def locked_versions(lock: Path) -> dict[str, set[str]]:
    """Package → the versions the lock pins (a universal lock may pin two, by marker)."""
    out: dict[str, set[str]] = {}
    for line in lock.read_text().splitlines():
        m = PIN.match(line)
        if m:
            out.setdefault(_norm(m.group(1)), set()).add(m.group(2))
    return out


def installed_versions(python: Path) -> dict[str, str]:
    text = subprocess.run([str(python), "-m", "pip", "list", "--format=freeze"],
                          check=True, capture_output=True, text=True).stdout
    out = {}
    for line in text.splitlines():
        m = PIN.match(line)
        if m:
            out[_norm(m.group(1))] = m.group(2)
    return out


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def differences(lock: dict[str, set[str]], now: dict[str, str]) -> list[str]:
    """'name: 4.3.0 (lock 4.2.0)' for every package not at a locked version; 'dwd' left out."""
    out = []
    for name, version in sorted(now.items()):
        if name == "dwd":
            continue
        pinned = lock.get(name)
        if pinned is None:
            out.append(f"{name}: {version} (not in the lock)")
        elif version not in pinned:
            out.append(f"{name}: {version} (lock {', '.join(sorted(pinned))})")
    return out


def copy_tree(dest: Path) -> None:
    def ignore(folder: str, names: list[str]) -> set[str]:
        skip = {n for n in names if n in SKIP or n.endswith(".rrd")}
        if Path(folder) == ROOT / "generated":
            skip.discard("README.md")
        return skip
    shutil.copytree(ROOT, dest, ignore=ignore)
    (dest / "generated").mkdir(exist_ok=True)


def step(title: str, argv: list[str], cwd: Path) -> bool:
    print(f"test-latest: {title}", flush=True)
    return subprocess.run(argv, cwd=cwd).returncode == 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="make test-latest", description=__doc__.splitlines()[0])
    parser.add_argument("--lock", default="requirements.lock", help="the lock to compare with")
    parser.add_argument("--keep", action="store_true", help="keep the throw-away copy")
    args = parser.parse_args(argv)
    lock = locked_versions(ROOT / args.lock)
    work = Path(tempfile.mkdtemp(prefix="dwd-latest-"))
    tree = work / "dwd"
    try:
        copy_tree(tree)
        venv.create(work / "venv", with_pip=True)
        py = work / "venv" / "bin" / "python"
        ok = step("newest releases", [str(py), "-m", "pip", "install", "--quiet", "--upgrade",
                                      "pip"], tree)
        ok = ok and step("install .[codegen,sim,dev], newest first",
                         [str(py), "-m", "pip", "install", "--quiet", "--upgrade",
                          "--upgrade-strategy", "eager", "-e", ".[codegen,sim,dev]"], tree)
        if not ok:
            print("test-latest: FAILED to install the newest releases", file=sys.stderr)
            return 1
        changed = differences(lock, installed_versions(py))
        print("test-latest: differs from the lock: " + ("; ".join(changed) or "nothing"),
              flush=True)
        bin_ = py.parent
        for title, cmd in [("generate", [str(py), "-m", "dwd_codegen", "generate"]),
                           ("ruff", [str(py), "-m", "ruff", "check", "."]),
                           ("the fast suite", [str(py), "-m", "pytest", "-q"]),
                           ("the demo", [str(bin_ / "dwd"), "demo", "--no-record"])]:
            if not step(title, cmd, tree):
                print(f"test-latest: FAILED at {title} on the newest releases; they differ from "
                      f"the lock in: {'; '.join(changed) or 'nothing'}", file=sys.stderr)
                return 1
        print("test-latest: passed on the newest releases; `make lock` may move the lock")
        return 0
    finally:
        if args.keep:
            print(f"test-latest: the copy is kept in {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
