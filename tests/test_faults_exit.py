"""An exception inside the loop of `dwd run`: zero torque then stop to every motor, the
recording closed whole, one line on stderr and exit code 1 (in lock-step and in real time)."""

from __future__ import annotations

import can
import pytest

from dwd_lab.fault_readback import read_back
from runtime.motors import protocol as p
from runtime.motors.config import MotorUnitConfig, example_params
from runtime.operator import run
from runtime.robot.robot import Robot
from tests.conftest import ARMS, GENERATED

pytestmark = pytest.mark.usefixtures("generated")


class Boom(RuntimeError):
    pass


@pytest.mark.parametrize("bus", ["sim", "sim-realtime"])
def test_an_exception_in_the_loop_stops_the_motors_and_exits_1(bus, tmp_path, monkeypatch,
                                                                capsys):
    arm = ARMS[0]
    script = tmp_path / "s.dwd"
    script.write_text(f"attach {arm}\nwait 30\n")
    log, rrd = tmp_path / "s.log", tmp_path / "s.rrd"
    ticks = [0]
    tick = Robot.tick

    def failing(self, *args, **kwargs):
        ticks[0] += 1
        if ticks[0] == 400:  # in ATTACH, its motors turning
            raise Boom("a bug in a tick")
        return tick(self, *args, **kwargs)

    monkeypatch.setattr(Robot, "tick", failing)
    code = run.main(["--bus", bus, "--generated", str(GENERATED), "--script", str(script),
                     "--can-log", str(log), "--record", str(rrd)])
    err = capsys.readouterr().err
    assert code == 1, err
    said = [line for line in err.splitlines() if "control loop failed" in line]
    assert len(said) == 1 and "Boom('a bug in a tick')" in said[0], err
    assert "Traceback" not in err
    unit = MotorUnitConfig.from_params(example_params())
    ranges = {m.can_id: m.ranges for m in unit.motors}
    last: dict[int, list[tuple[str, float]]] = {}
    for msg in can.LogReader(str(log)):
        motor, kind = msg.arbitration_id & 0xFF, (msg.arbitration_id >> 24) & 0x1F
        if motor in ranges and kind == p.CommType.OPERATION_CONTROL:
            r = p.decode_request(msg, ranges[motor])
            last.setdefault(motor, []).append(("command", abs(r.torque_nm) + abs(r.kd)))
        elif motor in ranges and kind == p.CommType.STOP:
            last.setdefault(motor, []).append(("stop", 0.0))
    assert sorted(last) == sorted(ranges)
    for frames in last.values():
        assert frames[-1][0] == "stop" and frames[-2][0] == "command"
        assert frames[-2][1] < 1e-3  # zero torque (and no velocity loop) before stop
    back = read_back(rrd)
    assert back.error is None and back.ticks >= 300
    assert back.logged("control loop stopped"), (err, back.log)
