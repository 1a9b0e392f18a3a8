"""A short lock-step session recorded through the recorder API, as the control loop will.

An arm and an end-effector from generated/ (the paper's rigid arm and
parallel gripper where present; masters, wires, joints and motors all read
from their generated files) follow made-up references (the loop is
not this file's subject), but what is drawn and what the motors report is
real: H(q) and the 3D points come from the generated modules, and the four
motors are driven by `MotorUnitDriver` over the `dwd-sim` bus with the
torques the tensions ask for, so torque, angle, velocity and temperature are
the simulated firmware's replies. Used by the recording tests (the browser
test records a real `dwd run` session instead).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dwd_lab.bench_faults import default_modules
from runtime.model.module import CompiledModule
from runtime.model.wiring import resolve_wiring
from runtime.motors.bus import open_bus
from runtime.motors.driver import MotorUnitDriver
from runtime.recording import Recorder, paths, shapes
from runtime.recording.signals import ModuleBlocks, MotorBlocks, loop_block

RATE_HZ = 500.0
STATES = ((0.0, "FREE"), (0.3, "ATTACH"), (0.8, "CALIBRATE"), (1.2, "CONTROL"))


@dataclass(frozen=True)
class Session:
    path: Path
    ticks: int
    scalar_paths: tuple[str, ...]
    layout_modules: tuple[dict, ...]
    motors: tuple[str, ...]
    drawings: tuple[str, ...]
    torque_cmd: np.ndarray  # ticks × motors, as sent


@dataclass(frozen=True)
class _Module:
    """What the session draws of one module, all read from its generated files."""

    name: str
    kind: str
    masters: tuple[str, ...]
    wires: tuple[str, ...]
    units: dict[str, tuple[str, ...]]  # master -> the physical joints it moves
    motors: tuple[str, ...]            # the motor of each wire


def _units(module: CompiledModule) -> dict[str, tuple[str, ...]]:
    """Per master, the joints of the generated `joints` function that move with it."""
    body = module.body
    q0 = (body.q_lo + body.q_hi) / 2
    (base,) = module["joints"](q0)
    base = base.ravel().copy()
    out = {}
    for k, master in enumerate(body.master_names):
        q = q0.copy()
        q[k] += 1e-3 * (body.q_hi[k] - body.q_lo[k])
        (moved,) = module["joints"](q)
        out[master] = tuple(j for j, a, b in zip(body.joint_names, moved.ravel(), base,
                                                  strict=True) if abs(a - b) > 1e-12)
    return out


def _describe(mods: dict[str, CompiledModule], unit, arm: str) -> list[_Module]:
    out = []
    for name, m in mods.items():
        ee_slot = None if name == arm else mods[arm].body.ee_mount.wire_slot
        wiring = resolve_wiring(unit, m.body, ee_slot)
        out.append(_Module(name, m.kind, m.body.master_names,
                           tuple(w.name for w in m.body.wires), _units(m),
                           tuple(unit.motors[i].name for i in wiring.motor_index)))
    return out


def _state_at(t_s: float) -> str:
    return [s for t0, s in STATES if t_s >= t0][-1]


def record_session(path: Path, generated: Path, seconds: float = 3.0, **open_kw) -> Session:
    arm_name, ee_name = default_modules(generated)  # the paper's first pair where present
    mods = {name: CompiledModule.load(generated / name) for name in (arm_name, ee_name)}
    unit = CompiledModule.load(generated / "motor_unit").unit
    assert unit is not None
    described = _describe(mods, unit, arm_name)
    motors = tuple(m.name for m in unit.motors)
    signs = np.array([m.sign for m in unit.motors], dtype=float)
    radius = unit.winding_radius_m
    ticks = round(seconds * RATE_HZ)
    rng = np.random.default_rng(7)
    layout = tuple({"name": d.name, "kind": d.kind, "masters": list(d.masters),
                    "wires": list(d.wires), "motors": list(d.motors)} for d in described)
    sent = np.zeros((ticks, len(motors)))
    with Recorder.open(path, recording_name="test session", **open_kw) as rec, \
            open_bus("sim", seed=3) as bus, MotorUnitDriver(bus, unit) as driver:
        blocks = {d.name: ModuleBlocks.open(rec, d.name, d.masters, d.wires, truth=True,
                                            units=d.units) for d in described}
        motor_blocks = MotorBlocks.open(rec, motors)
        loop = loop_block(rec)
        rec.layout(layout, motors)
        arm = mods[arm_name]
        arm_strips = shapes.strips(arm.body.point_names, arm.body.links)
        for n in blocks:
            rec.event(0.0, f"attach {n}")
        state = None
        q_true = {n: mods[n].body.calibration.q0.copy() for n in blocks}
        last = time.perf_counter()
        for k in range(ticks):
            t0 = time.perf_counter()
            t_s = k / RATE_HZ
            if _state_at(t_s) != state:
                state = _state_at(t_s)
                for n in blocks:
                    rec.state(t_s, n, state)
                rec.event(t_s, f"state {state}", "INFO")
                if state == "CALIBRATE":
                    rec.event(t_s, "refused: CONTROL before CALIBRATE finished", "WARN")
            torques = np.zeros(len(motors))
            for d in described:
                n, units, mo = d.name, d.units, d.motors
                m, b = mods[n], blocks[n]
                lo, hi = m.body.q_lo, m.body.q_hi
                mid, half = (lo + hi) / 2, (hi - lo) / 2
                phase = np.arange(len(lo))
                q_ref = mid + 0.6 * half * np.sin(2 * math.pi * 0.5 * t_s + phase) \
                    if state == "CONTROL" else m.body.calibration.q0
                q_true[n] += (q_ref - q_true[n]) * (1.0 - math.exp(-1.0 / (0.15 * RATE_HZ)))
                q_hat = q_true[n] + rng.normal(0.0, 0.002 * half)
                (h_hat,) = m["H"](q_hat)
                (h_true,) = m["H"](q_true[n])
                f_ref = 20.0 + 10.0 * np.sin(2 * math.pi * 0.3 * t_s + np.arange(len(h_hat)))
                b.q_ref.set(q_ref)
                b.q_hat.set(q_hat)
                b.q_true.set(q_true[n])
                b.units.set(np.repeat(q_true[n], [len(j) for j in units.values()])
                            + rng.normal(0.0, 0.01 * half.mean(), b.units.row.size))
                b.H_qhat.set(h_hat.ravel())
                b.dl_meas.set(h_true.ravel() + rng.normal(0.0, 1e-5, h_true.size))
                b.f_ref.set(f_ref)
                b.f_meas.set(f_ref + rng.normal(0.0, 0.5, f_ref.size))
                b.estimator.set((1e-9 * (1 + rng.random()), 3.0, 1.0))
                b.qp.set((0.01 * rng.random(), 1.0))
                for i, name in enumerate(mo):
                    j = motors.index(name)
                    torques[j] = signs[j] * radius * f_ref[i] if state == "CONTROL" else 0.0
            result = driver.tick_torques(torques)
            sent[k] = np.clip(torques, -unit.torque_peak_nm, unit.torque_peak_nm)
            fb = result.feedback
            motor_blocks.torque_cmd.set(torques)
            motor_blocks.torque_meas.set([f.torque_nm for f in fb])
            motor_blocks.angle.set([f.position_rad for f in fb])
            motor_blocks.velocity.set([f.velocity_rad_s for f in fb])
            motor_blocks.temperature.set([f.temperature_c for f in fb])
            if k % round(RATE_HZ / 30) == 0:
                (p_hat,) = arm["points"](blocks[arm_name].q_hat.row)
                (p_true,) = arm["points"](blocks[arm_name].q_true.row)
                rec.points3d(t_s, paths.drawing(arm_name), p_hat, arm_strips)
                rec.points3d(t_s, paths.drawing(arm_name, truth=True), p_true, arm_strips)
            now = time.perf_counter()
            loop.set(((now - t0) * 1e6, (now - last) * 1e6))
            last = now
            rec.end_tick(t_s)
        drawings = [paths.drawing(arm_name), paths.drawing(arm_name, truth=True)]
        scalar = []
        for b in [*blocks.values(), motor_blocks]:
            for name in b.__dataclass_fields__:
                block = getattr(b, name)
                if block is not None:
                    scalar += block.paths
        scalar += loop.paths
    for m in mods.values():
        m.close()
    return Session(path, ticks, tuple(scalar), layout, motors, tuple(drawings), sent)
