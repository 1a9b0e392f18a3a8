"""The MuJoCo plant behind "dwd-sim": the motor-unit with whatever is attached, as physics.

`MujocoPlant` implements `dwd_sim.plant.MotorPlant` (the firmware's hook):
every motor runs the firmware's MIT law as its rotor actuator (`dwd_sim.rotors`, evaluated by
MuJoCo every physics step); an engaged rotor winds its Wire Detach Unit
pulley through a near-rigid feature with a little play; the wound length
stretches an elastic, pull-only wire that pulls the module's joints through
MuJoCo's own tendon kinematics. Nothing here evaluates the controller's model:
the continuum arm's units and the fingers move one by one, so the
estimator's equal-angle assumption is a real model error.

Rates: physics every `physics.timestep_s`; every `physics.update_period_s`
the plant refreshes what MuJoCo cannot compute itself (the torque-speed line,
the wire's stiffness from its free length, the WDU friction from the
tension, the features' winding curve, engagement). Both are fixed, whatever
period the host advances the plant by.

Conventions: motor angles are the output shaft's, multi-turn, in the motor's
own direction. A motor with manifest `sign` s winds its wire when s·θ grows:
the wound length is x = r·s·Δθ (plus radius growth), which shortens the free
wire, as the paper's l = -rθ does in the control side's coordinates.

Plug in: `SimBus(plant="mujoco", sim_config=..., generated=...)`, or
`SimBus(plant_factory=plant_factory(arm="rigid_arm", ...))`. The operator's
hands and the ground truth are `bus.world` (`dwd_sim.world.SimWorld`); the
controller sees only CAN frames.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from dwd_sim import as_built
from dwd_sim.assembly import ARM, EE, Layout, ModuleFiles, compose
from dwd_sim.couplings import Couplings
from dwd_sim.plant import MitLaw, PlantFactory
from dwd_sim.plant_faults import PlantFaults
from dwd_sim.rotors import Rotors
from dwd_sim.scene import place_objects
from dwd_sim.sim_config import SimConfig, as_built_robot
from dwd_sim.truth import Truth, TruthIndex
from dwd_sim.wire_paths import WirePaths
from runtime.core.errors import ConfigError, RefusedCommand

log = logging.getLogger(__name__)


class MujocoPlant:
    """The simulated robot; arrays are indexed like the unit's `motor_ids`."""

    def __init__(self, cfg: SimConfig, motor_unit: ModuleFiles, generated: Path,
                 order: np.ndarray, rng: np.random.Generator) -> None:
        cfg = as_built.effective(cfg)  # the robot as built: its latency and radius growth
        self.cfg, self.motor_unit, self.generated, self.rng = cfg, motor_unit, generated, rng
        self._order = order  # motor_ids index -> manifest motor index
        self.rotors = Rotors(cfg, cfg.motor.torque_limit_nm
                             or float(motor_unit.params["torque_peak_nm"]), order)
        self.couplings = Couplings(cfg, float(motor_unit.params["winding_radius_m"]), rng)
        self._free: dict[str, float] = {}  # path -> the wire's unstretched length of its tendon
        self._chunk_steps = round(cfg.update_period_s / cfg.timestep_s)
        self._period_step = 0  # physics steps into the current update period
        self._positions_at = -1.0  # simulated time of the positions last brought up to date
        self._carry_s = 0.0
        self._wall0: float | None = None
        self._sim0 = 0.0
        self._placed = False
        self.faults = PlantFaults()  # loads a test's hand puts on the robot (plant_faults)
        self.model: mujoco.MjModel
        self.data: mujoco.MjData
        self.layout: Layout
        self.paths: WirePaths
        self.truth_index: TruthIndex

    @classmethod
    def create(cls, cfg: SimConfig, generated: str | Path, motor_ids: tuple[int, ...],
               rng: np.random.Generator, *, arm: str | None = None,
               end_effector: str | None = None) -> MujocoPlant:
        """A plant for the unit's CAN ids, with `arm` and `end_effector` attached (unengaged)."""
        generated = Path(generated)
        mu = ModuleFiles.read(generated, "motor_unit")
        ids = [int(m["can_id"]) for m in mu.params["motors"]]
        missing = [i for i in motor_ids if i not in ids]
        if missing:
            raise ConfigError(f"dwd-sim: CAN ids {missing} are not motors of the motor-unit "
                              f"manifest (its motors have ids {ids})")
        plant = cls(cfg, mu, generated, np.array([ids.index(i) for i in motor_ids]), rng)
        spread = cfg.motor.initial_angle_spread_rad
        plant._recompose(None if arm is None else ModuleFiles.read(generated, arm),
                         None if end_effector is None else ModuleFiles.read(generated,
                                                                             end_effector),
                         rotor_rad=rng.uniform(-spread, spread, len(motor_ids)))
        plant.rotors.sample()
        return plant

    @property
    def velocity_noise_rad_s(self) -> float:
        """The firmware's velocity noise, from this plant's sim config (the unit reads it)."""
        return self.cfg.motor.velocity_noise_rad_s

    # ------------------------------------------------------------------ MotorPlant

    def motor_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Encoder angle (quantised, `feedback_latency_s` old) and velocity of every motor."""
        return self.rotors.state()

    def apply_law(self, law: MitLaw) -> None:
        self.rotors.apply(law)

    def apply_torques(self, torque_nm: np.ndarray) -> None:
        """Pure torques until the next command (a bench without firmware: tests, benchmarks)."""
        self.apply_law(MitLaw.torques(torque_nm))

    def advance(self, dt_s: float) -> None:
        """Integrate `dt_s` in whole physics steps (a remainder carries over to the next call).

        Update periods run on their own schedule in simulated time, across advance
        calls. The shaft is sampled at the end and at the step boundary before
        `feedback_latency_s` earlier, which the next reply's encoder reading needs.
        """
        if self._wall0 is None:
            self._wall0, self._sim0 = time.monotonic(), self.data.time
        h, chunk = self.cfg.timestep_s, self._chunk_steps
        steps = int((dt_s + self._carry_s) / h + 1e-9)
        self._carry_s = dt_s + self._carry_s - steps * h
        early = steps - min(self.rotors.latency_steps, steps)
        done = 0
        while done < steps:
            if self._period_step == 0:
                self._refresh()
            n = min(chunk - self._period_step, steps - done)
            if done < early < done + n:
                n = early - done
            mujoco.mj_step(self.model, self.data, n)
            done += n
            self._period_step += n
            if done == early and early < steps:
                self.rotors.sample()
            if self._period_step == chunk:
                self._period_step = 0
                self.couplings.check(self.model, self.data, self.layout)
                self.rotors.heat(chunk * h)
        if steps:
            self.rotors.sample()

    # ------------------------------------------------------------------ composition

    @property
    def arm(self) -> str | None:
        return None if self.layout.arm is None else self.layout.arm.name

    @property
    def end_effector(self) -> str | None:
        return None if self.layout.ee is None else self.layout.ee.name

    def build_for(self, change: str, module: str) -> Built | None:
        """The assembly after `change` ("attach" or "detach") of `module`, compiled without
        touching this plant, or None if the change would be refused (it then says why).

        MuJoCo's compiler is the slow part of a change (10-30 ms): a hand calls this before
        it takes `plant_lock`, so the firmware keeps answering meanwhile (it still waits out
        the compiler's own holds on the interpreter, a few ms each)."""
        try:
            if change == "attach":
                target = self._after_attach(module)
            elif module == self.end_effector:
                target = self._after_detach("end_effector")
            elif module == self.arm and self.end_effector is None:
                target = self._after_detach("arm")
            else:
                return None
        except (RefusedCommand, ConfigError, OSError):  # the change says it, under the lock
            return None
        model, layout = compose(self.cfg, self.motor_unit, *target)
        return Built(target, model, layout, mujoco.MjData(model))

    def attach(self, module: str, built: Built | None = None) -> None:
        """Put a module on: an arm on the motor-arm detacher, an end-effector on the arm
        (`built`: the assembly `build_for` compiled, if it still fits)."""
        self._recompose(*self._after_attach(module), built=built)
        log.info("sim: attached %s at t=%.3f s", module, self.data.time)

    def detach(self, kind: str, built: Built | None = None) -> None:
        """Take off the end-effector ("end_effector") or the arm with anything on it ("arm")."""
        self._recompose(*self._after_detach(kind), built=built)
        log.info("sim: detached the %s at t=%.3f s", kind, self.data.time)

    def _after_attach(self, module: str) -> tuple[ModuleFiles | None, ModuleFiles | None]:
        """(arm, end-effector) once `module` is on, or why it cannot go on."""
        files = ModuleFiles.read(self.generated, module)
        if files.kind == "arm":
            if self.layout.arm is not None:
                raise RefusedCommand(f"{self.arm} is attached; detach it before attaching "
                                     f"{module}")
            return files, None
        if files.kind == "end_effector":
            if self.layout.arm is None:
                raise RefusedCommand(f"{module} mounts on an arm's arm-ee detacher; attach an "
                                     "arm first")
            if self.layout.ee is not None:
                raise RefusedCommand(f"{self.end_effector} is attached; detach it first")
            return self.layout.arm, files
        raise RefusedCommand(f"{module} is a {files.kind}; only arms and end-effectors attach")

    def _after_detach(self, kind: str) -> tuple[ModuleFiles | None, ModuleFiles | None]:
        """(arm, end-effector) once the `kind` is off, or why nothing comes off."""
        if kind not in ("arm", "end_effector"):
            raise ValueError(f"detach 'arm' or 'end_effector', not {kind!r}")
        if kind == "end_effector" and self.layout.ee is not None:
            return self.layout.arm, None
        if kind == "arm" and self.layout.arm is not None:
            return None, None
        raise RefusedCommand(f"nothing to detach: no {kind.replace('_', '-')} attached")

    def engage_all(self) -> None:
        """Engage every feature now, as if ATTACH had finished (tests and benchmarks only)."""
        self.couplings.engage_all(self.model, self.data, self.layout)

    def engage(self, *names: str) -> None:
        """Engage these features now ("engage_s0", "engage_ee"; tests and benchmarks only)."""
        self.couplings.engage_all(self.model, self.data, self.layout, names)

    def place_objects(self) -> None:
        """Put every object where the gripper's grasp site is at the object's arm pose."""
        place_objects(self.model, self.data, self.cfg.objects, self.arm, self.end_effector,
                      follow=self.cfg.as_built is not None)
        self._placed = True

    # ------------------------------------------------------------------ truth

    def truth(self) -> Truth:
        """Ground truth now, in the manifests' orders (`dwd_sim.truth`).

        Positions (joints, H, objects, points) are brought to the current state
        first; forces and contacts are MuJoCo's from the start of the last step.
        """
        self._positions_now()
        temperature = np.full(len(self.layout.motors), self.cfg.motor.thermal.ambient_c)
        temperature[self._order] = self.rotors.temperature_c
        engaged = {name: f.engaged for name, f in self.couplings.features.items()}
        return self.truth_index.read(self.model, self.data, self.wire_tension_n(), engaged,
                                     temperature)

    def points(self, module: str) -> np.ndarray:
        """True 3×n positions of the module's generated `points`, in its frame (dearer: ~30 Hz)."""
        self._positions_now()
        return self.truth_index.points(self.data, module)

    def _positions_now(self) -> None:
        """Body and site positions of the current qpos (mj_step leaves the step's start).

        Harmless between steps: every step recomputes them from qpos first.
        """
        if self._positions_at != self.data.time:
            mujoco.mj_kinematics(self.model, self.data)
            self._positions_at = self.data.time

    def wire_tension_n(self) -> np.ndarray:
        """Tension through every path's pulley; a Bowden path carries its gripper's, if engaged."""
        return self.paths.tension(self.data, self.couplings.engaged("engage_ee"))

    def motor_temperature_c(self) -> np.ndarray:
        """Winding temperature from I²R heating (firmware may report it instead of its own)."""
        return self.rotors.temperature_c.copy()

    def realtime_lag_s(self) -> float:
        """Wall-clock time since the first advance minus simulated time (real-time mode)."""
        if self._wall0 is None:
            return 0.0
        return (time.monotonic() - self._wall0) - (self.data.time - self._sim0)

    # ------------------------------------------------------------------ internals

    def _recompose(self, arm: ModuleFiles | None, ee: ModuleFiles | None,
                   rotor_rad: np.ndarray | None = None, built: Built | None = None) -> None:
        """Compile the new assembly (or take the one `build_for` compiled for it) and carry
        over what stays: joints, wires, couplings."""
        old = getattr(self, "model", None)
        if built is not None and built.fits(arm, ee):
            model, layout, data = built.model, built.layout, built.data
        else:
            model, layout = compose(self.cfg, self.motor_unit, arm, ee)
            data = mujoco.MjData(model)
        if old is not None:
            _copy_state(old, self.data, model, data)
        self.model, self.data, self.layout = model, data, layout
        self.rotors.bind(model, data, layout.motors, rotor_rad)
        mujoco.mj_forward(model, data)
        self.paths = paths = WirePaths(self.cfg, model, layout)
        length = paths.tendon_length(data)
        free = {}
        for k, i in enumerate(paths.wired):  # a fresh wire hangs a little slack
            name = paths.names[i]
            free[name] = self._free.get(name, float(length[k]) + self.cfg.wire.slack_at_attach_m
                                        + as_built.length_offset_m(self.cfg, as_built.wire_name(
                                            layout, paths.module_wire[k])))
        self._free = free
        paths.set_free(model, np.array([free[paths.names[i]] for i in paths.wired]))
        self.couplings.sync(model, data, layout)
        self.rotors.write()
        if ee is not None and (self.cfg.replace_objects_on_attach or not self._placed):
            self.place_objects()
        self.truth_index = TruthIndex(model, layout, paths, self.motor_unit)
        self.faults.apply(model, data)
        self._refresh()
        mujoco.mj_forward(model, data)
        self._positions_at = -1.0

    def _refresh(self) -> None:
        """Every update period: the torque-speed line, the wires' stiffness and WDU friction."""
        m, d = self.model, self.data
        self.rotors.speed_line(force=False)
        self.couplings.relinearise(m, d)
        self.paths.refresh_stiffness(d)
        self.paths.refresh_friction(m, d, self.couplings, self.layout, self.paths.tension_list(
            d, self.couplings.engaged("engage_ee")))


@dataclass(frozen=True)
class Built:
    """An assembly compiled ahead of the change that needs it (`MujocoPlant.build_for`)."""

    modules: tuple[ModuleFiles | None, ModuleFiles | None]  # (arm, end-effector)
    model: mujoco.MjModel
    layout: Layout
    data: mujoco.MjData

    def fits(self, arm: ModuleFiles | None, ee: ModuleFiles | None) -> bool:
        return tuple(None if f is None else f.name for f in self.modules) == (
            None if arm is None else arm.name, None if ee is None else ee.name)


def _copy_state(m0: mujoco.MjModel, d0: mujoco.MjData, m1: mujoco.MjModel,
                d1: mujoco.MjData) -> None:
    """Carry time and every joint that exists in both worlds over by name."""
    d1.time = d0.time
    d1.ctrl[:] = 0.0
    for j in range(m1.njnt):
        name = m1.joint(j).name
        try:
            j0 = m0.joint(name).id
        except KeyError:
            continue
        nq = {0: 7, 1: 4}.get(int(m1.jnt_type[j]), 1)
        nv = {0: 6, 1: 3}.get(int(m1.jnt_type[j]), 1)
        q0, q1 = m0.jnt_qposadr[j0], m1.jnt_qposadr[j]
        v0, v1 = m0.jnt_dofadr[j0], m1.jnt_dofadr[j]
        d1.qpos[q1:q1 + nq] = d0.qpos[q0:q0 + nq]
        d1.qvel[v1:v1 + nv] = d0.qvel[v0:v0 + nv]


def plant_factory(*, arm: str | None = None, end_effector: str | None = None,
                  config: SimConfig | str | Path | None = None,
                  generated: str | Path = "generated",
                  as_built: int | str | None = None,
                  run_seed: int | None = None) -> PlantFactory:
    """A `PlantFactory` for `SimBus(plant_factory=...)`: this assembly, this sim config.

    `as_built`: a robot seed, "none" (the exact model) or None (the config's choice, else
    `run_seed`'s robot: `SimConfig.load`).
    """
    cfg = (as_built_robot(config, as_built) if isinstance(config, SimConfig)
           else SimConfig.load(config, as_built, run_seed))

    def make(motor_ids: tuple[int, ...], rng: np.random.Generator) -> MujocoPlant:
        return MujocoPlant.create(cfg, generated, motor_ids, rng, arm=arm,
                                  end_effector=end_effector)

    return make


__all__ = ["ARM", "EE", "MujocoPlant", "Truth", "plant_factory"]
