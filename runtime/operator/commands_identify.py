"""`identify`: excite a calibrated module on its stops, fit its as-built values, use and keep them.

The module must rest in a finished CALIBRATE against its joint limits. The
excitation (`runtime.robot.excitation`) takes about 20 s; the fit
(`runtime.robot.identification`) runs off the loop. A fit that does not
explain the data better than the description is refused with both residuals;
a kept fit goes into the estimator at once (l0 recomputed from the θ0 the
calibration recorded: same pose, same tension) and, with an instance id, into
`<identified folder>/<module>/<instance>.yaml`, which `attach <module>
--instance <id>` uses from then on.
"""

from __future__ import annotations

from runtime.core.errors import ConfigError, RefusedCommand
from runtime.operator.command_table import WrongArgs, command, pick
from runtime.robot import identification
from runtime.robot.excitation import Excitation, plan
from runtime.robot.states import State
from runtime.session.session import Session


def _fit(m) -> int:
    return 2 if m.holding_calibration else 0


@command("identify [<module>] [<instance>]", "excite the calibrated module on its stops "
         "(about 20 s), fit each wire's EA and friction band from its motor's angle and torque, "
         "use the fit if it explains the data better than the description, and keep it as "
         "<instance> (the physical module's id) for `attach <module> --instance <id>`",
         "identify rigid_arm arm-07", "module")
def do_identify(s: Session, args: list[str]) -> str:
    p = pick(s, args, "identify", _fit, "the only module calibrated",
             "a calibrated module (state CALIBRATE, settled)")
    if len(p.rest) > 1:
        raise WrongArgs
    instance = p.rest[0] if p.rest else None
    if instance is not None:
        try:
            identification.check_instance(instance)
        except ConfigError as e:
            raise WrongArgs(str(e)) from None
    m = p.module

    def start() -> Excitation:
        if not _fit(m):
            raise RefusedCommand(f"identify {m.name}: needs a finished calibration (state "
                                 f"{m.state}); calibrate {m.name}, wait settled {m.name}")
        x = Excitation(plan(m.module, m.wiring), s.loop.t_s, m.wiring.motor_index)
        s.robot.excitations[m.name] = x
        s.say(m.name, "identify", f"{m.name}: identify: cycling each wire's tension on the "
              f"stops for {x.plan.duration_s:.1f} s")
        return x

    x = s.at_boundary(start)
    s.wait_until(lambda: x.finished, x.plan.duration_s + 2.0, "identify")
    state = s.at_boundary(lambda: (m.state, m.calibrated))
    if not x.finished or state != (State.CALIBRATE, True):
        s.at_boundary(lambda: s.robot.end_excitation(m))  # the estimator's bounds back
        raise RefusedCommand(f"identify {m.name}: stopped before the excitation ended (state "
                             f"{state[0]}); nothing was fitted")
    t, theta, torque = x.arrays()
    ident = identification.fit(m.control, m.wiring, t, theta, torque, x.plan, instance)
    lines = ident.lines()
    if not ident.better:
        raise RefusedCommand(
            f"identify {m.name}: the fit explains the data no better than the description "
            f"(residual {ident.rms_fit_um:.1f} µm against {ident.rms_nominal_um:.1f} µm; "
            f"kept only below {identification.KEEP_BELOW:.0%} of it); the description stays")

    def use() -> None:
        identification.apply(m.control, ident)
        m.control.calibrate(m.control.step.input("theta0").copy())  # l0 with the new EA
        arms = "" if ident.moment_arm is None else " and moment arms"
        s.say(m.name, "identified", f"{m.name}: the estimator uses the identified EA{arms}; "
              f"residual {ident.rms_fit_um:.1f} µm against {ident.rms_nominal_um:.1f} µm")
        s.record_properties(f"identification_{m.name}", ident.properties())

    s.at_boundary(use)
    if instance is None:
        lines.append("used for this session; not stored (name an instance id to keep it)")
    else:
        lines.append(f"stored in {ident.save(s.identified)}")
    return p.said("\n".join(lines))
