"""Each cell's own velocity from its own track, and links when cells move at different paces."""

import numpy as np
import pandas as pd
import pytest

from rbcvision.clusters import gap_rates
from rbcvision.flow import ChannelFlow
from rbcvision.link import LinkParams, cell_velocities, link_tracks, summarize_tracks
from rbcvision.link.velocity import adaptive_windows
from rbcvision.render.motion import MotionSpec
from rbcvision.render.scene import ChannelSpec, SceneSpec, random_train, render_recording


def test_local_fit_follows_a_changing_velocity_to_the_ends_of_the_track():
    t = np.arange(12.0)
    s = 5.0 + 3.0 * t + 0.1 * t**2                   # accelerating: v = 3 + 0.2 t
    det = pd.DataFrame({"particle": 0, "frame": t, "s": s})
    v, err = cell_velocities(det, 5)
    np.testing.assert_allclose(v, 3.0 + 0.2 * t, atol=1e-9)
    assert np.nanmax(err) < 1e-5


def test_uncertainty_matches_the_scatter_of_noisy_tracks():
    rng = np.random.default_rng(0)
    n_tracks, n = 400, 9
    t = np.tile(np.arange(n, dtype=float), n_tracks)
    p = np.repeat(np.arange(n_tracks), n)
    v_true = np.repeat(rng.uniform(50, 150, n_tracks), n)
    s = v_true * t + rng.normal(0, 0.2, len(t))
    v, err = cell_velocities(pd.DataFrame({"particle": p, "frame": t, "s": s}), 5)
    z = np.abs(v - v_true) / err
    # the standard error from the residuals (5 points, a parabola: 2 degrees of freedom)
    # scales the errors as Student's t with 2 dof, whose median |t| is 0.816
    assert 0.816 * 0.85 <= np.nanmedian(z) <= 0.816 * 1.15
    assert np.median(np.abs(v - v_true)) < 0.2


def test_edge_rows_take_their_nearest_fit_and_short_tracks_are_nan():
    det = pd.DataFrame({
        "particle": [0, 0, 0, 0, 1, 2, 2, -1],
        "frame": [0, 1, 2, 3, 0, 0, 1, 0],
        "s": [-40.0, 10.0, 20.0, 30.0, 5.0, 0.0, 7.0, 1.0],   # row 0 cut by the border
        "edge": [True, False, False, False, False, False, False, False],
    })
    v, err = cell_velocities(det, 5)
    np.testing.assert_allclose(v[:4], 10.0)          # the cut row does not bias the fit
    assert np.isnan(v[4]) and np.isnan(v[7])          # seen once; unlinked
    np.testing.assert_allclose(v[5:7], 7.0)           # two frames: a line, no error
    assert np.isnan(err[5:7]).all()


def test_tracks_carry_their_mean_velocity_and_its_spread():
    det = pd.DataFrame({"particle": [0, 0, 0, 1], "channel": 0, "frame": [0, 1, 2, 0],
                        "velocity": [9.0, 10.0, 11.0, np.nan], "offset": 0.0,
                        "shape": "parachute"})
    tr = summarize_tracks(det)
    assert tr["velocity"].tolist()[0] == pytest.approx(10.0)
    assert tr["velocity_sd"].tolist()[0] == pytest.approx(1.0)
    assert np.isnan(tr["velocity_sd"].iloc[1])


def test_gap_rate_is_the_front_cells_velocity_minus_the_back_cells():
    # a follower closing at 1.5 px/frame, then held at its leader's pace from
    # frame 4 on: rows of the pair from frame 3 on (too few for a fit of the gap's
    # own series to place the stop); a pair with an unlinked cell; a cell whose
    # track has no velocity
    frame = np.arange(8)
    cells = pd.DataFrame({"frame": np.r_[frame, frame, 0],
                          "particle": np.r_[[3] * 8, [4] * 8, 9],
                          "velocity": np.r_[[10.0] * 8, np.where(frame < 4, 11.5, 10.0),
                                            np.nan]})
    pairs = pd.DataFrame({"frame": np.r_[frame[3:], 0, 0], "channel": 0,
                          "front_particle": np.r_[[3] * 5, -1, 3],
                          "back_particle": np.r_[[4] * 5, 4, 9],
                          "gap_px": 1.0})
    rate = gap_rates(pairs, cells)
    np.testing.assert_allclose(rate[:5], [-1.5, 0.0, 0.0, 0.0, 0.0])
    assert np.isnan(rate[5:]).all()                  # unlinked; no velocity


