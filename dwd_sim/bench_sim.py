"""`dwd bench sim`: how much faster than real time the simulated robot runs, in lock-step.

Each assembly runs with a 1 kHz control tick: every tick four type-1 torque
commands reach the simulated RS00 firmware, which answers, and the MuJoCo
plant advances one tick (two physics steps at the default 2 kHz). The
couplings are engaged up front (ATTACH is not what is timed) and the wires
carry tensions of 15 ± 8 N, so arm and gripper move. Three figures, each
simulated time over wall-clock time:

- `realtime_factor`: the simulator, firmware and plant (`SimUnit` fed the
  frames a host would send): what the simulated robot costs per second.
- `with_driver_realtime_factor`: the whole lock-step loop as the runtime runs
  it, the motor-unit driver on a `dwd-sim` python-can bus (adds the host's
  side of a tick, which `dwd bench bus` times on its own).
- `plant_realtime_factor`: the plant alone.

`realtime_factor_cpu` is the first figure over this process's CPU time
instead of the wall clock: what the simulated robot costs on a core of its
own, which a machine shared with other jobs does not show in wall-clock time.
The controller's compute is not included (`dwd bench compute`).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np

from dwd_sim import as_built
from dwd_sim.assembly import ModuleFiles
from dwd_sim.mujoco_plant import MujocoPlant, plant_factory
from dwd_sim.sim_config import SimConfig
from dwd_sim.sim_unit import SimUnit
from runtime.core.errors import StaleModuleError
from runtime.motors import protocol as p
from runtime.motors.config import MotorUnitConfig
from runtime.motors.driver import MotorUnitDriver

TICK_S = 0.001


def generated_modules(generated: Path) -> tuple[list[str], list[str]]:
    """(arms, end-effectors) generated in the folder, by name."""
    arms, ees = [], []
    for manifest in sorted(Path(generated).glob("*/manifest.json")):
        files = ModuleFiles.read(generated, manifest.parent.name)
        if files.kind == "arm":
            arms.append(files.name)
        elif files.kind == "end_effector":
            ees.append(files.name)
    if not arms or not ees:
        raise StaleModuleError(f"{generated}/: needs a generated arm and end-effector; "
                               "run `make generate`")
    return arms, ees


def assemblies(generated: Path) -> list[tuple[str, str]]:
    """Every arm with an end-effector on it (taken in turn), so each module is timed."""
    arms, ees = generated_modules(generated)
    n = max(len(arms), len(ees))
    return [(arms[k % len(arms)], ees[k % len(ees)]) for k in range(n)]


def _torques(k: int, signs: np.ndarray, radius_m: float) -> np.ndarray:
    """Wire tensions of 15 ± 8 N at 0.5 Hz, out of phase, as motor torques."""
    t = k * TICK_S
    tension = 15.0 + 8.0 * np.sin(2 * math.pi * 0.5 * t + np.arange(len(signs)))
    return signs * radius_m * tension


def _median_rtf(tick: Callable[[int], object], ticks: int) -> tuple[float, float]:
    """Real-time factor of `tick(k)` for k in range(ticks), the median over 1 s segments,
    over wall-clock and over CPU time.

    The median keeps a moment of load from another process out of the figure.
    """
    segment = round(1.0 / TICK_S)
    wall, cpu = [], []
    for first in range(0, ticks, segment):
        last = min(first + segment, ticks)
        start, start_cpu = time.perf_counter(), time.process_time()
        for k in range(first, last):
            tick(k)
        simulated = (last - first) * TICK_S
        wall.append(simulated / (time.perf_counter() - start))
        cpu.append(simulated / max(time.process_time() - start_cpu, 1e-9))
    return round(statistics.median(wall), 2), round(statistics.median(cpu), 2)


def run(arm: str, ee: str, seconds: float, cfg: SimConfig, generated: Path) -> dict[str, float]:
    """Time one assembly three ways; the figures `--json` prints."""
    mu = ModuleFiles.read(generated, "motor_unit")
    unit = MotorUnitConfig.from_params(mu.params)
    ids = tuple(m.can_id for m in unit.motors)
    signs = np.array([m.sign for m in unit.motors], dtype=float)
    radius = float(mu.params["winding_radius_m"])
    ticks = round(seconds / TICK_S)
    torques = [_torques(k, signs, radius) for k in range(ticks)]
    factory = plant_factory(arm=arm, end_effector=ee, config=cfg, generated=generated)

    sim = SimUnit(ids, host_id=unit.host_id, seed=0, tick_s=TICK_S, plant_factory=factory)
    sim.plant.engage_all()
    for m in unit.motors:
        sim.receive(p.enable(m.can_id, unit.host_id))
    frames = [[p.operation_control(m.can_id, m.ranges, torque_nm=float(t))
               for m, t in zip(unit.motors, tq, strict=True)] for tq in torques]
    def simulator(k: int) -> None:
        for frame in frames[k]:
            sim.receive(frame)

    sim_rtf, sim_cpu = _median_rtf(simulator, ticks)
    if abs(sim.time_s - ticks * TICK_S) > 1e-6:
        raise RuntimeError(f"lock-step ran {sim.time_s} s, not {ticks * TICK_S} s")

    with can.Bus(interface="dwd-sim-inproc", channel="dwd-bench-sim", clock="lockstep", seed=0,
                 tick_s=TICK_S, motor_ids=ids, host_id=unit.host_id, plant_factory=factory,
                 ignore_config=True) as bus:
        bus.unit.plant.engage_all()
        with MotorUnitDriver(bus, unit) as driver:
            bus_rtf, _ = _median_rtf(lambda k: driver.tick_torques(torques[k].tolist()), ticks)

    alone = MujocoPlant.create(cfg, generated, ids, np.random.default_rng(0), arm=arm,
                               end_effector=ee)
    alone.engage_all()

    def plant(k: int) -> None:
        alone.apply_torques(torques[k])
        alone.advance(TICK_S)

    plant_rtf, _ = _median_rtf(plant, ticks)
    simulated = ticks * TICK_S
    return {"realtime_factor": sim_rtf, "realtime_factor_cpu": sim_cpu,
            "with_driver_realtime_factor": bus_rtf,
            "plant_realtime_factor": plant_rtf,
            "control_hz": round(1.0 / TICK_S), "physics_hz": round(1.0 / cfg.timestep_s),
            "simulated_s": round(simulated, 3), "dof": int(alone.model.nv)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="dwd bench sim",
                                 description="Real-time factor of the simulated robot in "
                                             "lock-step with a 1 kHz control tick.")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per assembly")
    ap.add_argument("--sim-config", type=Path, help="sim YAML overriding the defaults key by key")
    ap.add_argument("--generated", type=Path, default=Path("generated"),
                    help="generated modules folder (default: generated)")
    as_built.add_arguments(ap)
    args = ap.parse_args(argv)
    cfg = SimConfig.load(args.sim_config, as_built.chosen(args))
    results = {f"{arm}+{ee}": run(arm, ee, args.seconds, cfg, args.generated)
               for arm, ee in assemblies(args.generated)}
    if args.json:
        print(json.dumps({"assemblies": results}, indent=1))
    else:
        for name, r in results.items():
            print(f"{name:38s} {r['realtime_factor']:6.2f}x real time (firmware + plant; "
                  f"{r['realtime_factor_cpu']:.2f}x per CPU second); "
                  f"{r['with_driver_realtime_factor']:.2f}x with the driver; "
                  f"{r['plant_realtime_factor']:.2f}x plant alone ({r['dof']} dof, physics "
                  f"{r['physics_hz']} Hz, control {r['control_hz']} Hz)")
    return 0
