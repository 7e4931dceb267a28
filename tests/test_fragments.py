"""Signs of cells detected in parts: small pieces beside pieces they move with."""

import numpy as np
import pytest

from rbcvision.fragments import MAX_SMALL_SHARE, check_fragments


def _train(rng, n_frames=30, n_cells=8, length=32.0, adhering=False):
    """Cells 32 px long moving 10 px/frame along a line; adhering: in touching pairs."""
    rows = []
    starts = np.cumsum(rng.uniform(1.0, 1.05 if adhering else 3.0, n_cells)) * length
    for f in range(n_frames):
        for pid, s0 in enumerate(starts):
            rows.append((f, s0 + 10.0 * f, 40.0 + rng.normal(0, 0.3), pid,
                         np.pi * 16 * 12 * rng.uniform(0.95, 1.05)))
    return np.array(rows)


def _report(rows):
    f, x, y, pid, area = rows.T
    return check_fragments(f, x, y, area, pid.astype(int))


def test_whole_cells_and_adhering_pairs_raise_nothing():
    rng = np.random.default_rng(0)
    for adhering in (False, True):
        rep = _report(_train(rng, adhering=adhering))
        assert rep.small_share == 0 and rep.comoving_share == 0 and rep.warning is None


def test_cells_in_two_pieces_are_flagged():
    rng = np.random.default_rng(1)
    rows = _train(rng)
    # each cell as a dark crescent (a third of it) and a bright half beside it
    crescent = rows.copy()
    crescent[:, 1] -= 10.0
    crescent[:, 3] += 100
    crescent[:, 4] *= 0.3
    rows[:, 4] *= 0.7
    rep = _report(np.concatenate([rows, crescent]))
    assert rep.small_share == pytest.approx(0.5)
    assert rep.beside_share == pytest.approx(0.5)
    assert rep.comoving_share == pytest.approx(0.5)
    assert "parts of cells: 50%" in rep.warning


def test_scattered_debris_is_small_but_does_not_move_with_cells():
    rng = np.random.default_rng(2)
    rows = _train(rng, n_cells=4)
    n = len(rows) // 10   # one small speck per ten cells, anywhere in the view
    debris = np.column_stack([rng.integers(0, 30, n), rng.uniform(0, 2000, n),
                              rng.uniform(0, 400, n), np.full(n, -1), np.full(n, 60.0)])
    rep = _report(np.concatenate([rows, debris]))
    assert 0.05 < rep.small_share < MAX_SMALL_SHARE
    assert rep.comoving_share == 0 and rep.warning is None


def test_border_cells_and_empty_input():
    rows = _train(np.random.default_rng(3))
    f, x, y, pid, area = rows.T
    area = area.copy()
    area[::2] *= 0.3                       # cut cells are small ...
    rep = check_fragments(f, x, y, area, pid.astype(int), edge=np.arange(len(f)) % 2 == 0)
    assert rep.small_share == 0            # ... and left out
    assert check_fragments([], [], [], [], []).n_detections == 0

