"""The fault reactions' thresholds: YAML → validated spec → manifest → typed runtime settings."""

from __future__ import annotations

import json
from dataclasses import asdict

import pytest

from dwd_codegen.errors import SpecError
from dwd_codegen.manifest_params import motor_unit_params
from dwd_codegen.spec import load
from runtime.core.errors import ConfigError, StaleModuleError
from runtime.core.safety_settings import MODULE_KEYS, SafetySettings, settings_from
from runtime.model.params import BodyParams
from runtime.motors.config import MotorUnitConfig, example_params
from tests.conftest import BODY_MODULES, MORPHOLOGIES


def _with(tmp_path, name: str, extra: str):
    path = tmp_path / f"{name}.yaml"
    text = (MORPHOLOGIES / f"{name}.yaml").read_text()
    if extra.startswith("safety:") and "\nsafety:" in text:  # replace the shipped section
        head, _, rest = text.partition("\nsafety:")
        lines = rest.splitlines()[1:]
        while lines and lines[0].startswith(" "):
            lines.pop(0)
        text = head + "\n" + "\n".join(lines)
    path.write_text(text + "\n" + extra + "\n")
    return path


def test_the_shipped_motor_unit_states_the_defaults():
    spec = load(MORPHOLOGIES / "motor_unit.yaml")
    unit = MotorUnitConfig.from_params(motor_unit_params(spec))
    assert unit.safety == SafetySettings()
    assert dict(spec.safety) == asdict(SafetySettings())


def test_motor_unit_values_reach_the_runtime(tmp_path):
    spec = load(_with(tmp_path, "motor_unit", "safety: {missing_reply_ticks: 5, "
                                              "max_temperature_c: 70, limit_margin: 0.1}"))
    unit = MotorUnitConfig.from_params(json.loads(json.dumps(motor_unit_params(spec))))
    assert (unit.safety.missing_reply_ticks, unit.safety.max_temperature_c,
            unit.safety.limit_margin) == (5, 70.0, 0.1)
    assert unit.safety.overtension_ticks == SafetySettings().overtension_ticks  # not given


@pytest.mark.parametrize("module", BODY_MODULES)
def test_a_module_sets_its_own_thresholds_over_the_motor_units(module, tmp_path, generated):
    spec = load(_with(tmp_path, module, "safety: {max_residual_m: 0.012, estimator_ticks: 7}"))
    assert dict(spec.safety) == {"max_residual_m": 0.012, "estimator_ticks": 7}
    manifest = json.loads((generated / module / "manifest.json").read_text())
    params = {**manifest["params"], "safety": dict(spec.safety)}
    body = BodyParams.from_params(params, manifest["kind"])
    unit = MotorUnitConfig.from_params(example_params(safety={"max_residual_m": 0.002,
                                                              "missing_reply_ticks": 4}))
    mine = settings_from(dict(body.safety), unit.safety)
    assert (mine.max_residual_m, mine.estimator_ticks, mine.missing_reply_ticks) == (
        0.012, 7, 4)
    shipped = BodyParams.from_params(manifest["params"], manifest["kind"])
    own = load(MORPHOLOGIES / f"{module}.yaml").safety  # the shipped module's own limits win
    assert settings_from(dict(shipped.safety), unit.safety).max_residual_m == dict(own).get(
        "max_residual_m", 0.002)


@pytest.mark.parametrize(("extra", "words"), [
    ("safety: {missing_reply_ticks: 2.5}", "safety.missing_reply_ticks: expected an integer"),
    ("safety: {max_temperature_c: 900}", "safety.max_temperature_c: must be ≤ 145"),
    ("safety: {limit_margn: 0.1}", "did you mean 'limit_margin'"),
    ("safety: {overtension_margin_n: -1}", "must be ≥ 0"),
    ("safety: 3", "safety: expected a mapping"),
])
def test_bad_motor_unit_values_are_refused_with_their_key(tmp_path, extra, words):
    with pytest.raises(SpecError, match=words):
        load(_with(tmp_path, "motor_unit", extra))


def test_a_module_cannot_set_the_motors_thresholds(tmp_path):
    with pytest.raises(SpecError, match=r"missing_reply_ticks: a threshold of the motors or "
                                        r"the bus.*motor_unit.yaml"):
        load(_with(tmp_path, BODY_MODULES[0], "safety: {missing_reply_ticks: 2}"))
    assert "missing_reply_ticks" not in MODULE_KEYS


@pytest.mark.parametrize(("safety", "words"), [
    ({"missing_reply_ticks": 0}, "missing_reply_ticks: must be in"),
    ({"max_residual_m": float("nan")}, "max_residual_m: must be in"),
    ({"bogus": 1}, "safety.bogus: unknown key"),
    ([1, 2], "safety: must be a mapping"),
])
def test_a_damaged_manifest_is_refused(safety, words):
    with pytest.raises(ConfigError, match=words):
        MotorUnitConfig.from_params(example_params(safety=safety))


def test_a_damaged_module_manifest_says_rebuild(generated):
    manifest = json.loads((generated / BODY_MODULES[0] / "manifest.json").read_text())
    params = {**manifest["params"], "safety": {"missing_reply_ticks": 2}}
    with pytest.raises(StaleModuleError, match=r"safety.missing_reply_ticks: unknown key.*make "
                                               r"generate"):
        BodyParams.from_params(params, manifest["kind"])
