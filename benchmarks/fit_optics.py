"""Fit the renderer's wave optics to real bright-field frames; draw real beside rendered.

Two real data sets (``../shared/real/``, skipped where absent):

- ``rbcdataset_fourslits``: 86 frames, 512 x 512, cells ~40 px across, pixel size not
  stated. Cells that move are isolated from the temporal median background; the
  ones kept follow one rule (below); their radial mean profile and its first
  angular harmonics (the relief's direction) are matched by a disc rendered with
  the discocyte thickness profile. The pixel size is estimated from the fitted
  diameter, assuming a 7.8 um discocyte.
- ``rtdc_dcnum``: 0.2645 um/px, single cells with the instrument's masks; each
  mask's outline (moved outwards by a fitted edge offset) is rendered with the
  dome profile and matched pixel by pixel on a window around the cell.

The model is :mod:`rbcvision.render.imaging` (the same transfer functions the
renderer uses); images are compared as ``I / background - 1``.

    python benchmarks/fit_optics.py            # fit both, print parameters and residuals
    python benchmarks/fit_optics.py --figure docs/images/optics_real_vs_rendered.png
    python benchmarks/fit_optics.py --speed    # CPU ms per frame of the presets
"""

from __future__ import annotations

import argparse
import glob
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage, optimize

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rbcvision.render.imaging import (  # noqa: E402
    aperture_fraction,
    image_change,
    thickness_patches,
    transfer_functions,
)
from rbcvision.render.optics import (  # noqa: E402
    OPTICS_PRESETS,
    Microscope,
    optics_preset,
)

REAL = ROOT.parent / "shared" / "real"
FOURSLITS = REAL / "rbcdataset_fourslits"
RTDC = REAL / "rtdc_dcnum"
RTDC_UM_PER_PX = 0.2645
RTDC_WINDOW = (40, 96)  # rows, columns around a mask's centre
DISCOCYTE_UM = 7.8  # assumed diameter of a resting cell, for the four-slits pixel size
R_MAX = 30  # px, radial profiles
N_THETA = 64

# fitted parameters: name, start, low, high
# (the condenser as the fraction of the objective's aperture left by the tilt, the
# tilt's components as fractions of the objective's NA: every point is bright field)
# the last number is the finite-difference step (relative above 1): the drawn
# thickness moves in 1/4 px steps, so the geometry's steps must be wider
FREE = (("defocus_um", 0.0, -6.0, 6.0, 0.01), ("na_objective", 0.5, 0.15, 0.95, 0.005),
        ("condenser_fill", 0.4, 0.02, 1.0, 0.01), ("tilt_x", 0.0, -0.9, 0.9, 0.01),
        ("tilt_y", 0.0, -0.9, 0.9, 0.01), ("absorption_per_um", 0.065, 0.0, 0.6, 0.002),
        ("index_contrast", 0.06, 0.0, 0.2, 0.001), ("blur_px", 0.5, 0.0, 5.0, 0.02))
THICKNESS_UM = 2.0
WAVELENGTH_UM = 0.55


# ---------------------------------------------------------------------------
# profiles
# ---------------------------------------------------------------------------
def polar_samples(img: np.ndarray, cx: float, cy: float, r_max: int = R_MAX) -> np.ndarray:
    """``img`` on a polar grid around ``(cx, cy)``: (r_max + 1, N_THETA), bilinear."""
    r = np.arange(r_max + 1, dtype=np.float32)[:, None]
    t = (np.arange(N_THETA) * 2 * np.pi / N_THETA).astype(np.float32)[None, :]
    mx = (cx + r * np.cos(t)).astype(np.float32)
    my = (cy + r * np.sin(t)).astype(np.float32)
    return cv2.remap(img.astype(np.float32), mx, my, cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REFLECT)


def harmonics(polar: np.ndarray) -> np.ndarray:
    """Radial mean profile and first angular harmonics (cos, sin), stacked (3, R)."""
    t = np.arange(N_THETA) * 2 * np.pi / N_THETA
    return np.stack([polar.mean(1), 2 * (polar * np.cos(t)).mean(1),
                     2 * (polar * np.sin(t)).mean(1)])


# ---------------------------------------------------------------------------
# the model on a crop
# ---------------------------------------------------------------------------
def params_dict(x) -> dict:
    return {name: float(v) for (name, *_), v in zip(FREE, x, strict=True)}


