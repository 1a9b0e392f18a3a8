"""Bench procedures: the plant's physics measured as a user would measure the real robot.

Each function builds its own plant, drives its motors (pure torques, or the
firmware's ATTACH velocity law through the real driver) and reads only what a
test bench could read: the force gauge on the wire (the true tension), the
pulley's and the motor's encoders (wound length, shaft angle), the joint
angles (the AprilTags of the paper's tracking experiment). `dwd sim
characterise` prints these figures; the tests assert them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np

from dwd_sim.assembly import ModuleFiles, bowden_length_m, rest_model
from dwd_sim.mujoco_plant import MujocoPlant, plant_factory
from dwd_sim.sim_config import SimConfig
from runtime.motors.config import MotorUnitConfig
from runtime.motors.driver import MotorUnitDriver
from runtime.motors.events import DriveMode, MotorCommand

TICK_S = 0.001
RAMP_PEAK_N = 450.0  # the paper's Wire Detach Unit experiment: 0 → 450 → 0 N


class Bench:
    """A plant with one module attached (an end-effector on the arm `arm`), objects off."""

    def __init__(self, cfg: SimConfig, generated: Path, module: str, *, arm: str | None = None,
                 seed: int = 0, objects: bool = False) -> None:
        if not objects:
            cfg = dataclasses.replace(cfg, objects=())
        self.generated = Path(generated)
        files = ModuleFiles.read(self.generated, module)
        self.module = module
        ee = module if files.kind == "end_effector" else None
        mu = ModuleFiles.read(self.generated, "motor_unit")
        ids = tuple(int(m["can_id"]) for m in mu.params["motors"])
        self.plant = MujocoPlant.create(cfg, self.generated, ids, np.random.default_rng(seed),
                                        arm=arm if ee else module, end_effector=ee)
        unit = MotorUnitConfig.from_params(self.plant.motor_unit.params)
        self.unit = unit
        self.sign = np.array([m.sign for m in unit.motors], dtype=float)
        self.radius_m = unit.winding_radius_m
        names = self.plant.truth().module(module).names
        self.wire_motor = [next(k for k, m in enumerate(unit.motors) if m.name == w)
                           for w in names.wire_motor]
        self.names = names

    def hold(self, tension_n: np.ndarray, seconds: float,
             each: Callable[[], None] | None = None) -> None:
        """Motor torques for these wire tensions (per motor, winding-positive) for a while."""
        torque = self.sign * self.radius_m * np.asarray(tension_n, dtype=float)
        for _ in range(round(seconds / TICK_S)):
            self.plant.apply_torques(torque)
            self.plant.advance(TICK_S)
            if each is not None:
                each()

    def tensions(self, per_wire: dict[int, float]) -> np.ndarray:
        """Per motor: wire index → tension for this module's wires, 0 elsewhere."""
        out = np.zeros(len(self.sign))
        for w, t in per_wire.items():
            out[self.wire_motor[w]] = t
        return out


def feature_travel_mm(cfg: SimConfig, generated: Path, module: str, wire: int = 0,
                      arm: str | None = None,
                      load_n: float = RAMP_PEAK_N) -> tuple[float, float]:
    """Motor-to-pulley travel across an engaged feature from a slack wire to `load_n`.

    Measured as the drive's winding angle minus the pulley's (each from its own
    encoder), times the pulley radius: the feature's compliance plus any play
    taken up. An end-effector's path: across its arm-ee feature. Returns (mm, the
    gauge's tension at the end, N).
    """
    b = Bench(cfg, generated, module, arm=arm)
    p = b.plant
    p.engage_all()
    b.hold(np.zeros(4), 0.2)
    name = "engage_" + b.names.wire_path[wire]
    before = p.couplings.relative(p.model, p.data, p.layout, name)[0]
    b.hold(b.tensions({wire: load_n}), 0.8)
    after = p.couplings.relative(p.model, p.data, p.layout, name)[0]
    tension = float(p.truth().module(module).wire_tension_n[wire])
    return abs(after - before) * b.radius_m * 1e3, tension


