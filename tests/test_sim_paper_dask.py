"""The paper's sweep on dask through an injected mapper (the simulator imports no dask)."""

import math
import subprocess
import sys

import pandas as pd

from rbcvision.batch import as_mapper
from rbcvision.cli import main
from rbcvision.sim.paper import run_paper


def test_sweep_cases_run_on_the_dask_cluster(tmp_path, batch_client):
    # the mapper's plumbing, not the physics: two tiny cases (one job each, from
    # ellipses, 0.005 boxes: ~0.01 tau, 70-100 steps) instead of a BS case at its stable
    # gap (a 12 tau relaxation and a search of the pair law)
    table = run_paper(tmp_path, quick=True, solutions=("BS",), velocities=(0.5, 1.0),
                      mapper=as_mapper(client=batch_client), continuation=False,
                      bs_start="ellipses", boxes=0.005)
    assert len(table) == 2
    assert table["solution"].tolist() == ["BS", "BS"]
    assert table["vmax_mm_s"].tolist() == [0.5, 1.0]
    assert table["gap_um"].map(math.isfinite).all() and (table["gap_um"] > 0).all()
    written = pd.read_csv(tmp_path / "paper_pairs.csv")
    assert written["gap_um"].tolist() == table["gap_um"].tolist()
    assert written["stopped"].isna().all()  # both ran to their end


def test_a_failed_case_is_recorded_with_its_reason(tmp_path):
    def failing(fn, jobs):
        return ["RuntimeError: solver diverged" for _ in jobs]

    table = run_paper(tmp_path, quick=True, solutions=("BS",), velocities=(1.0, 2.5),
                      mapper=failing)
    assert table["stopped"].tolist() == ["RuntimeError: solver diverged"] * 2
    assert table["gap_um"].isna().all()
    assert (tmp_path / "paper_pairs.csv").is_file()


def test_the_simulator_does_not_import_dask():
    code = ("import sys, rbcvision.sim, rbcvision.sim.paper, rbcvision.sim.run; "
            "print('distributed' in sys.modules or 'dask' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


def test_scheduler_needs_paper(tmp_path, capsys):
    assert main(["simulate", str(tmp_path / "c.toml"), "--out", str(tmp_path / "o"),
                 "--scheduler", "local"]) == 2
    assert "--scheduler goes with --paper" in capsys.readouterr().err
