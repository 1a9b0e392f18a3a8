"""Checks across keys of one description, and of a body module against the motor-unit.

Each check adds a Problem with the key path of the offending entry and what to do.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable

from dwd_codegen.errors import Problem
from dwd_codegen.schema import Reader
from dwd_codegen.spec_types import BASE, ModuleSpec, MotorUnitSpec, Spec
from runtime.motors.ranges import MODEL_RANGES


def check_spec(spec: Spec, top: Reader) -> None:
    if isinstance(spec, MotorUnitSpec):
        _check_motor_unit(spec, top)
    else:
        _check_module(spec, top)


def _duplicates(top: Reader, key: str, names: Iterable[object], what: str = "name") -> None:
    seen: Counter = Counter()
    for i, name in enumerate(names):
        seen[name] += 1
        if seen[name] == 2:
            top.get(key).child(i, None).child(what, None).fail(
                f"duplicate {what} '{name}'; every entry of {key} needs its own")


def _limits(r: Reader, lo: float, hi: float, what: str) -> None:
    if lo > hi:
        r.fail(f"{what}: min {lo} is greater than max {hi}; swap them")


def _check_motor_unit(mu: MotorUnitSpec, top: Reader) -> None:
    _duplicates(top, "motors", [m.name for m in mu.motors])
    _duplicates(top, "motors", [m.can_id for m in mu.motors], "can_id")
    if any(m.can_id == mu.host_id for m in mu.motors):
        top.get("host_id").fail(f"host id {mu.host_id} is also a motor's can_id; pick another")
    _limits(top.get("tension_limit_n"), mu.tension_min_n, mu.tension_max_n, "tension limits")
    if mu.tension_min_n <= 0:
        top.get("tension_limit_n").get("min").fail(
            "must be > 0 N so wires never go slack under control")
    if mu.torque_rated_nm > mu.torque_peak_nm:
        top.get("torque_limit_nm").fail(
            f"rated {mu.torque_rated_nm} N m exceeds peak {mu.torque_peak_nm} N m")
    for i, m in enumerate(mu.motors):
        ranges = MODEL_RANGES.get(m.model)
        if ranges is not None and mu.torque_peak_nm > ranges.torque_nm:
            top.get("torque_limit_nm").get("peak").fail(
                f"{mu.torque_peak_nm} N m is beyond the {m.model}'s ±{ranges.torque_nm} N m "
                f"(motors[{i}], {m.name}); the motor cannot give it")
            break
    slots_r = top.get("motor_arm_detacher").get("slots")
    motor_names = {m.name for m in mu.motors}
    seen_slot: set[int] = set()
    used_motor: dict[str, int] = {}
    for i, (slot, motor) in enumerate(mu.slots):
        entry = slots_r.child(i, None)
        if slot in seen_slot:
            entry.child("slot", None).fail(f"slot {slot} is listed twice")
        seen_slot.add(slot)
        if motor is None:
            continue
        if motor not in motor_names:
            entry.child("motor", None).fail(
                f"unknown motor '{motor}'; motors are {sorted(motor_names)}")
        elif motor in used_motor:
            entry.child("motor", None).fail(
                f"motor '{motor}' already drives slot {used_motor[motor]}; one motor, one slot")
        else:
            used_motor[motor] = slot


def _check_module(spec: ModuleSpec, top: Reader) -> None:
    masters = {m.name: m for m in spec.masters}
    _duplicates(top, "masters", [m.name for m in spec.masters])
    _duplicates(top, "links", [link.name for link in spec.links])
    _duplicates(top, "wires", [w.name for w in spec.wires])
    defined = {BASE}
    used_masters: set[str] = set()
    joint_names: Counter = Counter()
    for i, link in enumerate(spec.links):
        lr = top.get("links").child(i, link)
        if link.name == BASE:
            lr.child("name", None).fail(f"'{BASE}' is the module's mounting frame; rename the link")
        if link.parent not in defined:
            known = sorted(defined)
            lr.child("parent", None).fail(
                f"unknown parent link '{link.parent}'; a parent must be '{BASE}' or a link listed "
                f"earlier ({', '.join(known)})")
        defined.add(link.name)
        if link.joints and not link.mass_kg > 0:
            lr.child("mass", None).fail("a moving link needs a mass (the gravity model and the "
                                        "simulator use it); add mass: {kg: ...}")
        for k, joint in enumerate(link.joints):
            jr = lr.child("joints", None).child(k, None)
            joint_names[joint.name] += 1
            if joint_names[joint.name] == 2:
                jr.child("name", None).fail(f"duplicate joint name '{joint.name}'")
            master = masters.get(joint.master)
            if master is None:
                jr.child("master", None).fail(
                    f"unknown master joint '{joint.master}'; masters are {sorted(masters)}")
                continue
            used_masters.add(master.name)
            if master.type != joint.type:
                jr.child("type", None).fail(
                    f"a {joint.type} joint cannot follow the {master.type} master "
                    f"'{master.name}'")
            if joint.spring and joint.spring.kind == "band":
                _check_band(jr.child("spring", None), joint, master)
    for i, m in enumerate(spec.masters):
        if m.name not in used_masters:
            top.get("masters").child(i, None).child("name", None).fail(
                f"master '{m.name}' moves no joint; reference it from a link's joints or remove it")
    links = {link.name for link in spec.links} | {BASE}
    wires_r = top.get("wires")
    for i, wire in enumerate(spec.wires):
        wr = wires_r.child(i, wires_r.value[i])
        for b, branch in enumerate(wire.branches):
            pr = wr.get("branches").child(b, None) if wr.has("branches") else wr
            for p, point in enumerate(branch.path):
                if point.link not in links:
                    pr.child("path", None).child(p, None).child("link", None).fail(
                        f"routing point on unknown link '{point.link}'; links are {sorted(links)}")
    if spec.kind == "end_effector" and len(spec.wires) != 1:
        top.get("wires").fail("an end-effector has exactly one wire (the arm-ee detacher has one "
                              "path); split it with 'branches' for a common pulley")
    _check_slots(spec, top)
    if spec.ee_mount and spec.ee_mount.link not in links:
        top.get("ee_mount").get("link").fail(f"unknown link '{spec.ee_mount.link}'")
    if spec.tension_min_n is not None and spec.tension_max_n is not None:
        _limits(top.get("tension_limit_n"), spec.tension_min_n, spec.tension_max_n,
                "tension limits")
    for i, (m, q0) in enumerate(zip(spec.masters, spec.calibration.q0, strict=False)):
        if m.lo < m.hi and not m.lo <= q0 <= m.hi:  # an inverted range is reported already
            top.get("calibration").get("q0").get(m.name).fail(
                f"calibration pose {q0} is outside the range [{m.lo}, {m.hi}] of master {i}")


def _check_band(r: Reader, joint, master) -> None:
    """An elastic band only pulls: it must stay stretched over the whole joint range."""
    ends = sorted(joint.ratio * v + joint.offset for v in (master.lo, master.hi))
    if ends[0] < joint.spring.rest < ends[1]:
        r.child("rest", None).fail(
            f"the band goes slack inside the joint range {ends}; put its rest length "
            "outside the range (a preloaded band)")


def _check_slots(spec: ModuleSpec, top: Reader) -> None:
    seen: dict[int, str] = {}
    for i, wire in enumerate(spec.wires):
        if wire.slot is None:
            continue
        if wire.slot in seen:
            top.get("wires").child(i, None).child("slot", None).fail(
                f"slot {wire.slot} is already used by wire '{seen[wire.slot]}'; "
                "each wire needs its own detacher slot")
        else:
            seen[wire.slot] = wire.name
    if spec.ee_mount and spec.ee_mount.wire_slot in seen:
        top.get("ee_mount").get("wire_slot").fail(
            f"slot {spec.ee_mount.wire_slot} is already used by wire "
            f"'{seen[spec.ee_mount.wire_slot]}'")


def check_against_motor_unit(spec: ModuleSpec, mu: MotorUnitSpec) -> list[Problem]:
    """A body module's slots must be driven by motors, and its limits fit the motor-unit's."""
    problems: list[Problem] = []
    top = Reader(spec.source, "", None, problems)
    slots = [(top.get("wires").child(i, None).child("slot", None), w.slot)
             for i, w in enumerate(spec.wires) if w.slot is not None]
    if spec.ee_mount:
        slots.append((top.get("ee_mount").get("wire_slot"), spec.ee_mount.wire_slot))
    for where, slot in slots:
        if mu.motor_of_slot(slot) is None:
            driven = sorted(s for s, m in mu.slots if m is not None)
            where.fail(f"slot {slot} has no motor in {mu.source}; driven slots are {driven}")
    if spec.tension_max_n is not None and spec.tension_max_n > mu.tension_max_n:
        top.get("tension_limit_n").get("max").fail(
            f"{spec.tension_max_n} N exceeds the motor-unit's {mu.tension_max_n} N "
            f"({mu.source})")
    if spec.tension_min_n is not None and spec.tension_min_n < mu.tension_min_n:
        top.get("tension_limit_n").get("min").fail(
            f"{spec.tension_min_n} N is below the motor-unit's minimum {mu.tension_min_n} N "
            f"({mu.source})")
    return [Problem(p.file, p.path, p.message, spec.line_of(p.path)) for p in problems]
