"""The state machine's table: every allowed and every refused transition, and the reasons."""

from __future__ import annotations

import itertools

import pytest

from runtime.robot.states import TRANSITIONS, Request, State, next_state, refusal

ALLOWED = {
    (State.FREE, Request.FREE): State.FREE,
    (State.ATTACH, Request.FREE): State.FREE,
    (State.CALIBRATE, Request.FREE): State.FREE,
    (State.CONTROL, Request.FREE): State.FREE,
    (State.FREE, Request.ATTACH): State.ATTACH,
    (State.FREE, Request.CALIBRATE): State.CALIBRATE,
    (State.ATTACH, Request.CALIBRATE): State.CALIBRATE,
    (State.CALIBRATE, Request.CALIBRATE): State.CALIBRATE,
    (State.CONTROL, Request.CALIBRATE): State.CALIBRATE,
    (State.CALIBRATE, Request.CONTROL): State.CONTROL,
}


def test_the_table_is_exactly_the_papers():
    assert dict(TRANSITIONS) == ALLOWED


@pytest.mark.parametrize(("state", "req"), list(itertools.product(State, Request)))
def test_every_pair_is_allowed_or_refused_with_what_to_do(state, req):
    why = refusal("rigid_arm", state, req, calibrated=True)
    if (state, req) in ALLOWED:
        assert why is None
        assert next_state(state, req) is ALLOWED[(state, req)]
    else:
        assert why is not None and why.startswith("rigid_arm: ")
        assert f"state {state}" in why
        assert ("run free rigid_arm" in why) or ("run calibrate rigid_arm" in why)


def test_control_needs_a_finished_calibration():
    why = refusal("rigid_arm", State.CALIBRATE, Request.CONTROL, calibrated=False)
    assert why is not None and "finished CALIBRATE" in why and "wait settled rigid_arm" in why


def test_the_refusal_the_issue_quotes():
    assert refusal("rigid_arm", State.FREE, Request.CONTROL, calibrated=False) == (
        "rigid_arm: CONTROL needs a finished CALIBRATE (state FREE); run calibrate rigid_arm")
