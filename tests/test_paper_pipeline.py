"""pipelines/paper/run.py: the plan of virtual recordings covers the paper."""

import importlib.util
from pathlib import Path

import pytest

from rbcvision.synth.config import TABLE1_V_MEAN_MM_S, SynthConfig

RUN = Path(__file__).resolve().parents[1] / "pipelines" / "paper" / "run.py"


@pytest.fixture(scope="module")
def run_module():
    spec = importlib.util.spec_from_file_location("paper_run", RUN)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("quick", [True, False])
def test_every_condition_of_table1_at_every_position(run_module, quick):
    configs = run_module.recording_configs(quick=quick)
    seen = {(c["recording"]["solution"], c["recording"]["dp_mbar"],
             c["recording"]["position_mm"]) for c in configs}
    assert seen == {(s, dp, p) for (s, dp) in TABLE1_V_MEAN_MM_S for p in (0, 1, 2, 10)}
    names = [run_module.name_of(c) for c in configs]
    assert len(set(names)) == len(names)
    for c in configs:
        cfg = SynthConfig.from_dict(c)  # every plan entry is a valid synth config
        assert cfg.train.shapes == ("parametric" if quick else "simulator")
        # the paper's frame rates: 300 fps at 1000 mbar, 30 fps below
        assert cfg.recording.frame_rate == (300.0 if cfg.recording.dp_mbar == 1000 else 30.0)


def test_quick_recordings_see_about_the_same_train_length(run_module):
    from rbcvision.synth.config import RecordingParams

    lo, hi = run_module.QUICK_FRAMES
    total = 0
    for c in run_module.recording_configs(quick=True):
        r = c["recording"]
        rec = RecordingParams(solution=r["solution"], dp_mbar=r["dp_mbar"])
        frames = r["frames"] * (2 if r["position_mm"] == 0 else 1)  # 0 mm gets half
        total += r["frames"]
        assert lo <= frames <= hi
        train_um = frames * rec.v_mean_mm_s * 1000 / rec.frame_rate
        if lo < frames < hi:  # not clipped: 3 mm of train passes the view
            assert train_um == pytest.approx(run_module.QUICK_TRAIN_UM, rel=0.02)
    assert total < 6000  # the 5-minute budget: 9600 frames took 380 s last time


def test_shipped_simulator_output_is_reused_in_quick(run_module, tmp_path, monkeypatch):
    repo = tmp_path / "repo"
    shipped = repo / "sample_data" / "sim_paper"
    shipped.mkdir(parents=True)
    (shipped / "paper_pairs.csv").write_text("solution,vmax_mm_s\nBS,1.0\n")
    monkeypatch.setattr(run_module, "REPO", repo)
    sim, source = run_module.simulations(tmp_path / "out", quick=True)
    assert (sim / "paper_pairs.csv").read_text() == "solution,vmax_mm_s\nBS,1.0\n"
    assert source.startswith("shipped")


def test_smoke_run_end_to_end(run_module, tmp_path, monkeypatch):
    # the whole chain in this process on four short BS recordings (one per position)
    def tiny(*, quick, **_):
        return [{"recording": {"solution": "BS", "dp_mbar": 100, "position_mm": p,
                               "frames": 60, "width_px": 600, "hematocrit_pct": 0.8,
                               "seed": 7 + j}, "train": {"shapes": "parametric"}}
                for j, p in enumerate((0.0, 1.0, 2.0, 10.0))]

    monkeypatch.setattr(run_module, "recording_configs", tiny)
    out = tmp_path / "paper"
    assert run_module.main(["--out", str(out), "--quick", "--scheduler", "sync",
                            "--no-sim"]) == 0
    report = (out / "report.md").read_text()
    for step in ("virtual recordings", "pipeline (batch)", "figures and statistics", "CPU time"):
        assert step in report
    assert "simulations: skipped" in report
    for label in ("dist", "cluster_occ", "inter", "pdf_CT2"):
        assert (out / "figures" / f"{label}.png").is_file()
    table1 = (out / "figures" / "table1.csv").read_text().splitlines()
    assert len(table1) == 2 and table1[1].startswith("BS,100")


def test_full_run_plan_is_what_the_docstring_says(run_module):
    from rbcvision.synth.library import SIM_POINTS

    configs = run_module.recording_configs(quick=False)
    assert len(configs) == 40
    doc = " ".join(run_module.__doc__.split())
    assert f"{run_module.FULL_FRAMES} frames per recording" in doc
    for c in configs:
        cfg = SynthConfig.from_dict(c)
        assert cfg.recording.frames == run_module.FULL_FRAMES
        assert cfg.recording.hematocrit_pct == 0.6
        assert cfg.train.shapes == "simulator" and cfg.train.sim_points == SIM_POINTS == 96
    # one simulator condition per (solution, dp) of Table 1, shared by its four positions
    requests = {run_module.condition_request(c) for c in configs}
    assert len(requests) == len(TABLE1_V_MEAN_MM_S)
    assert {(s, round(v)) for s, v, _ in requests} == {
        (s, round(1000 * v)) for (s, _), v in TABLE1_V_MEAN_MM_S.items()}
    sized = run_module.recording_configs(quick=False, frames=500, shapes="parametric")
    assert {c["recording"]["frames"] for c in sized} == {500}
    assert run_module.condition_request(sized[0]) is None


def test_a_failed_simulator_condition_gets_parametric_cells_and_says_so(run_module, tmp_path,
                                                                        monkeypatch):
    from rbcvision.synth.library import parametric

    def measure(request):
        solution, v, points = request
        if solution == "BS+Dex70":
            raise RuntimeError("the single-cell run stopped: the velocity blew up")
        cond = parametric(solution, v).to_dict()
        return {"condition": {**cond, "source": "simulator", "cost_cpu_s": 3.0,
                              "points": points}, "cached": False}

    monkeypatch.setattr(run_module, "measure_condition", measure)
    plan = [c for c in run_module.recording_configs(quick=False)
            if c["recording"]["dp_mbar"] == 100]
    conditions, notes = run_module.cell_conditions(plan, tmp_path, client=None)
    assert len(conditions) == 3 and len(notes) == 3
    by_solution = {req[0]: d for req, d in conditions.items()}
    assert by_solution["BS+Dex70"]["source"] == "parametric"
    assert by_solution["BS"]["source"] == by_solution["BS+Dex150"]["source"] == "simulator"
    failed = [n for n in notes if n.startswith("BS+Dex70 ")]
    assert len(failed) == 1 and "PARAMETRIC" in failed[0] and "blew up" in failed[0]
    assert "one-off cost 3 s CPU" in next(n for n in notes if n.startswith("BS 1.39"))
    assert len(list((tmp_path / "conditions").glob("*.json"))) == 3
