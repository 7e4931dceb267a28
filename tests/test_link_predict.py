"""The per-track predictor: followers closing in on their leaders in single file."""

import numpy as np

from rbcvision.link.predict import _TrackVelocityPredictor, small_median, spread_between

NEAR = 30.0          # pool reach (px): 1.25 cell lengths of 24 px


class _Track:
    def __init__(self, i):
        self.id = i


class _Point:
    def __init__(self, i, t, pos):
        self.track, self.t, self.pos = _Track(i), t, np.asarray(pos, float)


def predict_after(tracks, t1):
    """Predictions at ``t1`` of a pooling predictor fed ``tracks`` (id -> (n, 3) rows of
    frame, axial, cross position; de-flowed), one call per frame as trackpy makes."""
    pred = _TrackVelocityPredictor(2, NEAR, 5, True)
    frames = sorted({int(r[0]) for rows in tracks.values() for r in rows})
    out = None
    for t in frames:
        points = [_Point(i, t, rows[rows[:, 0] == t][0, 1:]) for i, rows in tracks.items()
                  if (rows[:, 0] == t).any()]
        out = pred(t + 1 if t < frames[-1] else t1, points)
    return dict(zip([p.track.id for p in points], out[:, 0], strict=True))


def test_a_follower_closing_in_is_not_pooled_into_its_leaders_slope():
    # the leader at 0 px per frame (de-flowed), a follower 40 px per frame faster that
    # is now 27 px behind it: pooled, the leader's median slope would be 20 and its
    # prediction 60 px ahead of where it goes (the mean frame of its fit is 2 back)
    t = np.arange(5.0)
    leader = np.c_[t, 500.0 + 0 * t, 0 * t]
    follower = np.c_[t, 313.0 + 40.0 * t, 0.5 + 0 * t]
    got = predict_after({0: leader, 1: follower}, 5)
    assert abs(got[0] - 500.0) < 1e-9, got
    assert got[1] <= got[0] - 27.0 + 1e-9       # held behind it at the gap it keeps
    # slopes a misplaced split apart stay pooled (one rouleau): the median of the two
    near = np.c_[t, 473.0 + 3.0 * t, 0.5 + 0 * t]
    got = predict_after({0: leader, 1: near}, 5)
    assert abs(got[0] - (500.0 + 1.5 * 3)) < 1e-9, got


def test_a_follower_further_back_stops_a_cell_length_behind_its_leaders_prediction():
    # a pair 31 px per frame faster than a train's last cell, 37 px behind it (beyond
    # the pool reach): its own fit would put it 6 px behind the train's prediction
    t = np.arange(5.0)
    leader = np.c_[t, 372.0 + 0 * t, -1.0 + 0 * t]
    follower = np.c_[t, 335.0 - 124.0 + 31.0 * t, 0.0 * t]
    got = predict_after({0: leader, 1: follower}, 5)
    assert abs(got[1] - (got[0] - 0.8 * NEAR)) < 1e-9, got
    # in another file (side by side), it passes freely
    beside = follower.copy()
    beside[:, 2] = 0.5 * NEAR
    got = predict_after({0: leader, 1: beside}, 5)
    assert abs(got[1] - (335.0 + 31.0)) < 1e-9, got


def test_small_median_and_spread_equal_numpys():
    rng = np.random.default_rng(2)
    for n in (1, 2, 3, 8, 11):
        x = rng.normal(50.0, 20.0, n)
        assert small_median(x) == float(np.median(x))
    x = rng.normal(0.0, 4.0, 9)
    assert spread_between(x) == 1.4826 * float(np.median(np.abs(x - np.median(x))))
    assert np.isnan(spread_between(x[:2]))
