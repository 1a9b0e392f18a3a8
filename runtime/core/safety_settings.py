"""The fault reactions' thresholds: one typed object, from the motor-unit's and modules' YAML.

`motor_unit.yaml` may carry a `safety:` mapping with any key below (the whole
robot's values); a body module's YAML may carry `safety:` with the keys that
are about one module (`MODULE_KEYS`), which then win for that module. The
generator validates both (`dwd_codegen/spec_safety.py`) and writes what was
given into the manifests' `params.safety`; a key given nowhere takes its
default here, so older manifests run with the defaults.

Defaults are chosen to fail safe without false alarms on the shipped modules:
`dwd demo` runs clean at every one of them (the largest estimator residual
there is 2.3 mm on the rigid arm, the measured tension never exceeds f_max).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

from runtime.core.errors import ConfigError, DwdError


@dataclass(frozen=True, slots=True)
class SafetySettings:
    """Thresholds of the fault reactions (`runtime.robot.safety.SafetyMonitor`)."""

    #: a motor with no reply at all for this many ticks in a row: its modules FREE
    missing_reply_ticks: int = 3
    #: every motor silent in the same ticks is the bus or this computer (a USB adapter's
    #: latency spike, a descheduled host), not one motor: FREE once that lasts this long
    #: (never sooner than `missing_reply_ticks`). A bus that is really down (bus-off, an
    #: unplugged cable: no ACK) shows as a bus error at once.
    bus_silence_s: float = 0.02
    #: a motor reporting more than this: its modules FREE (below the RS00's own cut-out)
    max_temperature_c: float = 90.0
    #: measured wire tension (τ − J·dω/dt)/r above the module's f_max by this much ...
    overtension_margin_n: float = 30.0
    #: ... for this many ticks in a row: that module FREE
    overtension_ticks: int = 3
    #: the estimator's residual above this (a wire length change no pose explains) ...
    max_residual_m: float = 0.005
    #: ... or the estimator not converged, for this many ticks in a row: that module FREE
    estimator_ticks: int = 3
    #: both checks above allow the stretch between the tensions of this long (applied, and
    #: shown by the rotors' motion) and the one applied now: a wire keeps its old stretch
    #: until the rotor has turned, and a rotor snaps a slack wire taut
    tension_step_s: float = 0.05
    #: q̂ pinned at a joint limit while the wires put the pose beyond it by more than this
    #: fraction of the master's range: that module FREE
    limit_margin: float = 0.05
    #: the QP leaves more than this of τ_ref unmet (N m or N, the master's unit) ...
    saturation_unmet: float = 0.5
    #: ... for this long: a warning (counted), repeated every such interval; so is q̂ staying
    #: further than this share of a master's range from a q_ref at rest while the QP meets τ_ref (a
    #: load holds the module, or a wire is slack: nothing else in the motors' data shows it)
    saturation_warn_s: float = 1.0
    stall_share: float = 0.2


#: (minimum, maximum, integer) per key: what the YAML and a manifest may say
LIMITS: dict[str, tuple[float, float, bool]] = {
    "missing_reply_ticks": (1, 50, True),
    "bus_silence_s": (0.0, 0.5, False),
    "max_temperature_c": (30.0, 145.0, False),
    "overtension_margin_n": (0.0, 500.0, False),
    "overtension_ticks": (1, 50, True),
    "max_residual_m": (1e-5, 0.1, False),
    "estimator_ticks": (1, 100, True),
    "tension_step_s": (0.0, 1.0, False),
    "limit_margin": (0.0, 1.0, False),
    "saturation_unmet": (0.0, 1000.0, False),
    "saturation_warn_s": (0.01, 600.0, False),
    "stall_share": (0.0, 1.0, False),
}
UNIT_KEYS = frozenset(f.name for f in fields(SafetySettings))
#: the keys a body module may set for itself (the others are the motors' and the bus's)
MODULE_KEYS = frozenset({"overtension_margin_n", "overtension_ticks", "max_residual_m",
                         "estimator_ticks", "tension_step_s", "limit_margin", "saturation_unmet",
                         "saturation_warn_s", "stall_share"})
assert set(LIMITS) == UNIT_KEYS


def problem(key: str, value: Any) -> str | None:
    """What is wrong with `value` for `key` (None: fine). Shared with the YAML validation."""
    lo, hi, integer = LIMITS[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        return f"expected {'an integer' if integer else 'a number'}, got {value!r:.40}"
    if integer and not isinstance(value, int):
        return f"expected an integer (ticks), got {value!r:.40}"
    if not math.isfinite(value) or not lo <= value <= hi:
        return f"must be in [{lo:g}, {hi:g}], got {value!r:.40}"
    return None


def read_safety(raw: Any, allowed: frozenset[str], where: str,
                error: type[DwdError] = ConfigError, hint: str = "") -> dict[str, float]:
    """A manifest's `safety` mapping, checked (`error` naming the key); None: empty."""
    if raw is None:
        return {}
    if not isinstance(raw, Mapping):
        raise error(f"{where}.safety: must be a mapping, got {type(raw).__name__}{hint}")
    out: dict[str, float] = {}
    for key, value in raw.items():
        if key not in allowed:
            raise error(f"{where}.safety.{key}: unknown key (known: "
                        f"{', '.join(sorted(allowed))}){hint}")
        why = problem(key, value)
        if why:
            raise error(f"{where}.safety.{key}: {why}{hint}")
        out[key] = value
    return out


def settings_from(values: Mapping[str, float], base: SafetySettings | None = None
                  ) -> SafetySettings:
    """`base` (the defaults) with these keys replaced."""
    return replace(base or SafetySettings(), **dict(values))
