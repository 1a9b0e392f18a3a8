"""The console as an operator's terminal shows it: `dwd run` on a pseudo-terminal.

Each refusal is on the screen once; a note that arrives while a line is half
typed goes above the prompt and leaves the typed text (and the cursor) as they
were; `watch` redraws in place and gives the prompt back on a key; commands
left without a module choose the only one that fits and say so; completion
offers only what can be attached; the history is there in the next session.
The console runs lock-step (`--bus sim`) on its own thread, so nothing here
waits on the wall clock's pace.
"""

from __future__ import annotations

import re
import time

import pytest

from tests.conftest import ARMS, BODY_MODULES, END_EFFECTORS
from tests.console_pty import Console

pytestmark = pytest.mark.usefixtures("generated")

NOTE = r"(\[ *\d+\.\d{3} s\] |  … )"  # a note's or a progress line's start


@pytest.fixture
def console(tmp_path):
    c = Console(["--bus", "sim", "--no-record"], tmp_path)
    c.expect("Type help")
    c.prompt()
    yield c
    assert c.close() == 0


def test_each_refusal_is_on_the_screen_once(console):
    for line, reason in (("frobnicate 3", "unknown command 'frobnicate'"),
                         ("width 1", "width: no module is attached; attach one first"),
                         ("calibrate", "calibrate: no module is attached"),
                         ("attach motor_unit", "only arms and end-effectors attach"),
                         ("attach no_such_arm", "unknown module 'no_such_arm'"),
                         ("watch no_such_arm", "no_such_arm is not attached")):
        mark = console.line(line)
        console.expect(re.escape(reason), after=mark)
        console.prompt()
        console.pump(0.5)  # a second copy (the session's note of it) would be here by now
        shown = console.text[mark:]
        assert shown.count(reason) == 1, shown
        assert shown.count("refused") == 1, shown
    unknown = console.text[console.text.index("unknown module"):].splitlines()[0]
    assert "motor_unit" not in unknown and all(n in unknown for n in BODY_MODULES), unknown


def test_a_note_while_a_line_is_typed_goes_above_it_and_defaults_say_which(console):
    arm = ARMS[0]
    console.line(f"attach {arm}")
    console.expect(f"{arm}: attached")
    console.prompt()
    console.send("stat")
    console.send("\x1b[D\x1b[D")  # the cursor two to the left, between "st" and "at"
    mark = len(console.text)
    console.expect(NOTE, after=mark)  # ATTACH's progress or an engagement, while typing
    console.pump(0.3)
    lines = console.lines()
    assert lines[-1] == "dwd> stat", lines[-6:]
    assert re.match(NOTE, lines[-2]), lines[-6:]  # on a line of its own, above the prompt
    assert console.cursor == (len(lines) - 1, len("dwd> st"))
    assert not [ln for ln in lines if re.match(r"dwd> .*" + NOTE, ln)], lines
    console.send("X")
    assert console.lines()[-1] == "dwd> stXat"
    mark = console.line("\x05\x15status")  # end of line, kill it, type another
    console.expect(r"loop: lock-step at 500 Hz, simulated t = ", after=mark)
    assert "achieved" not in console.text[mark:] and "jitter" not in console.text[mark:]
    mark = console.line("wait engaged")
    console.expect(rf"{arm}: engaged after [\d.]+ s \(the only module attached\)", after=mark)
    mark = console.line("calibrate")
    console.expect(rf"{arm}: CALIBRATE \(the only module attached\)", after=mark)
    console.prompt()


def test_watch_redraws_in_place_and_a_key_gives_the_prompt_back(console):
    mark = console.line("watch")
    console.expect(r"watching the robot: t = [\d.]+ s", after=mark)
    times = []
    for _ in range(3):
        console.pump(0.8)
        heads = [ln for ln in console.lines() if ln.startswith("watching the robot")]
        assert len(heads) == 1, console.lines()  # redrawn where it was, not appended
        times.append(float(re.search(r"t = ([\d.]+) s", heads[0])[1]))
    assert times[0] < times[1] < times[2]
    assert console.text[mark:].count("watching the robot") >= 3
    console.send("q")
    console.expect("stopped watching the robot", after=mark)
    console.prompt()
    mark = console.line("help watch")  # the key was taken by watch, not typed into this
    console.expect(r"example: watch", after=mark)
    assert "dwd> help watch" in console.lines()


def test_completion_offers_only_what_can_be_attached(console):
    console.send("attach \t\t")
    console.pump(0.5)
    offered = " ".join(console.lines()[-3:-1])
    assert all(a in offered for a in ARMS), console.lines()[-4:]
    assert "motor_unit" not in offered
    assert not any(e in offered for e in END_EFFECTORS)  # an end-effector needs an arm first
    console.send("\x15")


def test_the_history_is_there_in_the_next_session(tmp_path):
    first = Console(["--bus", "sim", "--no-record"], tmp_path)
    first.expect("Type help")
    first.prompt()
    first.line("help status")
    first.expect("example: status")
    assert first.close() == 0
    assert "help status" in (tmp_path / ".dwd_history").read_text()
    again = Console(["--bus", "sim", "--no-record"], tmp_path)
    again.expect("Type help")
    again.prompt()
    again.send("\x1b[A\x1b[A")  # up, up: the line before the last session's `quit`
    deadline = time.monotonic() + 5
    while again.lines()[-1] != "dwd> help status" and time.monotonic() < deadline:
        again.pump(0.1)
    assert again.lines()[-1] == "dwd> help status"
    again.send("\x15")
    assert again.close() == 0


def test_ctrl_c_at_the_prompt_leaves_everything_safe_and_exits_130(tmp_path):
    c = Console(["--bus", "sim", "--no-record"], tmp_path)
    c.expect("Type help")
    c.prompt()
    c.send("grasp L")
    c.send("\x03")
    c.expect("interrupted; every module FREE, motors stopped")
    assert c.close() == 130
    assert "dwd run: interrupted; every module FREE, motors stopped" in c.lines()
    assert "Traceback" not in c.text
