"""Relief frames integrated along the light, segmented as dark cells: a tried idea.

Oblique light (relief, like DIC) images roughly the derivative of a cell's optical
path along the light's direction ``u``; with absorption on top the foreground (dark
> 0) is about ``fg = a h - c dh/du`` for a thickness ``h``. Its regularised
(Tikhonov) inverse in Fourier space, ``k`` the angular frequency along ``u`` (per px),

    H(k) = (1 / l + i k) / (1 / l^2 + k^2 + 1 / L^2),

``l = c / a`` (relief over absorption, px) and ``L`` a regularisation length (px, the
cells' size), should give a one-signed, cell-shaped image that the ordinary (dark
cell) path segments, with a dip between touching cells. This script measures that
against the default relief path (contrast energy, filled, inset) on the renderer's
relief preset (truth: the physical boundary) and on the real four-slits frames (our
annotation), the segmentation alone (``detect_cells``, no channel: chamber mode as
the pipeline runs the four-slits frames; the rendered channel scene is also run with
its true channel). Results: docs/image_stages.md, "Relief integrated along the light".

    python benchmarks/relief_integration.py [--um 0.25] [--mix singles]
        [--ratios 0.05,0.15,0.4] [--levels 0.3,0.5] [--real /path/to/rbcdataset_fourslits]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import scipy.fft

from rbcvision.segment import SegmentParams, detect_cells

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fourslits_score import load_annotation, score
from optics_accuracy import _rendered, found_once

REAL = Path(__file__).resolve().parents[2] / "shared" / "real" / "rbcdataset_fourslits"


def relief_filter(shape, direction_deg: float, ratio_px: float, reg_px: float) -> np.ndarray:
    """``H`` (module docstring) on the ``rfft2`` grid of ``shape``, complex64."""
    h, w = shape
    a = math.radians(direction_deg)
    k = 2 * math.pi * (np.fft.rfftfreq(w)[None, :] * math.cos(a)
                       + np.fft.fftfreq(h)[:, None] * math.sin(a))
    inv_l = 1.0 / ratio_px if math.isfinite(ratio_px) else 0.0
    den = inv_l * inv_l + 1.0 / reg_px ** 2 + k * k
    return ((inv_l + 1j * k) / den).astype(np.complex64)


def integrate_relief(fg: np.ndarray, direction_deg: float, ratio_px: float,
                     reg_px: float) -> np.ndarray:
    """Each frame of ``fg`` (n, H, W) through ``H``, zero-padded by ``3 L`` (<= 128 px)
    so that cells at one border do not wrap onto the other; float32."""
    n, h, w = fg.shape
    pad = int(min(math.ceil(3 * reg_px), 128))
    hh = scipy.fft.next_fast_len(h + 2 * pad, real=True)
    ww = scipy.fft.next_fast_len(w + 2 * pad, real=True)
    filt = relief_filter((hh, ww), direction_deg, ratio_px, reg_px)
    out = np.empty(fg.shape, np.float32)
    buf = np.zeros((hh, ww), np.float32)
    for i, f in enumerate(fg):
        buf[pad:pad + h, pad:pad + w] = f
        spec = scipy.fft.rfft2(buf, workers=1) * filt
        out[i] = scipy.fft.irfft2(spec, s=(hh, ww), workers=1)[pad:pad + h, pad:pad + w]
    return out


def integrated_cells(fg, optics, cell_px, ratio, level, channels, um_per_px):
    """Detections of the integrated image by the dark path (ratio in cell sizes) and
    the CPU ms per frame of the integration alone."""
    t0 = time.process_time()
    work = integrate_relief(fg, optics.relief_direction_deg, ratio * cell_px, cell_px)
    ms = (time.process_time() - t0) / len(fg) * 1e3
    params = SegmentParams(edge_level=level, correct_neighbours=False, fit_outlines=False)
    return detect_cells(work, 0, channels, segment=params, um_per_px=um_per_px), ms


def _median(v) -> float:
    return float(np.median(v)) if len(v) else math.nan


def rendered_row(det, truth, um) -> dict:
    """Found-once share, extra detections, median centroid, |length| and signed
    length errors (um) of the detections against the renderer's truth."""
    cells, once, dc, dl = found_once(det, truth, um)
    return {"once": once / max(len(cells), 1), "extra": len(det) - once,
            "centroid_um": _median(dc), "length_um": _median(np.abs(dl)),
            "length_signed_um": _median(dl)}


