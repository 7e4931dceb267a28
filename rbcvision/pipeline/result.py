"""What one recording's run gives: its tables, summary and pictures, and how they are
written (:class:`ProcessResult`)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from .. import contracts
from ..errors import RbcVisionError

if TYPE_CHECKING:
    from ..geometry import Channel
    from ..reading import ReadParams

#: What a result folder holds: a re-run into it replaces these as a whole.
OUTPUT_FILES = ("cells.*", "pairs.*", "clusters.*", "tracks.*", "summary.json",
                "config.toml", "overlay.png", "overlay.mp4", "quicklook.png")


@dataclass
class ProcessResult:
    """The tables of one recording (public contract columns) and its summary.

    Attributes
    ----------
    cells, pairs, clusters, tracks : DataFrame
        The output tables (:mod:`rbcvision.contracts`), in physical units where
        the calibration allows, with ``_px`` twins.
    summary : dict
        What ``summary.json`` holds.
    channels : list of Channel
        The channels, oriented with the flow (``s`` increases downstream).
    detections : DataFrame
        Detections in pixels with their outlines, of the frames ``process_video`` was
        asked to keep (``outline_frames``; default the first 60 with cells), for overlays.
    read_params : ReadParams or None
        How the frames were read (frame range and step, for the overlay).
    """

    cells: pd.DataFrame
    pairs: pd.DataFrame
    clusters: pd.DataFrame
    tracks: pd.DataFrame
    summary: dict
    channels: list[Channel]
    detections: pd.DataFrame = field(default_factory=pd.DataFrame, repr=False)
    read_params: ReadParams | None = field(default=None, repr=False)

    def write(self, out_dir, *, fmt: str = "parquet", overlay: bool = False,
              overlay_frames=None, overlay_video: bool = False,
              quicklook: bool = False) -> Path:
        """Write the four tables, ``summary.json`` and ``config.toml`` atomically.

        A re-run into the same folder replaces the earlier run's files as a whole
        (:data:`OUTPUT_FILES`: no table of another format, no overlay of another
        run is left); files of the user's own in the folder are kept.

        Parameters
        ----------
        out_dir : str or Path
            Output folder (created; files in it are replaced only once all are written).
        fmt : {"parquet", "csv"}
            Table format.
        overlay : bool
            Also write ``overlay.png``, annotated frames one under the other.
        overlay_frames : array of int, optional
            Frames (input indices) to draw in ``overlay.png`` and ``overlay.mp4``;
            their outlines must have been kept (``process_video(outline_frames=...)``).
            Default: up to 6 of the kept frames with the largest clusters (PNG), every
            kept frame (video).
        overlay_video : bool
            Also write ``overlay.mp4``, an annotated H.264 video.
        quicklook : bool
            Also write ``quicklook.png``, the distributions of this recording.

        Returns
        -------
        Path
            ``out_dir``.
        """
        from ..files import AtomicDir, dumps_json, table_path, write_table
        from ..params import dumps_toml

        if fmt not in ("parquet", "csv"):
            raise RbcVisionError(f"unknown table format {fmt!r}; expected 'parquet' or 'csv'")
        t0 = time.perf_counter()
        out_dir = Path(out_dir)
        with AtomicDir(out_dir, owns=OUTPUT_FILES) as stage:
            for name in contracts.TABLES:
                write_table(getattr(self, name), table_path(stage, name, fmt), fmt)
            self._write_pictures(stage, overlay=overlay, overlay_frames=overlay_frames,
                                 overlay_video=overlay_video, quicklook=quicklook)
            summary = dict(self.summary)
            summary["timings_s"] = dict(summary.get("timings_s", {}),
                                        write=time.perf_counter() - t0)
            summary["outputs"] = {"format": fmt, "overlay": bool(overlay),
                                  "overlay_video": bool(overlay_video),
                                  "quicklook": bool(quicklook)}
            (stage / "config.toml").write_text(dumps_toml(summary.get("config", {})))
            (stage / "summary.json").write_text(dumps_json(summary) + "\n")
        return out_dir

    def _write_pictures(self, stage: Path, *, overlay, overlay_frames, overlay_video,
                        quicklook) -> None:
        if overlay:
            from ..overlay import write_overlay

            write_overlay(self, stage / "overlay.png", frames=overlay_frames)
        if overlay_video:
            from ..overlay import write_overlay_video

            frames = (np.unique(self.detections["frame"]) if overlay_frames is None
                      else overlay_frames)
            write_overlay_video(self, stage / "overlay.mp4", frames=frames)
        if quicklook:
            from ..figures.quicklook import write_quicklook

            write_quicklook(self, stage / "quicklook.png")


