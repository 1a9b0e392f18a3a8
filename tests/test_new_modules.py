"""Modules nobody tuned for: what `dwd check` accepts attaches, calibrates and tracks; what it
refuses is refused with the pose, the wire or spring and the shortfall in one line.

The descriptions in tests/data/modules/ were written for these tests, of other
topologies than the shipped ones: a 1-DOF pendulum arm, a 2-DOF pan-tilt arm on
three wires with helical segments, a prismatic slide (zero rest force at every
pose) and a spring-return hook end-effector. Variants that cannot be controlled
are made from them here by changing one physical number.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

DATA = Path(__file__).resolve().parent / "data" / "modules"
MODULES = tuple(sorted(p.stem for p in DATA.glob("*.yaml") if p.stem != "motor_unit"))
ARMS = tuple(n for n in MODULES
             if yaml.safe_load((DATA / f"{n}.yaml").read_text())["kind"] == "arm")
END_EFFECTORS = tuple(n for n in MODULES if n not in ARMS)


def _check(capsys, *files: Path) -> tuple[int, str, str]:
    from dwd_codegen.cli import main

    capsys.readouterr()
    code = main(["check", *map(str, files)])
    out = capsys.readouterr()
    return code, out.out, out.err


def _variant(tmp_path: Path, name: str, old: str, new: str) -> Path:
    """A copy of a test description with one number changed, beside the motor-unit."""
    shutil.copy(DATA / "motor_unit.yaml", tmp_path / "motor_unit.yaml")
    text = (DATA / f"{name}.yaml").read_text()
    assert text.count(old) == 1, old
    path = tmp_path / f"{name}.yaml"
    path.write_text(text.replace(old, new))
    return path


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    """Every test description checked and generated (with the motor-unit) into a tmp folder."""
    from dwd_codegen.cli import main

    out = tmp_path_factory.mktemp("generated")
    files = [str(DATA / "motor_unit.yaml"), *(str(DATA / f"{n}.yaml") for n in MODULES)]
    assert main(["check", *files]) == 0  # check ok ...
    assert main(["generate", "--out", str(out), *files]) == 0
    return out


# -- fast: the check's diagnoses ---------------------------------------------------------------

def test_every_test_module_passes_dwd_check_with_attach_checks(capsys):
    code, out, err = _check(capsys, *(DATA / f"{n}.yaml" for n in MODULES))
    assert code == 0, err
    for name in MODULES:  # attach's checks ran at the default rate, the motor-unit beside them
        assert re.search(rf"^{name}: stable at 500 Hz", out, re.M), out
    assert "gains unstable" not in out + err


def test_a_heavy_arm_is_refused_with_pose_wire_and_shortfall_in_one_line(tmp_path, capsys):
    """3 kg at 0.3 m on wires limited to 60 N: the corners cannot be held, whatever the gains."""
    path = _variant(tmp_path, "one_dof_arm",
                    "mass: {kg: 0.30, com: [0, 0, -0.10]", "mass: {kg: 3.0, com: [0, 0, -0.30]")
    text = path.read_text().replace("name: one_dof_arm\n",
                                    "name: one_dof_arm\ntension_limit_n: {min: 5.0, max: 60.0}\n")
    # hanging at q0 = 0 (its weight holds it there; 60 N could not press it onto a stop)
    text = text.replace("q0: {swing: 0.7}", "q0: {swing: 0.0}").replace(
        "tension_n: {w_left: 40, w_right: 5}", "tension_n: {w_left: 8, w_right: 8}")
    path.write_text(text)
    code, _, err = _check(capsys, path)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, lines
    line = lines[0]
    assert line.startswith(f"{path}:") and "gains unstable" not in line
    pose = re.search(r"cannot rest at \[swing (-?[\d.]+)\]", line)
    assert pose and abs(float(pose.group(1))) == pytest.approx(0.63, abs=0.01)
    short = re.search(r"leave ([\d.]+) N m of swing's ([\d.]+) N m unmet", line)
    assert short, line
    # the gravity torque there, computed here: m g l sin q
    assert float(short.group(2)) == pytest.approx(3.0 * 9.81 * 0.30 * np.sin(0.63), rel=0.05)
    assert re.search(r"w_(left|right) at the 60 N maximum", line)
    want = re.search(r"raise tension_limit_n.max to ≥ (\d+) N \(now 60 N; the motor-unit "
                     r"allows 450 N\)", line)
    assert want and 60 < float(want.group(1)) <= 450
    assert re.search(r"narrow swing's range to \[", line)
    # the advice holds: with the maximum it names every pose rests (a 3 kg arm is another
    # plant, so its gains are checked next, and may be refused for themselves)
    path.write_text(text.replace("max: 60.0", f"max: {want.group(1)}"))
    assert "cannot rest" not in _check(capsys, path)[2]


def test_a_hook_whose_spring_overpowers_its_wire_is_refused_naming_the_spring(tmp_path, capsys):
    """A spring ten times stiffer: at the curled end its torque exceeds 120 N on the wire."""
    path = _variant(tmp_path, "hook", "stiffness: 0.5,", "stiffness: 5.0,")
    code, _, err = _check(capsys, path)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, lines
    line = lines[0]
    assert "cannot rest at [curl 1.14]" in line and "gains unstable" not in line
    spring = re.search(r"the springs ask ([\d.]+) N m", line)
    assert spring and float(spring.group(1)) == pytest.approx(5.0 * (1.14 + 0.8), rel=0.02)
    assert "w_curl at the 120 N maximum" in line
    assert "raise tension_limit_n.max" not in line  # the motor-unit's 450 N would not do either
    assert re.search(r"softer or less preloaded springs on curl \(at most [\d.]+ N m there", line)
    assert re.search(r"leave [\d.]+ N m of curl's", line)


def test_a_hook_with_too_small_a_lambda_is_told_the_lambda_that_does(tmp_path, capsys):
    """The QP's regularisation leaves too much unmet: the check names a lambda, and it works."""
    path = _variant(tmp_path, "hook", "lambda: 1.0e6", "lambda: 1.0e2")
    code, _, err = _check(capsys, path)
    assert code == 2 and "gains unstable" not in err
    lam = re.search(r"raise control.lambda to ([\d.e+]+) \(now 100\)", err)
    assert lam, err
    path.write_text(path.read_text().replace("lambda: 1.0e2", f"lambda: {lam.group(1)}"))
    assert _check(capsys, path)[0] == 0


