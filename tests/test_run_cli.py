"""`dwd run` as a process: scripts good and bad, and Ctrl-C / SIGTERM leaving zero torque behind."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest

from runtime.motors import protocol as p
from runtime.motors.config import MotorUnitConfig, example_params
from tests.conftest import ARMS, GENERATED, ROOT
from tests.rrd_read import read_rows, read_series

pytestmark = pytest.mark.usefixtures("generated")


def dwd_run(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "runtime", "run", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def script(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "session.dwd"
    path.write_text(text)
    return path


def test_a_good_script_runs_to_its_end(tmp_path):
    arm = ARMS[0]
    path = script(tmp_path, f"# attach and free\nattach {arm}\nwait 0.5\nstatus\n"
                            f"free {arm}\ndetach {arm}\n")
    proc = dwd_run("--bus", "sim", "--generated", str(GENERATED), "--script", str(path),
                   "--no-record")
    assert proc.returncode == 0, proc.stderr
    assert f"{arm}: detached" in proc.stdout
    assert "Traceback" not in proc.stdout + proc.stderr


# a process each: a malformed line and a refused one fast, the rest -m slow (every one of them
# is also refused in-process, tests/test_bad_input*.py)
@pytest.mark.parametrize(("line", "words"), [
    ("frobnicate 3", "unknown command 'frobnicate'"),
    pytest.param("attach a b", "usage: attach [<module>]", marks=pytest.mark.slow),
    pytest.param("target 0.1", "target: no module is attached; attach one first",
                 marks=pytest.mark.slow),
    ("control {arm}", "CONTROL needs a finished CALIBRATE (state ATTACH)"),
    pytest.param("wait 0.2 0.3", "usage: wait", marks=pytest.mark.slow),
    pytest.param("wait state {arm} FLYING", "unknown state 'FLYING'", marks=pytest.mark.slow),
    pytest.param("wait engaged {arm} 0.5", "not engaged after 0.5 s", marks=pytest.mark.slow),
])
def test_a_bad_line_stops_the_script_with_file_and_line(tmp_path, line, words):
    arm = ARMS[0]
    first = "attach {arm}\n" if "{arm}" in line else ""
    path = script(tmp_path, ("# a comment\n\n" + first + line + "\nstatus\n").format(arm=arm))
    proc = dwd_run("--bus", "sim", "--generated", str(GENERATED), "--script", str(path),
                   "--no-record")
    assert proc.returncode == 2
    err = proc.stderr.strip().splitlines()
    number = 4 if first else 3
    assert err[-1].startswith(f"{path}:{number}: "), proc.stderr
    assert words in err[-1]
    assert "Traceback" not in proc.stdout + proc.stderr
    assert f"{path.name}:{number + 1}>" not in proc.stdout  # the script stopped there


def test_bad_arguments_are_one_line_and_exit_2(tmp_path):
    for args, words in ((["--rate", "0"], "--rate 0"), (["--script", "missing.dwd"],
                                                        "no such file"),
                        (["--bus", "nonsense"], "bus 'nonsense'"),
                        (["--bus", "virtual:x", "--sim-config", "a.yaml"], "simulator")):
        proc = dwd_run(*args, "--no-record")
        assert proc.returncode == 2, (args, proc.stderr)
        assert words in proc.stderr and "Traceback" not in proc.stderr


def _last_commands(log: Path) -> dict[int, tuple[str, float]]:
    """Per motor id: the last frame the host sent it ('torque' with its value, or 'stop')."""
    unit = MotorUnitConfig.from_params(example_params())
    ranges = {m.can_id: m.ranges for m in unit.motors}
    last: dict[int, tuple[str, float]] = {}
    for msg in can.LogReader(str(log)):
        motor, ctype = msg.arbitration_id & 0xFF, (msg.arbitration_id >> 24) & 0x1F
        if motor not in ranges:
            continue  # a reply (addressed to the host)
        if ctype == p.CommType.OPERATION_CONTROL:
            req = p.decode_request(msg, ranges[motor])
            last[motor] = ("torque", req.torque_nm + 100 * (abs(req.velocity_rad_s) > 1e-3))
        elif ctype == p.CommType.STOP:
            last[motor] = ("stop", last.get(motor, ("", 0.0))[1])
    return last


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_leaves_zero_torque_then_stop_on_every_motor(tmp_path, sig, code):
    """And the recording is closed whole: readable, up to the signal."""
    arm = ARMS[0]
    log = tmp_path / "session.log"
    rrd = tmp_path / "session.rrd"
    path = script(tmp_path, f"attach {arm}\nwait 120\n")
    proc = subprocess.Popen(
        [sys.executable, "-m", "runtime", "run", "--bus", "sim-realtime", "--generated",
         str(GENERATED), "--can-log", str(log), "--script", str(path), "--record", str(rrd)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < deadline:  # wait until it is turning
        if log.is_file() and log.stat().st_size > 200_000:
            break
        time.sleep(0.2)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert "Traceback" not in out + err
    last = _last_commands(log)
    assert sorted(last) == [1, 2, 3, 4]
    for motor, (kind, torque) in last.items():
        assert kind == "stop", (motor, kind)
        assert abs(torque) < 1e-3, (motor, torque)  # the last type-1 before stop: zero
    series = read_series(rrd)
    ticks = series["/loop/tick"]
    q_hat = series[f"/{arm}/joints/{_first_master(arm)}/q_hat"]
    # its columns since attach: a row per 5 ticks at 500 Hz (the recording's 100 Hz rows)
    assert len(ticks[0]) > 20 and q_hat[0][0] > 0.0
    assert ticks[1][-1] + 1 >= 100 and np.all(np.diff(ticks[1]) > 0)
    assert read_rows(rrd)["/log"] >= 2  # the attach and the signal's FREE are in the text log


def _first_master(arm: str) -> str:
    from runtime.model.module import CompiledModule

    with CompiledModule.load(GENERATED / arm) as m:
        return m.body.masters[0].name
