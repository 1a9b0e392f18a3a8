"""The typed module description: frozen dataclasses that `spec.load` fills from YAML.

Apart from `spec.py` so that the cross-key checks (`checks.py`) can name the
types that `spec.load` runs them on without importing their caller.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from dwd_codegen.motor_unit_spec import MotorUnitSpec
from dwd_codegen.spec_control import Control
from dwd_codegen.spec_safety import Safety
from dwd_codegen.yaml_lines import LineOf, no_lines

ORIGIN = (0.0, 0.0, 0.0)
BASE = "base"  # the module's mounting frame: the detacher it attaches through


@dataclass(frozen=True)
class Master:
    """A joint coordinate the estimator solves for; slave joints follow it."""

    name: str
    type: str  # revolute | prismatic
    lo: float
    hi: float


@dataclass(frozen=True)
class Spring:
    stiffness: float  # N m/rad or N/m
    rest: float       # joint value where the element is unloaded
    kind: str         # spring (pushes both ways) | band (pull only, must stay stretched)


@dataclass(frozen=True)
class Joint:
    """A physical joint: `value = ratio * master + offset`, about/along `axis` in its link frame."""

    name: str
    type: str
    axis: tuple[float, float, float]
    master: str
    ratio: float
    offset: float
    spring: Spring | None
    damping: float
    coupling: str  # rigid (a linkage or gear ties it to its master) | assumed (estimation only)


@dataclass(frozen=True)
class Link:
    name: str
    parent: str
    pos: tuple[float, float, float]
    rpy: tuple[float, float, float]
    joints: tuple[Joint, ...]
    mass_kg: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float]


@dataclass(frozen=True)
class Point:
    link: str
    pos: tuple[float, float, float]


@dataclass(frozen=True)
class Branch:
    divisor: float
    path: tuple[Point, ...]


@dataclass(frozen=True)
class Wire:
    name: str
    slot: int | None
    branches: tuple[Branch, ...]


@dataclass(frozen=True)
class EeMount:
    """Where an arm carries its arm-ee detacher, and which slot its Bowden wire uses."""

    link: str
    pos: tuple[float, float, float]
    rpy: tuple[float, float, float]
    wire_slot: int


@dataclass(frozen=True)
class Calibration:
    method: str  # joint_limit | gravity
    q0: tuple[float, ...]
    tension_n: tuple[float, ...]  # per wire, in the order of `wires`
    settle_s: float


@dataclass(frozen=True)
class ModuleSpec:
    name: str
    kind: str  # arm | end_effector
    source: str
    yaml_sha256: str
    masters: tuple[Master, ...]
    links: tuple[Link, ...]
    wires: tuple[Wire, ...]
    ee_mount: EeMount | None
    tension_min_n: float | None
    tension_max_n: float | None
    calibration: Calibration
    control: Control
    safety: Safety = ()  # this module's own fault thresholds (over the motor-unit's)
    line_of: LineOf = field(default=no_lines, compare=False, repr=False)

    @property
    def master_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.masters)


Spec = MotorUnitSpec | ModuleSpec
