"""Module descriptions: YAML → frozen dataclasses, with every problem reported by key path.

Two kinds of file: the motor-unit (`motor_unit_spec.py`: motors, winding radius,
limits, detacher slots, reply deadline) and body modules (here: arms and
end-effectors: masters, links, wires, calibration, gains). Reading the file
itself is `reading.py`; size and plausibility limits are `limits.py`. Semantic
checks that need more than one key live in `checks.py`; the check that the
wires can move every master joint both ways needs the model (`actuation.py`).
"""

from __future__ import annotations

import hashlib
import math
from functools import partial
from pathlib import Path

from dwd_codegen import limits, reading, yaml_lines
from dwd_codegen.checks import check_spec
from dwd_codegen.consequences import without_consequences
from dwd_codegen.errors import Problem, SpecError
from dwd_codegen.motor_unit_spec import Motor as Motor  # re-exported: the spec's types
from dwd_codegen.motor_unit_spec import read_motor_unit
from dwd_codegen.schema import Reader
from dwd_codegen.spec_control import read_control
from dwd_codegen.spec_safety import read_safety
from dwd_codegen.spec_types import (  # re-exported: the spec's types
    BASE,
    ORIGIN,
    Branch,
    Calibration,
    EeMount,
    Joint,
    Link,
    Master,
    ModuleSpec,
    MotorUnitSpec,
    Point,
    Spec,
    Spring,
    Wire,
)
from dwd_codegen.yaml_lines import LineOf

__all__ = ["BASE", "ORIGIN", "Branch", "Calibration", "EeMount", "Joint", "Link", "Master",
           "ModuleSpec", "Motor", "MotorUnitSpec", "Point", "Spec", "Spring", "Wire", "load"]


def load(path: str | Path) -> Spec:
    """Read and type one description; raises SpecError listing every problem."""
    path = Path(path)
    raw, data = reading.read(path, str(path))
    top = Reader(str(path), "", data)
    sha = hashlib.sha256(raw).hexdigest()
    line_of = partial(yaml_lines.line_of, data)
    kind = top.get("kind").string(("motor_unit", "arm", "end_effector"))
    if kind == "motor_unit":
        spec: Spec = read_motor_unit(top, sha, line_of)
    elif kind in ("arm", "end_effector"):
        spec = _module(top, kind, sha, line_of)
    else:
        raise SpecError([_located(p, data) for p in top.problems])
    typed = list(top.problems)
    check_spec(spec, top)
    if top.problems:
        problems = without_consequences(typed, top.problems[len(typed):])
        raise SpecError([_located(p, data) for p in problems])
    return spec


def _located(problem: Problem, data: object) -> Problem:
    """The problem with the YAML line of its key path."""
    line = yaml_lines.line_of(data, problem.path)
    return Problem(problem.file, problem.path, problem.message, line)


# -- body modules ----------------------------------------------------------------------

def _module(top: Reader, kind: str, sha: str, line_of: LineOf) -> ModuleSpec:
    allowed = {"description", "tension_limit_n", "safety"} | (
        {"ee_mount"} if kind == "arm" else set())
    top.mapping(allowed, {"name", "kind", "masters", "links", "wires", "calibration", "control"})
    masters = tuple(_master(r) for r in top.get("masters").items(
        limits.MAX_DIM, "masters", "the estimator solves its steps exactly over every active "
        "set; tie joints to fewer masters"))
    names = [m.name for m in masters]
    links = tuple(_link(r) for r in top.get("links").items(
        limits.MAX_LINKS, "links", "far beyond any wire-driven module; the continuum arm has 7"))
    wires = tuple(_wire(r, kind) for r in top.get("wires").items(
        limits.MAX_DIM, "wires", "the motor-unit's motors; the tension QP is solved exactly over "
        "every active set"))
    ee_mount = None
    if kind == "arm":
        if top.has("ee_mount"):
            r = top.get("ee_mount")
            r.mapping({"rpy"}, {"link", "pos", "wire_slot"})
            ee_mount = EeMount(r.get("link").string(), _position(r.get("pos")),
                               _rpy(r), r.get("wire_slot").integer(0, 5))
        else:
            top.get("ee_mount").fail("missing required key (an arm carries the arm-ee detacher)")
    tmin = tmax = None
    if top.has("tension_limit_n"):
        t = top.get("tension_limit_n")
        t.mapping(set(), {"min", "max"})
        tmin = t.get("min").number(minimum=0.0, unit="N")
        tmax = t.get("max").number(positive=True, maximum=limits.WIRE_STRENGTH_N, unit="N")
    return ModuleSpec(
        name=top.get("name").identifier(c_symbol=True), kind=kind, source=top.file, yaml_sha256=sha,
        masters=masters, links=links, wires=wires, ee_mount=ee_mount,
        tension_min_n=tmin, tension_max_n=tmax,
        calibration=_calibration(top.get("calibration"), names, [w.name for w in wires]),
        control=read_control(top.get("control"), names, kind),
        safety=read_safety(top, kind), line_of=line_of)


