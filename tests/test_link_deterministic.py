"""Linking gives the same tracks on every run, even in crowded subnets.

trackpy's points hash by ``id`` (trackpy issue 776), so the order in which it
builds and solves subnets, and the links it picks among equal costs, changed
from run to run; the linker hashes them by their creation number for the
duration of its calls only.
"""

import numpy as np
import pandas as pd

from rbcvision.link import link_tracks


def crowded_chamber(n_side=8, n_frames=12):
    """Cells outside every channel on a square lattice (6 px), all moving half a
    spacing per frame along x: every cell lies as near the one it continues as the
    one behind it, so trackpy's subnets are large and full of links of equal cost."""
    grid = np.stack(np.meshgrid(np.arange(n_side), np.arange(n_side)), -1).reshape(-1, 2)
    rows = []
    for k in range(n_frames):
        xy = 6.0 * grid + np.array([3.0 * k, 0.0])
        for x, y in xy:
            rows.append({"frame": k, "x": x, "y": y, "channel": -1, "s": np.nan,
                         "offset": np.nan, "length": 5.0, "width": 5.0, "area": 20.0,
                         "edge": False})
    return pd.DataFrame(rows)


def canonical(particle):
    """Track ids renumbered by first appearance (ids are labels)."""
    _, first = np.unique(particle, return_index=True)
    order = {p: i for i, p in enumerate(particle[np.sort(first)])}
    return np.array([order[p] for p in particle])


def test_same_crowded_input_links_the_same_twice():
    import trackpy

    det = crowded_chamber()
    runs = []
    for _ in range(2):
        junk = [object() for _ in range(1000)]   # shift the allocator between runs
        runs.append(canonical(link_tracks(det, [], {})["particle"].to_numpy()))
        del junk
    assert len(np.unique(runs[0])) < len(det) / 2      # the input links into tracks
    np.testing.assert_array_equal(runs[0], runs[1])
    # trackpy's own class is left as it was
    assert "__hash__" not in vars(trackpy.linking.utils.Point)
