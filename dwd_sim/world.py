"""What the operator's hands do in the simulated world, offered on the `dwd-sim` bus object.

On the real robot a person pushes an arm onto the motor-unit, twists it off,
or puts a box in reach; the runtime only sees the motors. In simulation the
same acts go through this one small interface, `bus.world`, which the CLI
layer (never the control loop) calls. The runtime reaches it by duck typing on
the bus object, so it never imports the simulator.

Every method takes the unit's plant lock: in real time the simulator's clock
thread advances the plant concurrently, while the firmware goes on answering.

Fault hooks (the fault-injection suite's hands, `dwd_sim.plant_faults`):
`pull` a link, `load_joint`, `release` every load; `slip_wire`, `break_wire`,
`repair_wire`. Names are the module's own (its manifest's links, joint_names
and wires).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any

from dwd_sim import plant_faults
from runtime.core.errors import RefusedCommand


class SimWorld:
    """Hands and eyes in the simulated world of one `SimUnit` (MuJoCo plant only)."""

    def __init__(self, unit: Any) -> None:
        self._unit = unit
        self.cpu_s = 0.0  # CPU time spent reading the truth on callers' threads
        # the last truth read, keyed by (plant, simulated time, changes made by hand): the
        # recorder and the demo's grader both read it every tick, so read it once per state
        self._changes = 0
        self._truth: tuple[tuple[int, float, int], Any] | None = None

    @property
    def _plant(self) -> Any:
        return self._unit.plant

    def attached(self) -> tuple[str | None, str | None]:
        """(arm, end-effector) physically on the robot now."""
        with self._unit.plant_lock:
            return self._plant.arm, self._plant.end_effector

    def _build_for(self, change: str, module: str) -> tuple[Any, ...]:
        """(the new assembly,) compiled before the lock is taken (MuJoCo plants), else ()."""
        build = getattr(self._plant, "build_for", None)
        built = None if build is None else build(change, module)
        return () if built is None else (built,)

    def attach(self, module: str) -> None:
        """Push a module on: an arm onto the motor-unit, an end-effector onto the arm."""
        built = self._build_for("attach", module)
        with self._unit.plant_lock:
            self._changes += 1
            self._plant.attach(module, *built)

    def detach(self, module: str) -> None:
        """Take a module off by name (an arm only once its end-effector is off)."""
        built = self._build_for("detach", module)
        with self._unit.plant_lock:
            self._changes += 1
            arm, ee = self._plant.arm, self._plant.end_effector
            if module == ee:
                self._plant.detach("end_effector", *built)
            elif module == arm:
                if ee is not None:
                    raise RefusedCommand(f"{arm} still carries {ee}; take {ee} off first")
                self._plant.detach("arm", *built)
            else:
                on = [m for m in (arm, ee) if m] or ["nothing"]
                raise RefusedCommand(f"{module} is not on the simulated robot "
                                     f"(attached: {', '.join(on)})")

    def place_objects(self) -> None:
        """Put the objects back where the attached gripper can grasp them."""
        with self._unit.plant_lock:
            self._changes += 1
            self._plant.place_objects()

    def as_built(self) -> int | None:
        """The simulated robot's as-built seed (None: the exact model, its description)."""
        spec = self._plant.cfg.as_built
        return None if spec is None else spec.seed

    def object_width(self, name: str) -> float:
        """An object's true width across a gripper's jaws (box: its x size; cylinder: 2 r)."""
        for obj in self._plant.cfg.objects:
            if obj.name == name:
                return 2.0 * float(obj.size_m[0])
        known = ", ".join(o.name for o in self._plant.cfg.objects) or "none"
        raise RefusedCommand(f"no object {name!r} in the simulated world (objects: {known})")

    def truth(self) -> Any:
        """The simulator's ground truth now, a `dwd_sim.truth.Truth` (recording, benchmarks).

        Arrays with their name mapping: motors in the motor-unit manifest's order,
        per attached module its masters, joints (`params.joint_names`) and wires
        (`params.wires`) in manifest order. Cheap enough for every tick at 1 kHz,
        and read once per simulated instant: a second reader gets the same object (read it,
        do not change it).
        """
        started = time.thread_time()
        with self._unit.plant_lock:
            plant = self._plant
            key = (id(plant), float(plant.data.time), self._changes)
            if self._truth is None or self._truth[0] != key:
                self._truth = (key, plant.truth())
            truth = self._truth[1]
        self.cpu_s += time.thread_time() - started
        return truth

    def config(self) -> dict[str, Any]:
        """The simulator's effective settings (default_sim.yaml with the overrides) as plain
        data: what a recording keeps of the world it ran in."""
        with self._unit.lock:
            return dataclasses.asdict(self._plant.cfg)

    def points(self, module: str) -> Any:
        """True 3×n positions of the module's generated `points` (`params.point_names`), in
        the module's frame: what a viewer draws beside the estimate (dearer: ~30 Hz)."""
        started = time.thread_time()
        with self._unit.plant_lock:
            points = self._plant.points(module)
        self.cpu_s += time.thread_time() - started
        return points

    # ------------------------------------------------------------------ fault hooks

    def pull(self, module: str, link: str, force_n: Sequence[float],
             torque_nm: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """A hand pulls on a module's link (world frame, at its centre of mass) until released."""
        with self._unit.plant_lock:
            self._changes += 1
            plant_faults.pull(self._plant, module, link, force_n, torque_nm)

    def load_joint(self, module: str, joint: str, value: float) -> None:
        """A generalised force on a module's joint (N m or N) until released."""
        with self._unit.plant_lock:
            self._changes += 1
            plant_faults.load_joint(self._plant, module, joint, value)

    def release(self) -> None:
        """Take every load off."""
        with self._unit.plant_lock:
            self._changes += 1
            self._plant.faults.release(self._plant.model, self._plant.data)

    def slip_wire(self, module: str, wire: str, metres: float) -> None:
        """The wire's anchor slides by `metres` (its unstretched length grows)."""
        with self._unit.plant_lock:
            self._changes += 1
            plant_faults.slip(self._plant, module, wire, metres)

    def break_wire(self, module: str, wire: str) -> None:
        """The wire parts: slack for good, until repaired."""
        with self._unit.plant_lock:
            self._changes += 1
            plant_faults.break_wire(self._plant, module, wire)

    def repair_wire(self, module: str, wire: str) -> None:
        """A new wire tied at the present length (with a fresh wire's slack)."""
        with self._unit.plant_lock:
            self._changes += 1
            plant_faults.repair(self._plant, module, wire)