def run_rendered(um, mix, ratios, levels) -> None:
    from rbcvision.background import background_from_samples
    from rbcvision.segment.optics import recognise_optics

    _, frames, truth, channels = _rendered("relief", um, 20, mix)
    bg = background_from_samples(frames, np.arange(len(frames)))
    fg = bg.foreground(frames.astype(np.float32), 0)
    optics = recognise_optics(fg[::2])
    cell = bg.blob_size_px
    print(f"\nrendered relief, {mix}, {um} um/px: recognised {optics.kind}, direction "
          f"{optics.relief_direction_deg:.1f} deg, cells {cell:.1f} px")
    print(f"{'path':28s} {'where':7s} {'once':>5s} {'extra':>5s} {'centr_um':>8s} "
          f"{'len_um':>7s} {'len_signed':>10s} {'ms/frame':>8s}")
    for where, ch in (("channel", channels), ("free", [])):
        t0 = time.process_time()
        det = detect_cells(fg, 0, ch, optics=optics, noise=bg.noise, um_per_px=um)
        ms = (time.process_time() - t0) / len(fg) * 1e3
        _print("default (energy, inset)", where, rendered_row(det, truth, um), ms)
        if not math.isfinite(optics.relief_direction_deg):
            print("(no relief direction recognised: nothing to integrate along)")
            continue
        for ratio in ratios:
            for level in levels:
                det, ms = integrated_cells(fg, optics, cell, ratio, level, ch, um)
                _print(f"integrated l={ratio:g} L, level {level:g}", where,
                       rendered_row(det, truth, um), ms)


def _print(name, where, r, ms) -> None:
    print(f"{name:28s} {where:7s} {r['once']:5.3f} {r['extra']:5d} {r['centroid_um']:8.3f} "
          f"{r['length_um']:7.3f} {r['length_signed_um']:+10.3f} {ms:8.1f}", flush=True)


def run_real(folder: Path, ratios, levels) -> None:
    from rbcvision.background import estimate_background
    from rbcvision.reading import open_recording
    from rbcvision.segment.optics import optics_of_recording

    with open_recording(folder) as rec:
        bg = estimate_background(rec)
        optics = optics_of_recording(rec, bg)
        frames = rec.read(np.arange(rec.n_frames))
    fg = bg.foreground(frames, 0)
    cell = bg.blob_size_px
    ann = load_annotation()
    print(f"\nfour-slits frames ({len(fg)}), segmentation alone, no channel: recognised "
          f"{optics.kind}, direction {optics.relief_direction_deg:.1f} deg, cells "
          f"{cell:.1f} px (links not measured: no tracking)")
    print(f"{'path':28s} {'recall':>6s} {'false/fr':>8s} {'whole':>6s} {'area/ell':>8s}")

    def row(name, det):
        d = det.rename(columns={"x": "x_px", "y": "y_px", "area": "area_px2"})
        d = d.assign(particle=np.nan)[["frame", "x_px", "y_px", "particle", "area_px2"]]
        s = score(ann, d.reset_index(drop=True))
        print(f"{name:28s} {s['moving_recall']:6.3f} {s['false_per_frame']:8.2f} "
              f"{s['whole_cell_share']:6.3f} {s['area_ratio_median']:8.2f}", flush=True)

    row("default (energy, inset)", detect_cells(fg, 0, [], optics=optics, noise=bg.noise))
    for ratio in ratios:
        for level in levels:
            det, ms = integrated_cells(fg, optics, cell, ratio, level, [], None)
            row(f"integrated l={ratio:g} L, level {level:g}", det)
    print(f"(integration alone: {ms:.1f} CPU ms per {fg.shape[2]}x{fg.shape[1]} frame)")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--um", default="0.25")
    ap.add_argument("--mix", default="singles")
    ap.add_argument("--ratios", default="0.05,0.15,0.4")
    ap.add_argument("--levels", default="0.3,0.5")
    ap.add_argument("--real", type=Path, default=REAL)
    args = ap.parse_args(argv)
    ratios = [float(v) for v in args.ratios.split(",")]
    levels = [float(v) for v in args.levels.split(",")]
    for um in (float(u) for u in args.um.split(",")):
        for mix in args.mix.split(","):
            run_rendered(um, mix, ratios, levels)
    if args.real.is_dir():
        run_real(args.real, ratios, levels)


if __name__ == "__main__":
    main()
