"""What a running session records: every tick's signals, the notes, the states, a 3D view.

A `SessionRecorder` is a tick observer and a note sink of the session. Per
tick it copies the loop's own arrays into the recorder's preallocated blocks
(a few assignments: no per-signal logging); the writer process turns them
into the `.rrd`. Entities (runtime/recording/paths.py): per module and
master q_ref, q̂ and, in simulation, the true q and each physical joint in
its master's coordinate, with the errors q̂ − q and q_ref − q̂; per wire
f_ref, the measured tension (motor torque / r), the measured length l − l0,
H(q̂) and the residual l − l0 − H(q̂); per motor commanded and measured
torque, angle, velocity, temperature; the estimator's residual, iterations
and converged flag; the QP's unmet torque and qp_ok; the loop's tick time,
period and index (a reader sees that no tick is missing).

A value is NaN (no value, a gap in its plot) where it means nothing: q_ref
outside CONTROL and while tensions are commanded (a grasp), l − l0 until
calibration has set l0, every estimate while the step does not run. Notes
go to the text log, phases to /phases, state changes to each module's state
timeline. About 30 times a second (never more) the 3D view gets each
module's links and wires: the simulator's truth in every state, the estimate
while there is one; a detached module's drawings are cleared. The truth is
read through the session's `world` only (`truth()`, `points()`, `config()`):
in simulation, and nowhere else.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from runtime.core.notes import Note
from runtime.motors.events import TickResult
from runtime.recording import Recorder, paths
from runtime.recording.context import library_properties, sim_properties
from runtime.recording.shapes import strips
from runtime.robot.attached import AttachedModule
from runtime.robot.states import State
from runtime.session.session import Session

log = logging.getLogger(__name__)

DRAW_HZ = 30.0
NAN = math.nan


class _Recorded:
    """One attached module's blocks, bindings and scratch (made at attach, retired at detach).

    Every block names its source array (scratch filled here from the step's outputs), so
    the recorder copies them itself at `end_tick`.
    """

    def __init__(self, rec: Recorder, m: AttachedModule, truth_names: Any) -> None:
        self.m = m
        body = m.body
        joints = [paths.joint(m.name, q) for q in body.master_names]
        lines = [paths.wire(m.name, w.name) for w in body.wires]
        self.h = m.module["H"].bind()
        self.points = m.module["points"].bind()
        self.strips = strips(body.point_names, body.links)
        w = m.wiring
        n, k = len(body.wires), len(body.masters)
        self.idx_list = list(w.motor_index)
        self.f_gain_list = (w.sign / w.radius_m).tolist()  # f = sign·T/r
        self.l_gain_list = (-w.radius_m * w.sign).tolist()  # l = −r·sign·θ
        self.h_in = self.h.inputs[0]
        self.f_meas, self.dl = np.zeros(n), np.full(n, NAN)
        self.q_ref, self.q_hat, self.q_true = (np.full(k, NAN) for _ in range(3))
        self.e_est, self.e_track = np.full(k, NAN), np.full(k, NAN)
        self.f_ref, self.h_qhat, self.resid = (np.full(n, NAN) for _ in range(3))
        self.est, self.qp = np.full(3, NAN), np.full(2, NAN)
        self.blank = True  # the estimates are NaN now
        self.drawn = False  # an estimate is drawn in 3D now
        self.blocks = [
            rec.scalars("/", paths.across(joints, "q_ref"), source=self.q_ref),
            rec.scalars("/", paths.across(joints, "q_hat"), source=self.q_hat),
            rec.scalars("/", paths.across(joints, "qref_minus_qhat"), source=self.e_track),
            rec.scalars("/", paths.across(lines, "f_ref"), source=self.f_ref),
            rec.scalars("/", paths.across(lines, "f_meas"), source=self.f_meas),
            rec.scalars("/", paths.across(lines, "dl_meas"), source=self.dl),
            rec.scalars("/", paths.across(lines, "H_qhat"), source=self.h_qhat),
            rec.scalars("/", paths.across(lines, "residual"), source=self.resid),
            rec.scalars(paths.estimator(m.name), paths.ESTIMATOR_FIELDS, source=self.est),
            rec.scalars(paths.qp(m.name), paths.QP_FIELDS, source=self.qp),
        ]
        self.unit_index: np.ndarray | None = None
        self.units: np.ndarray | None = None
        if truth_names is not None:
            self.blocks.append(rec.scalars("/", paths.across(joints, "q_true"),
                                           source=self.q_true))
            self.blocks.append(rec.scalars("/", paths.across(joints, "qhat_minus_q"),
                                           source=self.e_est))
            per: dict[str, list[str]] = {}
            for j, i in zip(truth_names.joints, truth_names.joint_master, strict=True):
                per.setdefault(truth_names.masters[i], []).append(j)
            if any(len(v) > 1 for v in per.values()):  # joints beyond the masters: units
                names = [f"{q}/units/{j}" for q, js in per.items() for j in js]
                self.unit_index = np.array([truth_names.joints.index(j)
                                            for js in per.values() for j in js])
                self.units = np.full(len(names), NAN)
                self.blocks.append(rec.scalars(paths.entity(m.name, "joints"), names,
                                               source=self.units))

    def extremes(self) -> None:
        """A tick not recorded: only what its row's MAX/MIN columns fold (batches.REDUCE)."""
        m = self.m
        if m.stepped:
            out = m.control.out
            self.est[1:] = (out.iterations[0], out.converged[0])
            self.qp[:] = (max(abs(x) for x in out.tau_unmet.tolist()), out.qp_ok[0])
        elif not self.blank:
            self.est[1:] = NAN
            self.qp[:] = NAN

    def retire(self) -> None:
        for b in self.blocks:
            b.retire()


class SessionRecorder:
    """Records a session into one `.rrd`; add it with `attach_to(session)`."""

    def __init__(self, rec: Recorder, session: Session, *,
                 context: Mapping[str, Any] | None = None) -> None:
        self.rec, self.s = rec, session
        self.context = dict(context or {})
        unit = session.robot.unit
        self.motor_names = tuple(m.name for m in unit.motors)
        names = [paths.motor(m) for m in self.motor_names]
        n = len(names)
        self._motors = np.zeros((5, n))  # torque_cmd, then the feedback's four, per motor
        self._fb = self._motors[1:].T  # (motor, quantity) view for one assignment a tick
        self._blocks = [rec.scalars("/", paths.across(names, f), source=self._motors[k])
                        for k, f in enumerate(paths.MOTOR_FIELDS)]
        self._loop = np.zeros(3)
        self._blocks.append(rec.scalars(paths.LOOP, paths.LOOP_FIELDS, source=self._loop))
        self.modules: dict[str, _Recorded] = {}
        self._seen: dict[str, dict] = {}
        self._loaded: dict[str, Any] = {}  # every module loaded in the session, for hashes
        self._attached: tuple = (None, None)
        self._draw_every = max(1, math.ceil(session.loop.rate_hz / rec.every / DRAW_HZ))  # rows
        self._ticks = 0
        self._rows = 0
        self._lockstep = not session.loop.realtime
        self._truth: Any = None  # lock-step: the truth read last tick, of this tick's instant

    def attach_to(self, session: Session) -> None:
        session.loop.observers.append(self.observe)
        session.sinks.append(self.note)
        if self.context:
            self.rec.properties("dwd", self.context)
        if session.world is not None:
            self.rec.properties("sim", sim_properties(session.world.config()))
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
        elif n.kind == "phase":
            self.rec.phase(n.t_s, n.text.removeprefix("phase: "))

    def _layout(self) -> None:
        """The blueprint: a tab for every module attached so far in the session (a detached
        module's signals stay in the file and keep their tab); the libraries' hashes."""
        for m in self.s.robot.modules:
            self._loaded[m.name] = m.module
            self._seen[m.name] = {"name": m.name, "kind": m.body.kind,
                                  "masters": m.body.master_names,
                                  "wires": [w.name for w in m.body.wires],
                                  "motors": m.motor_names,
                                  "units": [q.unit for q in m.body.masters]}
        self.rec.layout(list(self._seen.values()), self.motor_names)
        if self._loaded:
            self.rec.properties("libraries", library_properties(self._loaded.values()))

    def _sync_modules(self, t_s: float) -> None:
        """Blocks for newly attached modules, retire those of detached ones (between ticks)."""
        robot = self.s.robot
        self._attached = (robot.arm, robot.ee)
        names = {m.name for m in robot.modules}
        for name in [n for n in self.modules if n not in names]:
            self.modules.pop(name).retire()
            for truth in (False, True):  # flat clears (rerun deprecates recursive ones)
                self.rec.clear(t_s, paths.drawing(name, truth=truth), recursive=False)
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
            self._sync_modules(t_s)
        rec = self.rec
        lp = s.loop
        self._loop[0] = lp.last_tick_us
        self._loop[1] = lp.last_period_us
        self._loop[2] = self._ticks
        self._ticks += 1
        world = s.world
        if rec.records_next:
            self._row(t_s, result, world)
        else:  # a tick folded into the next row: only its extremes count
            for r in self.modules.values():
                r.extremes()
        rec.end_tick(t_s)
        if self._lockstep and world is not None and rec.records_next:
            # lock-step: the plant moves on inside the next tick's exchange, so the truth of
            # the next recorded tick's instant is read now
            self._truth = world.truth()

    def _row(self, t_s: float, result: TickResult, world: Any) -> None:
        """A recorded tick's whole row: motors, every module's signals, the truth, 3D."""
        self._motors[0] = [c.torque_nm for c in self.s.robot.commands]
        self._fb[:] = [(f.torque_nm, f.position_rad, f.velocity_rad_s, f.temperature_c)
                       for f in result.feedback]
        truth = None
        if world is not None:
            if not self._lockstep:
                truth = world.truth()  # the reader thread's latest
            elif self._truth is not None:  # read after the last tick: this instant's
                truth, self._truth = self._truth, None
        fb = self._fb.tolist()
        draw = self._rows % self._draw_every == 0
        self._rows += 1
        for r in self.modules.values():
            self._module(r, fb, truth)
            if draw:
                self._draw(r, t_s)

    def _module(self, r: _Recorded, fb: list, truth: Any) -> None:
        """Plain floats for a module's few wires: cheaper than numpy's per-call cost."""
        m = r.m
        c = m.control
        out = c.out
        r.f_meas[:] = [fb[i][0] * g for i, g in zip(r.idx_list, r.f_gain_list, strict=True)]
        if m.calibrated:  # l0 is set: the lengths are absolute
            r.dl[:] = [fb[i][1] * g - l0 for i, g, l0 in
                       zip(r.idx_list, r.l_gain_list, c.l0.tolist(), strict=True)]
        if m.state is State.CONTROL and not c.tension_mode:
            r.q_ref[:] = c.q_ref
        else:
            r.q_ref[:] = NAN
        if m.stepped:
            r.q_hat[:] = out.q_hat
            r.f_ref[:] = out.f_ref_n
            r.h_in[:] = out.q_hat
            r.h.call()
            r.h_qhat[:] = r.h.outputs[0]
            r.est[0] = out.residual_m[0]
            r.extremes()  # iterations, converged, unmet torque, qp_ok
            r.blank = False
        elif not r.blank:  # stopped estimating: gaps in the plots, not stale values
            for a in (r.q_hat, r.f_ref, r.h_qhat, r.est, r.qp):
                a[:] = NAN
            r.blank = True
        np.subtract(r.q_ref, r.q_hat, out=r.e_track)
        np.subtract(r.dl, r.h_qhat, out=r.resid)
        if truth is not None:
            t = truth.modules.get(m.name)
            if t is not None:
                r.q_true[:] = t.q_master
                if r.units is not None:
                    r.units[:] = t.joint_as_master[r.unit_index]
                np.subtract(r.q_hat, r.q_true, out=r.e_est)

    def _draw(self, r: _Recorded, t_s: float) -> None:
        m = r.m
        world = self.s.world
        if world is not None:  # the truth in every state, FREE included
            self.rec.points3d(t_s, paths.drawing(m.name, truth=True), world.points(m.name),
                              r.strips)
        if m.stepped:
            self.rec.points3d(t_s, paths.drawing(m.name), r.points(m.control.out.q_hat)[0],
                              r.strips)
            r.drawn = True
        elif r.drawn:  # no estimate any more: none drawn
            self.rec.clear(t_s, paths.drawing(m.name), recursive=False)
            r.drawn = False

    def document(self, name: str, markdown: str) -> None:
        """A text document in the recording at /documents/{name} (e.g. the demo's table)."""
        self.rec.document(self.s.loop.t_s, paths.entity("documents", name), markdown)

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
