"""The simulated robot as built (issue 19): the plant is not its description, measurably.

Each perturbation is checked on the built plant by the physical quantity it
changes: the wires' lengths through MuJoCo's own tendons against the
description's (and exactly the as-built fragment's), the stretch under load
against the as-built EA, the friction band against the drawn scale. Modules
come from the morphologies folder.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from dwd_sim import as_built, measure
from dwd_sim.assembly import ModuleFiles
from dwd_sim.sim_config import SimConfig
from runtime.core.errors import ConfigError
from tests.conftest import ARMS, BODY_MODULES, END_EFFECTORS
from tests.plant_helpers import make, run

SEED = 3


def _fragment_lengths(xml: str, cfg: SimConfig | None, module: str, joints: dict[str, float],
                      wires: tuple[str, ...]) -> np.ndarray:
    """The module's own fragment (as built for `cfg`, or as described) set to these joints."""
    spec = as_built.perturb_fragment(mujoco.MjSpec.from_file(xml), module, cfg)
    model = spec.compile()
    data = mujoco.MjData(model)
    for name, value in joints.items():
        data.qpos[model.joint(name).qposadr[0]] = value
    mujoco.mj_fwdPosition(model, data)
    return np.array([data.ten_length[model.tendon(w).id] for w in wires])


@pytest.mark.parametrize("module", BODY_MODULES)
def test_the_wires_measure_the_as_built_geometry_not_the_description(generated, module):
    """MuJoCo's tendon lengths are the as-built fragment's exactly, and differ from the
    description's H by the routing points' and links' perturbation, within its bound."""
    cfg = SimConfig.load(None, SEED)
    ee = module in END_EFFECTORS
    plant = make(generated, cfg, arm=ARMS[0] if ee else module, ee=module if ee else None)
    plant.engage_all()
    run(plant, [20, 8, 12, 15], 0.8)
    truth = plant.truth().module(module)
    joints = dict(zip(truth.names.joints, truth.q_joint, strict=True))
    xml = str(ModuleFiles.read(generated, module).xml)
    built = _fragment_lengths(xml, cfg, module, joints, truth.names.wires)
    described = _fragment_lengths(xml, None, module, joints, truth.names.wires)
    np.testing.assert_allclose(truth.wire_length_m, built, atol=1e-9)
    gap = np.abs(truth.wire_length_m - described)
    spec = mujoco.MjSpec.from_file(xml)
    points = sum(1 for s in spec.sites if as_built.is_routing_site(s.name))
    reach = sum(float(np.linalg.norm(b.pos)) for b in spec.bodies if b.name not in ("world",
                                                                                    "base"))
    s = cfg.as_built
    bound = 2 * s.routing_point_m * points + 2 * s.link_length * reach
    assert gap.max() > 1e-4, (module, gap)  # a tenth of a millimetre at least: not the model
    assert gap.max() < bound, (module, gap, bound)


@pytest.mark.parametrize("module", BODY_MODULES)
def test_routing_points_move_within_their_tolerance(generated, module):
    cfg = SimConfig.load(None, SEED)
    ee = module in END_EFFECTORS
    plant = make(generated, cfg, arm=ARMS[0] if ee else module, ee=module if ee else None)
    nominal = mujoco.MjModel.from_xml_path(str(ModuleFiles.read(generated, module).xml))
    prefix = "ee/" if ee else "arm/"
    shifts = []
    for k in range(nominal.nsite):
        name = nominal.site(k).name
        if as_built.is_routing_site(name):
            shifts.append(plant.model.site(prefix + name).pos - nominal.site_pos[k])
    shifts = np.linalg.norm(np.array(shifts), axis=1)
    assert shifts.max() <= cfg.as_built.routing_point_m + 1e-12
    assert shifts.max() > 0.3 * cfg.as_built.routing_point_m


def test_the_exact_model_is_the_description(generated):
    cfg = SimConfig.load(None, "none")
    assert cfg.as_built is None
    plant = make(generated, cfg, arm=ARMS[0])
    nominal = mujoco.MjModel.from_xml_path(str(ModuleFiles.read(generated, ARMS[0]).xml))
    for k in range(nominal.nsite):
        np.testing.assert_array_equal(plant.model.site("arm/" + nominal.site(k).name).pos,
                                      nominal.site_pos[k])
    assert plant.paths.ea_n == [cfg.wire.axial_stiffness_n] * len(plant.paths.ea_n)


def _soft_or_stiff_wire(generated) -> tuple[int, str, int, float]:
    """(seed, arm, wire index, EA scale) of a wire at least 15 % off the description."""
    for seed in range(20):
        cfg = SimConfig.load(None, seed)
        for arm in ARMS:
            for w, wire in enumerate(ModuleFiles.read(generated, arm).params["wires"]):
                scale = as_built.ea_scale(cfg, f"{arm}/{wire['name']}")
                if abs(scale - 1.0) > 0.15:
                    return seed, arm, w, scale
    pytest.fail("no wire 15 % off its EA in 20 robots: the EA tolerance is not applied")


