"""The console's commands without a terminal: the table, the defaults, the operator's units.

One lock-step session walks an arm and an end-effector through their states
with every module left out of the lines, checking that each command chooses
the only module that fits and says which (and refuses, naming the candidates,
when several fit); the width of a gripper with a width mode is refused and
reported in the jaws' millimetres. The command table gives every usage line,
help text and example; repeated warnings are summarised with a count.
"""

from __future__ import annotations

import io
import logging
import re
import time
from types import SimpleNamespace

import numpy as np
import pytest

from dwd_lab.bench_faults import default_modules
from dwd_lab.fault_suite import fault_sim_config
from runtime.core.errors import DwdError
from runtime.core.notes import Repeats
from runtime.operator.commands import COMMANDS, UsageError, execute
from runtime.operator.console_screen import Printer, Screen
from runtime.session.opening import RunOptions, open_session
from tests.conftest import ARMS, END_EFFECTORS, GENERATED

pytestmark = pytest.mark.usefixtures("generated")


def _refused(s, line: str) -> str:
    with pytest.raises(DwdError) as caught:
        execute(s, line)
    return str(caught.value)


def test_help_gives_each_commands_usage_what_it_does_and_an_example():
    for name, c in COMMANDS.items():
        text = COMMANDS["help"].run(None, [name])  # help reads only the table
        assert text.splitlines()[0] == f"usage: {c.usage}"
        assert c.usage.split()[0] == name and c.help
        example = text.splitlines()[-1]
        assert example.startswith(f"example: {name}"), text
    listing = COMMANDS["help"].run(None, [])
    assert all(c.usage in listing for c in COMMANDS.values())


@pytest.fixture(scope="module")
def session(generated):
    notes: list = []
    with open_session(RunOptions(bus="sim", generated=GENERATED,  # quick ATTACH
                                 sim_config=fault_sim_config()), [notes.append]) as s:
        s.notes_seen = notes
        yield s


def test_a_malformed_line_quotes_the_usage_from_the_table(session):
    for line in ("status now", "modules all", "watch a b", "place thing", "phase",
                 "attach a b", "control a b"):
        with pytest.raises(UsageError) as caught:
            execute(session, line)
        assert str(caught.value).startswith(f"usage: {COMMANDS[line.split()[0]].usage}")


def test_commands_left_without_a_module_choose_the_one_that_fits_and_say_so(session):
    s = session
    arm, ee = default_modules(GENERATED)
    assert "no module is attached" in _refused(s, "calibrate")
    if len(ARMS) > 1:
        assert all(a in _refused(s, "attach") for a in ARMS)
    s.advance(0.1)
    status = execute(s, "status")
    assert re.search(r"lock-step at 500 Hz, simulated t = 0\.1\d* s, \d+ ticks", status)
    assert "achieved" not in status and "jitter" not in status

    execute(s, f"attach {arm}")
    said = execute(s, "wait engaged")
    assert said.startswith(f"{arm}: engaged after") and "(the only module attached)" in said
    assert execute(s, "calibrate") == f"{arm}: CALIBRATE (the only module attached)"
    assert "the only module attached" in execute(s, "wait settled")
    assert execute(s, "control") == f"{arm}: CONTROL (the only module attached)"

    if len(END_EFFECTORS) > 1:
        assert all(e in _refused(s, "attach") for e in END_EFFECTORS)
    execute(s, f"attach {ee}")
    assert execute(s, "wait engaged").endswith("(the only module in ATTACH)")
    assert execute(s, "calibrate") == (f"{ee}: CALIBRATE (the only module engaged and "
                                       "waiting to calibrate)")
    both = _refused(s, "wait settled")  # the arm in CONTROL and the gripper calibrating
    assert "which module?" in both and arm in both and ee in both
    execute(s, f"wait settled {ee}")
    assert execute(s, "control") == (f"{ee}: CONTROL (the only module calibrated and waiting "
                                     "for control)")
    m = s.robot.get(arm)
    mid = (m.body.q_lo + m.body.q_hi) / 2
    said = execute(s, "target " + " ".join(f"{v:.4f}" for v in mid))
    assert said.startswith(f"{arm}: moving to") and said.endswith("(the arm)")
    assert execute(s, "grasp L1").endswith("(the end-effector)")
    assert execute(s, "open").endswith("(the end-effector)")
    execute(s, "wait 1")

    listed = execute(s, "modules")
    assert "motor_unit" not in listed and "(attached, CONTROL)" in listed
    assert "motor_unit" not in _refused(s, "attach no_such_module")

    _width_in_the_operators_units(s, s.robot.get(ee))
    assert execute(s, "detach") == f"{ee}: detached (the outermost module)"
    assert execute(s, "detach") == f"{arm}: detached (the only module attached)"


