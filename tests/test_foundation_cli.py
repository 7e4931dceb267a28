import subprocess
import sys

import pytest

from rbcvision.cli import COMMANDS, main

MISSING = {
    "process": ["{d}/missing.avi", "--out", "{d}/out"],
    "simulate": ["{d}/missing.toml", "--out", "{d}/out"],
    "synth": ["{d}/missing.toml", "--out", "{d}/out"],
    "validate": ["{d}/missing", "{d}/missing2"],
    "fit-peaks": ["{d}/missing.csv", "--column", "length_um"],
    "tables": ["--out", "{d}/out", "--velocities", "{d}/missing.csv"],
    "figures": ["{d}/missing.csv", "--results", "{d}/r", "--out", "{d}/out"],
    "batch": ["{d}/missing.csv", "--out", "{d}/out"],
}


def test_every_command_is_covered():
    assert set(MISSING) == set(COMMANDS)


def test_help_imports_nothing_heavy():
    code = ("import sys; from rbcvision.cli import build_parser; build_parser(); "
            "heavy = {'numpy', 'pandas', 'scipy', 'cv2', 'trackpy', 'dask', 'matplotlib'}; "
            "print(sorted(heavy & set(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("command", sorted(MISSING))
def test_missing_input_is_one_line_and_exit_2(command, tmp_path, capsys):
    argv = [command] + [a.format(d=tmp_path) for a in MISSING[command]]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"rbcvision {command}: error:")
    assert not (tmp_path / "out").exists()


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "rbcvision", "--version"],
                         capture_output=True, text=True, check=True)
    assert out.stdout.startswith("rbcvision ")


def test_usage_errors_exit_2():
    with pytest.raises(SystemExit) as exc:
        main(["no-such-command"])
    assert exc.value.code == 2
