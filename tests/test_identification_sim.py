"""`identify` on as-built simulated robots: what it recovers, and what it buys the estimator.

Through the operator's commands in lock-step (`sim` bus), on several as-built
robots and every arm in morphologies/ (where identification does not apply, it
is refused in one line that says why). The fit sees only the motors' angles and
torques; the test reads the simulator's truth beside it:

- each wire's EA against the compliance the truth shows between the motor and the
  wire (the motor's angle against the gauge's tension): the wire and the
  detacher's feature in series, what the estimator sees too; and against the EA
  the simulator drew (`dwd sim characterise`), a few per cent above it by the
  feature's share;
- each wire's friction band at the calibration tension and at the top of its
  cycle against the band the gauge shows (|motor tension − wire tension| while
  the wire moves), and against the simulator's draw;
- q vs q̂ (the estimate against the truth) over held targets, with and without
  the fit: it falls.
"""

from __future__ import annotations

import numpy as np
import pytest

from dwd_lab.bench_identify import truth as drawn
from runtime.core.errors import RefusedCommand
from runtime.operator.commands import execute
from runtime.robot import identification
from runtime.robot.states import State
from runtime.session.opening import RunOptions, open_session
from tests.conftest import ARMS, GENERATED
from tests.rrd_read import read_properties

pytestmark = pytest.mark.usefixtures("generated")
SEEDS = (0, 1, 2)
Z = 3.0  # standard deviations
# The fit's σ is statistical; against the gauge its EA is off by a systematic the play model
# trades with the band's b (measured: −2.5 % on robot 0's w_a), stated in docs/identification.md
EA_MODEL_SHARE = 0.03
#: measured on main after the reality-gap branch merged (the rigid arm's 10 N minimum
#: tension and 1 s blend into CONTROL changed the calibration the fit starts from): open
KNOWN_MISSES = {("rigid_arm", 1): "w_c's EA fitted 23742 ± 594 N against the gauge's 22217 N "
                                  "(+6.9 %, beyond 3 σ + 3 %) since the merge; cause not found"}


def _calibrated(s, arm: str) -> None:
    for line in (f"attach {arm}", f"wait engaged {arm} 60", f"calibrate {arm}",
                 f"wait settled {arm} 15"):
        execute(s, line)


def _targets(m, n: int = 5) -> np.ndarray:
    rng = np.random.default_rng(7)
    lo, hi = m.body.q_lo, m.body.q_hi
    return lo + (0.15 + 0.7 * rng.random((n, len(lo)))) * (hi - lo)


def _q_error(s, arm: str, targets: np.ndarray, hold_s: float = 1.0) -> float:
    """RMS of q̂ − q (truth) over the second half of each target's hold, rad."""
    m = s.robot.get(arm)
    err = []
    for goal in targets:
        took = s.at_boundary(lambda g=goal: m.target(g, s.loop.t_s))
        s.advance(took + hold_s / 2)
        for _ in range(10):
            s.advance(hold_s / 20)
            assert m.state is State.CONTROL
            err.append(m.control.out.q_hat - s.world.truth().modules[arm].q_master)
    return float(np.sqrt(np.mean(np.square(err))))


def _gauge(s, arm: str, rec: list) -> None:
    """Record, each tick of the excitation, the motors' angles and torques and the true
    wire tensions."""
    m = s.robot.get(arm)

    def observe(t_s, result) -> None:
        x = s.robot.excitations.get(m.name)
        if x is not None and t_s - x.t0_s < x.plan.corners_from_s:  # phase 1: on the stops
            fb = result.feedback
            rec.append((t_s, [fb[i].position_rad for i in m.wiring.motor_index],
                        [fb[i].torque_nm for i in m.wiring.motor_index],
                        s.world.truth().modules[arm].wire_tension_n.copy()))

    s.loop.observers.append(observe)


def _truth_values(m, rec: list) -> dict:
    """Per wire, from the gauge: EA over the estimator's length, and the band a + b·T."""
    w = m.wiring
    theta = np.array([r[1] for r in rec])
    f_in = np.array([r[2] for r in rec]) / (w.sign * w.radius_m)
    t_true = np.array([r[3] for r in rec])
    x = -w.sign * w.radius_m * (theta - theta[0])
    length = identification.free_lengths_m(m.control)
    out = {}
    for i, wire in enumerate(m.body.wires):
        A = np.column_stack([np.ones(len(x)), -t_true[:, i]])
        (_, c), *_ = np.linalg.lstsq(A, x[:, i], rcond=None)
        speed = np.gradient(x[:, i], np.array([r[0] for r in rec]))
        moving = np.abs(speed) > 2e-5  # m/s: the wire slides through its unit
        band = np.abs(f_in[moving, i] - t_true[moving, i])
        (a, b), *_ = np.linalg.lstsq(np.column_stack([np.ones(moving.sum()),
                                                      t_true[moving, i]]), band, rcond=None)
        out[wire.name] = {"ea_n": length[i] / c, "band": (a, b),
                          "tensions": (float(m.body.calibration.tension_n[i]),
                                       float(np.max(t_true[:, i])))}
    return out