@pytest.mark.parametrize("stop", [3, 6, 11])
def test_a_follower_stopped_at_its_leader_keeps_its_velocity_up_to_the_stop(stop):
    # 60 tracks closing at 12 px/frame, then held (the leader's pace, 10 px/frame)
    # from frame ``stop`` on, 0.05 px of scatter: a window across the stop would give
    # the rows beside it velocities between the two
    rng = np.random.default_rng(1)
    n_tracks, n = 60, 16
    t = np.tile(np.arange(n, dtype=float), n_tracks)
    p = np.repeat(np.arange(n_tracks), n)
    v_true = np.where(t < stop, 12.0, 10.0)
    s = np.where(t < stop, 12.0 * t, 12.0 * stop + 10.0 * (t - stop)) \
        + rng.normal(0, 0.05, len(t))
    det = pd.DataFrame({"particle": p, "frame": t, "s": s})
    v, _ = cell_velocities(det, 7)
    off = np.abs(v - v_true)
    beside = np.abs(t - stop + 0.5) < 1            # the rows on either side of it
    assert np.median(off[beside]) < 0.05 and np.quantile(off, 0.95) < 0.1
    # without the cut (the same fit, one segment per track) the rows beside it are
    # off by a large part of the 2 px/frame change
    from rbcvision.link.velocity import _window_fits
    whole, _, _ = _window_fits(p, t, s, np.full(len(t), 7))
    assert np.median(np.abs(whole - v_true)[beside]) > 0.3


def test_smooth_noisy_tracks_are_not_cut():
    from rbcvision.link.velocity import kink_segments
    rng = np.random.default_rng(2)
    n_tracks, n = 300, 20
    t = np.tile(np.arange(n, dtype=float), n_tracks)
    p = np.repeat(np.arange(n_tracks), n)
    s = 10.0 * t + 0.02 * t**2 + rng.normal(0, 0.2, len(t))
    seg = kink_segments(p, t, s, np.full(len(t), 5))
    # 5-point fits (2 degrees of freedom) pass the kink ratio in ~1e-3 of rows
    assert len(np.unique(seg)) <= n_tracks + 3


UM, V = 0.3, 920.0


def spread_detections(spread, fps, n_frames, seed=3):
    """True detections (0.1 px of noise on s) of a Dex70-like train whose groups move
    at paces spread by ``spread``, +-3 % along a track, Poiseuille lag, 1 um gaps."""
    rng = np.random.default_rng(seed)
    groups = random_train(rng, view_length_um=800 * UM, duration_s=n_frames / fps,
                          velocity_um_s=V, kinds=("parachute",),
                          adhering_kinds=("parachute", "bullet"), velocity_sd=spread,
                          mix={"single": 0.5, "hydrodynamic": 0.2, "adhering": 0.2,
                               "cluster3": 0.1})
    spec = SceneSpec(width_px=800, height_px=73, um_per_px=UM, fps=fps, n_frames=n_frames,
                     channels=(ChannelSpec(),), groups=groups,
                     motion=MotionSpec(poiseuille=True, fluctuation=0.03, min_gap_um=1.0,
                                       seed=1))
    _, truth, channels = render_recording(spec, seed=seed + 1)
    det = truth["detections"].copy()
    det["s"] += np.random.default_rng(seed).normal(0, 0.1, len(det))
    return det, channels


def link_scores(det, channels, fps, *, v=None, params=LinkParams()):  # noqa: B008 (frozen)
    v = V / UM / fps if v is None else v
    flow = {0: ChannelFlow(0, v, 0.05 * v, 50, 0.8)}
    out = link_tracks(det.drop(columns=["particle", "velocity"]), channels, flow, params=params)
    d = pd.DataFrame({"tp": det["particle"], "f": det["frame"], "rp": out["particle"]})
    d = d.sort_values(["tp", "f"])
    step = d["tp"].diff().eq(0)
    kept = float((d["rp"].diff().eq(0) & (d["rp"] >= 0))[step].mean())
    rel = np.abs(out["velocity"] / det["velocity"] - 1).to_numpy()
    return kept, float(np.nanmedian(rel)), float(np.nanpercentile(rel, 90))


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_closing_pairs_gap_rates_from_linked_cells_match_the_truth(seed):
    # 300 fps, 20 % spread: followers close on their leaders and are held; a pair's
    # mean rate over the frames it closes (its gap changing by > 0.5 um) is within
    # 10 % of the truth's, scored on the frames whose next interval still closes
    # (the last one holds the stop within it: its true rate is the one just before)
    rng = np.random.default_rng(seed)
    groups = random_train(rng, view_length_um=800 * UM, duration_s=150 / 300.0,
                          velocity_um_s=V, kinds=("parachute",),
                          adhering_kinds=("parachute", "bullet"), velocity_sd=0.2,
                          mix={"single": 0.5, "hydrodynamic": 0.2, "adhering": 0.2,
                               "cluster3": 0.1})
    spec = SceneSpec(width_px=800, height_px=73, um_per_px=UM, fps=300.0, n_frames=150,
                     channels=(ChannelSpec(),), groups=groups,
                     motion=MotionSpec(poiseuille=True, fluctuation=0.03, min_gap_um=1.0,
                                       seed=1))
    _, truth, channels = render_recording(spec, seed=seed + 1)
    det = truth["detections"].reset_index(drop=True)
    noisy = det.assign(s=det["s"] + np.random.default_rng(seed).normal(0, 0.05, len(det)))
    flow = {0: ChannelFlow(0, V / UM / 300.0, 0.5, 50, 0.8)}
    out = link_tracks(noisy.drop(columns=["particle", "velocity"]), channels, flow)
    ids = pd.DataFrame({"frame": det["frame"], "true": det["particle"],
                        "found": out["particle"].to_numpy()})
    tp = truth["pairs"]
    found = tp.copy()
    for end in ("front", "back"):
        key = tp[["frame", f"{end}_particle"]].set_axis(["frame", "true"], axis=1)
        found[f"{end}_particle"] = key.merge(ids, how="left")["found"].to_numpy()
    measured = gap_rates(found, out)
    true = gap_rates(tp, det)
    scored = 0
    for pair, g in tp.assign(m=measured, t=true).groupby(["front_particle", "back_particle"]):
        moving = g["t"].to_numpy() != 0
        still = g[moving & np.r_[moving[1:], False]]
        if len(still) < 2 or np.ptp(g["gap_um"][moving]) <= 0.5:
            continue
        scored += 1
        got, want = still["m"].mean(), still["t"].mean()
        assert got == pytest.approx(want, rel=0.1), (pair, got, want)
    assert scored >= 1


