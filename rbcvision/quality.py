"""Is a recording good enough for the accuracy targets? The summary's warnings.

The checks read what the stages measured (the cells' contrast and edge width,
the flow estimate, the tracks) and return plain-language notes for
``summary.json``; they change no table. Their limits are
:class:`QualityParams`, the ``[quality]`` table of the config. How each limit
was set (the stress sweeps of ``benchmarks/stress.py``) is in
``docs/pipeline.md`` and ``docs/virtual_experiment.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import RbcVisionError


@dataclass(frozen=True)
class QualityParams:
    """Limits of the summary's warnings; every field is a TOML key of ``[quality]``."""

    min_contrast_to_noise: float = 3.5
    """Median cell contrast over the background noise (per pixel) below which the
    summary warns that faint cells may be missed and adhering ones mis-split; > 0."""
    max_edge_um: float = 0.72
    """Edge width (25-75 % rise, um) above which the summary warns that defocus biases
    lengths beyond what the outline fit corrects; > 0."""
    max_edge_px: float = 3.0
    """Edge width (px) above which the summary warns that close cells' images merge; > 0."""
    min_frames_in_view: float = 3.0
    """A channel whose cells cross the view in fewer frames than this is flagged as too
    fast to link; > 0."""
    flow_min_peak: float = 0.3
    """A flow estimate whose correlation peak is below this is flagged as unreliable;
    in [0, 1]."""
    max_single_frame_share: float = 0.5
    """If more than this share of at least 10 tracks last one frame, the summary says
    the cells could not be linked; in [0, 1]."""

    def __post_init__(self):
        for name in ("min_contrast_to_noise", "max_edge_um", "max_edge_px",
                     "min_frames_in_view"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise RbcVisionError(f"quality.{name} must be a positive number, got {value!r}")
        for name in ("flow_min_peak", "max_single_frame_share"):
            value = getattr(self, name)
            if not 0 <= value <= 1:
                raise RbcVisionError(f"quality.{name} must lie in [0, 1], got {value!r}")


def _ratio(total: float, count: int) -> float:
    return total / count if count else math.nan


def image_quality(stats: dict, noise: float, um_per_px: float | None) -> dict:
    """The image's quality from the segmentation's counters (summary ``image_quality``).

    Parameters
    ----------
    stats : dict
        ``detect_cells``' counters summed over the chunks (``contrast_sum``,
        ``contrast_cells``, ``edge_px_sum``, ``edge_cells``, ``chunks``,
        ``fitted_alone_chunks``).
    noise : float
        The background's noise per pixel (contrast units).
    um_per_px : float or None
        Pixel size (None: the edge width in um is NaN).

    Returns
    -------
    dict
        ``cell_contrast``, ``noise``, ``contrast_to_noise``, ``edge_width_px``,
        ``edge_width_um``, ``cells_measured``, ``lone_cells_fitted_share``.
    """
    contrast = _ratio(stats.get("contrast_sum", 0.0), stats.get("contrast_cells", 0))
    cnr = contrast / noise if noise > 0 else math.nan
    edge_px = _ratio(stats.get("edge_px_sum", 0.0), stats.get("edge_cells", 0))
    edge_um = edge_px * um_per_px if um_per_px is not None else math.nan
    chunks = stats.get("chunks", 0)
    return {"cell_contrast": contrast, "noise": noise, "contrast_to_noise": cnr,
            "edge_width_px": edge_px, "edge_width_um": edge_um,
            "cells_measured": int(stats.get("edge_cells", 0)),
            "lone_cells_fitted_share": (stats.get("fitted_alone_chunks", 0) / chunks
                                        if chunks else 0.0)}


def image_notes(quality: dict, *, contrast_cells: int, frames_read: int,
                params: QualityParams) -> list[str]:
    """Warnings where the image is too poor for the accuracy targets.

    Parameters
    ----------
    quality : dict
        From :func:`image_quality`.
    contrast_cells : int
        Cells whose interior contrast was measured (0: nothing to judge).
    frames_read : int
        Frames processed (0: no note about missing cells).
    params : QualityParams
        The limits.

    Returns
    -------
    list of str
        Zero to two notes.
    """
    p, notes = params, []
    contrast, noise, cnr = (quality["cell_contrast"], quality["noise"],
                            quality["contrast_to_noise"])
    edge_px, edge_um = quality["edge_width_px"], quality["edge_width_um"]
    if not contrast_cells and frames_read:
        notes.append(
            f"no cell with a measurable interior contrast was detected: an empty "
            f"recording, or cells too faint for the noise ({noise:.3f} per pixel)")
    elif cnr < p.min_contrast_to_noise:
        notes.append(
            f"low contrast to noise: cells {contrast:.3f} over noise {noise:.3f} per pixel "
            f"= {cnr:.1f} < {p.min_contrast_to_noise}: faint cells may be missed and "
            "adhering cells mis-split (the accuracy targets may not hold)")
    if edge_um > p.max_edge_um or edge_px > p.max_edge_px:
        notes.append(
            f"blurred image (defocus?): cell edges {edge_px:.1f} px = {edge_um:.2f} um wide "
            f"(25-75 % rise; limits {p.max_edge_px} px, {p.max_edge_um} um): lengths "
            "biased beyond what the outline fit corrects, close cells merged (the "
            "accuracy targets may not hold)")
    return notes


def flow_notes(channels, flow: dict, *, params: QualityParams,
               max_fraction: float) -> list[str]:
    """Warnings about each channel's flow estimate (unmeasured, unreliable, too fast).

    Parameters
    ----------
    channels : sequence of Channel
        The oriented channels.
    flow : dict
        Channel id -> :class:`~rbcvision.flow.ChannelFlow`, oriented.
    params : QualityParams
        ``flow_min_peak`` and ``min_frames_in_view``.
    max_fraction : float
        The flow search's limit (:attr:`rbcvision.flow.FlowParams.max_fraction`), for
        the message.

    Returns
    -------
    list of str
        At most two notes per channel.
    """
    notes = []
    for ch in channels:
        f = flow.get(ch.id)
        if f is None or not f.measured:
            notes.append(f"channel {ch.id}: no flow measured (no frame pair with "
                         "cells); orientation as found, linking without prediction")
            continue
        if f.peak < params.flow_min_peak:
            notes.append(
                f"channel {ch.id}: the flow estimate is unreliable (correlation peak "
                f"{f.peak:.2f} < {params.flow_min_peak}): cells may move further "
                "than the view per frame; displacement per frame too large to link, "
                "velocities not trustworthy (record at a higher frame rate)")
        elif f.at_limit:
            notes.append(
                f"channel {ch.id}: the flow peak sits at the edge of the search "
                f"({max_fraction:.0%} of the view per frame): cells "
                "may move further than measured; too fast to link reliably (record at a "
                "higher frame rate or raise flow.max_fraction)")
        elif f.displacement_px > 0 and ch.length_px / f.displacement_px \
                < params.min_frames_in_view:
            notes.append(
                f"channel {ch.id}: cells move {f.displacement_px:.0f} px per frame and "
                f"cross the {ch.length_px:.0f}-px view in "
                f"{ch.length_px / f.displacement_px:.1f} frames: too fast to link reliably "
                "(record at a higher frame rate)")
        if f.ambiguous:
            notes.append(
                f"channel {ch.id}: the flow is ambiguous: {f.displacement_px:.1f} and "
                f"{f.second_peak_px:.1f} px per frame fit about as well (second correlation "
                f"peak {f.second_peak:.2f} of the first: alike cells evenly spaced); "
                "velocities and links may be off by one spacing per frame")
    return notes


def track_notes(tracks, *, params: QualityParams) -> list[str]:
    """A warning when the cells could not be followed from frame to frame.

    Parameters
    ----------
    tracks : DataFrame
        The tracks table (``n_frames``); fewer than 10 tracks are not judged.
    params : QualityParams
        ``max_single_frame_share``.

    Returns
    -------
    list of str
        Zero or one note.
    """
    if len(tracks) < 10:
        return []
    single = float((tracks["n_frames"] == 1).mean())
    if single <= params.max_single_frame_share:
        return []
    return [f"{single:.0%} of the {len(tracks)} tracks are a single frame: displacement "
            "per frame too large to link (or cells lost between frames); velocities and "
            "cluster tracks are not trustworthy"]