def test_zero_rest_torque_is_not_refused_for_the_qps_own_remainder(capsys):
    """The slide rests with no force anywhere and the pan-tilt's yaw at its centre: the QP
    leaves a remainder there (its minimum tensions against ‖f‖²) that 5 % of zero would
    refuse; the absolute floor (REST_OFFSET against M·ω²) accepts it, as attach does."""
    from dwd_codegen.manifest_params import module_params, motor_unit_params
    from dwd_codegen.model import build
    from dwd_codegen.rate_check import casadi_evaluator
    from dwd_codegen.spec import load
    from runtime.control.gains import loop_gains
    from runtime.control.rest_poses import UNMET_SHARE, required_poses, rest_at
    from runtime.model.params import BodyParams
    from runtime.model.wiring import resolve_wiring
    from runtime.motors.config import MotorUnitConfig

    unit = MotorUnitConfig.from_params(motor_unit_params(load(DATA / "motor_unit.yaml")))
    relative_only = 0
    for name in ("linear_slide", "pan_tilt_arm"):
        spec = load(DATA / f"{name}.yaml")
        body = BodyParams.from_params(module_params(spec, build(spec)), spec.kind, spec.source)
        wiring = resolve_wiring(unit, body)
        gains = loop_gains(body, 1 / 500)
        evaluate = casadi_evaluator(spec)
        for q in required_poses(body):
            rest = rest_at(evaluate, body, wiring, gains, q)
            assert rest.holds, (name, q, rest.unmet, rest.allowed)
            relative_only += bool(np.any(np.abs(rest.unmet) > UNMET_SHARE * np.abs(rest.tau)))
    assert relative_only > 0  # the case the floor is for did occur
    code, _, err = _check(capsys, DATA / "linear_slide.yaml", DATA / "pan_tilt_arm.yaml")
    assert code == 0, err


