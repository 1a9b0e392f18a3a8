"""Holding a module's calibration tensions leaves it still: the plant's physics, not the engine's.

The calibration's constant pull is the plainest thing the simulated robot does:
every feature engaged, each wire at its declared `calibration.tension_n`. A
real robot held so is still (within the Wire Detach Units' friction), and so
must the plant be, whichever MuJoCo release steps it. Each wire is a tendon
spanning two branches of the tree (the motor-unit's pulley and the module's
links); from MuJoCo 4.2 on, `implicitfast` integrates such a tendon's damping
explicitly (4.1 did so partly implicitly), and the stiff wire on the continuum
arm's light units then rattled (wires jumping between slack and 30 N) so that
CALIBRATE never settled; the plant now steps with `discrete`, which keeps both
implicit (dwd_sim/default_sim.yaml, physics.integrator). This test measures
the hold itself, for every module in `morphologies/` (an end-effector on every
arm): the true motor speeds stay under the calibration's stillness threshold
and no held wire goes slack.
"""

from __future__ import annotations

import numpy as np
import pytest

from dwd_sim import measure
from dwd_sim.assembly import ModuleFiles
from dwd_sim.sim_config import SimConfig
from runtime.robot.calibration import CalibrateSettings
from tests.conftest import ARMS, BODY_MODULES, END_EFFECTORS

SETTLE_S = 1.5   # the pull builds up and the module comes to rest (no module needs longer here)
WINDOW_S = 1.0   # then watched for this long, every physics millisecond
TAUT_SHARE = 0.25  # a held wire below a quarter of its tension has gone (nearly) slack

CASES = [(m, None) for m in BODY_MODULES if m not in END_EFFECTORS]
CASES += [(ee, arm) for ee in END_EFFECTORS for arm in ARMS]


def _hold_tensions(bench: measure.Bench, module: str) -> np.ndarray:
    """Per motor: the module's calibration tensions, and its arm's for an end-effector."""
    files = ModuleFiles.read(bench.generated, module)
    tension = bench.tensions(dict(enumerate(files.params["calibration"]["tension_n"])))
    if files.kind == "end_effector":
        host = ModuleFiles.read(bench.generated, bench.plant.arm)
        names = bench.plant.truth().module(host.name).names
        for w, t in enumerate(host.params["calibration"]["tension_n"]):
            k = next(i for i, m in enumerate(bench.unit.motors) if m.name == names.wire_motor[w])
            tension[k] = t
    return tension


@pytest.mark.parametrize("module,arm", [pytest.param(m, a, id=f"{m}-on-{a}" if a else m)
                                        for m, a in CASES])
def test_a_calibration_hold_is_still(generated, module, arm):
    # The description's plant (--exact-model): this studies how the engine integrates a held
    # wire. As built, a 5 N hold through two Wire Detach Units at twice the paper's friction
    # may rest anywhere in its ±6 N band, slack included (robot 0's three-finger gripper on
    # the continuum arm: docs/safety.md)
    bench = measure.Bench(SimConfig.load(None, "none"), generated, module, arm=arm)
    bench.plant.engage_all()
    tension = _hold_tensions(bench, module)
    held = np.nonzero(tension > 0)[0]
    paths = [bench.plant.truth().paths.index(p)
             for name in {module, bench.plant.arm}
             for p in bench.plant.truth().module(name).names.wire_path]
    bench.hold(tension, SETTLE_S)
    speed, low = [], []

    def watch() -> None:
        truth = bench.plant.truth()
        speed.append(np.abs(truth.motor_velocity_rad_s[held]).max())
        low.append(truth.path_tension_n[paths].min())

    bench.hold(tension, WINDOW_S, watch)
    still = CalibrateSettings().speed_rad_s
    assert max(speed) < still, (
        f"{module}: a motor moves at {max(speed):.3f} rad/s while its calibration tensions "
        f"are held (still is < {still} rad/s)")
    floor = TAUT_SHARE * tension[held].min()
    assert min(low) > floor, (
        f"{module}: a held wire fell to {min(low):.2f} N (held at >= {tension[held].min():.1f} N)")
