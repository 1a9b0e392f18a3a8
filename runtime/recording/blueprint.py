"""The default blueprint: per module a tab (joints and their errors, tensions, lengths and
residuals, 3D, motors, estimator and QP), a motors tab and a loop tab; below all of them the
text log beside one timeline of the phases and every module's states.

Built in the writer from the `RecordingLayout` the loop sends when modules are
attached or detached, and sent into the recording, so `dwd view` opens on it.
Every view's name gives its unit; quantities of different scales (a residual
of 1e-4 m and an iteration count, a flag and a torque) get views of their own.
"""

from __future__ import annotations

import rerun as rr
import rerun.blueprint as rrb

from runtime.recording import paths
from runtime.recording.layout import ModuleLayout, RecordingLayout
from runtime.recording.style import BLUE, GREEN, GREY, ORANGE, RED

#: the paper's module states, and a detached module, with their colours in the timeline
STATES = (("FREE", GREY), ("ATTACH", ORANGE), ("CALIBRATE", BLUE), ("CONTROL", GREEN),
          ("DETACHED", RED))
QUIET = rrb.PlotLegend(visible=False)  # small plots: the colours say it (style.py)


def state_configuration() -> rr.StateConfiguration:
    return rr.StateConfiguration(values=[s for s, _ in STATES], colors=[c for _, c in STATES])


def _series(origin: str, name: str, fields: tuple[str, ...], legend: bool = True
            ) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(origin=origin, contents=[f"$origin/{f}" for f in fields],
                              name=name, plot_legend=None if legend else QUIET)


def world_view() -> rrb.Spatial3DView:
    """The modules in the motor-unit's frame (z up), seen from the side their arms swing in."""
    eye = rrb.EyeControls3D(position=(0.12, -0.55, -0.1), look_target=(0.12, 0.0, -0.15),
                            eye_up=(0.0, 0.0, 1.0))
    return rrb.Spatial3DView(origin=paths.WORLD, name="3D (m)", eye_controls=eye)


def joint_views(m: ModuleLayout) -> list[rrb.TimeSeriesView]:
    out = []
    for k, q in enumerate(m.masters):
        origin, unit = paths.joint(m.name, q), m.unit(k)
        out += [_series(origin, f"{q} ({unit})", ("q", "units")),
                _series(origin, f"{q} error ({unit})", ("error",))]
    return out


def module_tab(m: ModuleLayout, motors: tuple[str, ...]) -> rrb.Container:
    joints = rrb.Grid(*joint_views(m), grid_columns=2, name="joints")
    tensions = rrb.Grid(*[_series(paths.wire(m.name, w), f"{w} tension (N)", ("tension",),
                                  legend=False) for w in m.wires], name="tensions")
    lengths = rrb.Grid(*[v for w in m.wires for v in (
        _series(paths.wire(m.name, w), f"{w} length (m)", ("length",), legend=False),
        _series(paths.wire(m.name, w), f"{w} residual (m)", ("residual",), legend=False))],
        grid_columns=2, name="wire lengths")
    torques = rrb.Grid(*[_series(paths.motor(mo), f"{mo} torque (N·m)", ("torque",),
                                 legend=False) for mo in (m.motors or motors)], name="motors")
    est, qp = paths.estimator(m.name), paths.qp(m.name)
    solver = rrb.Grid(_series(est, "estimator residual (m)", ("residual",), legend=False),
                      _series(est, "estimator iterations", ("iterations",), legend=False),
                      _series(est, "estimator converged (0/1)", ("converged",), legend=False),
                      _series(qp, "unmet torque (N·m)", ("tau_unmet",), legend=False),
                      _series(qp, "qp_ok (0/1)", ("qp_ok",), legend=False),
                      grid_columns=5, name="estimator and QP")
    left = rrb.Vertical(joints, tensions, lengths, row_shares=[3, 2, 2])
    right = rrb.Vertical(world_view(), torques, solver, row_shares=[4, 2, 1.5])
    return rrb.Horizontal(left, right, column_shares=[3, 2], name=m.name)


def motors_tab(motors: tuple[str, ...]) -> rrb.Container:
    views = []
    for mo in motors:
        origin = paths.motor(mo)
        views += [_series(origin, f"{mo} torque (N·m)", ("torque",)),
                  _series(origin, f"{mo} angle (rad)", ("angle",), legend=False),
                  _series(origin, f"{mo} velocity (rad/s)", ("velocity",), legend=False),
                  _series(origin, f"{mo} temperature (°C)", ("temperature",), legend=False)]
    return rrb.Grid(*views, grid_columns=4, name="motors")


def timelines(layout: RecordingLayout) -> rrb.StateTimelineView:
    """The phases and every module's states as rows of one view: a view of its own per
    strip left each too thin to show its bars once four modules had come."""
    return rrb.StateTimelineView(
        origin="/", name="phases and states",
        contents=[paths.PHASES, *(paths.state(m.name) for m in layout.modules)])


def blueprint(layout: RecordingLayout, timeline: str, documents: tuple[str, ...] = ()
              ) -> rrb.Blueprint:
    tabs = [module_tab(m, layout.motors) for m in layout.modules]
    tabs += [rrb.TextDocumentView(origin=d, name=d.rsplit("/", 1)[-1]) for d in documents]
    if layout.motors:
        tabs.append(motors_tab(layout.motors))
    tabs.append(_series(paths.LOOP, "loop timing (µs)", ("timing",)))
    bottom = rrb.Horizontal(rrb.TextLogView(origin=paths.LOG, name="log"), timelines(layout),
                            column_shares=[3, 2])
    root = rrb.Vertical(rrb.Tabs(*tabs, name="modules"), bottom, row_shares=[3, 1.3])
    # the side panels and the time panel's stream tree folded away: the room goes to the views
    return rrb.Blueprint(root, rrb.TimePanel(timeline=timeline, state="collapsed"),
                         rrb.BlueprintPanel(state="collapsed"),
                         rrb.SelectionPanel(state="collapsed"))
