"""Cells at one flow: labels of simulated outlines, and the pair law's bins."""

import math

import numpy as np
import pytest

from rbcvision.render.shapes import default_shape
from rbcvision.synth.library import _bin_law, _label


@pytest.mark.parametrize("kind", ["parachute", "slipper"])
@pytest.mark.parametrize("points", [32, 48, 96])
def test_simulated_outlines_get_the_pipelines_label(kind, points):
    xy = default_shape(kind).outline(points)
    assert _label(xy - xy.mean(0)) == kind


def test_a_parachute_off_the_axis_is_still_a_parachute():
    # a symmetric cupped cell still drifting towards the axis (the old rule: slipper)
    xy = default_shape("parachute").outline(32)
    assert _label(xy - xy.mean(0) + (0.0, 0.8)) == "parachute"


def test_pair_law_bins_recover_a_known_law():
    rng = np.random.default_rng(0)
    g = rng.uniform(0.1, 9.0, 4000)
    rate = 5.0 * (3.0 - g) * np.exp(-g / 2.85)
    law = _bin_law(np.c_[g, rate + rng.normal(0, 0.2, g.size)], adhesive=False)
    assert law.stable_gap_um() == pytest.approx(3.0, abs=0.15)
    inside = np.linspace(0.5, 8.5, 30)
    truth = 5.0 * (3.0 - inside) * np.exp(-inside / 2.85)
    assert np.abs(law.rate(inside) - truth).max() < 1.2  # bin width x slope


def test_train_of_places_copies_at_the_requested_gaps():
    from rbcvision.synth.library import train_of

    xy = default_shape("parachute").outline(48) + (12.0, 0.4)
    ves = train_of(xy, [0.3, 2.0])
    x = [np.asarray(v["outline_x_um"]) for v in ves]
    assert [v["outline_y_um"] for v in ves] == [tuple(xy[:, 1])] * 3
    gaps = [x[i].min() - x[i + 1].max() for i in range(2)]  # leader first
    assert gaps == pytest.approx([0.3, 2.0], abs=1e-12)
    assert np.ptp(x[2]) == pytest.approx(np.ptp(xy[:, 0]))


def test_flat_head_holds_the_rate_below_its_peak_and_keeps_the_tail():
    from rbcvision.synth.library import flat_head
    from rbcvision.synth.train import PairLaw

    law = PairLaw((0.9, 1.3, 2.5, 4.5, 7.0, 10.0), (9.0, 11.3, 12.5, 8.0, 3.0, 0.0))
    flat = flat_head(law)
    assert flat.rate_um_s == (12.5, 12.5, 12.5, 8.0, 3.0, 0.0)
    assert flat.gap_um == law.gap_um
    # in a chain, a small gap between two wider ones closes to contact with the
    # measured law (its neighbours separate faster) and opens with the flat head
    import pandas as pd

    from rbcvision.synth.train import advance

    gaps = np.array([3.0, 0.6, 3.0, 3.0])
    s0 = -np.concatenate([[0.0], np.cumsum(6.0 + gaps)])
    train = pd.DataFrame({"cell": range(5), "s0_um": s0 - s0.min() + 1,
                          "v_free_um_s": 1000.0, "aggregate": -1})
    for one, closes in ((law, True), (flat, False)):
        s = advance(train, one, t_s=np.array([0.5]), length_um=6.0)
        g = s[0, :-1] - s[0, 1:] - 6.0
        assert (g[1] < 0.3) == closes, g


# --- simulator-derived conditions: robustness and the cache -------------------------------


def test_a_simulator_run_that_stops_early_is_an_error_not_a_condition(monkeypatch):
    # from_simulator once binned whatever a blown-up run had saved into a pair law
    import rbcvision.sim.run as sim_run
    from rbcvision.errors import RbcVisionError
    from rbcvision.synth import library

    class Stopped:
        summary = {"stopped": "time step fell below 1e-09 ...; the velocity blew up"}

    monkeypatch.setattr(sim_run, "run_case", lambda cfg: Stopped())
    cfg = library._sim_config("BS", 18.5, [{"y_um": 0.3}], 0.03, 48)
    with pytest.raises(RbcVisionError, match="single-cell run at vmax = 18.5 mm/s, N = 48 "
                                             "stopped: .*blew up"):
        library._run(cfg, "single-cell")


