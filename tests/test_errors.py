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
