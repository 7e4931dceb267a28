"""``rbcvision validate --check``: exit 1 and name each missed target."""

import shutil
from pathlib import Path

import pandas as pd
import pytest

from rbcvision.cli import main
from rbcvision.validate import missed_targets

TRUTH = Path(__file__).resolve().parents[1] / "sample_data" / "truth"


def _result(tmp_path, keep_every: int) -> Path:
    """The truth itself as a result, with all but every ``keep_every``-th cell dropped."""
    out = tmp_path / "result"
    shutil.copytree(TRUTH, out)
    cells = pd.read_csv(out / "cells.csv")
    cells.iloc[::keep_every].to_csv(out / "cells.csv", index=False)
    return out


def test_check_passes_on_the_truth_itself(tmp_path, capsys):
    assert main(["validate", str(TRUTH), str(_result(tmp_path, 1)), "--check", "-q"]) == 0
    assert "missed target" not in capsys.readouterr().err


def test_check_fails_and_names_what_is_missed(tmp_path, capsys):
    code = main(["validate", str(TRUTH), str(_result(tmp_path, 2)), "--check", "-q"])
    err = capsys.readouterr().err
    assert code == 1
    assert "missed target: recall 0.49" in err
    assert "(target >= 0.99)" in err
    # without --check the same scores exit 0 (a report, not a test)
    assert main(["validate", str(TRUTH), str(_result(tmp_path / "b", 2)), "-q"]) == 0


@pytest.mark.parametrize("scores, missed", [
    ({"precision": 0.995, "recall": 0.98}, ["recall 0.98 (target >= 0.99)"]),
    ({"length_err_um": 0.21, "gap_err_um": float("nan")}, ["length_err_um 0.21 (target <= 0.2)"]),
    ({"precision": 1.0, "velocity_rel_err": 0.01}, []),
])
def test_missed_targets(scores, missed):
    assert missed_targets(scores) == missed