@pytest.mark.parametrize(("spread", "fps", "n_frames"), [
    (0.05, 30.0, 90),           # ~100 px (3-4 cell spacings) per frame
    (0.12, 300.0, 150),         # ~10 px per frame
])
def test_links_and_own_velocities_with_spread_paces(spread, fps, n_frames):
    det, channels = spread_detections(spread, fps, n_frames)
    kept, med, p90 = link_scores(det, channels, fps)
    assert kept >= 0.995, f"{kept:.4f} of consecutive detections kept their id"
    assert med <= 0.01 and p90 <= 0.03, (med, p90)


@pytest.mark.parametrize(("spread", "seed"), [(0.12, 3), (0.12, 4), (0.12, 5), (0.2, 3),
                                              (0.2, 4), (0.2, 5)])
def test_links_hold_with_12_to_20_percent_spread_at_30_fps(spread, seed):
    # trains of touching cells 3-4 spacings per frame, about one spacing off the flow,
    # and followers held behind slower leaders
    det, channels = spread_detections(spread, 30.0, 90, seed=seed)
    kept, med, p90 = link_scores(det, channels, 30.0)
    assert kept >= 0.995 and med <= 0.01 and p90 <= 0.03, (kept, med, p90)


@pytest.mark.parametrize(("seed", "flow"), [(3, 78.0), (4, 130.0), (5, 130.0)])
def test_links_hold_when_the_flow_misses_the_pace_of_the_first_frames(seed, flow):
    # 20 % spread: the first frames' cells move at a pace 25-30 % off the flow
    # estimate (78: the pipeline's estimate on a scene like seed 3, whose later cells
    # move at it); the channel is linked again at the pace its tracks measured
    det, channels = spread_detections(0.2, 30.0, 90, seed=seed)
    kept, med, p90 = link_scores(det, channels, 30.0, v=flow)
    assert kept >= 0.995 and med <= 0.01 and p90 <= 0.03, (kept, med, p90)
    once, _, _ = link_scores(det, channels, 30.0, v=flow,
                             params=LinkParams(relink=False, chain_starts=False))
    assert once < 0.99, once                # linked once: 0.983, 0.976, 0.978


def test_adaptive_window_follows_the_displacement_per_frame():
    # ~100 px per frame: 5 detections; ~10 px per frame: the ~150 px of travel of 15
    t = np.tile(np.arange(40.0), 3)
    p = np.repeat([0, 1, 2], 40)
    step = np.repeat([100.0, 10.0, 0.5], 40)
    win = adaptive_windows(p, t, step * t)
    assert (win[p == 0] == 5).all() and (win[p == 1] == 15).all() and (win[p == 2] == 21).all()


@pytest.mark.parametrize("noise", [0.1, 0.3])
def test_adaptive_window_is_as_good_as_the_best_fixed_one_at_30_and_300_fps(noise):
    # truth: each cell's instantaneous velocity (12 % spread between groups, +-3 %
    # along a track, followers held behind their leaders); detections scattered by
    # ``noise`` px along the axis, linked by their true ids
    for fps, n_frames in ((30.0, 90), (300.0, 150)):
        det, _ = spread_detections(0.12, fps, n_frames)
        det["s"] += np.random.default_rng(1).normal(0, noise, len(det))
        err = {}
        for window in (0, 5, 9, 15):
            v, _ = cell_velocities(det, window)
            rel = np.abs(v / det["velocity"] - 1)
            err[window] = (np.nanmedian(rel), np.nanpercentile(rel, 90))
        best = min(err[w][1] for w in (5, 9, 15))
        assert err[0][1] <= 1.1 * best, (fps, err)
        assert err[0][0] <= 0.01 and err[0][1] <= 0.03, (fps, err)
    # at 300 fps five detections are noise-limited: the adaptive window is far better
    assert err[0][1] < 0.5 * err[5][1], err