def _position(r: Reader) -> tuple[float, float, float]:
    """A point in a link frame, in metres, within what a module on this motor-unit can span."""
    pos = r.vector(3, "m")
    if any(abs(x) > limits.MAX_OFFSET_M for x in pos):
        r.fail(f"{list(pos)} is more than {limits.MAX_OFFSET_M} m from its frame's origin; no "
               "module the motor-unit can drive is that large (positions are in metres)")
    return pos


def _master(r: Reader) -> Master:
    r.mapping(set(), {"name", "type", "range"})
    jtype = r.get("type").string(("revolute", "prismatic"))
    unit = "rad" if jtype == "revolute" else "m"
    lo, hi = r.get("range").vector(2, unit)
    if lo >= hi:
        r.get("range").fail(f"empty or inverted range [{lo}, {hi}]; write [lower, upper]")
    elif jtype == "revolute" and max(abs(lo), abs(hi)) > 2 * math.pi:
        r.get("range").fail(f"[{lo}, {hi}] is beyond ±2π: give revolute ranges in radians "
                            "(pi/4 is accepted), not degrees")
    elif jtype == "prismatic" and max(abs(lo), abs(hi)) > 2.0:
        r.get("range").fail(f"[{lo}, {hi}] is beyond ±2 m: give prismatic ranges in metres")
    return Master(r.get("name").identifier(), jtype, lo, hi)


def _rpy(r: Reader) -> tuple[float, float, float]:
    return r.get("rpy").vector(3, "rad") if r.has("rpy") else ORIGIN


def _link(r: Reader) -> Link:
    r.mapping({"rpy", "joints", "mass"}, {"name", "parent", "pos"})
    name = r.get("name").identifier()
    joints = []
    if r.has("joints"):
        for i, j in enumerate(r.get("joints").items(
                limits.MAX_JOINTS_PER_LINK, "joints", "a rigid body has six degrees of freedom")):
            joints.append(_joint(j, f"{name}_j{i}"))
    mass, com, inertia = 0.0, ORIGIN, ORIGIN
    if r.has("mass"):
        m = r.get("mass")
        m.mapping({"com", "inertia"}, {"kg"})
        mass = m.get("kg").number(minimum=0.0, maximum=100.0, unit="kg")
        com = _position(m.get("com")) if m.has("com") else ORIGIN
        inertia = m.get("inertia").vector(3, "kg m²", minimum=0.0) if m.has("inertia") else (
            _default_inertia(mass))
    return Link(name, r.get("parent").string(), _position(r.get("pos")), _rpy(r),
                tuple(joints), mass, com, inertia)


def _default_inertia(mass: float) -> tuple[float, float, float]:
    """A small sphere's inertia for a link given only a mass (simulator needs one)."""
    i = 0.4 * mass * 0.01 ** 2
    return (i, i, i)