def feature_play_rad(cfg: SimConfig, generated: Path, module: str, wire: int = 0) -> float:
    """How far the motor turns back, wire slack, before its pulley moves: the feature's play.

    The wire must hang slack (a tension above the pulley's friction would pull the
    pulley after the motor): give the plant `wire.slack_at_attach_m` enough.
    """
    b = Bench(cfg, generated, module)
    b.plant.engage_all()
    b.hold(np.zeros(4), 0.1)
    p = b.plant
    k = b.wire_motor[wire]
    spool = p.paths.spool_q[p.paths.index[b.names.wire_path[wire]]]
    x0, theta0 = float(p.data.qpos[spool]), float(p.truth().motor_angle_rad[k])
    speed = np.zeros(4)
    speed[k] = -b.sign[k] * 0.05  # unwinding, slowly
    for _ in range(4000):
        _, velocity = p.motor_state()
        torque = np.zeros(4)
        torque[k] = 0.2 * (speed[k] - velocity[k]) + (-b.sign[k]) * 0.05  # and past the stiction
        p.apply_torques(torque)
        p.advance(TICK_S)
        if abs(float(p.data.qpos[spool]) - x0) > 1e-6:
            break
    return abs(float(p.truth().motor_angle_rad[k]) - theta0)


@dataclass(frozen=True)
class Stretch:
    """One path loaded at two static tensions: what a bench's gauge and encoders read."""

    stretch_m: float                 # Δ(wound + H): wire wound beyond what the path took
    tension_n: tuple[float, float]   # the gauge at each load
    wire_length_m: tuple[float, float]  # the path's H(q) at each load (joint angles → H)

    def ratio(self, ea_n: float, outside_m: float) -> float:
        """Measured over expected: the change of F·L/EA, L = outside (relay, Bowden) + H."""
        (f0, f1), (h0, h1) = self.tension_n, self.wire_length_m
        return self.stretch_m / ((f1 * (outside_m + h1) - f0 * (outside_m + h0)) / ea_n)


def wire_stretch(cfg: SimConfig, generated: Path, module: str, wire: int,
                 arm: str | None = None, low_n: float = 10.0, high_n: float = 110.0) -> Stretch:
    """A path's stretch between two static loads (so no slack-to-taut transition counts)."""
    b = Bench(cfg, generated, module, arm=arm)
    p = b.plant
    p.engage_all()
    path = p.paths.index[b.names.wire_path[wire]]
    reads = []
    for load in (low_n, high_n):
        b.hold(b.tensions({wire: load}), 1.5)
        truth = p.truth()
        m = truth.module(module)
        reads.append((float(truth.path_wound_m[path]), float(m.wire_tension_n[wire]),
                      float(m.wire_length_m[wire])))
    (x0, f0, h0), (x1, f1, h1) = reads
    return Stretch((x1 + h1) - (x0 + h0), (f0, f1), (h0, h1))


def outside_length_m(cfg: SimConfig, generated: Path, module: str, arm: str | None) -> float:
    """Free wire outside the module's routing: the relay, and for an end-effector the Bowden."""
    if arm is None:
        return cfg.wire.relay_length_m
    rest, rest_data = rest_model(ModuleFiles.read(Path(generated), arm))
    return cfg.wire.relay_length_m + bowden_length_m(cfg, rest, rest_data)


