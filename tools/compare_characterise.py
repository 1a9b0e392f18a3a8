"""Two `dwd sim characterise --json` outputs side by side, each figure against its tolerance.

Used to show that the simulated robot's physics does not depend on one MuJoCo
release: characterise under each release's venv, then compare. Timing figures
(realtime factor, µs per call) depend on the machine and are left out. Exit 1
when a figure differs by more than its tolerance. Standard library only.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

# (key prefix, absolute tolerance): the first matching prefix applies
TOLERANCES = [
    ("feature_travel_mm", 0.02),       # mm: a tenth of the declared 0.08 mm play
    ("wire_stretch_ratio", 0.01),      # measured / F·L/EA
    ("friction_band_n", 0.5),          # N, of the paper's ±16 N
    ("engage_s", 0.1),                 # s: five host ticks at 50 Hz
    ("calibration_error", 0.002),      # rad (m for a slide): a fifth of the test's 0.01 rad
    ("backlash_rad", 2e-4),
]
MACHINE = ("realtime_factor", "truth_us_per_call")


def flatten(doc: object, prefix: str = "") -> dict[str, float]:
    out: dict[str, float] = {}
    if isinstance(doc, dict):
        for key, value in doc.items():
            out.update(flatten(value, f"{prefix}.{key}" if prefix else str(key)))
    elif isinstance(doc, int | float) and not isinstance(doc, bool):
        out[prefix] = float(doc)
    return out


def tolerance(key: str) -> float | None:
    if key.startswith(MACHINE):
        return None
    return next((tol for prefix, tol in TOLERANCES if key.startswith(prefix)), 0.0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    args = ap.parse_args(argv)
    a, b = (flatten(json.loads(p.read_text())) for p in (args.a, args.b))
    bad = 0
    print(f"{'figure':60s} {args.a.name:>12s} {args.b.name:>12s} {'|diff|':>9s} {'tol':>7s}")
    for key in sorted(set(a) | set(b)):
        tol = tolerance(key)
        if tol is None:
            continue
        if key not in a or key not in b:
            print(f"{key:60s} only in {'the first' if key in a else 'the second'}")
            bad += 1
            continue
        diff = abs(a[key] - b[key])
        flag = "" if diff <= tol else "  OUT"
        bad += bool(flag)
        print(f"{key:60s} {a[key]:12.5g} {b[key]:12.5g} {diff:9.2g} {tol:7.2g}{flag}")
    print(f"{bad} figure(s) out of tolerance" if bad else "every figure within tolerance")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
