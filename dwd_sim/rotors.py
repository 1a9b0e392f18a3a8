"""The motor-unit's rotors in MuJoCo: what the firmware's law drives and its encoder reads.

Apart from the assembly (`mujoco_plant`), because this side only meets the
physics through the rotor joints and their actuators, and it is the hot path:
each host tick writes the MIT law (only what changed), each physics step the
actuator evaluates it, and the encoder's samples are kept for a reply
`motor.feedback_latency_s` old. Plain floats where numpy's per-call cost
would dominate four motors.
"""

from __future__ import annotations

import math
from collections import deque

import mujoco
import numpy as np

from dwd_sim.plant import MitLaw
from dwd_sim.sim_config import SimConfig

THERMAL_STEP_S = 0.01  # the winding's time constant is minutes: integrate it at 100 Hz
SPEED_LINE_STEP = 0.01  # rad/s: below this change of speed the torque-speed cap stays put


class Rotors:
    """Every motor's rotor joint and actuator in the current world; arrays in `order`."""

    def __init__(self, cfg: SimConfig, limit_nm: float, order: np.ndarray) -> None:
        self.cfg, self._limit, self._order = cfg, limit_nm, order
        n = len(order)
        self.law = MitLaw.torques([0.0] * n)
        self.temperature_c = np.full(n, cfg.motor.thermal.ambient_c)
        self._heat_s = 0.0
        counts = cfg.motor.encoder_counts_per_rev
        self._resolution = None if counts is None else 2 * np.pi / counts
        #: physics steps from the latest sample the encoder reading may need back to
        self.latency_steps = math.ceil(cfg.motor.feedback_latency_s / cfg.timestep_s - 1e-9)
        self._samples: deque = deque(maxlen=256)
        self.model: mujoco.MjModel
        self.data: mujoco.MjData

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData, motors: tuple[str, ...],
             rotor_rad: np.ndarray | None = None) -> None:
        """Find the rotors in a newly composed world (`motors`: the manifest's names)."""
        self.model, self.data = model, data
        names = [motors[i] for i in self._order]
        self.qpos_adr = np.array([model.jnt_qposadr[model.joint(f"rotor_{n}").id]
                                  for n in names])
        self._rotor_v = np.array([model.jnt_dofadr[model.joint(f"rotor_{n}").id] for n in names])
        self._motor_act = np.array([model.actuator(f"motor_{n}").id for n in names])
        self._motor_act_list = self._motor_act.tolist()
        self._hot = list(zip(self._rotor_v.tolist(), self._motor_act_list, strict=True))
        self._qvel, self._forcerange = data.qvel, model.actuator_forcerange
        self._speed_at = [0.0] * len(names)
        if rotor_rad is not None:
            data.qpos[self.qpos_adr] = rotor_rad

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Encoder angle (quantised, `feedback_latency_s` old) and velocity of every motor.

        The state `feedback_latency_s` ago is interpolated between the samples taken
        at the physics steps around it. The velocity is the true one at that instant;
        the firmware adds its measurement noise and the protocol its uint16 quantisation.
        """
        due = self.data.time - self.cfg.motor.feedback_latency_s + 1e-12
        after = self._samples[-1]
        before = after
        for sample in reversed(self._samples):
            if sample[0] <= due:
                before = sample
                break
            after = sample
        if after[0] > before[0]:
            w = (due - before[0]) / (after[0] - before[0])
            angle = [a + w * (b - a) for a, b in zip(before[1], after[1], strict=True)]
            velocity = [a + w * (b - a) for a, b in zip(before[2], after[2], strict=True)]
        else:
            angle, velocity = before[1], before[2]
        res = self._resolution
        if res is not None:
            angle = [round(a / res) * res for a in angle]
        return np.array(angle), np.array(velocity)

    def apply(self, law: MitLaw) -> None:
        previous, self.law = self.law, law
        self.write(previous)

    def write(self, previous: MitLaw | None = None) -> None:
        """The firmware's law into the rotor actuators: ctrl = t0, bias = −kp·θ − kd·ω.

        Only what changed since `previous` is written (a host tick usually changes t0 only).
        """
        law, ctrl, bias = self.law, self.data.ctrl, self.model.actuator_biasprm
        acts = self._motor_act_list
        if previous is None or law.t0_nm != previous.t0_nm:
            for a, t0 in zip(acts, law.t0_nm, strict=True):
                ctrl[a] = t0
        if previous is None or (law.kp_nm_rad, law.kd_nm_s_rad) != (previous.kp_nm_rad,
                                                                    previous.kd_nm_s_rad):
            for a, kp, kd in zip(acts, law.kp_nm_rad, law.kd_nm_s_rad, strict=True):
                bias[a, 1], bias[a, 2] = -kp, -kd
        if previous is None or (law.limit_nm, law.peak_nm, law.no_load_rad_s) != (
                previous.limit_nm, previous.peak_nm, previous.no_load_rad_s):
            self._limits = [(min(lim, self._limit), peak, no_load) for lim, peak, no_load in
                            zip(law.limit_nm, law.peak_nm, law.no_load_rad_s, strict=True)]
            self.speed_line()

    def speed_line(self, force: bool = True) -> None:
        """The law's limit, and along the motion the torque-speed line, as the actuator's range.

        Rewritten only where the speed moved by more than SPEED_LINE_STEP (the cap then
        moves by under 0.005 N m), unless `force`d (a new limit).
        """
        qvel, forcerange, last = self._qvel, self._forcerange, self._speed_at
        for k, ((v_adr, act), (limit, peak, no_load)) in enumerate(zip(
                self._hot, self._limits, strict=True)):
            v = qvel[v_adr]
            if not force and abs(v - last[k]) < SPEED_LINE_STEP:
                continue
            last[k] = v
            capped = min(limit, peak * max(0.0, 1.0 - abs(v) / no_load))
            forcerange[act, 0] = -capped if v < 0.0 else -limit
            forcerange[act, 1] = capped if v > 0.0 else limit

    def heat(self, dt_s: float) -> None:
        """First-order winding temperature, every THERMAL_STEP_S on the torque then.

        The winding's time constant is minutes: sampling I² at 100 Hz is plenty.
        """
        self._heat_s += dt_s
        if self._heat_s < THERMAL_STEP_S:
            return
        th = self.cfg.motor.thermal
        current_sq = (self.data.actuator_force[self._motor_act] / th.torque_constant_nm_a) ** 2
        target = th.ambient_c + current_sq * th.winding_resistance_ohm * th.thermal_resistance_k_w
        self.temperature_c += (target - self.temperature_c) * min(
            1.0, self._heat_s / th.time_constant_s)
        self._heat_s = 0.0

    def sample(self) -> None:
        """Keep the shaft's angle and speed now, for a reply `feedback_latency_s` later."""
        d = self.data
        self._samples.append((d.time, d.qpos[self.qpos_adr].tolist(),
                              d.qvel[self._rotor_v].tolist()))
