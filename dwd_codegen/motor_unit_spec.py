"""The motor-unit's description: motors, winding radius, limits, detacher slots, reply deadline.

Read from `morphologies/motor_unit.yaml` (kind: motor_unit) by `spec.load`;
the body modules are checked against it (`checks.check_against_motor_unit`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from dwd_codegen import limits
from dwd_codegen.schema import Reader
from dwd_codegen.spec_safety import Safety, read_safety
from dwd_codegen.yaml_lines import LineOf, no_lines
from runtime.motors.ranges import MODEL_RANGES

MOTOR_MODELS = tuple(MODEL_RANGES)
#: How long a tick waits for the motors' replies when motor_unit.yaml names no
#: `reply_deadline_ms`, in ms. The eight frames of a four-motor exchange take 1.05-1.28 ms on
#: a 1 Mbit/s bus; a USB adapter adds about 1 ms; the host's own receive path, measured on
#: the threaded virtual bus (`dwd bench bus`, median), 0.3-0.5 ms. 3.0 ms covers all three.
#: It bounds only a tick in which a reply is missing: a tick ends when every reply is in.
DEFAULT_REPLY_DEADLINE_MS = 3.0


@dataclass(frozen=True)
class Motor:
    name: str
    can_id: int
    sign: int
    model: str


@dataclass(frozen=True)
class MotorUnitSpec:
    name: str
    source: str
    yaml_sha256: str
    host_id: int
    can_timeout_ms: int
    winding_radius_m: float
    torque_peak_nm: float
    torque_rated_nm: float
    tension_min_n: float
    tension_max_n: float
    rotor_inertia_kg_m2: float  # each motor's rotor through its gear, at the output shaft
    motors: tuple[Motor, ...]
    slots: tuple[tuple[int, str | None], ...]  # detacher slot → motor name (None: spare)
    reply_deadline_ms: float = DEFAULT_REPLY_DEADLINE_MS
    safety: Safety = ()  # the fault reactions' thresholds given (the runtime has defaults)
    line_of: LineOf = field(default=no_lines, compare=False, repr=False)

    kind = "motor_unit"

    def motor_of_slot(self, slot: int) -> str | None:
        return dict(self.slots).get(slot)


def read_motor_unit(top: Reader, sha: str, line_of: LineOf) -> MotorUnitSpec:
    """Type a motor-unit description; problems go to `top.problems`."""
    top.mapping({"description", "reply_deadline_ms", "safety"},
                {"name", "kind", "host_id", "can_timeout_ms", "winding_radius_m",
                 "torque_limit_nm", "tension_limit_n", "rotor_inertia_kg_m2", "motors",
                 "motor_arm_detacher"})
    torque = top.get("torque_limit_nm")
    torque.mapping(set(), {"peak", "rated"})
    tension = top.get("tension_limit_n")
    tension.mapping(set(), {"min", "max"})
    motors = []
    for m in top.get("motors").items(limits.MAX_MOTORS, "motors",
                                     "the motor-unit holds four RS00s"):
        m.mapping({"model"}, {"name", "can_id", "sign"})
        sign = m.get("sign").integer(-1, 1)
        if sign == 0:
            m.get("sign").fail("direction sign must be 1 or -1")
        model = m.get("model").string(MOTOR_MODELS) if m.has("model") else "RS00"
        motors.append(Motor(m.get("name").identifier(), m.get("can_id").integer(1, 127), sign,
                            model))
    slots = []
    detacher = top.get("motor_arm_detacher")
    detacher.mapping(set(), {"slots"})
    for s in detacher.get("slots").items():
        s.mapping(set(), {"slot", "motor"})
        motor = s.get("motor").string() if s.get("motor").value is not None else None
        slots.append((s.get("slot").integer(0, 5), motor))
    deadline = top.get("reply_deadline_ms")
    return MotorUnitSpec(
        name=top.get("name").identifier(c_symbol=True), source=top.file, yaml_sha256=sha,
        host_id=top.get("host_id").integer(0, 0xFD),
        can_timeout_ms=top.get("can_timeout_ms").integer(0, 100000),
        winding_radius_m=top.get("winding_radius_m").number(positive=True, maximum=0.2,
                                                            unit="m"),
        torque_peak_nm=torque.get("peak").number(positive=True, unit="N m"),
        torque_rated_nm=torque.get("rated").number(positive=True, unit="N m"),
        tension_min_n=tension.get("min").number(minimum=0.0, unit="N"),
        tension_max_n=tension.get("max").number(positive=True, maximum=limits.WIRE_STRENGTH_N,
                                                unit="N"),
        rotor_inertia_kg_m2=top.get("rotor_inertia_kg_m2").number(positive=True, maximum=1.0,
                                                                  unit="kg m²"),
        motors=tuple(motors), slots=tuple(slots),
        reply_deadline_ms=deadline.number(minimum=0.2, maximum=50.0, unit="ms")
        if top.has("reply_deadline_ms") else DEFAULT_REPLY_DEADLINE_MS,
        safety=read_safety(top, "motor_unit"), line_of=line_of)