def test_joint_limit_calibration_says_where_q0_must_be(tmp_path, capsys):
    path = _variant(tmp_path, "pan_tilt_arm", "tension_n: {w_yaw: 60, w_up: 5, w_down: 25}",
                    "tension_n: {w_yaw: 60, w_up: 40, w_down: 40}")
    path.write_text(path.read_text().replace("q0: {yaw: -0.6, pitch: -0.5}",
                                             "q0: {yaw: -0.6, pitch: 0.0}"))
    code, _, err = _check(capsys, path)
    assert code == 2
    assert "method joint_limit needs q0 on a stop (pitch at -0.5 or 0.5)" in err
    assert "(method: joint_limit)" not in err  # not sent to the method it already uses


def test_calibration_advice_stays_within_the_modules_tension_limits(tmp_path, capsys):
    """A wire wound in on the way to the stop is never told to go below the minimum."""
    path = _variant(tmp_path, "linear_slide", "tension_n: {w_left: 15, w_right: 5}",
                    "tension_n: {w_left: 5, w_right: 30}")
    code, _, err = _check(capsys, path)
    assert code == 2
    for value in re.findall(r"calibration.tension_n \w+ to at (?:most|least) ([\d.]+) N", err):
        assert 5.0 <= float(value) <= 450.0, err


def test_a_missing_motor_is_reported_before_schema_errors(tmp_path, capsys):
    path = _variant(tmp_path, "one_dof_arm", "slot: 1\n", "slot: 4\n")
    path.write_text(path.read_text().replace("damping_ratio: 0.9", "damping_ratio: fast"))
    code, _, err = _check(capsys, path)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) >= 2
    assert "slot 4 has no motor" in lines[0], lines


def test_generate_builds_the_valid_modules_and_names_the_bad_one(tmp_path, capsys):
    from dwd_codegen.cli import main

    bad = _variant(tmp_path, "hook", "lambda: 1.0e6", "lambda: 1.0e2")
    shutil.copy(DATA / "linear_slide.yaml", tmp_path / "linear_slide.yaml")
    out = tmp_path / "generated"
    code = main(["generate", "--out", str(out), str(tmp_path / "motor_unit.yaml"),
                 str(tmp_path / "linear_slide.yaml"), str(bad)])
    printed = capsys.readouterr()
    assert code == 2
    assert (out / "linear_slide" / "manifest.json").is_file()
    assert not (out / "hook").exists()
    assert f"not generated: {bad}" in printed.out
    assert printed.err.strip().startswith(f"{bad}:") and "lambda" in printed.err


# -- slow: generated, attached, calibrated and tracked in lock-step ------------------------------

def _ready(session, name: str) -> None:
    from runtime.operator.commands import execute
    from runtime.robot.states import State

    for line in (f"attach {name}", f"wait engaged {name} 40", f"calibrate {name}",
                 f"wait settled {name} 15", f"control {name}"):
        execute(session, line)
    assert session.robot.get(name).state is State.CONTROL


