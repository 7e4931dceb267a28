"""Groups at their own pace: Poiseuille lag, fluctuation along a track, minimum gaps."""

import numpy as np
import pytest

from rbcvision.render.motion import MotionSpec, group_motion
from rbcvision.render.scene import ChannelSpec, GroupSpec, SceneSpec, render_recording

UM, FPS = 0.3, 30.0


def motion(spec, **kw):
    args = {"s0_px": [300.0, 200.0, 100.0], "v_px_frame": [90.0, 100.0, 110.0],
            "offset_px": [0.0, 5.0, -10.0], "half_width_px": [20.0] * 3,
            "extent_px": [[-13.0, 13.0]] * 3, "channel": [0, 0, 0], "n_frames": 60,
            "fps": FPS, "um_per_px": UM}
    args.update(kw)
    return group_motion(spec, **args)


def test_default_motion_is_one_constant_velocity_per_group():
    front, v = motion(MotionSpec())
    k = np.arange(60)
    np.testing.assert_array_equal(front, np.array([300.0, 200.0, 100.0])[:, None]
                                  + np.array([90.0, 100.0, 110.0])[:, None] * k)
    np.testing.assert_array_equal(v, np.repeat([[90.0], [100.0], [110.0]], 60, 1))


def test_poiseuille_lag_of_off_axis_groups():
    _, v = motion(MotionSpec(poiseuille=True))
    lag = 1 - (np.array([0.0, 5.0, -10.0]) / 20.0) ** 2
    np.testing.assert_allclose(v[:, 0], np.array([90.0, 100.0, 110.0]) * lag, rtol=1e-12)


def test_fluctuation_is_bounded_smooth_and_integrates_to_the_positions():
    spec = MotionSpec(fluctuation=0.03, seed=2)
    front, v = motion(spec, n_frames=300, extent_px=[[-1.0, 1.0]] * 3,
                      s0_px=[3000.0, 2000.0, 1000.0])
    rel = v / np.array([90.0, 100.0, 110.0])[:, None] - 1
    assert np.abs(rel).max() <= 0.03 + 1e-12 and np.abs(rel).max() > 0.01
    # positions are the integral of the velocity: the mean of the two ends' velocities
    # gives each step to second order
    step = np.diff(front, axis=1)
    np.testing.assert_allclose(step, 0.5 * (v[:, 1:] + v[:, :-1]), rtol=2e-4)
    assert np.abs(np.diff(rel, axis=1)).max() < 0.01     # smooth: < 1 % per frame
    # another seed, another series; the same seed, the same series
    assert not np.allclose(motion(MotionSpec(fluctuation=0.03, seed=3), n_frames=300)[1],
                           motion(MotionSpec(fluctuation=0.03, seed=2), n_frames=300)[1])


def test_followers_stop_at_the_minimum_gap_and_move_with_the_leader():
    # the slow leader at 300 px; followers 10 and 20 % faster catch up
    gap_um = 1.0
    front, v = motion(MotionSpec(min_gap_um=gap_um), n_frames=40)
    gap_px = gap_um / UM
    surface = (front[:-1] - 13.0) - (front[1:] + 13.0)    # rear of leader - front of follower
    assert surface.min() >= gap_px - 1e-9
    held = np.isclose(surface, gap_px)
    assert held[:, -1].all()                               # all caught up by the end
    # a held follower moves at its leader's velocity, a free one at its own
    assert np.allclose(v[1:][held], np.broadcast_to(v[0], v[1:].shape)[held])
    first_free = ~held[0]
    np.testing.assert_allclose(v[1, first_free], 100.0)
    # free, the gap closes at the velocity difference
    np.testing.assert_allclose(np.diff(surface[0])[first_free[1:] & first_free[:-1]], -10.0)


def test_truth_carries_instantaneous_velocities_and_gap_rates():
    groups = (GroupSpec(s0_um=60.0, velocity_um_s=300.0), GroupSpec(s0_um=50.0,
                                                                   velocity_um_s=315.0))
    spec = SceneSpec(width_px=400, height_px=70, um_per_px=UM, fps=FPS, n_frames=16,
                     channels=(ChannelSpec(),), groups=groups,
                     motion=MotionSpec(min_gap_um=0.5, fluctuation=0.02, seed=1))
    _, truth, _ = render_recording(spec, seed=0)
    cells, pairs = truth["cells"], truth["pairs"]
    # the truth's velocity is ds/dt of its own positions (away from the instant the
    # follower catches up, where it jumps to the leader's)
    for _, c in cells.groupby("particle"):
        v = c["velocity_um_s"].to_numpy()
        v_fd = np.gradient(c["s_um"].to_numpy(), c["frame"].to_numpy()) * FPS
        steady = np.r_[False, np.abs(v[2:] - v[:-2]) < 0.01 * v[1:-1], False]
        assert steady.sum() >= 3
        np.testing.assert_allclose(v[steady], v_fd[steady], rtol=0.002)
    assert (cells["velocity_err_um_s"] == 0).all()
    # a pair's gap rate is the front cell's velocity minus the back cell's, and the
    # gap follows it while it closes
    assert len(pairs) >= 2
    v = cells.set_index(["frame", "particle"])["velocity_um_s"]
    want = (v.loc[list(zip(pairs["frame"], pairs["front_particle"], strict=True))].to_numpy()
            - v.loc[list(zip(pairs["frame"], pairs["back_particle"], strict=True))].to_numpy())
    np.testing.assert_allclose(pairs["gap_rate_um_s"], want, rtol=1e-9)
    closing = pairs["gap_rate_um_s"].to_numpy() < -1.0
    assert closing.any() and (~closing).any()             # it closes, then holds
    assert pairs["gap_um"].min() >= 0.5 - 0.05
    tr = truth["tracks"]
    assert (tr["velocity_sd_um_s"].dropna() >= 0).all()


def test_random_train_spread_keeps_the_layout():
    from rbcvision.render.scene import random_train

    kw = {"view_length_um": 240.0, "duration_s": 2.0, "velocity_um_s": 900.0}
    same = random_train(np.random.default_rng(0), **kw)
    spread = random_train(np.random.default_rng(0), velocity_sd=0.12, **kw)
    assert [g.s0_um for g in same] == [g.s0_um for g in spread]
    v = np.array([g.velocity_um_s for g in spread])
    assert {g.velocity_um_s for g in same} == {900.0}
    assert np.std(v) / 900.0 == pytest.approx(0.12, rel=0.4)
    with pytest.raises(Exception, match="velocity_sd"):
        random_train(np.random.default_rng(0), velocity_sd=0.5, **kw)
