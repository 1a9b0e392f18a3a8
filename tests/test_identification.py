"""Identification without the simulator: the fit against known data, the plan on every module,
the stored file and its bad forms.

The fit's model (a wire's compliance behind a friction play) is checked on data
made by that model with noise: the values come back within their stated
standard deviations, as often as a Gaussian says. The plan is checked on every
module in morphologies/: where it applies, the net torque keeps every master
in its stop at every knot; where not, one line says why.
"""

from __future__ import annotations

import numpy as np
import pytest

from runtime.core.errors import ConfigError, RefusedCommand
from runtime.model.wiring import resolve_wiring
from runtime.robot import identification
from runtime.robot.excitation import PUSH_NM, plan
from runtime.robot.ident_fit import PARAMS, fit_wire, play
from tests.conftest import BODY_MODULES, ee_slot_for

TRUE = {"c_m": 1e-3, "compliance_m_per_n": 0.35 / 21000, "band_n": 2.4, "band_per_n": 0.07}


def _cycle(seconds: float = 12.0, n: int = 1200) -> np.ndarray:
    t = np.linspace(0.0, seconds, n)
    return 160.0 + 120.0 * (1.0 - np.abs((t / 3.0) % 2.0 - 1.0))


def test_play_is_coulomb_friction():
    """Rising, the wire lags the motor by the band; falling, it leads; turning, it sticks."""
    f = np.concatenate([np.linspace(100, 200, 101), np.linspace(200, 100, 101)])
    t = play(f, 2.0, 0.05)
    rising, falling = t[50], t[151]
    assert rising == pytest.approx((f[50] - 2.0) / 1.05)
    assert falling == pytest.approx((f[151] + 2.0) / 0.95)
    assert np.ptp(t[101:106]) == 0.0  # stuck just after the turn: the band is not yet crossed


def test_the_fit_recovers_its_model_within_the_stated_uncertainty():
    f = _cycle()
    z = []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        x = TRUE["c_m"] - TRUE["compliance_m_per_n"] * play(f, TRUE["band_n"], TRUE["band_per_n"])
        fit = fit_wire(x + rng.normal(0.0, 2e-6, len(f)), f, 0.35 / 28000)
        z.append([(fit.values[k] - TRUE[k]) / fit.sigma[k] for k in PARAMS])
        assert fit.rms_fit_m < 0.1 * fit.rms_nominal_m  # friction and EA explain the data
    z = np.abs(np.array(z))
    assert np.all(z < 4.5)
    assert np.mean(z < 2.0) > 0.85  # a standard deviation, not a bound pulled from the air


def test_data_the_description_explains_gain_nothing():
    """No friction, the description's EA: the fit is no better than the nominal model."""
    f = _cycle()
    c = 0.35 / 28000
    x = 1e-3 - c * f + np.random.default_rng(1).normal(0.0, 2e-6, len(f))
    fit = fit_wire(x, f, c)
    assert fit.rms_fit_m > 0.9 * fit.rms_nominal_m
    assert fit.values["compliance_m_per_n"] == pytest.approx(c, rel=0.01)


def test_a_fit_needs_a_tension_range():
    with pytest.raises(ValueError, match="tension range"):
        fit_wire(np.zeros(100), np.full(100, 160.0), 1e-5)


