"""The paper's state machine for one attached module, as data in one place.

States (paper, State Transition): FREE — zero tension, for safe detachment or
recalibration, reachable from any state; ATTACH — the motor-side features turn
by low-gain velocity control until they engage, only from FREE; CALIBRATE —
apply a tension, let the module settle (by gravity or against a joint limit),
record the winding reference, from any state; CONTROL — track target joint
angles, only from a finished CALIBRATE.

`TRANSITIONS` maps (state, request) to the next state; any pair not in it is
refused. `refusal()` says why and what to do, so the console and scripts can
print one line and leave the state unchanged (as ros2_control's lifecycle
returns FAILURE).
"""

from __future__ import annotations

from enum import StrEnum


class State(StrEnum):
    FREE = "FREE"
    ATTACH = "ATTACH"
    CALIBRATE = "CALIBRATE"
    CONTROL = "CONTROL"


class Request(StrEnum):
    """What an operator (or a fault) asks of a module's state machine."""

    FREE = "free"
    ATTACH = "attach"
    CALIBRATE = "calibrate"
    CONTROL = "control"


#: (state now, request) -> state next. FREE and CALIBRATE from any state; ATTACH only from
#: FREE; CONTROL only from CALIBRATE (and only once it has finished: see `refusal`).
TRANSITIONS: dict[tuple[State, Request], State] = {
    **{(s, Request.FREE): State.FREE for s in State},
    **{(s, Request.CALIBRATE): State.CALIBRATE for s in State},
    (State.FREE, Request.ATTACH): State.ATTACH,
    (State.CALIBRATE, Request.CONTROL): State.CONTROL,
}

_WHY = {
    Request.ATTACH: "ATTACH only starts from FREE",
    Request.CONTROL: "CONTROL needs a finished CALIBRATE",
}


def refusal(module: str, state: State, request: Request, *, calibrated: bool) -> str | None:
    """Why `request` is refused in `state` (None: allowed). `calibrated`: CALIBRATE finished."""
    if (state, request) in TRANSITIONS:
        if request is Request.CONTROL and not calibrated:
            return (f"{module}: CONTROL needs a finished CALIBRATE (calibration still "
                    f"settling); wait settled {module}")
        return None
    if request is Request.ATTACH:
        return f"{module}: {_WHY[request]} (state {state}); run free {module} first"
    if request is Request.CONTROL:
        return (f"{module}: {_WHY[request]} (state {state}); run calibrate {module}")
    return f"{module}: {request.value} is not allowed in state {state}"  # unreachable today


def next_state(state: State, request: Request) -> State:
    """The state `request` leads to; call only after `refusal` returned None."""
    return TRANSITIONS[(state, request)]