def _joint(r: Reader, default_name: str) -> Joint:
    r.mapping({"name", "ratio", "offset", "spring", "damping", "coupling"},
              {"master", "type", "axis"})
    jtype = r.get("type").string(("revolute", "prismatic"))
    axis = r.get("axis").vector(3)
    norm = math.sqrt(sum(a * a for a in axis))
    if not norm > 1e-9:
        r.get("axis").fail("axis has zero length; give a direction like [0, 1, 0]")
        norm = 1.0
    spring = None
    if r.has("spring"):
        s = r.get("spring")
        s.mapping({"kind"}, {"stiffness", "rest"})
        unit = "N m/rad" if jtype == "revolute" else "N/m"
        spring = Spring(s.get("stiffness").number(minimum=0.0, unit=unit),
                        s.get("rest").number(unit="rad" if jtype == "revolute" else "m"),
                        s.get("kind").string(("spring", "band")) if s.has("kind") else "spring")
    return Joint(
        name=r.get("name").identifier() if r.has("name") else default_name,
        type=jtype, axis=tuple(a / norm for a in axis), master=r.get("master").string(),
        ratio=r.get("ratio").number() if r.has("ratio") else 1.0,
        offset=r.get("offset").number() if r.has("offset") else 0.0,
        spring=spring,
        damping=r.get("damping").number(minimum=0.0) if r.has("damping") else 0.0,
        coupling=r.get("coupling").string(("rigid", "assumed")) if r.has("coupling")
        else "assumed")


def _point(r: Reader) -> Point:
    r.mapping(set(), {"link", "pos"})
    return Point(r.get("link").string(), _position(r.get("pos")))


def _path(r: Reader) -> tuple[Point, ...]:
    points = tuple(_point(p) for p in r.items(
        limits.MAX_PATH_POINTS, "routing points", "the continuum arm's wires have 8"))
    if isinstance(r.value, list) and len(r.value) < 2:
        r.fail("a wire path needs at least two routing points (from the detacher to the link)")
    return points


def _wire(r: Reader, kind: str) -> Wire:
    required = {"name"} | ({"slot"} if kind == "arm" else set())
    r.mapping({"path", "branches", "slot"}, required)
    if r.has("path") == r.has("branches"):
        r.fail("give exactly one of 'path' (one strand) or 'branches' (a common pulley)")
        return Wire(r.get("name").identifier(), None, ())
    if r.has("path"):
        branches = (Branch(1.0, _path(r.get("path"))),)
    else:
        branches = []
        for b in r.get("branches").items(limits.MAX_BRANCHES, "branches",
                                         "strands of one common pulley; the three-finger "
                                         "gripper has 3"):
            b.mapping(set(), {"divisor", "path"})
            branches.append(Branch(b.get("divisor").number(positive=True), _path(b.get("path"))))
        branches = tuple(branches)
    slot = None
    if r.has("slot"):
        if kind != "arm":
            r.get("slot").fail("an end-effector's wire has no slot: it runs through the arm's "
                               "ee_mount.wire_slot; remove this key")
        else:
            slot = r.get("slot").integer(0, 5)
    return Wire(r.get("name").identifier(), slot, branches)


def _calibration(r: Reader, names: list[str], wires: list[str]) -> Calibration:
    """`tension_n` is one tension for every wire, or a mapping wire → tension (explicit)."""
    r.mapping({"settle_s"}, {"method", "q0", "tension_n"})
    q0 = r.get("q0")
    values: tuple[float, ...] = ()
    if q0.mapping(set(), set(names)):
        values = tuple(q0.get(n).number() for n in names)
    t = r.get("tension_n")
    if isinstance(t.value, dict):
        t.mapping(set(), set(wires))
        tension = tuple(t.get(w).number(positive=True, unit="N") for w in wires)
    else:
        tension = (t.number(positive=True, unit="N"),) * len(wires)
    return Calibration(r.get("method").string(("joint_limit", "gravity")), values, tension,
                       r.get("settle_s").number(positive=True, unit="s")
                       if r.has("settle_s") else 2.0)
