"""Synthetic chamber scenes for the motion and chamber-linking tests: discs moving
in a known displacement field, drawn as foreground (contrast units) with noise.

Each frame every cell moves by the field at its position (one Euler step: the truth
is exactly that displacement). A cell that leaves the view is replaced by a new cell
(new id) at a free place near the upstream border (uniform and shear fields) or
anywhere free (rotation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd


@dataclass(frozen=True)
class Field:
    """Displacement per frame ``(vx, vy)`` = ``u0 + A @ (p - centre)`` (px/frame)."""

    u0: tuple[float, float]
    a: tuple[tuple[float, float], tuple[float, float]] = ((0.0, 0.0), (0.0, 0.0))
    centre: tuple[float, float] = (0.0, 0.0)

    def __call__(self, x, y):
        x = np.asarray(x, float) - self.centre[0]
        y = np.asarray(y, float) - self.centre[1]
        (a, b), (c, d) = self.a
        return self.u0[0] + a * x + b * y, self.u0[1] + c * x + d * y


def uniform(vx: float, vy: float) -> Field:
    return Field((vx, vy))


def shear(v0: float, rate: float, height: int) -> Field:
    """``vx = v0 + rate * (y - height / 2)``, ``vy = 0``."""
    return Field((v0, 0.0), ((0.0, rate), (0.0, 0.0)), (0.0, height / 2))


def rotation(omega: float, width: int, height: int) -> Field:
    """Rigid rotation by ``omega`` rad/frame about the centre of the view (y down)."""
    return Field((0.0, 0.0), ((0.0, -omega), (omega, 0.0)), ((width - 1) / 2, (height - 1) / 2))


def _disc(diameter: float, sub_x: float, sub_y: float, half: int) -> np.ndarray:
    """A dark cell with a brighter rim as foreground: ~0.25 inside, a halo of -0.05."""
    yy, xx = np.mgrid[-half:half + 1, -half:half + 1]
    r = np.hypot(xx - sub_x, yy - sub_y)
    edge = 0.5 - 0.5 * np.tanh((r - diameter / 2) / 1.0)
    halo = np.exp(-((r - diameter / 2 - 2.0) / 1.5) ** 2)
    return (0.25 * edge * (1.0 - 0.3 * np.exp(-(r / (0.25 * diameter)) ** 2))
            - 0.05 * halo).astype(np.float32)


def scene(field: Field, *, width: int = 256, height: int = 256, diameter: float = 24.0,
          fill: float = 0.2, n_frames: int = 30, noise: float = 0.01, seed: int = 0,
          stuck: int = 0, images: bool = True):
    """Frames and truth of cells moving in ``field``.

    Returns
    -------
    frames : (n_frames, height, width) float32 ndarray or None
        Foreground frames (``images=False``: None). Stuck cells are not drawn: they
        are in the background model of a real recording.
    truth : DataFrame
        ``frame``, ``x``, ``y`` (px), ``particle`` (true id), ``vx``, ``vy`` (the
        displacement to the next frame, px/frame), ``stuck`` (bool).
    """
    rng = np.random.default_rng(seed)
    n = int(round(fill * width * height / (np.pi * diameter**2 / 4)))
    pos = np.empty((0, 2))
    margin = diameter / 2

    def free_place(region=None, others=None):
        others = pos if others is None else others
        for _ in range(2000):
            if region is None:
                p = rng.uniform([margin, margin], [width - margin, height - margin])
            else:
                p = rng.uniform(*region)
            if len(others) == 0 or np.hypot(*(others - p).T).min() > 1.1 * diameter:
                return p
        return None

    for _ in range(n + stuck):
        p = free_place()
        if p is not None:
            pos = np.vstack([pos, p])
    ids = np.arange(len(pos))
    is_stuck = np.zeros(len(pos), bool)
    is_stuck[len(pos) - min(stuck, len(pos)):] = True
    next_id = len(pos)
    half = int(np.ceil(diameter / 2 + 6))
    frames = np.zeros((n_frames, height, width), np.float32) if images else None
    rows = []
    for k in range(n_frames):
        vx, vy = field(pos[:, 0], pos[:, 1])
        vx = np.where(is_stuck, 0.0, vx)
        vy = np.where(is_stuck, 0.0, vy)
        rows.append(pd.DataFrame({"frame": k, "x": pos[:, 0], "y": pos[:, 1], "particle": ids,
                                  "vx": vx, "vy": vy, "stuck": is_stuck}))
        if images:
            for (x, y), s in zip(pos, is_stuck, strict=True):
                if s:
                    continue
                ix, iy = int(round(x)), int(round(y))
                d = _disc(diameter, x - ix, y - iy, half)
                y0, y1, x0, x1 = iy - half, iy + half + 1, ix - half, ix + half + 1
                cy0, cx0 = max(y0, 0), max(x0, 0)
                cy1, cx1 = min(y1, height), min(x1, width)
                if cy1 > cy0 and cx1 > cx0:
                    frames[k, cy0:cy1, cx0:cx1] += d[cy0 - y0:cy1 - y0, cx0 - x0:cx1 - x0]
        pos = pos + np.c_[vx, vy]
        out = ((pos[:, 0] < -margin) | (pos[:, 0] > width - 1 + margin)
               | (pos[:, 1] < -margin) | (pos[:, 1] > height - 1 + margin))
        for i in np.flatnonzero(out):
            others = pos[np.isfinite(pos).all(axis=1) & (np.arange(len(pos)) != i)]
            p = free_place(_inflow(field, width, height, diameter), others)
            pos[i] = np.nan if p is None else p
            ids[i] = next_id
            next_id += 1
        alive = np.isfinite(pos).all(axis=1)
        pos, ids, is_stuck = pos[alive], ids[alive], is_stuck[alive]
    if images:
        frames += rng.normal(0.0, noise, frames.shape).astype(np.float32)
    return frames, pd.concat(rows, ignore_index=True)


def _inflow(field: Field, width: int, height: int, diameter: float):
    """Where a replacement cell enters: a band along the upstream border of a flow
    that is mostly along x or y; the whole view for a rotation."""
    ux, uy = field.u0
    if ux == 0 and uy == 0:
        return None
    band = 1.2 * diameter
    if abs(ux) >= abs(uy):
        x0 = 0.0 if ux > 0 else width - band
        return ([x0, diameter / 2], [x0 + band, height - diameter / 2])
    y0 = 0.0 if uy > 0 else height - band
    return ([diameter / 2, y0], [width - diameter / 2, y0 + band])