def test_stretch_under_load_is_the_as_built_ea(generated):
    """Between 10 N and 110 N the wire stretches F·L/EA with its own EA, not the description's."""
    seed, arm, wire, scale = _soft_or_stiff_wire(generated)
    cfg = SimConfig.load(None, seed)
    s = measure.wire_stretch(cfg, generated, arm, wire)
    ea = cfg.wire.axial_stiffness_n
    outside = cfg.wire.relay_length_m
    assert s.ratio(ea * scale, outside) == pytest.approx(1.0, rel=0.05)
    assert abs(s.ratio(ea, outside) - 1.0) > 0.1  # the estimator's EA is off


def test_the_friction_band_scales_with_the_as_built_unit(generated, specs):
    """A unit drawn at twice the paper's friction shows twice its band (the 6 s ramp)."""
    arm = next(a for a in ARMS if specs[a].calibration.method == "joint_limit")
    wire = int(np.argmax(specs[arm].calibration.tension_n))
    only = {k: 0.0 for k in as_built.SCALARS}
    exact = SimConfig.load(None, "none")
    doubled = SimConfig.load({"as_built": {**only, "friction_scale": [2.0, 2.0]}}, SEED)
    base = measure.friction_band_n(exact, generated, arm, wire, 6.0)
    twice = measure.friction_band_n(doubled, generated, arm, wire, 6.0)
    assert twice / base == pytest.approx(2.0, rel=0.1)


def test_the_robot_is_fixed_by_its_seed_and_reported():
    a, b = SimConfig.load(None, 1), SimConfig.load(None, 2)
    assert as_built.ea_scale(a, "rigid_arm/w_a") == as_built.ea_scale(SimConfig.load(None, 1),
                                                                      "rigid_arm/w_a")
    assert as_built.ea_scale(a, "rigid_arm/w_a") != as_built.ea_scale(b, "rigid_arm/w_a")
    built = as_built.effective(a)
    lo, hi = a.as_built.feedback_latency_s
    assert lo <= built.motor.feedback_latency_s <= hi
    assert as_built.effective(built) is built  # applied once
    for seed in range(10):
        c = SimConfig.load(None, seed)
        for what in ("wdu/s0", "gearbox/m1"):
            assert 1.0 <= as_built.friction_scale(c, what) <= 2.0


def test_the_default_robot_is_as_built():
    """The default simulated robot is robot 0 as built; a run's seed alone builds that robot;
    the exact model only when asked for."""
    from dwd_sim import sim_config

    assert sim_config.AS_BUILT_BY_DEFAULT is True
    assert SimConfig.load().as_built.seed == 0
    assert SimConfig.load(None, None, run_seed=4).as_built.seed == 4
    assert SimConfig.load(None, 3).as_built.seed == 3
    assert SimConfig.load(None, "none").as_built is None


def test_a_run_seed_picks_the_robot_unless_one_is_named(tmp_path, monkeypatch):
    from dwd_sim import sim_config

    monkeypatch.setattr(sim_config, "AS_BUILT_BY_DEFAULT", True)
    assert SimConfig.load(None, None, run_seed=4).as_built.seed == 4
    assert SimConfig.load(None, 7, run_seed=4).as_built.seed == 7
    named = tmp_path / "named.yaml"
    named.write_text("as_built: {seed: 9}\n")
    assert SimConfig.load(named, None, run_seed=4).as_built.seed == 9
    exact = tmp_path / "exact.yaml"
    exact.write_text("as_built: none\n")
    assert SimConfig.load(exact, None, run_seed=4).as_built is None


@pytest.mark.parametrize("bad", [{"seed": -1}, {"seed": "x"}, {"wire_ea": 2.0},
                                 {"friction_scale": [2.0, 1.0]}, {"nonsense": 1}])
def test_a_bad_as_built_section_is_refused_by_key(bad):
    with pytest.raises(ConfigError, match="as_built"):
        SimConfig.load({"as_built": bad})


def test_characterise_reports_the_as_built_values(generated):
    cfg = SimConfig.load(None, SEED)
    mu = ModuleFiles.read(generated, "motor_unit").params
    report = as_built.describe(cfg, mu, {m: ModuleFiles.read(generated, m).xml
                                         for m in BODY_MODULES})
    assert report["seed"] == SEED
    assert set(report["modules"]) == set(BODY_MODULES)
    wire = ModuleFiles.read(generated, ARMS[0]).params["wires"][0]["name"]
    assert report["modules"][ARMS[0]]["wire_ea_n"][wire] == round(
        cfg.wire.axial_stiffness_n * as_built.ea_scale(cfg, f"{ARMS[0]}/{wire}"))
    assert as_built.describe(dataclasses.replace(cfg, as_built=None), mu, {}) is None
