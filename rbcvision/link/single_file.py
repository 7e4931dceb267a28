"""Links within one frame pair of a single-file channel: order kept along the axis.

In a capillary only a few cells wide, cells that are not beside each other
cannot pass each other between two frames. At several cell spacings per frame
a train of touching cells is ambiguous cell by cell (each cell's detection is
about as near to its neighbour's prediction as to its own), but not as a
train: a shift by one spacing would make a cell overtake its neighbour or be
born downstream of a cell that continues. trackpy's subnet solvers minimise the
summed squared distances over all assignments; this one minimises the same
cost over the assignments that keep the cells' order along the axis, by dynamic
programming over the sources and destinations sorted by ``s`` (as sequence
alignment does), and charges a birth downstream of a continuing track as much as
a track left unlinked. Subnets whose cells are spread across the axis by a cell
width or more (cells side by side may pass) go to trackpy's solver.
"""

from __future__ import annotations

import math


def single_file_linker(trackpy, unlinked_factor: float, width_px: float, length_px: float):
    """A trackpy ``link_strategy``: order-keeping links where a subnet is single file.

    Parameters
    ----------
    trackpy : module
        The trackpy package (its subnet solver takes the other subnets).
    unlinked_factor : float
        A track left unlinked costs ``unlinked_factor`` squared search ranges
        (trackpy: 1), >= 1; so does a track born downstream of a continuing one.
    width_px : float
        Median cell width (px): a subnet whose points' offsets span less than it
        holds no cells side by side and is linked in order.
    length_px : float
        Median cell length (px): a subnet larger than trackpy's bound is linked in
        order only if its cells lie at least half a length apart on average (a
        train; a denser pile is beyond any order and raises trackpy's
        ``SubnetOversizeException``, as trackpy's solver would: its tracks restart).

    Returns
    -------
    callable
        ``(source_set, dest_set, search_range, **kwargs) -> (sources, dests)``, as
        trackpy's subnet linkers (``None`` for an unlinked source or a new track).
    """
    solve = trackpy.linking.subnetlinker.subnet_linker_numba

    oversize = trackpy.linking.utils.SubnetOversizeException

    def subnet_linker(source_set, dest_set, search_range, max_size=30, **kwargs):
        if _single_file(source_set, dest_set, width_px):
            # the search is polynomial: trackpy's bound on its exhaustive search is
            # kept only for piles no single file holds
            if (max(len(source_set), len(dest_set)) > max_size
                    and not _train(dest_set, 0.5 * length_px)):
                raise oversize(f"{len(dest_set)} cells within reach of each other in "
                               f"a frame, packed closer than any train")
            return _ordered_links(source_set, dest_set, search_range,
                                  (unlinked_factor * search_range) ** 2)
        return solve(source_set, dest_set, unlinked_factor * search_range,
                     max_size=max_size, **kwargs)

    return subnet_linker


def _single_file(source_set, dest_set, width_px: float) -> bool:
    """True when the subnet's points span less than ``width_px`` across the axis."""
    offsets = [p.pos[1] for p in source_set] + [p.pos[1] for p in dest_set]
    return len(offsets) > 2 and max(offsets) - min(offsets) < width_px


def _train(points, spacing_px: float) -> bool:
    """True when ``points`` lie ``spacing_px`` apart along the axis on average."""
    s = [p.pos[0] for p in points]
    return max(s) - min(s) >= spacing_px * (len(s) - 1)


def _ordered_links(source_set, dest_set, search_range: float, unlinked: float):
    """Least-cost links that keep the order along the axis (``pos[0]``, de-flowed).

    Costs: a link, its squared distance (trackpy's, in search ranges, as listed
    in the source's ``forward_cands``); a source left unlinked, ``unlinked``; a
    destination left for a new track, nothing upstream of every link (cells
    entering, or a track's first cells) and ``unlinked`` downstream of one.
    """
    src = sorted(source_set, key=lambda p: (p.pos[0], p.uuid))
    dst = sorted(dest_set, key=lambda p: (p.pos[0], p.uuid))
    col = {id(d): j for j, d in enumerate(dst)}
    cost = [{col[id(d)]: dist * dist for d, dist in p.forward_cands
             if d is not None and id(d) in col and dist <= search_range} for p in src]
    n, m = len(src), len(dst)
    inf = math.inf
    # best[i][j][b]: first i sources and first j destinations placed; b: a link made
    best = [[[inf, inf] for _ in range(m + 1)] for _ in range(n + 1)]
    step = [[[None, None] for _ in range(m + 1)] for _ in range(n + 1)]
    best[0][0][0] = 0.0
    for i in range(n + 1):
        for j in range(m + 1):
            for b in (0, 1):
                c = best[i][j][b]
                if c == inf:
                    continue
                if i < n and c + unlinked < best[i + 1][j][b]:          # source unlinked
                    best[i + 1][j][b], step[i + 1][j][b] = c + unlinked, (i, j, b)
                born = c + (unlinked if b else 0.0)
                if j < m and born < best[i][j + 1][b]:                  # a new track
                    best[i][j + 1][b], step[i][j + 1][b] = born, (i, j, b)
                if i < n and j < m and j in cost[i]:                    # linked
                    linked = c + cost[i][j]
                    if linked < best[i + 1][j + 1][1]:
                        best[i + 1][j + 1][1], step[i + 1][j + 1][1] = linked, (i, j, b)
    sources, dests = [], []
    i, j, b = n, m, 0 if best[n][m][0] <= best[n][m][1] else 1
    while (i, j) != (0, 0):
        pi, pj, pb = step[i][j][b]
        sources.append(src[pi] if pi < i else None)
        dests.append(dst[pj] if pj < j else None)
        i, j, b = pi, pj, pb
    return sources, dests