def test_cache_key_changes_with_every_input(monkeypatch):
    import dataclasses

    import rbcvision.sim as sim
    from rbcvision.synth import library

    base = library.condition_key("BS", 1390.0, points=96)
    assert library.condition_key("BS", 1390.0, points=96) == base
    assert library.condition_key("BS", 1390.0004, points=96) == base  # 1 nm/s rounding
    others = {library.condition_key("BS+Dex70", 1390.0, points=96),
              library.condition_key("BS", 1391.0, points=96),
              library.condition_key("BS", 1390.0, points=48)}
    # the simulator's step defaults (e.g. the velocity filter), its physics, its source
    no_filter = dataclasses.make_dataclass(
        "StepParams", [("filter_velocity", bool, False)], bases=(sim.StepParams,), frozen=True)
    with monkeypatch.context() as m:
        m.setattr(sim, "StepParams", no_filter)
        others.add(library.condition_key("BS", 1390.0, points=96))
    with monkeypatch.context() as m:
        m.setitem(sim.SOLUTIONS, "BS", (1.1, 0.0))
        others.add(library.condition_key("BS", 1390.0, points=96))
    with monkeypatch.context() as m:
        m.setattr(library, "_sim_source_digest", lambda: "edited")
        others.add(library.condition_key("BS", 1390.0, points=96))
    with monkeypatch.context() as m:
        m.setattr(library, "RECIPE_VERSION", library.RECIPE_VERSION + 1)
        others.add(library.condition_key("BS", 1390.0, points=96))
    assert len(others) == 7 and base not in others


def _same(a, b) -> bool:
    import json

    return json.dumps(a.to_dict(), sort_keys=True) == json.dumps(b.to_dict(), sort_keys=True)


def test_cached_condition_is_reused_and_a_new_input_is_not(monkeypatch, tmp_path):
    import dataclasses

    from rbcvision.synth import library

    monkeypatch.setenv("RBCVISION_CACHE", str(tmp_path))
    stored = dataclasses.replace(library.parametric("BS", 1390.0), source="simulator",
                                 cost_cpu_s=12.5, points=96)
    from rbcvision.outputs import write_json

    write_json(stored.to_dict(), library.cache_path("BS", 1390.0, points=96))
    calls = []
    monkeypatch.setattr(library, "_simulate_condition",
                        lambda *a: calls.append(a) or stored)
    back = library.from_simulator("BS", 1390.0, points=96)
    assert _same(back, stored) and math.isnan(back.adhered_clearance_um)  # null -> NaN
    assert calls == []
    # a label stored by an older classifier is the current classifier's on reading
    write_json(dataclasses.replace(stored, shape="round").to_dict(),
               library.cache_path("BS", 1390.0, points=96))
    assert library.from_simulator("BS", 1390.0, points=96).shape == stored.shape != "round"
    library.from_simulator("BS", 1390.0, points=64)
    assert calls == [("BS", 1390.0, 64)]
    assert library.cache_path("BS", 1390.0, points=64).is_file()


def test_from_simulator_runs_to_the_end_through_the_high_flow_path(monkeypatch, tmp_path):
    # the cheapest settings that still take every step of the recipe: 32 nodes, one
    # pair-law run, four held gaps, and the relax-then-continue start (used above
    # 2.5 mm/s) at 1 mm/s
    import functools

    from rbcvision.synth import library

    held = (9.0, 11.0, 12.5, 14.0)
    monkeypatch.setenv("RBCVISION_CACHE", str(tmp_path))
    monkeypatch.setattr(library, "RELAX_VMAX_MM_S", 1.0)
    monkeypatch.setattr(library, "PAIR_START_GAPS_UM", (1.5,))
    monkeypatch.setattr(library, "HELD_GAPS_UM", held)  # the cache key
    # simulated_pair_law's default held gaps were bound when it was defined, so the
    # line above alone left the run at all eight (8-18 um: 12 of its 20 s CPU)
    monkeypatch.setattr(library, "simulated_pair_law", functools.partial(
        library.simulated_pair_law, held_gaps_um=held))
    cond = library.from_simulator("BS", 1390.0, points=32)
    assert cond.source == "simulator" and cond.points == 32 and cond.cost_cpu_s > 0
    assert cond.shape in {"parachute", "bullet"}
    assert cond.offset_um < 0.3  # a BS cell centres on the axis at this flow
    assert 6.0 < cond.length_um < 8.5
    assert not cond.law.adhesive
    assert cond.law.gap_um[-len(held):] == held  # the far side: the held gaps asked for
    assert max(cond.law.rate_um_s) > 0  # 2D BS pairs separate (docs/virtual_experiment.md)
    # ... up to their stable gap, 13.4 um along the axis, ~11.9 um axial clearance at
    # N = 64 (docs/simulator.md); at 32 nodes it lies ~0.2 um further out
    assert 11.0 < cond.law.stable_gap_um() < 12.8
    assert cond.law.rate(np.array([14.0]))[0] < 0
    again = library.from_simulator("BS", 1390.0, points=32)  # from the cache now
    assert _same(again, cond)


