"""What a running session records: every tick's signals, the notes, the states, a 3D view.

A `SessionRecorder` is a tick observer and a note sink of the session. Per
tick it copies the loop's own arrays into the recorder's preallocated blocks
(a few numpy assignments: no per-signal logging); the writer process turns
them into the `.rrd`. Entities (runtime/recording/paths.py): per module and
master q_ref, q̂ and, in simulation, the true q (the truth reduced to the
masters) and each physical joint in its master's coordinate; per wire f_ref,
the measured tension (motor torque / r), the measured length l − l0 and H(q̂);
per motor commanded and measured torque, angle, velocity, temperature; the
estimator's residual, iterations and converged flag; the QP's unmet torque
and qp_ok; the loop's tick time and period. Notes go to the text log, state
changes to each module's state timeline, and about 30 times a second the
links and wires of `points(q̂)` — with the simulator's truth beside them — to
the 3D view, each module in its own frame.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from runtime.core.notes import Note
from runtime.motors.events import TickResult
from runtime.recording import Recorder, paths
from runtime.recording.shapes import strips
from runtime.robot.attached import AttachedModule
from runtime.robot.states import State
from runtime.session.session import Session

log = logging.getLogger(__name__)

DRAW_HZ = 30.0


class _Recorded:
    """One attached module's blocks, bindings and scratch (made at attach, retired at detach).

    Most blocks name their source array (the step's own output buffers, or scratch
    filled here), so the recorder copies them itself at `end_tick`: per tick this class
    computes only what the step does not output (measured tension and length, H(q̂)).
    """

    def __init__(self, rec: Recorder, m: AttachedModule, truth_names: Any) -> None:
        self.m = m
        body, c = m.body, m.control
        out = c.out
        joints = [paths.joint(m.name, q) for q in body.master_names]
        lines = [paths.wire(m.name, w.name) for w in body.wires]
        self.h = m.module["H"].bind()
        self.points = m.module["points"].bind()
        self.strips = strips(body.point_names, body.links)
        w = m.wiring
        n = len(body.wires)
        self.idx_list = list(w.motor_index)
        self.f_gain_list = (w.sign / w.radius_m).tolist()  # f = sign·T/r
        self.l_gain_list = (-w.radius_m * w.sign).tolist()  # l = −r·sign·θ
        self.h_in = self.h.inputs[0]
        self.f_meas, self.dl = np.zeros(n), np.zeros(n)
        # what the step estimates, NaN while it does not run (FREE, ATTACH, settling)
        self.q_hat, self.f_ref = np.full(len(body.masters), math.nan), np.full(n, math.nan)
        self.h_qhat = np.full(n, math.nan)
        self.est, self.qp = np.full(3, math.nan), np.full(2, math.nan)
        self.q_true = np.full(len(body.masters), math.nan)
        self.blank = True
        del out
        self.blocks = [
            rec.scalars("/", paths.across(joints, "q_ref"), source=c.q_ref),
            rec.scalars("/", paths.across(joints, "q_hat"), source=self.q_hat),
            rec.scalars("/", paths.across(lines, "f_ref"), source=self.f_ref),
            rec.scalars("/", paths.across(lines, "f_meas"), source=self.f_meas),
            rec.scalars("/", paths.across(lines, "dl_meas"), source=self.dl),
            rec.scalars("/", paths.across(lines, "H_qhat"), source=self.h_qhat),
            rec.scalars(paths.estimator(m.name), paths.ESTIMATOR_FIELDS, source=self.est),
            rec.scalars(paths.qp(m.name), paths.QP_FIELDS, source=self.qp),
        ]
        self.unit_index: np.ndarray | None = None
        self.units: np.ndarray | None = None
        if truth_names is not None:
            self.blocks.append(rec.scalars("/", paths.across(joints, "q_true"),
                                           source=self.q_true))
            per: dict[str, list[str]] = {}
            for j, k in zip(truth_names.joints, truth_names.joint_master, strict=True):
                per.setdefault(truth_names.masters[k], []).append(j)
            if any(len(v) > 1 for v in per.values()):  # joints beyond the masters: units
                names = [f"{q}/units/{j}" for q, js in per.items() for j in js]
                self.unit_index = np.array([truth_names.joints.index(j)
                                            for js in per.values() for j in js])
                self.units = np.full(len(names), math.nan)
                self.blocks.append(rec.scalars(paths.entity(m.name, "joints"), names,
                                               source=self.units))

    def retire(self) -> None:
        for b in self.blocks:
            b.retire()


class SessionRecorder:
    """Records a session into one `.rrd`; add it with `attach_to(session)`."""

    def __init__(self, rec: Recorder, session: Session, *, truth_every: int = 1) -> None:
        self.rec, self.s = rec, session
        self.truth_every = max(1, truth_every)  # ticks between truth reads (simulation only)
        unit = session.robot.unit
        self.motor_names = tuple(m.name for m in unit.motors)
        names = [paths.motor(m) for m in self.motor_names]
        n = len(names)
        self._motors = np.zeros((5, n))  # torque_cmd, then the feedback's four, per motor
        self._fb = self._motors[1:].T  # (motor, quantity) view for one assignment a tick
        self._blocks = [rec.scalars("/", paths.across(names, f), source=self._motors[k])
                        for k, f in enumerate(paths.MOTOR_FIELDS)]
        self._loop = np.zeros(2)
        self._blocks.append(rec.scalars(paths.LOOP, paths.LOOP_FIELDS, source=self._loop))
        self.modules: dict[str, _Recorded] = {}
        self._seen: dict[str, dict] = {}
        self._attached: tuple = (None, None)
        self._draw_every = max(1, round(session.loop.rate_hz / DRAW_HZ))
        self._ticks = 0
        self._lockstep = not session.loop.realtime
        self._truth: Any = None  # lock-step: the truth read last tick, of this tick's instant

    def attach_to(self, session: Session) -> None:
        session.loop.observers.append(self.observe)
        session.sinks.append(self.note)
        self._layout()

    @property
    def path(self) -> Path:
        return self.rec.path

    # ------------------------------------------------------------------ notes and layout

    def note(self, n: Note) -> None:
        self.rec.event(n.t_s, n.text, n.level.value)
        if n.kind in ("state", "fault"):
            m = next((x for x in self.s.robot.modules if x.name == n.module), None)
            if m is not None:
                self.rec.state(n.t_s, m.name, m.state.value)
        elif n.kind == "detached":
            self.rec.state(n.t_s, n.module, "DETACHED")

    def _layout(self) -> None:
        """The blueprint: a tab for every module attached so far in the session (a detached
        module's signals stay in the file and keep their tab)."""
        for m in self.s.robot.modules:
            self._seen[m.name] = {"name": m.name, "kind": m.body.kind,
                                  "masters": m.body.master_names,
                                  "wires": [w.name for w in m.body.wires],
                                  "motors": m.motor_names}
        self.rec.layout(list(self._seen.values()), self.motor_names)

    def _sync_modules(self) -> None:
        """Blocks for newly attached modules, retire those of detached ones (between ticks)."""
        robot = self.s.robot
        self._attached = (robot.arm, robot.ee)
        names = {m.name for m in robot.modules}
        for name in [n for n in self.modules if n not in names]:
            self.modules.pop(name).retire()
        world = self.s.world
        for m in robot.modules:
            if m.name not in self.modules:
                t = world.truth().modules.get(m.name) if world is not None else None
                self.modules[m.name] = _Recorded(self.rec, m, None if t is None else t.names)
        self._layout()

    # ------------------------------------------------------------------ the tick

    def observe(self, t_s: float, result: TickResult) -> None:
        s = self.s
        robot = s.robot
        if (robot.arm, robot.ee) != self._attached:
            self._sync_modules()
        self._motors[0] = [c.torque_nm for c in robot.commands]
        fb = [(f.torque_nm, f.position_rad, f.velocity_rad_s, f.temperature_c)
              for f in result.feedback]
        self._fb[:] = fb
        world = s.world
        truth = None
        if world is not None and self._ticks % self.truth_every == 0:
            truth = world.truth()
            if self._lockstep:  # the plant moved on inside this exchange: the truth read now
                truth, self._truth = self._truth, truth  # is the next tick's; pair the last
        elif self._lockstep:
            self._truth = None
        draw = self._ticks % self._draw_every == 0
        for r in self.modules.values():
            self._module(r, fb, truth, t_s, draw)
        lp = s.loop
        self._loop[0] = lp.last_tick_us
        self._loop[1] = lp.last_period_us
        self.rec.end_tick(t_s)
        self._ticks += 1

    def _module(self, r: _Recorded, fb: list, truth: Any, t_s: float, draw: bool) -> None:
        """Plain floats for a module's few wires: cheaper than numpy's per-call cost."""
        m = r.m
        c = m.control
        out = c.out
        r.f_meas[:] = [fb[i][0] * g for i, g in zip(r.idx_list, r.f_gain_list, strict=True)]
        r.dl[:] = [fb[i][1] * g - l0 for i, g, l0 in
                   zip(r.idx_list, r.l_gain_list, c.l0.tolist(), strict=True)]
        if m.stepped:
            r.q_hat[:] = out.q_hat
            r.f_ref[:] = out.f_ref_n
            r.h_in[:] = out.q_hat
            r.h.call()
            r.h_qhat[:] = r.h.outputs[0]
            r.est[:] = (out.residual_m[0], out.iterations[0], out.converged[0])
            r.qp[:] = (max(abs(x) for x in out.tau_unmet.tolist()), out.qp_ok[0])
            r.blank = False
        elif not r.blank:  # stopped estimating: gaps in the plots, not stale values
            for a in (r.q_hat, r.f_ref, r.h_qhat, r.est, r.qp):
                a[:] = math.nan
            r.blank = True
        if truth is not None:
            t = truth.modules.get(m.name)
            if t is not None:
                r.q_true[:] = t.q_master
                if r.units is not None:
                    r.units[:] = t.joint_as_master[r.unit_index]
        if draw and m.stepped and m.state is not State.FREE:
            self.rec.points3d(t_s, paths.entity(paths.WORLD, m.name, "estimate"),
                              r.points(out.q_hat)[0], r.strips)
            world = self.s.world
            if world is not None:
                self.rec.points3d(t_s, paths.entity(paths.WORLD, m.name, "truth"),
                                  world.points(m.name), r.strips)

    def close(self) -> None:
        for r in self.modules.values():
            r.retire()
        self.modules.clear()
        for b in self._blocks:
            b.retire()
        self._blocks.clear()
        self.rec.close()
        st = self.rec.stats
        if st.dropped_ticks or st.writer_died:
            log.warning("recording %s: %d ticks not recorded%s", self.rec.path,
                        st.dropped_ticks, " (the writer process died)" if st.writer_died
                        else "")
