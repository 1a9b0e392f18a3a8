"""The simulated robot in its own process (`dwd sim serve`) behind the `dwd-sim` interface.

Frames over the socket are the in-process unit's frames bit for bit; either side dying
is what the robot would see: the host's next tick is one bus error naming the simulated
robot, and a host that goes silent leaves the motors to their canTimeout.
"""

from __future__ import annotations

import os
import signal
import time

import can
import pytest

from runtime.core.errors import BusFault
from runtime.model.catalog import Catalog
from runtime.motors import protocol as p
from runtime.motors.bus import open_bus
from runtime.motors.driver import MotorUnitDriver
from runtime.motors.events import BusError
from tests.conftest import ARMS, GENERATED

pytestmark = pytest.mark.usefixtures("generated")


def _unit():
    unit = Catalog(GENERATED).motor_unit().unit
    assert unit is not None
    return unit


def _sim(unit, **extra):
    return {"tick_s": 0.002, "seed": 4, "motor_ids": tuple(m.can_id for m in unit.motors),
            "host_id": unit.host_id, **extra}


def _trace(spec: str, unit, torques) -> list[tuple]:
    """Every motor's feedback over a run of torque ticks."""
    out = []
    with open_bus(spec, **_sim(unit)) as bus, MotorUnitDriver(bus, unit) as driver:
        for t in torques:
            r = driver.tick_torques([t] * len(unit.motors))
            out.append(tuple((f.position_rad, f.velocity_rad_s, f.torque_nm, f.fresh)
                             for f in r.feedback))
    return out