def physical(p: dict) -> dict:
    """The :class:`~rbcvision.render.optics.Optics` fields of fitted parameters."""
    na_o = p["na_objective"]
    tilt = min(math.hypot(p["tilt_x"], p["tilt_y"]), 0.95) * na_o
    return {"defocus_um": p["defocus_um"], "na_objective": na_o,
            "na_condenser": p["condenser_fill"] * (na_o - tilt), "tilt_na": tilt,
            "tilt_angle_deg": math.degrees(math.atan2(p["tilt_y"], p["tilt_x"])),
            "absorption_per_um": p["absorption_per_um"],
            "index_contrast": p["index_contrast"], "blur_px": p["blur_px"]}


def model_change(outline_px, shape, p: dict, *, um_per_px: float, profile: str,
                 pad: int = 24) -> np.ndarray:
    """``I / B - 1`` of one outline on a crop of ``shape`` (rendered padded, then cut)."""
    h, w = shape
    big = (h + 2 * pad, w + 2 * pad)
    q = physical(p)
    t_a, t_p = transfer_functions(
        big, um_per_px=um_per_px, wavelength_um=WAVELENGTH_UM, medium_index=1.335,
        na_objective=q["na_objective"], na_condenser=q["na_condenser"],
        defocus_um=q["defocus_um"], tilt_na=q["tilt_na"], tilt_angle_deg=q["tilt_angle_deg"],
        blur_px=q["blur_px"])
    rel = np.zeros(big, np.float32)
    for y0, x0, patch in thickness_patches([np.asarray(outline_px) + pad], big,
                                           profile=profile):
        rel[y0:y0 + patch.shape[0], x0:x0 + patch.shape[1]] += patch
    ph = np.float32(2 * np.pi * p["index_contrast"] * THICKNESS_UM / WAVELENGTH_UM) * rel
    kept = aperture_fraction(ph, um_per_px=um_per_px, wavelength_um=WAVELENGTH_UM,
                             na_objective=q["na_objective"], na_condenser=q["na_condenser"],
                             tilt_na=q["tilt_na"], tilt_angle_deg=q["tilt_angle_deg"])
    dt = np.exp(-np.float32(p["absorption_per_um"] * THICKNESS_UM) * rel) * kept - 1
    return image_change(dt, ph, t_a, t_p)[pad:pad + h, pad:pad + w]


def circle(cx, cy, r, n=128):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([cx + r * np.cos(t), cy + r * np.sin(t)], 1)


# ---------------------------------------------------------------------------
# four slits
# ---------------------------------------------------------------------------
def fourslits_cells(frames: np.ndarray, bg: np.ndarray):
    """Isolated moving cells: ``[(frame, cx, cy)]``, and the frames as ``I / bg - 1``.

    The rule: blobs of ``|G_2 * (I / bg - 1)| > 0.03`` of 350-1,000 px whose box is
    at most 40 px and 1.3 times as long as wide (one whole cell; smaller are
    fragments, larger or longer are groups), no other blob of 150 px or
    more within 60 px of the centre, the 61 x 61 window inside the frame and on a flat background
    (the background's local sd under 2 % of its level: not on a slit or a wall).
    The centre is the centroid of the blob with its holes filled.
    """
    d = frames / np.maximum(bg, 1.0) - 1.0
    bg_sd = np.sqrt(np.maximum(ndimage.uniform_filter(bg**2, 31)
                               - ndimage.uniform_filter(bg, 31) ** 2, 0)) / bg
    h, w = bg.shape
    out = []
    for k in range(len(frames)):
        s = np.abs(ndimage.gaussian_filter(d[k], 2))
        lab, n = ndimage.label(s > 0.03)
        if n == 0:
            continue
        idx = np.arange(1, n + 1)
        areas = ndimage.sum(np.ones_like(s), lab, idx)
        cms = np.array(ndimage.center_of_mass(np.ones_like(s), lab, idx))  # (y, x)
        boxes = ndimage.find_objects(lab)
        sides = np.array([(b[0].stop - b[0].start, b[1].stop - b[1].start) for b in boxes])
        one = ((areas >= 350) & (areas <= 1000) & (sides.max(1) <= 40)
               & (sides.max(1) <= 1.3 * sides.min(1)))
        for i in np.nonzero(one)[0]:
            cy, cx = cms[i]
            others = cms[(areas >= 150) & (idx != i + 1)]
            if len(others) and np.min(np.hypot(*(others - cms[i]).T)) < 60:
                continue
            # the centre of the blob with its holes filled: the dark and the bright
            # side of a cell both pass the threshold, so relief does not pull it
            sl = boxes[i]
            filled = ndimage.binary_fill_holes(lab[sl] == i + 1)
            fy, fx = np.nonzero(filled)
            cx, cy = sl[1].start + fx.mean(), sl[0].start + fy.mean()
            x0, y0 = int(round(cx)) - 30, int(round(cy)) - 30
            if (x0 >= 0 and y0 >= 0 and x0 + 61 <= w and y0 + 61 <= h
                    and bg_sd[int(round(cy)), int(round(cx))] < 0.02):
                out.append((k, float(cx), float(cy)))
    return out, d


