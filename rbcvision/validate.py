"""Score measured tables against the truth of a synthetic recording.

:func:`match_detections` pairs each frame's detections with the true cells
(Hungarian matching on centroid distance, :func:`scipy.optimize.linear_sum_assignment`;
a detection may match a true cell only within half that cell's true length).
:func:`score` compares two folders of tables (``cells``, and ``pairs`` when
present) and returns the accuracy figures of the measurement issue.

True cells whose outline leaves the image (truth column ``edge``) are "don't
care": missing them is no error, a detection matched to one is neither a true
nor a false positive, and an unmatched detection within one true length of
such a cell is ignored too (a cut cell at the border is legitimately found or
not). Matches against every other true cell count.

Definitions
-----------
precision = TP / (TP + FP), recall = TP / (TP + FN), over non-edge true cells.
``centroid_err_um``, ``length_err_um``, ``offset_err_um``: medians of the absolute
differences over the true positives; ``velocity_rel_err``: median of
``|v - v_true| / |v_true|`` (each cell's own velocity against its true
instantaneous one), ``velocity_rel_err_p90`` its 90th percentile.
``cluster_n_acc``: share of true positives with the
true ``cluster_n``, over those whose true cluster lies wholly in view (a cluster
cut by the border has no measurable size in that frame). ``link_acc``: over
consecutive matched detections of one true cell (in frame order, so frame
skipping and short misses are allowed), the share of steps whose two detections
carry one particle id (not -1).

Pairs: a true pair is found when a measured pair of the same frame joins the
detections matched to its two cells (through their particle ids);
``gap_err_um`` is the median absolute gap error and ``adhering_acc`` the share
with the true ``adhering`` flag, over found pairs with no edge cell;
``pair_recall`` the share of true pairs found. ``shape_acc`` (no target): the share
of true positives whose ``shape`` label is the true one, over those with a labelled
true shape (not ``other``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import RbcVisionError
from .files import find_table, read_table
from .shapes import KINDS

#: the accuracy targets of the measurement-pipeline issue (for the readable table)
TARGETS = {
    "precision": (">=", 0.99), "recall": (">=", 0.99), "centroid_err_um": ("<=", 0.1),
    "length_err_um": ("<=", 0.2), "gap_err_um": ("<=", 0.25), "offset_err_um": ("<=", 0.15),
    "velocity_rel_err": ("<=", 0.01), "velocity_rel_err_p90": ("<=", 0.03),
    "cluster_n_acc": (">=", 0.98),
    "link_acc": (">=", 0.995), "adhering_acc": (">=", 0.95),
}
METRICS = tuple(TARGETS)
_BIG = 1e12


def match_detections(truth_cells: pd.DataFrame, result_cells: pd.DataFrame, *,
                     max_fraction: float = 0.5) -> pd.DataFrame:
    """Hungarian matching of detections to true cells, frame by frame.

    Parameters
    ----------
    truth_cells, result_cells : DataFrame
        Cells tables with ``frame``, ``x_px``, ``y_px``; the truth also ``length_px``.
    max_fraction : float
        A match needs a centroid distance of at most this times the true length.

    Returns
    -------
    DataFrame
        One row per match: ``frame``, ``truth_row``, ``result_row`` (positions,
        0-based, in the two tables) and ``distance_px``. The assignment first
        maximises the number of matches, then minimises the summed distance.
    """
    from scipy.optimize import linear_sum_assignment

    if max_fraction <= 0:
        raise RbcVisionError(f"max_fraction must be > 0, got {max_fraction}")
    t_frame = truth_cells["frame"].to_numpy(np.int64)
    r_frame = result_cells["frame"].to_numpy(np.int64)
    txy = truth_cells[["x_px", "y_px"]].to_numpy(float)
    rxy = result_cells[["x_px", "y_px"]].to_numpy(float)
    reach = max_fraction * truth_cells["length_px"].to_numpy(float)
    t_order, r_order = np.argsort(t_frame, kind="stable"), np.argsort(r_frame, kind="stable")
    t_sorted, r_sorted = t_frame[t_order], r_frame[r_order]
    out = []
    for f in np.intersect1d(t_sorted, r_sorted):
        ti = t_order[np.searchsorted(t_sorted, f):np.searchsorted(t_sorted, f, "right")]
        ri = r_order[np.searchsorted(r_sorted, f):np.searchsorted(r_sorted, f, "right")]
        d = np.hypot(*(txy[ti, None, :] - rxy[None, ri, :]).transpose(2, 0, 1))
        ok = d <= reach[ti, None]
        if not ok.any():
            continue
        rows, cols = linear_sum_assignment(np.where(ok, d, _BIG))
        keep = ok[rows, cols]
        out.append(np.stack([np.full(keep.sum(), f), ti[rows[keep]], ri[cols[keep]]], 1))
    if not out:
        return pd.DataFrame({"frame": pd.Series(dtype="int64"),
                             "truth_row": pd.Series(dtype="int64"),
                             "result_row": pd.Series(dtype="int64"),
                             "distance_px": pd.Series(dtype="float64")})
    m = np.concatenate(out).astype(np.int64)
    dist = np.hypot(*(txy[m[:, 1]] - rxy[m[:, 2]]).T)
    return pd.DataFrame({"frame": m[:, 0], "truth_row": m[:, 1], "result_row": m[:, 2],
                         "distance_px": dist})


def score_tables(truth_cells: pd.DataFrame, result_cells: pd.DataFrame, *,
                 truth_pairs: pd.DataFrame | None = None,
                 result_pairs: pd.DataFrame | None = None,
                 um_per_px: float | None = None, max_fraction: float = 0.5) -> dict:
    """Accuracy of measured tables against true ones (see the module notes).

    Parameters
    ----------
    truth_cells, result_cells : DataFrame
        Cells tables in the public contract columns; the truth may carry ``edge``.
    truth_pairs, result_pairs : DataFrame, optional
        Pairs tables; without them the pair metrics are NaN.
    um_per_px : float, optional
        Pixel size for ``centroid_err_um``; default from the truth's
        ``length_um / length_px``.
    max_fraction : float
        Matching radius as a fraction of the true cell length.

    Returns
    -------
    dict
        :data:`METRICS` (NaN where nothing could be scored) and counts
        ``n_truth``, ``n_result``, ``n_matched``, ``n_false_pos``, ``n_missed``,
        ``n_ignored``, ``n_pairs_truth``, ``n_pairs_found``, ``pair_recall`` and
        ``shape_acc``.
    """
    truth_cells = truth_cells.reset_index(drop=True)
    result_cells = result_cells.reset_index(drop=True)
    um = um_per_px if um_per_px is not None else _um_per_px(truth_cells)
    edge = (truth_cells["edge"].astype(bool).to_numpy() if "edge" in truth_cells
            else np.zeros(len(truth_cells), bool))
    m = match_detections(truth_cells, result_cells, max_fraction=max_fraction)
    m_edge = edge[m["truth_row"].to_numpy()]
    tp = m[~m_edge].reset_index(drop=True)
    unmatched = np.setdiff1d(np.arange(len(result_cells)), m["result_row"].to_numpy())
    ignored = _near_edge_cells(truth_cells[edge], result_cells.iloc[unmatched])
    n_fp = len(unmatched) - int(ignored.sum())
    n_truth = int((~edge).sum())
    out = {
        "precision": _ratio(len(tp), len(tp) + n_fp),
        "recall": _ratio(len(tp), n_truth),
    }
    t = truth_cells.iloc[tp["truth_row"]].reset_index(drop=True)
    r = result_cells.iloc[tp["result_row"]].reset_index(drop=True)
    out["centroid_err_um"] = _median(tp["distance_px"].to_numpy() * um)
    out["length_err_um"] = _median(np.abs(r["length_um"] - t["length_um"]))
    vt = t["velocity_um_s"].to_numpy(float)
    vr = r["velocity_um_s"].to_numpy(float)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.abs(vr - vt) / np.abs(vt)
    out["velocity_rel_err"] = _median(rel)
    out["velocity_rel_err_p90"] = _percentile(rel, 90)
    pair_scores = _score_pairs(truth_cells, result_cells, tp, edge, truth_pairs, result_pairs)
    out["gap_err_um"] = pair_scores.pop("gap_err_um")
    out["offset_err_um"] = _median(np.abs(r["offset_um"] - t["offset_um"]))
    # a cluster cut by the image border has no n to measure in that frame: its cells
    # are not scored on it (as pairs with a cut cell are not)
    whole = ~_in_cut_cluster(truth_cells, edge)[tp["truth_row"].to_numpy()]
    same_n = r["cluster_n"].to_numpy() == t["cluster_n"].to_numpy()
    out["cluster_n_acc"] = _ratio(int(same_n[whole].sum()), int(whole.sum()))
    out["link_acc"] = _link_acc(t, r)
    out["adhering_acc"] = pair_scores.pop("adhering_acc")
    out = {k: out[k] for k in METRICS}
    out.update({"n_truth": n_truth, "n_result": len(result_cells), "n_matched": len(tp),
                "n_false_pos": n_fp, "n_missed": n_truth - len(tp),
                "n_ignored": int(m_edge.sum() + ignored.sum()), **pair_scores,
                "shape_acc": _shape_acc(t, r)})
    return out


def _shape_acc(t: pd.DataFrame, r: pd.DataFrame) -> float:
    """Share of matched cells labelled with their true shape, over those whose true
    shape is one of the labels (NaN without shapes on either side)."""
    if "shape" not in t or "shape" not in r:
        return math.nan
    known = t["shape"].isin(KINDS).to_numpy()
    same = (t["shape"].to_numpy() == r["shape"].to_numpy())[known]
    return _ratio(int(same.sum()), len(same))


def _um_per_px(cells: pd.DataFrame) -> float:
    ratio = (cells["length_um"] / cells["length_px"]).to_numpy(float)
    ratio = ratio[np.isfinite(ratio)]
    return float(np.median(ratio)) if ratio.size else math.nan


def _ratio(a: int, b: int) -> float:
    return a / b if b else math.nan


def _median(x) -> float:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.median(x)) if x.size else math.nan


def _percentile(x, q: float) -> float:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.percentile(x, q)) if x.size else math.nan


def _in_cut_cluster(truth_cells: pd.DataFrame, edge: np.ndarray) -> np.ndarray:
    """Which true cells belong to a cluster with a member cut by the image border."""
    key = ["frame", "channel", "cluster"]
    if not set(key) <= set(truth_cells.columns):
        return np.zeros(len(truth_cells), bool)
    cut = pd.Series(edge, index=truth_cells.index).groupby(
        [truth_cells[k] for k in key]).transform("any")
    return cut.to_numpy(bool)


def _near_edge_cells(edge_truth: pd.DataFrame, cand: pd.DataFrame) -> np.ndarray:
    """Which candidate detections lie within one true length of an edge cell."""
    out = np.zeros(len(cand), bool)
    if not len(edge_truth) or not len(cand):
        return out
    e = edge_truth.groupby("frame")
    for i, (f, x, y) in enumerate(cand[["frame", "x_px", "y_px"]].itertuples(index=False)):
        if f in e.groups:
            g = e.get_group(f)
            d = np.hypot(g["x_px"].to_numpy() - x, g["y_px"].to_numpy() - y)
            out[i] = bool((d <= g["length_px"].to_numpy()).any())
    return out


def _link_acc(t: pd.DataFrame, r: pd.DataFrame) -> float:
    """Share of steps between consecutive matches of one true cell that keep one id."""
    df = pd.DataFrame({"tp": t["particle"].to_numpy(), "frame": t["frame"].to_numpy(),
                       "rp": r["particle"].to_numpy()}).sort_values(["tp", "frame"])
    steps = df["tp"].to_numpy()[1:] == df["tp"].to_numpy()[:-1]
    rp = df["rp"].to_numpy()
    kept = (rp[1:] == rp[:-1]) & (rp[1:] >= 0)
    return _ratio(int((kept & steps).sum()), int(steps.sum()))


def _score_pairs(truth_cells, result_cells, tp, edge, truth_pairs, result_pairs) -> dict:
    nan = {"gap_err_um": math.nan, "adhering_acc": math.nan, "n_pairs_truth": 0,
           "n_pairs_found": 0, "pair_recall": math.nan}
    if truth_pairs is None:
        return nan
    # true pairs with both cells fully in view
    key = pd.MultiIndex.from_arrays([truth_cells["frame"], truth_cells["particle"]])
    edge_of = pd.Series(edge, index=key)
    edge_of = edge_of[~edge_of.index.duplicated()]
    fk = pd.MultiIndex.from_arrays([truth_pairs["frame"], truth_pairs["front_particle"]])
    bk = pd.MultiIndex.from_arrays([truth_pairs["frame"], truth_pairs["back_particle"]])
    ok = ~(edge_of.reindex(fk).fillna(True).to_numpy(bool)
           | edge_of.reindex(bk).fillna(True).to_numpy(bool))
    tpairs = truth_pairs[ok].reset_index(drop=True)
    out = dict(nan, n_pairs_truth=len(tpairs))
    if result_pairs is None or not len(tpairs):
        return out
    # (frame, result particle) -> true particle, through the matches
    rp = result_cells["particle"].to_numpy()[tp["result_row"].to_numpy()]
    tpart = truth_cells["particle"].to_numpy()[tp["truth_row"].to_numpy()]
    mp = pd.DataFrame({"frame": tp["frame"].to_numpy(), "rp": rp, "tp": tpart})
    mp = mp[mp.rp >= 0].drop_duplicates(["frame", "rp"], keep=False)
    rpairs = result_pairs.copy()
    for end in ("front", "back"):
        rpairs = rpairs.merge(mp.rename(columns={"rp": f"{end}_particle", "tp": f"{end}_true"}),
                              on=["frame", f"{end}_particle"], how="inner")
    found = tpairs.merge(rpairs, left_on=["frame", "front_particle", "back_particle"],
                         right_on=["frame", "front_true", "back_true"], suffixes=("", "_r"))
    found = found.drop_duplicates(["frame", "front_particle", "back_particle"])
    out["n_pairs_found"] = len(found)
    out["pair_recall"] = _ratio(len(found), len(tpairs))
    if len(found):
        out["gap_err_um"] = _median(np.abs(found["gap_um_r"] - found["gap_um"]))
        out["adhering_acc"] = float((found["adhering_r"].astype(bool)
                                     == found["adhering"].astype(bool)).mean())
    return out


def _folder(path, what: str) -> Path:
    path = Path(path)
    if not path.is_dir():
        raise RbcVisionError(f"{what} folder {path} does not exist or is not a folder; give "
                             f"a folder holding cells.parquet or cells.csv")
    return path


def _optional_table(folder: Path, name: str) -> pd.DataFrame | None:
    try:
        p = find_table(folder, name)
    except RbcVisionError:
        return None
    return read_table(p, name)


def score(truth_dir, result_dir, *, max_fraction: float = 0.5) -> dict:
    """Score the tables in ``result_dir`` against the truth in ``truth_dir``.

    Parameters
    ----------
    truth_dir : str or Path
        Folder with ``cells`` (and ``pairs``) tables as written by the renderer,
        optionally ``truth.json`` with ``um_per_px``.
    result_dir : str or Path
        Folder written by ``rbcvision process`` (``cells``, optional ``pairs``).

    Returns
    -------
    dict
        See :func:`score_tables`.

    Raises
    ------
    RbcVisionError
        A folder or its cells table is missing or unreadable.
    """
    truth_dir, result_dir = _folder(truth_dir, "truth"), _folder(result_dir, "result")
    truth_cells = read_table(find_table(truth_dir, "cells"), "cells")
    result_cells = read_table(find_table(result_dir, "cells"), "cells")
    um = None
    meta = truth_dir / "truth.json"
    if meta.is_file():
        try:
            um = json.loads(meta.read_text()).get("um_per_px")
        except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
            raise RbcVisionError(f"{meta} is not valid JSON; regenerate the truth") from None
    return score_tables(truth_cells, result_cells,
                        truth_pairs=_optional_table(truth_dir, "pairs"),
                        result_pairs=_optional_table(result_dir, "pairs"),
                        um_per_px=um, max_fraction=max_fraction)


def missed_targets(scores: dict) -> list[str]:
    """The targets ``scores`` misses, one ``"metric value (target op limit)"`` each.

    A metric that could not be measured (NaN: e.g. no pairs in the truth) misses nothing.
    """
    missed = []
    for k, (op, lim) in TARGETS.items():
        v = scores.get(k, math.nan)
        if isinstance(v, float) and math.isfinite(v) and not (v >= lim if op == ">=" else
                                                               v <= lim):
            missed.append(f"{k} {v:.4g} (target {op} {lim:g})")
    return missed


def format_table(scores: dict) -> str:
    """A readable table of ``scores`` with the measurement issue's targets."""
    lines = [f"{'metric':<18} {'value':>10}  target", "-" * 38]
    for k, v in scores.items():
        val = "nan" if isinstance(v, float) and not math.isfinite(v) else (
            f"{v:.4g}" if isinstance(v, float) else str(v))
        tgt = ""
        if k in TARGETS:
            op, lim = TARGETS[k]
            tgt = f"{op} {lim:g}"
            if isinstance(v, float) and math.isfinite(v):
                tgt += "  ok" if (v >= lim if op == ">=" else v <= lim) else "  MISSED"
        lines.append(f"{k:<18} {val:>10}  {tgt}")
    return "\n".join(lines)