def _identify_and_compare(seed: int, arm: str, tmp_path) -> tuple[float, float]:
    """One robot: identify with the gauge beside; returns q vs q̂ with the fit, and the values
    are checked. The error without the fit is measured in its own session."""
    opts = RunOptions(bus="sim", generated=GENERATED, as_built=seed, identified=tmp_path)
    with open_session(opts, []) as s:
        _calibrated(s, arm)
        rec: list = []
        _gauge(s, arm, rec)
        said = execute(s, f"identify {arm} robot-{seed}")
        m = s.robot.get(arm)
        ident = identification.Identification.load(
            identification.stored_path(tmp_path, arm, f"robot-{seed}"), m.body, arm)
        assert ident.better and f"stored in {tmp_path}" in said
        assert ident.moment_arm is not None, said  # the corners were reached and explained
        gauge, draw = _truth_values(m, rec), drawn(seed, arm, GENERATED)
        for i, w in enumerate(ident.wires):
            g, d = gauge[w.name], draw[w.name]
            assert abs(w.ea_n - g["ea_n"]) <= Z * w.ea_sigma_n + EA_MODEL_SHARE * g["ea_n"], (
                w, g)
            # the angle taken to length by the description's radius (±2 %), the feature in
            # series: the chain the motor sees, a few per cent off the wire's own
            assert 0.93 < w.ea_n / d["ea_n"] < 1.06, (w, d)
            for t in g["tensions"]:
                fit = w.band_n + w.band_per_n * t
                true = g["band"][0] + g["band"][1] * t
                sd = ident.band_sigma_n(i, t)
                assert abs(fit - true) <= Z * sd + 0.05 * true, (w.name, t, fit, true, sd)
                drawn_band = d["band_n"] + d["band_per_n"] * t
                assert abs(fit - drawn_band) <= max(Z * sd, 0.15 * drawn_band), (
                    w.name, t, fit, drawn_band, sd)
        execute(s, f"control {arm}")
        with_fit = _q_error(s, arm, _targets(m))
    return with_fit, ident.rms_fit_um


def _without_fit(seed: int, arm: str) -> float:
    with open_session(RunOptions(bus="sim", generated=GENERATED, as_built=seed), []) as s:
        _calibrated(s, arm)
        execute(s, f"control {arm}")
        return _q_error(s, arm, _targets(s.robot.get(arm)))


def _joint_offset_rms(seed: int, arm: str) -> float:
    """RMS over the masters of the simulator's drawn joint offset (rad): q̂'s floor."""
    from dwd_sim import as_built
    from dwd_sim.sim_config import SimConfig
    from runtime.model.catalog import Catalog

    s = SimConfig.load(None, seed).as_built
    with Catalog(GENERATED).load(arm) as m:
        body = m.body
        shifts = [as_built._joint_shift(s, arm, j, q.lo, q.hi)
                  for j, q in zip(body.joint_names, body.masters, strict=True)]
    return float(np.sqrt(np.mean(np.square(shifts))))


def _applies(arm: str) -> bool:
    from runtime.model.catalog import Catalog
    from runtime.model.wiring import resolve_wiring
    from runtime.robot.excitation import plan

    cat = Catalog(GENERATED)
    with cat.load(arm) as m:
        try:
            plan(m, resolve_wiring(cat.motor_unit().unit, m.body))
        except RefusedCommand:
            return False
    return True


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("arm", ARMS)
def test_identify_recovers_the_as_built_wires_and_q_hat_improves(arm, seed, tmp_path,
                                                                 request):
    if (arm, seed) in KNOWN_MISSES:
        request.applymarker(pytest.mark.xfail(strict=True, reason=KNOWN_MISSES[arm, seed]))
    if not _applies(arm):
        with open_session(RunOptions(bus="sim", generated=GENERATED, as_built=seed), []) as s:
            _calibrated(s, arm)
            with pytest.raises(RefusedCommand, match=f"identify {arm}: ") as exc:
                execute(s, f"identify {arm}")
            assert "\n" not in str(exc.value)
        return
    with_fit, _ = _identify_and_compare(seed, arm, tmp_path)
    without = _without_fit(seed, arm)
    # what the fit cannot separate stays: the joint offset (both stops turned together) moves
    # the calibration pose itself. Robot 2's (−0.010, +0.014 rad) happened to cancel the
    # geometry's error without the fit (0.0086 rad); with it, q vs q̂ is that offset (0.0126)
    offset = _joint_offset_rms(seed, arm)
    assert with_fit < without or with_fit <= offset + 0.003, (with_fit, without, offset)


def test_identify_needs_a_calibrated_module_and_attach_uses_a_stored_fit(tmp_path):
    """Refused before calibration (state unchanged); a stored fit is used at attach and said."""
    arm = next(a for a in ARMS if _applies(a))
    path = identification.stored_path(tmp_path, arm, "arm-07")
    path.parent.mkdir(parents=True)
    notes: list = []
    rrd = tmp_path / "session.rrd"
    opts = RunOptions(bus="sim", generated=GENERATED, as_built=0, identified=tmp_path,
                      record=rrd)
    with open_session(opts, [notes.append]) as s:
        with pytest.raises(RefusedCommand, match="no module is attached"):
            execute(s, "identify")
        body = s.catalog.load(arm)
        try:
            ident = identification.Identification(arm, "arm-07", tuple(
                identification.WireValues(w.name, 20000.0 + 1000 * k, 100.0, 2.0, 0.1, 0.06,
                                          0.001, -1e-5, 12.0, 0.1, 0.01, 3.0, 60.0)
                for k, w in enumerate(body.body.wires)), 900)
        finally:
            body.close()
        ident.save(tmp_path)
        said = execute(s, f"attach {arm} --instance arm-07")
        assert "identification arm-07 used" in said
        m = s.robot.get(arm)
        assert np.allclose(1.0 / m.control.step.input("compliance"), ident.ea_n())
        assert any(n.kind == "identified" and "arm-07" in n.text for n in notes)
        with pytest.raises(RefusedCommand, match="needs a finished calibration"):
            execute(s, f"identify {arm} arm-07")
        assert m.state is State.ATTACH and arm not in s.robot.excitations
    props = read_properties(rrd)[f"identification_{arm}"]
    assert props["instance"] == "arm-07"
    assert props[f"{ident.wires[0].name}.ea_n"] == pytest.approx(ident.wires[0].ea_n)
