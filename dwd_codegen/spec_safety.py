"""The optional `safety:` section: thresholds of the runtime's fault reactions.

In `motor_unit.yaml` any key of `runtime.core.safety_settings.SafetySettings`; in a
body module's YAML the keys about one module (`MODULE_KEYS`), which win over
the motor-unit's for that module. Only what is written goes into the
manifest: the runtime fills the rest with its defaults.
"""

from __future__ import annotations

from dwd_codegen.schema import Reader
from runtime.core.safety_settings import LIMITS, MODULE_KEYS, UNIT_KEYS, problem

Safety = tuple[tuple[str, float], ...]


def read_safety(top: Reader, kind: str) -> Safety:
    """The `safety:` mapping of a description (empty when absent); problems to `top`."""
    if not top.has("safety"):
        return ()
    r = top.get("safety")
    allowed = UNIT_KEYS if kind == "motor_unit" else MODULE_KEYS
    if kind != "motor_unit" and isinstance(r.value, dict):  # before the generic unknown key
        for key in sorted(set(r.value) & (UNIT_KEYS - MODULE_KEYS)):
            r.get(key).fail("a threshold of the motors or the bus, the same for every module: "
                            "set it in motor_unit.yaml")
    if not r.mapping(set(allowed)):
        return ()
    out = []
    for key in sorted(set(r.value) & allowed):
        child = r.get(key)
        lo, hi, integer = LIMITS[key]
        value = child.integer(int(lo), int(hi)) if integer else child.number(minimum=lo,
                                                                               maximum=hi)
        why = problem(key, value)
        if why is None:
            out.append((key, value))
        else:
            child.fail(why)
    return tuple(out)