def friction_band_n(cfg: SimConfig, generated: Path, module: str, wire: int,
                    cycle_s: float) -> float:
    """Half-width of the input-output tension loop over a 0 → 450 → 0 N cycle, averaged.

    The paper's bench: one engaged Wire Detach Unit, its wire held (here: the
    arm against its stops), input = motor torque / r, output = the gauge. The
    loop's half-width (falling branch minus rising, halved) is averaged over
    inputs from 10 % to 90 % of the peak, where it is the friction itself.
    """
    b = Bench(cfg, generated, module)
    b.plant.engage_all()
    b.hold(b.tensions({wire: 10.0}), 1.0)
    path = b.plant.paths.index[b.names.wire_path[wire]]
    steps = round(cycle_s / 2 / TICK_S)
    rise_in, rise_out, fall_in, fall_out = [], [], [], []
    for k in range(2 * steps):
        f_in = RAMP_PEAK_N * (k / steps if k < steps else 2 - k / steps)
        b.hold(b.tensions({wire: f_in}), TICK_S)
        out = float(b.plant.wire_tension_n()[path])
        (rise_in if k < steps else fall_in).append(f_in)
        (rise_out if k < steps else fall_out).append(out)
    grid = np.linspace(0.1 * RAMP_PEAK_N, 0.9 * RAMP_PEAK_N, 81)
    rising = np.interp(grid, rise_in, rise_out)
    falling = np.interp(grid, fall_in[::-1], fall_out[::-1])
    return float(np.mean(falling - rising) / 2)


def engage_time_s(cfg: SimConfig, generated: Path, arm: str, ee: str | None = None,
                  speed_rad_s: float = 0.5, tick_s: float = 0.002, seed: int = 0,
                  timeout_s: float = 40.0) -> float:
    """ATTACH through the driver: seconds until every feature of one detacher has caught.

    `ee` None: the arm's motor-arm detacher (its paths start unengaged); else the
    arm's features are engaged first and the end-effector's arm-ee detacher is timed.
    Each motor gets the ATTACH velocity command in its winding direction.
    """
    cfg = dataclasses.replace(cfg, objects=())
    factory = plant_factory(arm=arm, end_effector=ee, config=cfg, generated=generated)
    with can.Bus(interface="dwd-sim-inproc", channel=f"measure-engage-{seed}", clock="lockstep",
                 seed=seed, tick_s=tick_s, plant_factory=factory, ignore_config=True) as bus:
        plant: MujocoPlant = bus.unit.plant
        unit = MotorUnitConfig.from_params(plant.motor_unit.params)
        names = ["engage_ee"] if ee else [n for n, c in plant.layout.couplings.items()
                                         if c[0] == "motor_arm"]
        if ee:
            plant.engage(*(n for n in plant.layout.couplings if n != "engage_ee"))
        commands = [MotorCommand.for_mode(DriveMode.ATTACH, velocity_rad_s=m.sign * speed_rad_s)
                    for m in unit.motors]
        with MotorUnitDriver(bus, unit) as driver:
            start = bus.unit.time_s
            while bus.unit.time_s - start < timeout_s:
                driver.tick(commands)
                if all(plant.couplings.engaged(n) for n in names):
                    return bus.unit.time_s - start
    return math.inf


def calibration_error(cfg: SimConfig, generated: Path, module: str,
                      arm: str | None = None, displace_n: float | None = 30.0) -> np.ndarray:
    """|q_master − q0| per master after the module's own calibration (rad or m).

    As the runtime's CALIBRATE does it: every path engaged; the module first
    pulled off its pose by `displace_n` on its first wire for 0.5 s (None: from
    the pose it was attached in); then each wire at its declared
    `calibration.tension_n` for `settle_s` + 0.5 s. An end-effector's arm holds
    its own calibration tensions meanwhile. Read from the truth, per master.
    """
    b = Bench(cfg, generated, module, arm=arm)
    b.plant.engage_all()
    files = ModuleFiles.read(b.generated, module)
    cal = files.params["calibration"]
    tension = b.tensions(dict(enumerate(cal["tension_n"])))
    if files.kind == "end_effector":
        host = ModuleFiles.read(b.generated, b.plant.arm)
        hb = b.plant.truth().module(host.name).names
        for w, t in enumerate(host.params["calibration"]["tension_n"]):
            tension[next(k for k, m in enumerate(b.unit.motors) if m.name == hb.wire_motor[w])] = t
    if displace_n is not None:
        away = tension.copy()
        away[b.wire_motor[0]] = displace_n
        b.hold(away, 0.5)
    b.hold(tension, float(cal["settle_s"]) + 0.5)
    return np.abs(b.plant.truth().module(module).q_master - np.array(cal["q0"]))
