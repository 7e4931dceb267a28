"""What the ``rbcvision`` command prints: each warning once, one line, no Python paths."""

import warnings

import pytest

from rbcvision import cli


@pytest.fixture
def warning_command(monkeypatch):
    """A command whose run warns twice with one message and logs it again as a note."""

    class Command:
        @staticmethod
        def add_arguments(p):
            pass

        @staticmethod
        def run(args):
            import logging

            warnings.warn("no pixel size (give --um-per-px)\n  continued", UserWarning,
                          stacklevel=1)
            warnings.warn("no pixel size (give --um-per-px)\n  continued", UserWarning,
                          stacklevel=1)
            logging.getLogger("rbcvision.process").info(
                "note: no pixel size (give --um-per-px) continued")
            logging.getLogger("rbcvision.process").info("note: another note")
            return 0

    monkeypatch.setattr(cli, "_command_module", lambda name: Command)
    return Command


def test_each_warning_once_on_one_line_without_paths(warning_command, capsys):
    before = warnings.showwarning
    assert cli.main(["process"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err == ["WARNING rbcvision: no pixel size (give --um-per-px) continued",
                   "INFO rbcvision.process: note: another note"]
    assert warnings.showwarning is before   # the command restores the warnings machinery
