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

from runtime.attached import AttachedModule
from runtime.motors.events import TickResult
from runtime.notes import Note
from runtime.recording import Recorder, paths
from runtime.recording.shapes import strips
from runtime.recording.signals import ModuleBlocks, MotorBlocks, loop_block
from runtime.session import Session
from runtime.states import State

log = logging.getLogger(__name__)

DRAW_HZ = 30.0


class _Recorded:
    """One attached module's blocks, bindings and scratch (made at attach, retired at detach)."""

    def __init__(self, rec: Recorder, m: AttachedModule, truth_names: Any) -> None:
        self.m = m
        body = m.body
        units = None
        self.unit_index: np.ndarray | None = None
        if truth_names is not None:
            per: dict[str, list[str]] = {}
            for j, k in zip(truth_names.joints, truth_names.joint_master, strict=True):
                per.setdefault(truth_names.masters[k], []).append(j)
            if any(len(v) > 1 for v in per.values()):  # joints beyond the masters: units
                units = per
                order = [truth_names.joints.index(j) for js in per.values() for j in js]
                self.unit_index = np.array(order)
        self.blocks = ModuleBlocks.open(rec, m.name, body.master_names,
                                        [w.name for w in body.wires],
                                        truth=truth_names is not None, units=units)
        self.h = m.module["H"].bind()
        self.points = m.module["points"].bind()
        self.strips = strips(body.point_names, body.links)
        n = len(body.wires)
        self.f_meas = np.zeros(n)
        self.dl = np.zeros(n)
        self.nan_q = np.full(len(body.masters), math.nan)
        self.nan_w = np.full(n, math.nan)

    def retire(self) -> None:
        self.blocks.retire()


class SessionRecorder:
    """Records a session into one `.rrd`; add it with `attach_to(session)`."""

    def __init__(self, rec: Recorder, session: Session, *, truth_every: int = 1) -> None:
        self.rec, self.s = rec, session
        self.truth_every = max(1, truth_every)  # ticks between truth reads (simulation only)
        unit = session.robot.unit
        self.motor_names = tuple(m.name for m in unit.motors)
        self.motors = MotorBlocks.open(rec, self.motor_names)
        self.loop = loop_block(rec)
        self.modules: dict[str, _Recorded] = {}
        self._seen: dict[str, dict] = {}
        self._draw_every = max(1, round(session.loop.rate_hz / DRAW_HZ))
        self._radius = unit.winding_radius_m
        self._sign = np.array([m.sign for m in unit.motors], dtype=float)
        self._n = len(unit.motors)
        self._scratch = np.zeros((4, self._n))
        self._last_start = None
        self._ticks = 0
        self._truth = None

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
        names = {m.name for m in self.s.robot.modules}
        changed = False
        for name in [n for n in self.modules if n not in names]:
            self.modules.pop(name).retire()
            changed = True
        for m in self.s.robot.modules:
            if m.name not in self.modules:
                truth_names = None
                world = self.s.world
                if world is not None:
                    t = world.truth().modules.get(m.name)
                    truth_names = None if t is None else t.names
                self.modules[m.name] = _Recorded(self.rec, m, truth_names)
                changed = True
        if changed:
            self._layout()

    # ------------------------------------------------------------------ the tick

    def observe(self, t_s: float, result: TickResult) -> None:
        s = self.s
        if len(self.modules) != len(s.robot.modules) or any(
                m.name not in self.modules for m in s.robot.modules):
            self._sync_modules()
        fb = result.feedback
        sc = self._scratch
        sc[0] = [f.torque_nm for f in fb]
        sc[1] = [f.position_rad for f in fb]
        sc[2] = [f.velocity_rad_s for f in fb]
        sc[3] = [f.temperature_c for f in fb]
        mb = self.motors
        mb.torque_cmd.row[:] = [c.torque_nm for c in s.robot.commands]
        mb.torque_meas.row[:] = sc[0]
        mb.angle.row[:] = sc[1]
        mb.velocity.row[:] = sc[2]
        mb.temperature.row[:] = sc[3]
        world = s.world
        truth = None
        if world is not None and self._ticks % self.truth_every == 0:
            truth = world.truth()
        draw = self._ticks % self._draw_every == 0
        for r in self.modules.values():
            self._module(r, sc, truth, t_s, draw)
        lp = s.loop
        self.loop.row[0] = lp.last_tick_us
        self.loop.row[1] = lp.last_period_us
        self.rec.end_tick(t_s)
        self._ticks += 1

    def _module(self, r: _Recorded, sc: np.ndarray, truth: Any, t_s: float,
                draw: bool) -> None:
        m, b = r.m, r.blocks
        c, out = m.control, m.control.out
        idx = m.wiring.motor_index
        w = m.wiring
        np.multiply(sc[0][list(idx)], w.sign / w.radius_m, out=r.f_meas)  # T = sign·r·f
        b.f_meas.row[:] = r.f_meas
        b.q_ref.row[:] = c.q_ref
        if m.stepped:
            b.q_hat.row[:] = out.q_hat
            b.f_ref.row[:] = out.f_ref_n
            np.multiply(sc[1][list(idx)], -w.radius_m * w.sign, out=r.dl)
            r.dl -= c.l0
            b.dl_meas.row[:] = r.dl
            b.H_qhat.row[:] = r.h(out.q_hat)[0]
            b.estimator.row[:] = (out.residual_m[0], out.iterations[0], out.converged[0])
            b.qp.row[:] = (float(np.max(np.abs(out.tau_unmet))), out.qp_ok[0])
        else:  # FREE, ATTACH or settling: no estimate this tick
            b.q_hat.row[:] = r.nan_q
            b.f_ref.row[:] = r.nan_w
            b.dl_meas.row[:] = r.nan_w
            b.H_qhat.row[:] = r.nan_w
            b.estimator.row[:] = math.nan
            b.qp.row[:] = math.nan
        t = None if truth is None else truth.modules.get(m.name)
        if b.q_true is not None:
            b.q_true.row[:] = r.nan_q if t is None else t.q_master
            if b.units is not None and r.unit_index is not None:
                b.units.row[:] = math.nan if t is None else t.joint_as_master[r.unit_index]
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
        self.rec.close()
        st = self.rec.stats
        if st.dropped_ticks or st.writer_died:
            log.warning("recording %s: %d ticks not recorded%s", self.rec.path,
                        st.dropped_ticks, " (the writer process died)" if st.writer_died
                        else "")