def _track(session, name: str, fractions: tuple[float, ...]) -> list[float]:
    """Visit targets at these fractions of every master's range; the settled |q̂ − q_ref|,
    in units of each master's tolerance (0.02 rad, 1 mm), and q̂ against the truth."""
    from runtime.operator.commands import execute

    m = session.robot.get(name)
    lo, hi = m.body.q_lo, m.body.q_hi
    tol = np.array([0.02 if x.type == "revolute" else 0.001 for x in m.body.masters])
    worst = []
    for k, frac in enumerate(fractions):
        shift = np.roll(np.linspace(frac, 1 - frac, len(lo)), k) if len(lo) > 1 else [frac]
        goal = lo + np.asarray(shift) * (hi - lo)
        cmd = "target " + " ".join(f"{v:.6f}" for v in goal)
        if name in END_EFFECTORS:
            cmd = f"target {name} " + " ".join(f"{v:.6f}" for v in goal)
        execute(session, cmd)
        if name in END_EFFECTORS:  # the hook's dq̂ jitters ±0.1 rad/s (a 20 mm moment arm
            session.advance(4.0)   # amplifies the rotor's buzz) about a still q̂: hold 4 s
        else:
            execute(session, f"wait settled {name} 10")
            session.advance(1.0)
        q_hat = m.control.out.q_hat.copy()
        truth = np.array(session.world.truth().modules[name].q_master)
        # q̂ against the simulator's truth, on robot 0 as built (the default): within a
        # tolerance plus 10 % of the way from the calibration pose. Routing points 1.5 mm off
        # on these 20-30 mm moment arms scale every angle the wires measure by up to ~7 %
        # (one_dof_arm 0.047 rad off at 0.42 from it, the hook 0.095 at 1.02; the rigid arm
        # up to 0.09 at the corners of its range): what the description cannot know, and what
        # identification fits. On the description the hook read 0.023 off, the arms ≤ 0.0075.
        bound = tol + 0.1 * np.abs(goal - m.body.calibration.q0)
        assert np.all(np.abs(truth - q_hat) < bound), (name, goal, q_hat, truth)
        worst.append(float(np.max(np.abs(q_hat - goal) / tol)))
    return worst


@pytest.fixture
def session(built):
    from runtime.session.opening import RunOptions, open_session

    with open_session(RunOptions(bus="sim", generated=built, record=None), []) as s:
        yield s


@pytest.mark.slow
@pytest.mark.parametrize("arm", ARMS)
def test_an_accepted_arm_attaches_and_tracks_its_targets(arm, session):
    _ready(session, arm)  # check ok ⇒ attach succeeds
    errors = _track(session, arm, (0.2, 0.5, 0.8, 0.35))
    assert max(errors) < 1.0, (arm, errors)


@pytest.mark.slow
@pytest.mark.parametrize("ee", END_EFFECTORS)
def test_an_accepted_end_effector_attaches_and_tracks(ee, session):
    _ready(session, ARMS[0])
    _ready(session, ee)
    errors = _track(session, ee, (0.25, 0.6, 0.85))
    # settled within a tolerance of each target, or two at the far end of a spring-return
    # module's range on robot 0 as built: the hook rests 1.8 tolerances (0.036 rad) short of
    # 85 % against its spring and 1.6-1.9× the paper's friction on its path (within 0.9 on
    # the description)
    assert max(errors[:-1]) < 1.0 and errors[-1] < 2.0, (ee, errors)


@pytest.mark.slow
def test_check_ok_implies_attachs_checks_pass_on_the_generated_library(built):
    """The runtime's own check (the generated step, no CasADi) accepts what dwd check did,
    at the default rate, and names the same rest poses."""
    from runtime.control.control_step import ControlStep
    from runtime.model.module import CompiledModule
    from runtime.model.wiring import resolve_wiring

    unit = CompiledModule.load(built / "motor_unit")
    arm = CompiledModule.load(built / ARMS[0])
    try:
        for name in MODULES:
            module = CompiledModule.load(built / name)
            try:
                slot = arm.body.ee_mount.wire_slot if module.kind == "end_effector" else None
                control = ControlStep(module, resolve_wiring(unit.unit, module.body, slot),
                                      period_s=1 / 500)
                assert control.stability.stable and control.stability.poses >= 4, name
            finally:
                module.close()
    finally:
        arm.close()
        unit.close()