def test_far_side_of_the_law_continues_the_binned_near_side():
    # free runs cover the near side; the held rates take over from their first gap on
    rng = np.random.default_rng(1)
    g = rng.uniform(0.1, 10.0, 4000)
    rate = 5.0 * np.exp(-g / 2.85)
    samples = np.c_[g, rate + rng.normal(0, 0.05, g.size)]
    far = np.array([[8.0, 0.30], [11.0, 0.02], [12.0, -0.01], [14.0, -0.02]])
    law = _bin_law(samples, adhesive=False, far=far)
    assert max(law.gap_um[: -len(far)]) < 8.0  # samples beyond the first held gap unused
    assert law.gap_um[-len(far):] == tuple(far[:, 0])
    assert law.rate_um_s[-len(far):] == tuple(far[:, 1])
    assert law.stable_gap_um() == pytest.approx(11.0 + 0.02 / 0.03, abs=1e-9)
    assert law.rate(np.array([13.0]))[0] < 0  # attraction beyond the stable gap
    near = _bin_law(samples, adhesive=False)
    assert near.rate_um_s[-1] == 0.0 and near.gap_um[-1] == pytest.approx(
        near.gap_um[-2] + 3.0)  # without held rates: screened 3 um past the last bin


def test_held_rate_matches_the_free_pair_at_the_same_clearance():
    # truth: a free pair (nothing held) passing a clearance separates at the held rate
    # there; holding the gap along the axis instead of the clearance (the rear cup's
    # depth, 1.7 um, apart) put the held rates 2-3x above the free pair's
    from rbcvision.synth import library

    n, vmax = 32, 1.4
    single = library.relaxed_single("BS", vmax, t_end_s=0.3, points=n)
    xy = library._final_outline(single)
    xy = xy - xy.mean(0)
    cfg = library._sim_config("BS", vmax, library.train_of(xy, [7.0]), 0.5, n,
                              adhesion=False)
    t, gap = library._surface_gaps(library._run(cfg, "free pair").outlines)
    rate = np.gradient(gap, t)
    late = t > 0.1  # the shapes have adjusted to each other (~4 tau at lambda 5)
    probe = float(np.median(gap[late]))
    free = float(np.interp(probe, gap[late], rate[late]))
    held = library.held_pair_rates("BS", vmax, outline_um=xy, gaps_um=(probe,), points=n)
    assert held[0, 0] == probe
    # a free pair still carries the shapes of its closer past: 3-8 % faster at 7.4-8.2 um
    # (N = 32 and 64 alike), 20 % at 6 um after a start at 4.5 um
    assert held[0, 1] == pytest.approx(free, rel=0.12), (probe, free, held)
    assert held[0, 1] < free


def test_single_cell_runs_until_its_shape_is_steady():
    # at 0.25 mm/s the parachute relaxes slowly: 6.20 um long after the old fixed 40
    # channel widths of travel, 5.97 um once steady (at 32, 48 and 96 nodes alike)
    from rbcvision.synth import library

    res = library.relaxed_single("BS", 0.25 / 0.85, t_end_s=15.0, points=32)
    assert res.summary["steady"] and not res.summary["stopped"]
    assert res.summary["t_end_s"] < 15.0  # stopped because steady, not at the cap
    assert np.ptp(library._final_outline(res)[:, 0]) == pytest.approx(5.97, abs=0.03)