def _width_in_the_operators_units(s, m) -> None:
    c = m.body.control
    if c.width_open_m is None:
        assert "has no width mode" in _refused(s, "width 0.02")
        return
    lo, hi = sorted(c.width_open_m + c.width_per_master * np.array([m.body.q_lo[0],
                                                                    m.body.q_hi[0]]))
    for word in ("1", "20", f"{hi + 0.001:g}", f"{lo - 0.001:g}"):
        why = _refused(s, f"width {word}")
        assert f"width {word} m ({float(word) * 1000:g} mm) is outside the jaws' " \
               f"{lo * 1000:.1f}..{hi * 1000:.1f} mm" in why, why
        assert "close=" not in why  # not in the master's internal units
    asked = lo + 0.25 * (hi - lo)
    seen = len(s.notes_seen)
    assert execute(s, f"width {asked:.4f}").startswith(f"{m.name}: to {asked * 1000:.1f} mm")
    s.wait_until(lambda: any(n.kind == "width" for n in s.notes_seen[seen:]), 10.0, "width")
    note = next(n for n in s.notes_seen[seen:] if n.kind == "width")
    got = float(re.search(r"the jaws are ([\d.]+) mm apart", note.text)[1])
    assert got == pytest.approx(m.control.width_m() * 1000, abs=0.15)  # what it read then
    if abs(got - asked * 1000) > 0.5:  # short: it says by how much and why
        assert f"than the {asked * 1000:.1f} mm asked: " in note.text, note.text
    assert re.search(r"jaws [\d.]+ mm", m.status())


def test_a_repeated_warning_is_shown_now_and_then_with_a_count():
    now = [0.0]
    r = Repeats(every_s=5.0, clock=lambda: now[0])
    assert r.seen("clock", "behind 0.1") == "behind 0.1"
    shown = []
    for k in range(1, 20):
        now[0] = k * 0.5
        shown.append(r.seen("clock", f"behind {k}"))
    assert [x for x in shown if x] == ["behind 10 (10× in the last 5 s, 11× in all)"]
    assert r.due() == []
    now[0] = 15.0
    assert r.due() == ["behind 19 (9× in the last 10 s, 20× in all)"]
    assert r.due() == []
    assert r.summary() == ["20×, last 6 s ago: behind 19"]


def test_the_consoles_printer_summarises_warnings_from_the_log():
    out, logged = io.StringIO(), []
    session = SimpleNamespace(repeats=Repeats(every_s=0.2),
                              loop=SimpleNamespace(t_s=1.5, realtime=False, overruns=0),
                              robot=SimpleNamespace(modules=[]),
                              at_boundary=lambda fn, timeout_s=None: fn(),
                              soon=lambda fn: fn(), say=lambda *note: logged.append(note))
    printer = Printer(Screen(out, tty=False))
    log = logging.getLogger("dwd_sim.test_console")
    with printer.running(session):
        for k in range(30):
            log.warning("the clock fell %.3f s behind", 0.1 + k / 1000)
        printer.drain()
        assert out.getvalue() == "[   1.500 s] the clock fell 0.100 s behind\n"
        deadline = time.monotonic() + 10
        while out.getvalue().count("\n") < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
    lines = out.getvalue().splitlines()
    assert len(lines) == 2 and lines[1].startswith("[   1.500 s] the clock fell 0.129 s behind")
    assert "(29× in the last" in lines[1] and "30× in all)" in lines[1]
    assert session.repeats.summary()[0].startswith("30×")
    assert len(logged) == 30 and logged[-1][1:3] == ("log", "the clock fell 0.129 s behind")


def test_the_console_page_lists_every_command_as_the_table_has_it():
    page = (GENERATED.parent / "docs" / "console.md").read_text()
    for c in COMMANDS.values():
        row = f"| `{c.usage.replace('|', chr(92) + '|')}` | {c.help} | `{c.example}` |"
        assert row in page, f"docs/console.md: no row {row}"