# -- dwd new ----------------------------------------------------------------------------------

@pytest.mark.parametrize(("kind", "source"), [("arm", "one_dof_arm"), ("end_effector", "hook")])
def test_dwd_new_writes_a_description_that_passes_check(kind, source, tmp_path, capsys):
    """The template is the tests' module (attached and tracked above) under a new name."""
    from dwd_codegen.cli import main

    shutil.copy(DATA / "motor_unit.yaml", tmp_path / "motor_unit.yaml")
    assert main(["new", kind, "my_module", "--folder", str(tmp_path)]) == 0
    written = (tmp_path / "my_module.yaml").read_text()
    body = written[written.index("name: my_module"):]
    test_module = (DATA / f"{source}.yaml").read_text()
    assert body == test_module[test_module.index(f"name: {source}"):].replace(
        f"name: {source}", "name: my_module")
    code, _, err = _check(capsys, tmp_path / "my_module.yaml")
    assert code == 0, err
    assert main(["new", kind, "my_module", "--folder", str(tmp_path)]) == 2  # never overwrites
    assert "already exists" in capsys.readouterr().err
    assert main(["new", kind, "9lives", "--folder", str(tmp_path)]) == 2


# -- dwd migrate ------------------------------------------------------------------------------

def test_dwd_migrate_turns_old_gains_into_the_response_they_gave(tmp_path, capsys):
    """Kp, Kd, Ki written for the pendulum's response at q0 (M from its link and, through
    G by differences of H, its rotors) come back as that bandwidth, damping and T_i."""
    from dwd_codegen.cli import main
    from dwd_codegen.model import build
    from dwd_codegen.spec import load

    spec = load(DATA / "one_dof_arm.yaml")
    h = build(spec)
    import casadi as ca

    lengths = ca.Function("H", [h.q], [h.lengths])
    q0, dq = 0.7, 1e-6
    g = (np.array(lengths(q0 + dq)) - np.array(lengths(q0 - dq))).ravel() / (2 * dq)
    m = 0.0015 + 0.30 * 0.10 ** 2 + 1.0e-3 / 0.016 ** 2 * float(g @ g)  # I + m d², rotors
    omega, zeta, t_i = 2 * np.pi * 3.0, 0.9, 1.0
    kp, kd = m * omega ** 2, 2 * zeta * omega * m
    text = (DATA / "one_dof_arm.yaml").read_text()
    old = text.replace("  bandwidth_hz: 3.0\n  damping_ratio: 0.9\n",
                       f"  kp: {kp:.6g}      # N m/rad\n  kd: {kd:.6g}\n  ki: {kp / t_i:.6g}\n")
    old = old.replace("  integral_time_s: 1.0\n", "").replace("    rel_tol: 1.0e-9\n",
                                                               "    tol: 1.4e-9\n")
    path = tmp_path / "old_arm.yaml"
    path.write_text(old)
    shutil.copy(DATA / "motor_unit.yaml", tmp_path / "motor_unit.yaml")
    assert _check(capsys, path)[0] == 2  # the old keys are refused ...
    assert main(["migrate", str(path)]) == 0  # ... rewritten ...
    new = yaml.safe_load(path.read_text())["control"]
    assert new["bandwidth_hz"] == pytest.approx(3.0, rel=2e-3)
    assert new["damping_ratio"] == pytest.approx(0.9, rel=2e-3)
    assert new["integral_time_s"] == pytest.approx(1.0, rel=2e-3)
    assert new["estimator"]["rel_tol"] == pytest.approx(1.4e-9 / 1.4, rel=1e-3)
    assert "kp" not in new and "tol" not in new["estimator"]
    assert _check(capsys, path)[0] == 0  # ... and accepted