def test_the_child_process_answers_as_the_in_process_unit_bit_for_bit():
    unit = _unit()
    torques = [0.3 * ((k // 25) % 3 - 1) for k in range(200)]
    remote = _trace("sim", unit, torques)
    local = _trace("sim-inproc", unit, torques)
    assert remote == local
    assert all(all(m[3] for m in tick) for tick in remote)  # every reply on time
    assert remote[-1] != remote[0]  # the motors moved


def test_the_world_and_its_truth_come_over_the_socket():
    unit = _unit()
    with open_bus("sim", **_sim(unit, plant="mujoco", generated=str(GENERATED))) as bus:
        assert bus.world.attached() == (None, None)
        bus.world.attach(ARMS[0])
        assert bus.world.attached()[0] == ARMS[0]
        truth = bus.world.truth()
        assert ARMS[0] in truth.modules and truth.motors
        with pytest.raises(Exception, match="not on the simulated robot"):
            bus.world.detach("no_such_module")


def test_the_simulated_robot_dying_is_one_bus_error_naming_it():
    unit = _unit()
    with open_bus("sim", **_sim(unit)) as bus, MotorUnitDriver(bus, unit) as driver:
        driver.tick_torques([0.0] * len(unit.motors))
        os.kill(bus.process.proc.pid, signal.SIGKILL)
        bus.process.proc.wait(10)
        r = driver.tick_torques([0.0] * len(unit.motors))
        errors = [e for e in r.events if isinstance(e, BusError)]
        assert errors and "killed by signal 9" in errors[0].detail
        assert bus.gone and "dwd sim serve" in bus.gone
        with pytest.raises(can.CanOperationError, match="is gone"):
            bus.send(can.Message(arbitration_id=1, is_extended_id=True))


def test_a_host_that_goes_silent_leaves_the_motors_to_their_can_timeout():
    unit = _unit()
    bus = open_bus("sim-realtime", **_sim(unit))
    driver = MotorUnitDriver(bus, unit, reply_deadline_s=0.01)
    driver.start()
    for _ in range(20):
        driver.tick_torques([0.2] * len(unit.motors))
        time.sleep(0.002)
    proc = bus.process
    for sock in (bus._bus, bus._hands):  # the host dies: its sockets close, no goodbye
        sock.close()
    assert proc.proc.wait(30) == 0
    time.sleep(0.2)
    said = " ".join(proc._errors)
    assert "without a goodbye" in said
    waited = float(said.split("every motor in reset mode ")[1].split()[0])
    assert unit.can_timeout_ms / 1000 <= waited + 0.01
    assert waited < unit.can_timeout_ms / 1000 + 0.2
    driver._closed = True  # nothing left to stop
    bus.shutdown()


def test_a_bad_sim_config_is_one_line_and_nothing_left_running(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("motor: {no_such_key: 1}\n")
    with pytest.raises(Exception) as info:
        open_bus("sim", plant="mujoco", generated=str(GENERATED), sim_config=str(bad))
    assert "did not start" in str(info.value) and "\n" not in str(info.value)


def test_the_stop_awaits_each_reply_before_the_next_frame(tmp_path):
    """On the trace: every motor's zero-torque and stop frames each go out only once the
    motor has answered everything it was sent before."""
    unit = _unit()
    log = tmp_path / "bus.log"
    with open_bus("sim", can_log=log, **_sim(unit)) as bus, MotorUnitDriver(bus, unit) as drv:
        for _ in range(10):
            drv.tick_torques([0.1] * len(unit.motors))
    owed = {m.can_id: 0 for m in unit.motors}
    ends: dict[int, list[tuple[str, int]]] = {cid: [] for cid in owed}
    for line in log.read_text().splitlines():
        arb = line.split()[2].partition("#")[0]
        aid = int(arb, 16)
        ctype = aid >> 24
        if line.endswith(" T"):
            cid = aid & 0xFF
            if ctype in (p.CommType.OPERATION_CONTROL, p.CommType.STOP) and cid in owed:
                ends[cid].append((p.CommType(ctype).name, owed[cid]))
            if cid in owed:
                owed[cid] += 1
        elif ctype in (p.CommType.FEEDBACK, p.CommType.READ_PARAM):
            owed[(aid >> 8) & 0xFF] -= 1
    for cid, sent in ends.items():
        assert [k for k, _ in sent[-2:]] == ["OPERATION_CONTROL", "STOP"], cid
        assert [n for _, n in sent[-2:]] == [0, 0], (cid, sent[-3:])
        assert owed[cid] == 0, cid  # and the stop's own reply came before the log closed


def test_a_rate_the_bus_cannot_carry_is_refused_with_the_figure():
    import subprocess
    import sys

    from runtime.motors.bus_time import max_rate_hz
    from runtime.session.opening import REPLY_WINDOW, check_bus_rate
    from tests.conftest import ROOT

    unit = _unit()
    typical_hz, _ = max_rate_hz([(m.can_id, m.ranges) for m in unit.motors], unit.host_id)
    check_bus_rate(500.0, unit)
    check_bus_rate(REPLY_WINDOW * typical_hz - 1, unit)
    # 800 Hz: the eight frames (about 1.17 ms) outlast the tick's reply window (1.0 ms), so
    # the last motor's reply missed every tick and it went FREE within three
    for rate in (800.0, 1000.0):
        with pytest.raises(Exception, match=r"carries at most \d+ ticks a second") as info:
            check_bus_rate(rate, unit)
        assert f"{len(unit.motors)} motors" in str(info.value)
    proc = subprocess.run([sys.executable, "-m", "runtime", "run", "--rate", "1000",
                           "--generated", str(GENERATED), "--no-record"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "carries at most" in proc.stderr


def test_a_named_python_can_interface_opens_through_the_robot_path():
    """`INTERFACE:CHANNEL` is how the robot's socketcan:can0 opens: here with `virtual`, the
    same code path with an interface this kernel has, through set-up to a refusal that names
    the silent motors (nobody answers on an empty virtual channel)."""
    unit = _unit()
    with open_bus(f"virtual:robot-{os.getpid()}") as bus:
        assert not getattr(bus, "answers_at_once", False)
        with pytest.raises(BusFault, match="no reply to stop"):
            MotorUnitDriver(bus, unit, setup_timeout_s=0.01, setup_attempts=1).start()


def test_dwd_run_says_in_one_line_that_the_simulated_robot_died(tmp_path):
    """The operator's process frees every module and exits 1 with one line naming it."""
    import subprocess
    import sys

    from tests.conftest import ROOT

    path = tmp_path / "long.dwd"
    path.write_text(f"attach {ARMS[0]}\nwait 600\n")
    log = tmp_path / "bus.log"
    proc = subprocess.Popen(
        [sys.executable, "-m", "runtime", "run", "--bus", "sim-realtime", "--generated",
         str(GENERATED), "--script", str(path), "--no-record", "--can-log", str(log)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (log.is_file() and log.stat().st_size > 20_000):
        time.sleep(0.2)
    from pathlib import Path

    children = []
    for task in Path(f"/proc/{proc.pid}/task").iterdir():
        children += (task / "children").read_text().split()
    sims = [int(c) for c in children if b"dwd_sim" in Path(f"/proc/{c}/cmdline").read_bytes()]
    assert len(sims) == 1
    os.kill(sims[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    assert "Traceback" not in err
    said = [line for line in err.splitlines() if "is gone" in line]
    assert said and all("killed by signal 9" in line for line in said)
    assert len(said) <= 2, err  # the loop's note and dwd run's own line, nothing per frame


def test_the_fault_hooks_reach_the_motors_in_the_other_process():
    from runtime.motors.events import MissingReply

    unit = _unit()
    first = unit.motors[0]
    with open_bus("sim", **_sim(unit)) as bus, MotorUnitDriver(bus, unit) as driver:
        bus.unit.motors[first.can_id].faults.stop_replying = True
        r = driver.tick_torques([0.0] * len(unit.motors))
        assert [e.name for e in r.events if isinstance(e, MissingReply)] == [first.name]
        bus.unit.motors[first.can_id].faults.stop_replying = False
        assert bus.unit.motors[first.can_id].mode is p.MotorMode.RUN
        bus.unit.power_cycle([first.can_id])
        assert bus.unit.motors[first.can_id].mode is p.MotorMode.RESET
        with pytest.raises(AttributeError):
            bus.unit.motors[first.can_id].faults.no_such_hook = 1


def test_every_hand_of_the_world_reaches_the_simulators_process():
    """Each public method of the in-process world is a call the remote world forwards (or
    `truth` and `points`, which it reads itself, off the loop's thread in real time): a hand
    added to one and not the other is caught here."""
    import inspect

    from dwd_sim.client import RemoteWorld
    from dwd_sim.world import SimWorld

    public = {n for n, _ in inspect.getmembers(SimWorld, inspect.isfunction)
              if not n.startswith("_")}
    read = {"truth", "points"}
    assert all(callable(getattr(RemoteWorld, n, None)) for n in read)
    assert public - read == set(RemoteWorld.CALLS), public ^ set(RemoteWorld.CALLS)
