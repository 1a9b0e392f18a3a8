"""One CLI error handler: an operator's error (`DwdError`) is one line and exit 2; a bug in
the program (`MisuseError`, any other exception) keeps its traceback."""

from __future__ import annotations

import pytest

from runtime import cli
from runtime.core.errors import ConfigError, DwdError, MisuseError
from runtime.operator import replay
from runtime.session.loop import ControlLoop


def test_an_operators_error_is_one_line_and_exit_2(tmp_path, capsys):
    assert cli.main(["modules", "--out", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dwd modules: ") and "make generate" in err
    assert err.count("\n") == 1


def test_a_programming_error_is_not_an_operators_error_and_keeps_its_traceback(monkeypatch):
    assert not issubclass(MisuseError, DwdError)

    def buggy(args):
        raise MisuseError("the driver was used after close")

    monkeypatch.setattr(replay, "run", buggy)  # the CLI binds the verb when it parses
    with pytest.raises(MisuseError, match="after close"):
        cli.main(["replay", "trace.log"])


def test_the_loop_refuses_a_rate_as_the_configuration_error_it_is():
    with pytest.raises(ConfigError, match=r"5000 Hz: use 1\.\.2000 Hz"):
        ControlLoop(None, None, 5000.0, realtime=False, notes=print,  # type: ignore[arg-type]
                    safety=None)  # type: ignore[arg-type]


@pytest.mark.parametrize("verb", ["run", "demo"])
def test_run_and_demo_share_the_handler_a_bug_keeps_its_traceback(verb, monkeypatch, tmp_path):
    """`dwd run` and `dwd demo` end through `runtime.core.exits.run_verb`, as every verb."""
    from dwd_lab import demo
    from runtime.operator import run

    def buggy(*args, **kwargs):
        raise MisuseError("a tick before start")

    monkeypatch.setattr(run, "run_script", buggy)
    monkeypatch.setattr(demo, "run_demo", buggy)
    script = tmp_path / "s.dwd"
    script.write_text("wait 0\n")
    with pytest.raises(MisuseError, match="before start"):
        cli.main([verb, "--bus", "sim", "--no-record", "--script", str(script)])


@pytest.mark.parametrize(("argv", "said"), [
    (["demo", "--bus", "virtual:x"], "dwd demo: runs on the simulator only"),
    (["run", "--bus", "sim", "--script", "no_such.dwd"], "dwd run: --script no_such.dwd: "),
    (["run", "--bus", "sim", "--rate", "9000"], "dwd run: --rate 9000: use 1..2000 Hz"),
])
def test_an_operators_error_in_run_or_demo_is_one_line_and_exit_2(argv, said, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(said) and err.count("\n") == 1, err
