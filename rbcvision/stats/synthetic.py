"""Result folders with known distributions, for checking the statistics and figures.

This is not the renderer (which makes frames): it writes the *tables* a batch run
would write, in the contract schema, drawn from distributions given here, so a
test can compare every statistic with its truth without any image processing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .. import contracts
from ..files import write_table
from ..shapes import BULLET, BY_LETTER, OTHER, PARACHUTE, SLIPPER
from .peaks import sample_mixture

#: Frame geometry of the synthetic recordings: a horizontal channel, flow to the right.
CHANNEL_X0_PX, CHANNEL_Y_PX, FRAME_SHAPE = 10.0, 24.0, (48, 200)
#: Front and back labels of each pair class (the letters of shapes.LETTERS); "Other"
#: pairs a bullet with an unlabelled cell.
_SHAPES_OF_CLASS = {**{c: (BY_LETTER[c[0]], BY_LETTER[c[1]]) for c in ("PP", "PR", "PS", "SS",
                                                                       "SP")},
                    "Other": (BULLET, OTHER)}


@dataclass(frozen=True)
class SyntheticRecording:
    """Truth of one synthetic recording (one manifest row)."""

    key: str
    solution: str = "BS"
    dp_mbar: float = 100.0
    position_mm: float = 1.0
    n_clusters: int = 300
    """Passing clusters (singles included)."""
    type_probabilities: tuple = (0.5, 0.3, 0.12, 0.08)
    """P(n = 1, 2, 3, 4)."""
    hydrodynamic_share: float = 1.0
    """Fraction of n = 2 clusters that are hydrodynamic (the rest adhere)."""
    peaks: tuple = ((7.67, 1.37, 1.52, 0.6), (11.56, 1.61, 1.64, 0.4))
    """Split-normal peaks (centre, w-, w+, weight) of the hydrodynamic n = 2 length (um)."""
    adhering_length_um: tuple = (5.0, 0.4)
    """Mean and sd of the adhering n = 2 length (um)."""
    length_per_cell_um: float = 7.7
    """Mean length of an n >= 3 cluster is this times (n - 1); sd 1 um."""
    gap_um: tuple = (4.0, 3.0, 2.0)
    """Median surface gap of hydrodynamic pairs in clusters of n = 2, 3, 4 (um; sd 0.5)."""
    class_probabilities: dict = field(default_factory=lambda: {"PP": 0.5, "PS": 0.3,
                                                               "SS": 0.2})
    """Shape-pair classes of hydrodynamic n = 2 clusters."""
    velocity_um_s: tuple = (1390.0, 50.0)
    """Mean and sd of the track velocities (um/s)."""
    offset_um: float = 0.0
    """Cells sit at +-offset_um from the axis (sd 0.3 um); 0 = axial."""
    frames_per_cluster: int = 4
    """Frames each followed cluster is seen in."""
    unfollowed_fraction: float = 0.1
    """Clusters seen in one frame only, with cluster_track -1."""
    um_per_px: float = 0.25
    fps: float = 300.0


def recording_tables(rec: SyntheticRecording, *, seed: int = 0) -> dict[str, pd.DataFrame]:
    """The four public tables of one synthetic recording.

    Each passing cluster has a true length; the length in each of its frames is that
    plus a +-0.05 um jitter of zero median, so the per-track median recovers it.
    """
    rng = np.random.default_rng(seed)
    probs = np.asarray(rec.type_probabilities, float)
    n_of = rng.choice(np.arange(1, probs.size + 1), rec.n_clusters, p=probs / probs.sum())
    cells, pairs, clusters, tracks = [], [], [], []
    particle = 0
    frame = 0
    classes = list(rec.class_probabilities)
    cprob = np.array([rec.class_probabilities[c] for c in classes], float)
    for track, n in enumerate(n_of):
        followed = rng.random() >= rec.unfollowed_fraction
        k_frames = rec.frames_per_cluster if followed else 1
        kind, cls, gap_med = "single", None, np.nan
        if n == 1:
            length = 0.0
        elif n == 2:
            if rng.random() < rec.hydrodynamic_share:
                kind = "hydrodynamic"
                length = float(sample_mixture(rng, 1, rec.peaks)[0])
                cls = classes[rng.choice(len(classes), p=cprob / cprob.sum())]
                gap_med = rec.gap_um[0]
            else:
                kind = "adhering"
                length = float(rng.normal(*rec.adhering_length_um))
                cls = "PP"
                gap_med = 0.0
        else:
            kind = "hydrodynamic"
            length = float(rng.normal(rec.length_per_cell_um * (n - 1), 1.0))
            gap_med = rec.gap_um[min(n, len(rec.gap_um) + 1) - 2]
        gaps = np.full(n - 1, gap_med if kind == "adhering" else np.nan)
        if kind == "hydrodynamic":
            gaps = rng.normal(gap_med, 0.5, n - 1)
        jitter = np.array([0.0, -0.05, 0.05, 0.0, -0.03, 0.03])[:k_frames] if k_frames > 1 \
            else np.zeros(1)
        side = rng.choice([-1.0, 1.0]) * rec.offset_um
        offsets = side + rng.normal(0, 0.3, n)
        shapes = list(_SHAPES_OF_CLASS[cls]) if cls else []
        shapes += list(rng.choice([PARACHUTE, SLIPPER], n - len(shapes)))
        ids = np.arange(particle, particle + n)
        particle += n
        for j in range(k_frames):
            length_j = length + jitter[j] if n > 1 else 0.0
            s_front = 35.0 + 2 * j
            s = s_front - np.linspace(0, length_j, n)       # front (downstream) first
            for i in range(n):
                cells.append({"frame": frame, "particle": ids[i], "channel": 0,
                              "x_px": s[i] / rec.um_per_px + CHANNEL_X0_PX,
                              "y_px": CHANNEL_Y_PX - offsets[i] / rec.um_per_px,
                              "s_um": s[i], "offset_um": offsets[i], "length_um": 7.0,
                              "width_um": 6.0, "area_um2": 30.0,
                              "velocity_um_s": np.nan, "cluster": 0, "cluster_n": n,
                              "shape": shapes[i]})
            for i in range(n - 1):
                pairs.append({"frame": frame, "channel": 0, "cluster": 0,
                              "front_particle": ids[i], "back_particle": ids[i + 1],
                              "center_distance_um": s[i] - s[i + 1],
                              "gap_um": gaps[i] + jitter[j], "min_gap_um": gaps[i],
                              "adhering": kind == "adhering"})
            clusters.append({"frame": frame, "channel": 0, "cluster": 0,
                             "cluster_track": track if followed else -1, "n": n,
                             "length_um": length_j, "kind": kind,
                             "mean_offset_um": offsets.mean()})
            frame += 1
        v = rng.normal(*rec.velocity_um_s, n)
        for i in range(n):
            tracks.append({"particle": ids[i], "channel": 0, "first_frame": frame - k_frames,
                           "last_frame": frame - 1, "n_frames": k_frames,
                           "velocity_um_s": v[i], "mean_offset_um": offsets[i],
                           "shape": shapes[i]})
    return {name: _to_contract(pd.DataFrame(rows), name, rec)
            for name, rows in (("cells", cells), ("pairs", pairs), ("clusters", clusters),
                               ("tracks", tracks))}


def _to_contract(df, name, rec):
    px = 1.0 / rec.um_per_px
    for um, pxcol in (("s_um", "s_px"), ("offset_um", "offset_px"), ("length_um", "length_px"),
                      ("width_um", "width_px"), ("center_distance_um", "center_distance_px"),
                      ("gap_um", "gap_px"), ("velocity_um_s", "velocity_px_frame")):
        if um in df:
            scale = px / rec.fps if um == "velocity_um_s" else px
            df[pxcol] = df[um] * scale
    return contracts.conform(df, name, strict=False)


def write_results(recordings, folder, *, seed: int = 0, fmt: str = "parquet",
                  frames: bool = False) -> Path:
    """Write ``folder/results/<key>/<table>`` for each recording and a manifest.

    Returns the manifest path (``folder/manifest.csv``); its paths point at
    ``<key>.tif`` beside it, written only with ``frames=True`` (see
    :func:`write_recording`).
    """
    folder = Path(folder)
    rows = []
    for i, rec in enumerate(recordings):
        tables = recording_tables(rec, seed=seed + i)
        for name, df in tables.items():
            write_table(df, folder / "results" / rec.key / f"{name}.{fmt}")
        if frames:
            write_recording(rec, tables["cells"], folder / f"{rec.key}.tif")
        rows.append({"path": f"{rec.key}.tif", "um_per_px": rec.um_per_px, "fps": rec.fps,
                     "solution": rec.solution, "dp_mbar": rec.dp_mbar,
                     "position_mm": rec.position_mm})
    manifest = folder / "manifest.csv"
    pd.DataFrame(rows).to_csv(manifest, index=False)
    return manifest


def write_recording(rec: SyntheticRecording, cells: pd.DataFrame, path) -> Path:
    """A uint8 TIFF stack showing each cell of ``cells`` as a dark disc.

    Discs have a 6 um diameter except the front (downstream) cell of each cluster,
    4 um, so a montage can be checked for the flow direction.
    """
    import tifffile

    n_frames = int(cells["frame"].max()) + 1 if len(cells) else 1
    h, w = FRAME_SHAPE
    yy, xx = np.mgrid[0:h, 0:w]
    frames = np.full((n_frames, h, w), 200, np.uint8)
    order = cells.sort_values(["frame", "s_px"], ascending=[True, False])
    first = ~order.duplicated(["frame", "cluster"])
    radius = np.where(first, 2.0, 3.0) / rec.um_per_px
    for (f, x, y), r in zip(order[["frame", "x_px", "y_px"]].to_numpy(), radius, strict=True):
        disc = (xx - x) ** 2 + (yy - y) ** 2 <= r * r
        frames[int(f)][disc] = 60
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tifffile.imwrite(path, frames)
    return path