@pytest.mark.parametrize("name", BODY_MODULES)
def test_the_plan_keeps_every_master_on_its_stop_or_says_why_not(name, compiled):
    module = compiled[name]
    body = module.body
    wiring = resolve_wiring(compiled["motor_unit"].unit, body, ee_slot_for(compiled, name))
    try:
        p = plan(module, wiring)
    except RefusedCommand as exc:
        assert str(exc).startswith(f"identify {name}: ") and "\n" not in str(exc)
        assert body.calibration.method != "joint_limit" or "stop" in str(exc)
        return
    cal = body.calibration
    side = np.where(np.isclose(cal.q0, body.q_lo), -1.0, 1.0)
    (G,) = module["G"](cal.q0)
    (tau_g,) = module["tau_gravity"](cal.q0)
    into = lambda f: side * (-G.T @ f - tau_g)  # noqa: E731  # > 0: pressed into the stop
    at_cal = into(cal.tension_n)
    assert np.all(at_cal > 0)
    phase1 = p.tension_n[p.times_s < p.corners_from_s]
    for k, f in enumerate(phase1):
        assert np.all(into(f) >= at_cal - 1e-9), (k, f)
    assert np.all(p.tension_n <= wiring.f_max_n) and np.all(p.tension_n >= wiring.f_min_n)
    swing = phase1.max(axis=0) - phase1.min(axis=0)
    assert np.all(swing >= 40.0)  # every wire cycled by tens of newtons
    # phase 2: every other corner of the joint range, each pressed into by at least PUSH_NM
    assert len(p.corners) in (0, 2 ** len(side) - 1)
    seen = {tuple(side)}
    for c in p.corners:
        (Gc,) = module["G"](c.q)
        (tau_c,) = module["tau_gravity"](c.q)
        assert np.all(c.side * (-Gc.T @ c.tension_n - tau_c) >= PUSH_NM - 1e-6)
        assert np.allclose(c.q, np.where(c.side < 0, body.q_lo, body.q_hi))
        seen.add(tuple(c.side))
        k = int(np.searchsorted(p.times_s, c.rest_s[1]))
        assert np.allclose(p.tension_n[k], c.tension_n)  # held through the averaged rest
    assert len(seen) == 2 ** len(side) or not p.corners


def _ident(instance: str = "arm-07") -> identification.Identification:
    w = identification.WireValues("w_a", 25000.0, 300.0, 2.0, 0.1, 0.06, 0.001, -5e-5, 12.0,
                                  0.2, 0.01, 3.0, 40.0)
    arms = np.array([[1.5e-3, 7e-4], [1.6e-4, 5.7e-5], [-8.3e-4, -1.2e-3]])
    return identification.Identification(
        "rigid_arm", instance, (w, identification.WireValues("w_b", *vars_tail(w)),
                                identification.WireValues("w_c", *vars_tail(w))), 900,
        arms, np.full((3, 2), 1e-4), 80.0, 2000.0)


def vars_tail(w: identification.WireValues) -> list:
    return [v for k, v in identification.vars_of(w).items() if k != "name"]


def test_a_stored_identification_reads_back(tmp_path, compiled):
    ident = _ident()
    path = ident.save(tmp_path)
    assert path == tmp_path / "rigid_arm" / "arm-07.yaml"
    back = identification.Identification.load(path, compiled["rigid_arm"].body, "rigid_arm")
    assert back == ident
    assert np.array_equal(back.moment_arm, ident.moment_arm)


@pytest.mark.parametrize("text, words", [
    ("schema: 9\n", "not a dwd identification"),
    ("[1, 2\n", "cannot read it"),
    ("schema: 1\nmodule: continuum_arm\nwires: {}\n", "identifies 'continuum_arm'"),
    ("schema: 1\nmodule: rigid_arm\nwires: {w_a: {}}\n", "wires must be"),
    (None, "moment_arm_m must give each"),
])
def test_a_bad_stored_file_is_one_line_naming_it(tmp_path, compiled, text, words):
    path = tmp_path / "bad.yaml"
    if text is None:  # a good file but for one wire's moment arms
        path = _ident().save(tmp_path)
        text = path.read_text()
        at = text.index("moment_arm_m:")
        text = text[:at] + text[at:].replace("- 0.0015", "- .inf", 1)
    path.write_text(text)
    with pytest.raises(ConfigError, match=words) as exc:
        identification.Identification.load(path, compiled["rigid_arm"].body, "rigid_arm")
    assert str(path) in str(exc.value) and "\n" not in str(exc.value)


def test_a_bad_value_names_its_key(tmp_path, compiled):
    path = _ident().save(tmp_path)
    path.write_text(path.read_text().replace("ea_n: 25000.0", "ea_n: -1.0", 1))
    with pytest.raises(ConfigError, match=r"wires.w_a.ea_n must be > 0"):
        identification.Identification.load(path, compiled["rigid_arm"].body, "rigid_arm")


@pytest.mark.parametrize("bad", ["", "../x", "a b", "-x", "x" * 65])
def test_an_instance_id_is_a_plain_name(bad):
    with pytest.raises(ConfigError, match="instance id"):
        identification.check_instance(bad)