def register(d: np.ndarray, cells, size: int = 61, iterations: int = 3):
    """Centres moved so the cells' crops align (phase correlation with their mean),
    then all moved together so the mean's filled blob is centred."""
    win = cv2.createHanningWindow((size, size), cv2.CV_64F)
    for _ in range(iterations):
        crops = [cv2.getRectSubPix(d[k], (size, size), (cx, cy)).astype(np.float64)
                 for k, cx, cy in cells]
        ref = np.mean(crops, 0)
        moved = []
        for (k, cx, cy), c in zip(cells, crops, strict=True):
            (sx, sy), _ = cv2.phaseCorrelate(ref, c, win)
            moved.append((k, cx + float(np.clip(sx, -4, 4)), cy + float(np.clip(sy, -4, 4))))
        cells = moved
    ref = np.mean([cv2.getRectSubPix(d[k], (size, size), (cx, cy)) for k, cx, cy in cells], 0)
    blob = ndimage.binary_fill_holes(np.abs(ndimage.gaussian_filter(ref, 2)) > 0.03)
    lab, _ = ndimage.label(blob)
    blob = lab == lab[size // 2, size // 2] if lab[size // 2, size // 2] else blob
    fy, fx = np.nonzero(blob)
    ox, oy = fx.mean() - size // 2, fy.mean() - size // 2
    return [(k, cx + ox, cy + oy) for k, cx, cy in cells]


def fit_fourslits():
    files = sorted(glob.glob(str(FOURSLITS / "frame_*.png")))
    frames = np.stack([cv2.imread(f, cv2.IMREAD_GRAYSCALE) for f in files]).astype(np.float32)
    bg = np.median(frames, 0)
    cells, d = fourslits_cells(frames, bg)
    cells = register(d, cells)
    real = np.mean([harmonics(polar_samples(d[k], cx, cy)) for k, cx, cy in cells], 0)
    crops = [cv2.getRectSubPix(d[k], (61, 61), (cx, cy)) for k, cx, cy in cells]
    size = 2 * R_MAX + 1

    def residual(x):
        p = params_dict(x[:-1])
        r_px = x[-1]
        um = DISCOCYTE_UM / (2 * r_px)
        img = model_change(circle(R_MAX, R_MAX, r_px), (size, size), p, um_per_px=um,
                           profile="discocyte")
        return (harmonics(polar_samples(img, R_MAX, R_MAX)) - real).ravel()

    # start the tilt towards the dark side of the mean cell and away from it
    i = int(np.argmax(np.hypot(real[1], real[2])))
    a = math.atan2(-real[2, i], -real[1, i])
    starts = [{"radius_px": r0, "tilt_x": sgn * 0.6 * math.cos(a),
               "tilt_y": sgn * 0.6 * math.sin(a), "condenser_fill": 0.3}
              for r0 in (14.0, 17.0) for sgn in (1, -1)]
    x, res = _fit(residual, extra=[("radius_px", 14.0, 8.0, 24.0, 0.02)], starts=starts)
    noise = _noise_sd(d)
    p = params_dict(x[:-1])
    r_px = x[-1]
    return {"name": "fourslits", "n_cells": len(cells), "params": p, "radius_px": r_px,
            "um_per_px": DISCOCYTE_UM / (2 * r_px), "rms": res, "noise": noise,
            "background": float(np.median(bg) / 255), "real": real,
            "real_crop": np.mean(crops, 0), "one_crop": crops[0],
            "profile": "discocyte",
            "illumination_sd": float(np.std(ndimage.gaussian_filter(bg, 40))
                                     / np.mean(bg))}


def _noise_sd(d: np.ndarray) -> float:
    """Robust sd of the frames' fine texture: ``I / B - 1`` minus its 3 px blur."""
    hp = d - ndimage.gaussian_filter(d, (0, 3, 3))
    return float(1.4826 * np.median(np.abs(hp)))


def _fit(residual, extra=(), starts=({},)):
    """Bounded least squares from several starts (the fit is not convex in the
    defocus: both sides of focus are tried); the best fit and its rms residual."""
    spec = list(FREE) + list(extra)
    names = [s[0] for s in spec]
    x0 = np.array([s[1] for s in spec])
    lo = np.array([s[2] for s in spec])
    hi = np.array([s[3] for s in spec])
    step = np.array([s[4] for s in spec])
    best = None
    for z0 in (-1.5, 1.5):
        for start in starts:
            x = x0.copy()
            x[0] = z0
            for k, v in start.items():
                x[names.index(k)] = v
            r = optimize.least_squares(residual, x, bounds=(lo, hi), x_scale=hi - lo,
                                       diff_step=step, max_nfev=100)
            if best is None or r.cost < best.cost:
                best = r
    return best.x, float(np.sqrt(np.mean(best.fun ** 2)))


# ---------------------------------------------------------------------------
# RT-DC
# ---------------------------------------------------------------------------
def rtdc_events():
    """Single-cell events: ``[(I / bg - 1 crop, outline px in the crop, event)]``."""
    import pandas as pd
    import tifffile
    from skimage import measure

    frames = tifffile.imread(RTDC / "cytoshot_events.tif").astype(np.float32)
    bg = np.median(frames, 0)
    table = pd.read_csv(RTDC / "cytoshot_events.csv")
    out = []
    for ev in table[table.kind_heuristic == "single_rbc"].event:
        mask = cv2.imread(str(RTDC / "cytoshot_masks" / f"e{ev:03d}.png"),
                          cv2.IMREAD_GRAYSCALE) > 127
        ys, xs = np.nonzero(mask)
        # one window size for all (one transfer function per trial of the fit)
        x0, y0 = int(round(xs.mean())) - RTDC_WINDOW[1] // 2, int(round(ys.mean())) \
            - RTDC_WINDOW[0] // 2
        x1, y1 = x0 + RTDC_WINDOW[1], y0 + RTDC_WINDOW[0]
        if (x0 < 0 or y0 < 0 or x1 > mask.shape[1] or y1 > mask.shape[0]
                or xs.max() - xs.min() > RTDC_WINDOW[1] - 16):
            continue
        contour = max(measure.find_contours(mask.astype(float), 0.5), key=len)
        # (x, y) through the pixel edges, in the crop; a 5-vertex running mean takes
        # the pixel staircase off (the cell's boundary is smooth)
        xy = contour[:-1, ::-1] - (x0, y0)
        outline = sum(np.roll(xy, k, 0) for k in range(-2, 3)) / 5
        d = frames[ev] / np.maximum(bg, 1.0) - 1.0
        out.append((d[y0:y1, x0:x1], outline, int(ev)))
    return out, _noise_sd(frames / np.maximum(bg, 1.0) - 1.0), float(np.median(bg) / 255)


def _offset_outline(xy: np.ndarray, e: float) -> np.ndarray:
    """Move a closed outline ``e`` px outwards along its normals."""
    nxt = np.roll(xy, -1, 0)
    t = nxt - np.roll(xy, 1, 0)
    n = np.stack([t[:, 1], -t[:, 0]], 1)
    n /= np.maximum(np.hypot(n[:, 0], n[:, 1]), 1e-12)[:, None]
    area2 = np.sum(xy[:, 0] * nxt[:, 1] - nxt[:, 0] * xy[:, 1])
    return xy + (e if area2 > 0 else -e) * n


def fit_rtdc():
    events, noise, level = rtdc_events()

    def render(x, crop, outline):
        return model_change(_offset_outline(outline, x[-1]), crop.shape, params_dict(x[:-1]),
                            um_per_px=RTDC_UM_PER_PX, profile="dome")

    def residual(x):
        return np.concatenate([(render(x, c, o) - c).ravel() for c, o, _ in events])

    # RT-DC cells are bodies of revolution ~4 um thick: start with a strong phase too
    starts = [{"edge_offset_px": 0.3}, {"edge_offset_px": 0.3, "index_contrast": 0.12,
                                        "absorption_per_um": 0.03, "condenser_fill": 0.9}]
    x, res = _fit(residual, extra=[("edge_offset_px", 0.0, -2.0, 2.0, 0.3)], starts=starts)
    rendered = [render(x, c, o) for c, o, _ in events]
    return {"name": "rtdc", "n_cells": len(events), "params": params_dict(x[:-1]),
            "edge_offset_px": float(x[-1]), "um_per_px": RTDC_UM_PER_PX, "rms": res,
            "noise": noise, "background": level, "events": events, "rendered": rendered,
            "profile": "dome",
            "rms_zero": float(np.sqrt(np.mean(np.concatenate(
                [c.ravel() for c, _, _ in events]) ** 2)))}


def preset_changes(fit: dict) -> dict:
    """The :data:`OPTICS_PRESETS` entry of a fit (wave model, tilt as NA and angle)."""
    q = physical(fit["params"])
    return {"image_model": "wave", "um_per_px": round(fit["um_per_px"], 4),
            **{k: round(v, 4) for k, v in q.items()},
            "thickness_profile": fit["profile"],
            "background": round(fit["background"], 3),
            "noise": round(fit["noise"] * fit["background"], 4), "photons": 0.0,
            "contrast_sd": 0.1}


def report(fit: dict) -> None:
    print(f"[{fit['name']}] {fit['n_cells']} cells, rms residual of I/B-1: {fit['rms']:.4f}"
          + (f" (no cell: {fit['rms_zero']:.4f})" if "rms_zero" in fit else ""))
    for k, v in fit["params"].items():
        print(f"  {k:18s} {v: .4f}")
    if "radius_px" in fit:
        print(f"  radius_px          {fit['radius_px']: .2f}  -> {fit['um_per_px']:.4f} um/px "
              f"(assuming a {DISCOCYTE_UM} um discocyte)")
    if "edge_offset_px" in fit:
        print(f"  edge_offset_px     {fit['edge_offset_px']: .3f}  (the mask's outline moved "
              f"outwards by this to the fitted physical boundary)")
    print(f"  noise sd           {fit['noise']:.4f} of the background "
          f"(background {fit['background']:.3f} of full scale)")
    print(f"  preset: {preset_changes(fit)}")


# ---------------------------------------------------------------------------
# figure and speed
# ---------------------------------------------------------------------------
def _preset_crop(name: str) -> np.ndarray:
    um = 0.25
    o = optics_preset(name, um_per_px=um, noise=0.0, photons=0.0, dust=0, gradient=0.0,
                      drift=0.0, bit_depth=32, contrast_sd=0.0)
    xy = circle(R_MAX, R_MAX, DISCOCYTE_UM / 2 / um)
    img = Microscope((2 * R_MAX + 1, 2 * R_MAX + 1), optics=o,
                     rng=np.random.default_rng(0)).clean([xy])
    return img / o.background - 1


def figure(fits, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vmin, vmax = -0.3, 0.3
    fig, axes = plt.subplots(3, 6, figsize=(15, 7.6), constrained_layout=True)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    r = np.arange(R_MAX + 1)
    fs = next((f for f in fits if f["name"] == "fourslits"), None)
    if fs is not None:
        size = 2 * R_MAX + 1
        model = model_change(circle(R_MAX, R_MAX, fs["radius_px"]), (size, size), fs["params"],
                             um_per_px=fs["um_per_px"], profile="discocyte")
        for ax, img, title in zip(axes[0, :3], (fs["one_crop"], fs["real_crop"], model),
                                  ("four slits: one cell", f"mean of {fs['n_cells']} cells",
                                   "rendered (fit)"), strict=True):
            ax.imshow(img, cmap="gray", vmin=vmin, vmax=vmax)
            ax.set_title(title, fontsize=9)
        h = harmonics(polar_samples(model, R_MAX, R_MAX))
        ax = axes[0, 3]
        ax.set_xticks([0, 10, 20, 30])
        ax.set_yticks([-0.2, 0, 0.2])
        for i, (lab, c) in enumerate((("mean", "k"), ("cos", "C0"), ("sin", "C1"))):
            ax.plot(r, fs["real"][i], c, lw=1.5, label=f"real {lab}")
            ax.plot(r, h[i], c + "--", lw=1, label=f"fit {lab}")
        ax.set_xlabel("radius (px)", fontsize=8)
        ax.set_title("radial profiles of I/B-1", fontsize=9)
        ax.legend(fontsize=6)
    rt = next((f for f in fits if f["name"] == "rtdc"), None)
    if rt is not None:
        for j in range(2):
            crop, _, ev = rt["events"][j]
            axes[1, 2 * j].imshow(crop, cmap="gray", vmin=vmin, vmax=vmax)
            axes[1, 2 * j].set_title(f"RT-DC event {ev}", fontsize=9)
            axes[1, 2 * j + 1].imshow(rt["rendered"][j], cmap="gray", vmin=vmin, vmax=vmax)
            axes[1, 2 * j + 1].set_title("rendered from its mask (fit)", fontsize=9)
        ax = axes[1, 4]
        ax.set_xticks([0, 20, 40, 60, 80])
        ax.set_yticks([-0.2, 0, 0.2])
        crop, _, _ = rt["events"][0]
        row = crop.shape[0] // 2
        ax.plot(crop[row], "k", lw=1.5, label="real, along the flow")
        ax.plot(rt["rendered"][0][row], "k--", lw=1, label="fit")
        col = crop.shape[1] // 2
        ax.plot(crop[:, col], "C0", lw=1.5, label="real, across")
        ax.plot(rt["rendered"][0][:, col], "C0--", lw=1, label="fit")
        ax.set_xlabel("px", fontsize=8)
        ax.set_title("profiles through the centre", fontsize=9)
        ax.legend(fontsize=6)
    names = ["dark", "in_focus", "relief", "defocus_above", "defocus_below"]
    ax_p = axes[2, 5]
    ax_p.set_xticks([0, 10, 20, 30])
    ax_p.set_yticks([-0.2, 0, 0.2])
    for j, name in enumerate(names):
        img = _preset_crop(name)
        axes[2, j].imshow(img, cmap="gray", vmin=vmin, vmax=vmax)
        axes[2, j].set_title(f"preset {name}", fontsize=9)
        ax_p.plot(r, harmonics(polar_samples(img, R_MAX, R_MAX))[0], lw=1, label=name)
    ax_p.set_title("presets: radial mean", fontsize=9)
    ax_p.set_xlabel("radius (px), 0.25 um/px", fontsize=8)
    ax_p.legend(fontsize=6)
    for ax in (axes[0, 4], axes[0, 5], axes[1, 5]):
        ax.axis("off")
    fig.suptitle("Real bright-field cells (I / background - 1, grey -0.3..0.3) beside the "
                 "wave model: fits and presets", fontsize=10)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    print(f"wrote {out}")


def speed() -> None:
    from rbcvision.render.shapes import default_shape

    def cells(shape, n, seed=0):
        rng = np.random.default_rng(seed)
        xy = default_shape("parachute").outline() / 0.25
        out = []
        for _ in range(n):
            a = rng.uniform(0, 2 * np.pi)
            rot = np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
            out.append(xy @ rot + rng.uniform((20, 20), (shape[1] - 20, shape[0] - 20)))
        return out

    for name in OPTICS_PRESETS:
        row = []
        for shape, n in (((88, 960), 7), ((512, 512), 30)):
            mic = Microscope(shape, optics=optics_preset(name), rng=np.random.default_rng(0))
            outs, dens = cells(shape, n), mic.densities(n)
            mic.frame(outs, density=dens)  # transfer functions cached
            ts = []
            for _ in range(20):  # CPU time: the machine is shared
                t = time.process_time()
                mic.frame(outs, density=dens, motion_px=[(3.0, 0.0)] * n)
                ts.append(time.process_time() - t)
            row.append(f"{shape[1]}x{shape[0]} ({n} cells) {1e3 * np.median(ts):6.2f} ms")
        print(f"{name:14s} " + "   ".join(row))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--figure", type=Path, help="write the real-vs-rendered figure here")
    ap.add_argument("--speed", action="store_true", help="time the presets and stop")
    args = ap.parse_args(argv)
    if args.speed:
        speed()
        return 0
    fits = []
    if FOURSLITS.is_dir():
        fits.append(fit_fourslits())
        report(fits[-1])
    if RTDC.is_dir():
        fits.append(fit_rtdc())
        report(fits[-1])
    if not fits:
        print(f"no real data under {REAL}", file=sys.stderr)
        return 1
    if args.figure:
        figure(fits, args.figure)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
