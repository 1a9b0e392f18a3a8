"""CAN traces: `--can-log` names the bus's channel; `dwd replay` decodes a trace back."""

from __future__ import annotations

import json
import uuid

import can
import numpy as np
import pytest

from runtime.cli import main as dwd
from runtime.model.module import CompiledModule
from runtime.motors import protocol as p
from runtime.motors.bus import SIM_CHANNEL, frame_to_message, open_bus
from runtime.motors.can_trace import Note, Tick, decode
from runtime.motors.driver import MotorUnitDriver
from runtime.motors.ranges import ranges_for
from tests.rrd_read import read_scalars

LSB_NM = ranges_for("RS00").lsb("torque")
TICKS = 200


@pytest.fixture(scope="module")
def unit(generated):
    with CompiledModule.load(generated / "motor_unit") as mu:
        return mu.unit


def scripted_torques(n: int) -> np.ndarray:
    k = np.arange(n)[:, None]
    return np.round(4.5 * np.sin(0.05 * k + np.arange(4)) + 0.3 * (k % 7), 6)  # inside f_max·r


@pytest.fixture(scope="module")
def trace(unit, tmp_path_factory):
    """A scripted run over dwd-sim, logged: (trace path, torques commanded per tick)."""
    path = tmp_path_factory.mktemp("trace") / "run.log"
    sent = scripted_torques(TICKS)
    with open_bus("sim", can_log=path) as bus, MotorUnitDriver(bus, unit) as driver:
        for row in sent:
            driver.tick_torques(row)
    return path, sent


def test_logged_frames_carry_the_bus_channel_name(trace, tmp_path):
    lines = trace[0].read_text().splitlines()
    assert lines and all(line.split()[1] == SIM_CHANNEL for line in lines)
    assert {line.split()[-1] for line in lines} == {"T", "R"}  # sent and received
    channel = f"dwd-test-{uuid.uuid4().hex[:8]}"
    with open_bus(f"virtual:{channel}", can_log=tmp_path / "v.log") as bus:
        bus.send(frame_to_message(p.enable(1, 0xFD)))
    (line,) = (tmp_path / "v.log").read_text().splitlines()
    assert line.split()[1] == channel and line.endswith(" T")


def test_replay_reproduces_the_commanded_torques(trace, unit):
    path, sent = trace
    dec, items = decode(can.LogReader(str(path)), unit)
    ticks = [i for i in items if isinstance(i, Tick)]
    assert len(ticks) == TICKS + 1  # and the zero torque of close()
    got = np.array([t.torque_cmd for t in ticks])
    limit = np.array([m.torque_limit_nm for m in unit.motors])  # the driver's clamp: f_max·r
    np.testing.assert_allclose(got[:-1], np.clip(sent, -limit, limit), atol=LSB_NM)
    assert np.all(got[-1] == pytest.approx(0.0, abs=LSB_NM))
    measured = np.array([t.torque_meas for t in ticks[:-1]])
    assert np.all(np.isfinite(measured))  # every command answered, within the tick
    for m, motor in enumerate(dec.summary()["motors"]):
        assert motor["commands"] == TICKS + 1
        assert (motor["missing"], motor["late"], motor["faults"]) == (0, 0, [])
        assert motor["torque_cmd_min_nm"] == pytest.approx(min(sent[:, m].min(), 0), abs=LSB_NM)
        assert motor["torque_cmd_max_nm"] == pytest.approx(max(sent[:, m].max(), 0), abs=LSB_NM)
    assert not [i for i in items if isinstance(i, Note)]


def test_dwd_replay_prints_the_summary_and_records_it(trace, generated, tmp_path, capsys):
    path, sent = trace
    assert dwd(["replay", str(path), "--generated", str(generated), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert [m["motor"] for m in summary["motors"]] == ["m1", "m2", "m3", "m4"]
    assert summary["malformed_frames"] == summary["unknown_frames"] == 0
    assert dwd(["replay", str(path), "--generated", str(generated)]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[1].split()[:4] == ["motor", "id", "frames", "cmds"]
    assert table[2].split()[:2] == ["m1", "1"] and table[2].split()[3] == str(TICKS + 1)
    out = tmp_path / "replay.rrd"
    assert dwd(["replay", str(path), "--generated", str(generated), "--record", str(out)]) == 0
    cmd = read_scalars(out, "/motors/m2/torque_cmd", timeline="trace_time")
    values = [cmd[t] for t in sorted(cmd)]
    np.testing.assert_allclose(values[:-1], sent[:, 1], atol=LSB_NM)
    assert len(read_scalars(out, "/motors/m4/temperature", timeline="trace_time")) == TICKS + 1


def test_replay_finds_missing_and_late_replies_and_faults(unit, tmp_path):
    path = tmp_path / "faulty.log"
    with open_bus("sim", can_log=path) as bus, MotorUnitDriver(bus, unit) as driver:
        driver.tick_torques([0, 0, 0, 0])
        bus.wrapped.unit.motors[2].faults.stop_replying = True
        driver.tick_torques([0, 0, 0, 0])
        bus.wrapped.unit.motors[2].faults.stop_replying = False
        bus.wrapped.unit.motors[3].faults.reply_delay_s = 0.003  # more than one 2 ms tick
        driver.tick_torques([0, 0, 1, 0])
        bus.wrapped.unit.motors[3].faults.reply_delay_s = 0.0
        for _ in range(3):
            driver.tick_torques([0, 0, 2, 0])
        bus.wrapped.unit.motors[4].faults.set_fault_bit(p.FeedbackFault.STALL_OVERLOAD)
        driver.tick_torques([1, 1, 1, 1])
        stats = driver.stats
    dec, items = decode(can.LogReader(str(path)), unit)
    by = {m["motor"]: m for m in dec.summary()["motors"]}
    assert by["m2"]["missing"] == 1 and by["m3"]["missing"] == 1 and by["m3"]["late"] == 1
    # what the driver saw: ticks without a fresh reply, which after a lost reply last until its
    # reply ledger has resynchronised (the trace, read whole, pairs them exactly)
    assert stats.by_motor_missing.get(2, 0) >= 1 and stats.by_motor_missing.get(3, 0) >= 1
    assert stats.late_replies >= 1 and 1 not in stats.by_motor_missing
    assert by["m1"]["missing"] == by["m1"]["late"] == 0
    assert "STALL_OVERLOAD" in by["m4"]["faults"] and by["m4"]["fault_reports"] == 1
    notes = [i for i in items if isinstance(i, Note)]
    assert any(n.level == "ERROR" and "m4" in n.text for n in notes)
    assert sum("no reply" in n.text for n in notes) == 2


@pytest.mark.parametrize(("name", "content", "message"), [
    ("absent.log", None, "no such file"),
    ("trace.rrd", b"hello", "use a .log, .blf or .asc"),
    ("broken.blf", b"LOGG" + bytes(60), "unreadable trace"),
])
def test_replay_refuses_bad_traces_in_one_line(generated, tmp_path, capsys, name, content,
                                               message):
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    assert dwd(["replay", str(path), "--generated", str(generated)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("dwd replay: ") and message in err and "\n" not in err


def test_replay_without_the_motor_unit_says_what_to_do(trace, tmp_path, capsys):
    assert dwd(["replay", str(trace[0]), "--generated", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "motor_unit" in err and "make generate" in err and "\n" not in err.strip()
