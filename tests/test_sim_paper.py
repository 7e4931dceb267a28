"""The paper sweep's continuation in velocity and the periodic folding of the solver."""

import numpy as np
import pandas as pd
import pytest

from rbcvision.errors import RbcVisionError
from rbcvision.sim import SimConfig, outline
from rbcvision.sim.paper import paper_case, run_paper
from rbcvision.sim.run import build_case
from rbcvision.sim.solver import Model, Simulation, StepParams


def test_continued_case_starts_from_the_previous_final_pair(tmp_path):
    # two velocities of one solution: the second case starts from the first's last save.
    # The plumbing needs no long run: 0.02 boxes (0.018 tau at 1 mm/s) move the pair by
    # ~1 um, so a second case started afresh would fail the shift check below
    table = run_paper(tmp_path, quick=True, solutions=("BS",), velocities=(2.5, 1.0),
                      workers=1, bs_start="ellipses", boxes=0.02)
    assert table["vmax_mm_s"].tolist() == [1.0, 2.5]
    assert table["start"].tolist() == ["ellipses", "continued"]
    first = pd.read_parquet(tmp_path / "BS_1mm_s" / "outlines.parquet")
    second = pd.read_parquet(tmp_path / "BS_2.5mm_s" / "outlines.parquet")
    end = first[first["t_s"] == first["t_s"].max()].sort_values(["vesicle", "node"])
    start = second[second["t_s"] == 0].sort_values(["vesicle", "node"])
    # the same outlines (32 nodes, re-equalised in arclength), folded into the first box
    shift = (start["x_um"].mean() - end["x_um"].mean()) / 60.0
    assert abs(shift - round(shift)) < 1e-3
    for v in (0, 1):
        a = end[end["vesicle"] == v][["x_um", "y_um"]].to_numpy()
        b = start[start["vesicle"] == v][["x_um", "y_um"]].to_numpy().copy()
        b[:, 0] -= 60.0 * round(shift)
        d = np.sqrt(((a[:, None] - b[None]) ** 2).sum(-1))
        assert d.min(1).max() < 0.05  # um: nodes moved along the outline only
        assert outline.geometry(b / 3).area == pytest.approx(outline.geometry(a / 3).area,
                                                             rel=1e-3)


def test_bs_cases_start_at_the_stable_gap_of_their_own_flow(tmp_path):
    # relaxed copies at the pair law's zero (N = 64: 13.40-13.46 um at 0.5-3.5 mm/s), the
    # second velocity's vesicle relaxed from the first's. Rates held 1.5 tau: the zeros
    # at N = 32 are 13.71 and 13.85 um (13.63 and 13.82 held 3 tau, in 1.6x the CPU; the
    # 16 held runs are 2/3 of this test); a case started from ellipses or continued
    # from the previous pair fails the gap or the start column
    table = run_paper(tmp_path, quick=True, solutions=("BS",), velocities=(1.0, 2.5),
                      workers=1, hold_tau=1.5)
    assert table["start"].tolist() == ["stable gap", "stable gap"]
    assert table["gap_um"].between(12.8, 14.2).all()
    start = pd.read_parquet(tmp_path / "BS_2.5mm_s" / "outlines.parquet")
    start = start[start["t_s"] == 0]
    lengths = start.groupby("vesicle")["x_um"].agg(np.ptp)
    assert lengths.iloc[0] == pytest.approx(lengths.iloc[1], abs=1e-6)  # copies


def test_paper_case_from_outlines_keeps_them_and_checks_steady_min():
    cfg = paper_case("BS+Dex70", 1.0, points=32)
    xy = [x * 3.0 + np.array([123.0, 0.0]) for x in build_case(cfg).outlines]
    again = build_case(paper_case("BS+Dex70", 1.0, points=32, start=xy))
    for a, b in zip(xy, again.outlines, strict=True):
        b = b * 3.0
        assert np.allclose(a[:, 1], b[:, 1], atol=1e-3)  # um: re-equalised arclength
        assert np.allclose(a[:, 0] - 120.0, b[:, 0], atol=1e-3)  # folded by 2 x 60 um
    assert again.config.run.steady_min_s == pytest.approx(2 * again.scales.tau_s)
    with pytest.raises(RbcVisionError, match="steady_min_s"):
        SimConfig.from_dict({"vesicle": [{}], "run": {"steady_min_s": -1.0}})


def test_a_whole_period_shift_changes_nothing():
    # the solver computes in the first box: a case moved by 37 periods gives the same
    # velocities and tensions (x is kept unwrapped in the state)
    m = Model(viscosity_ratio=5.0, vmax=20.0, period=8.0)
    X = [outline.ellipse(32, reduced=0.65, angle_deg=90, center=(c, 0.1)) for c in (1.0, 4.0)]
    far = [x + np.array([37 * 8.0, 0.0]) for x in X]
    a = Simulation(m, X, StepParams(dt=1e-3))
    b = Simulation(m, far, StepParams(dt=1e-3))
    for ua, ub in zip(a.state.u, b.state.u, strict=True):
        assert np.abs(ua - ub).max() < 1e-9 * np.abs(ua).max()
    a.advance(0.01)
    b.advance(0.01)
    assert b.state.X[0][:, 0].mean() > 37 * 8.0  # still unwrapped
    for xa, xb in zip(a.state.X, b.state.X, strict=True):
        assert np.abs(xa - (xb - [37 * 8.0, 0.0])).max() < 1e-9


def test_shipped_sweep_covers_the_paper_cases_with_the_sweep_columns():
    # sample_data/sim_paper is what `pipelines/paper/run.py --quick` reuses: it must be a
    # whole sweep written by this version's run_paper (same columns, every case, figure)
    from pathlib import Path

    from rbcvision.sim.paper import COLUMNS, PAPER_SOLUTIONS, PAPER_VELOCITIES, break_velocity

    shipped = Path(__file__).resolve().parents[1] / "sample_data" / "sim_paper"
    table = pd.read_csv(shipped / "paper_pairs.csv")
    assert set(COLUMNS) <= set(table.columns)
    cases = set(zip(table["solution"], table["vmax_mm_s"], strict=True))
    assert cases == {(s, v) for s in PAPER_SOLUTIONS for v in PAPER_VELOCITIES}
    assert (shipped / "paper_simulations.png").stat().st_size > 10_000
    assert table["stopped"].isna().all()  # every case ran to its end
    # no adhesion, no adhering pair; stronger adhesion holds to higher velocity
    assert not table.loc[table["solution"] == "BS", "adhering"].any()
    # BS pairs start at the zero of the held pair law; that it is a steady state of the free
    # pair is what the run shows: the gap's rate over the last fifth is what 0.05 um off the
    # zero would give (|slope| 1.2e-3-5.8e-3 / tau at 0.5-3.5 mm/s; measured |rate| <=
    # 8e-4 um/s), not the 0.4-2 um/s of a pair still separating
    bs = table[(table["solution"] == "BS") & (table["vmax_mm_s"] <= 3.5)]
    assert (bs["state"] == "steady").all()
    assert (bs["gap_rate_um_s"].abs() <= 1e-3).all()
    # adhered pairs sit at the contact's line equilibrium (1.063 sigma = 0.455 um) and stay
    adhered = table[table["adhering"]]
    assert (adhered["state"] == "steady").all()
    assert adhered["gap_um"].between(0.40, 0.50).all()
    assert (adhered["gap_rate_um_s"].abs() <= 0.1).all()
    assert break_velocity(table, "BS+Dex70") < break_velocity(table, "BS+Dex150")
