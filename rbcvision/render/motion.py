"""How the groups of a synthetic recording move: each its own pace, and no overtaking.

By default every group moves at its constant :attr:`GroupSpec.velocity_um_s`
(``s = s0 + v t``). A :class:`MotionSpec` adds what makes real channels differ:
the Poiseuille lag of off-axis cells, a smooth fluctuation of each group's
velocity along its track, and followers that catch up with their leaders but
cannot come closer than a minimum gap (they then move with the leader: a
hydrodynamic pair forms). :func:`group_motion` gives every group's front
position and instantaneous velocity in every frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import RbcVisionError

#: sinusoids summed into one group's velocity fluctuation
_N_MODES = 4


@dataclass(frozen=True)
class MotionSpec:
    """Departures from one constant velocity per group (defaults: none)."""

    poiseuille: bool = False
    """Scale each group's velocity by ``1 - (2 offset / W)^2``: the centreline
    velocity profile at the group's mean offset from the axis (``W`` the channel
    width), so off-axis cells lag centred ones."""
    fluctuation: float = 0.0
    """Largest relative departure of a group's velocity from its mean along its
    track (0.03: +-3 %), a smooth random series; in [0, 0.5)."""
    fluctuation_time_s: float = 1.0
    """Typical period of the fluctuation (s): its sinusoids' periods lie within a
    factor 2 of it; > 0."""
    min_gap_um: float | None = None
    """Smallest surface gap (along the axis, between the groups' axial extents) a
    follower keeps to its leader in one channel; it then moves with the leader.
    None: groups move independently (and may overlap if their velocities differ)."""
    seed: int = 0
    """Seeds the fluctuation series (``np.random.default_rng(seed)``)."""

    def __post_init__(self):
        if not 0 <= self.fluctuation < 0.5:
            raise RbcVisionError(f"motion.fluctuation must lie in [0, 0.5), got "
                                 f"{self.fluctuation!r}")
        if not (math.isfinite(self.fluctuation_time_s) and self.fluctuation_time_s > 0):
            raise RbcVisionError(f"motion.fluctuation_time_s must be > 0, got "
                                 f"{self.fluctuation_time_s!r}")
        if self.min_gap_um is not None and not (math.isfinite(self.min_gap_um)
                                                and self.min_gap_um >= 0):
            raise RbcVisionError(f"motion.min_gap_um must be None or >= 0, got "
                                 f"{self.min_gap_um!r}")

    @property
    def constant(self) -> bool:
        """True: every group at its own constant velocity (``s = s0 + v t``)."""
        return not self.poiseuille and self.fluctuation == 0 and self.min_gap_um is None


def group_motion(motion: MotionSpec, *, s0_px, v_px_frame, offset_px, half_width_px,
                 extent_px, channel, n_frames: int, fps: float, um_per_px: float):
    """Front positions and instantaneous velocities of every group in every frame.

    Parameters
    ----------
    motion : MotionSpec
    s0_px, v_px_frame, offset_px : (G,) array_like
        Each group's front centroid at frame 0 (px along its channel), nominal
        velocity (px per frame, downstream > 0) and mean offset from the axis (px).
    half_width_px : (G,) array_like
        Half the width of each group's channel (px).
    extent_px : (G, 2) array_like
        Rear and front of each group's axial extent relative to its front centroid
        (px; rear <= 0 <= front).
    channel : (G,) array_like of int
        Channel of each group (no constraint between groups of different channels).
    n_frames : int
    fps, um_per_px : float
        Frame rate and pixel size (convert ``fluctuation_time_s`` and ``min_gap_um``).

    Returns
    -------
    front : (G, n_frames) ndarray
        Front centroid along the channel (px) in each frame.
    velocity : (G, n_frames) ndarray
        Instantaneous velocity (px per frame): the group's own, or its leader's
        while it is held at the minimum gap.

    Notes
    -----
    Free motion is integrated exactly (the fluctuation is a sum of sinusoids);
    the gap constraint frame by frame: along a channel's train (front first) a
    follower's position is capped by its leader's rear, ``c_g <= c_{g-1} +
    rear_{g-1} - front_g - gap``; with ``D_g`` the running sum of those offsets
    the capped positions are ``D + cummin(free - D)``, one vector operation a frame.
    """
    s0 = np.asarray(s0_px, float)
    v = np.asarray(v_px_frame, float)
    g = len(s0)
    k = np.arange(n_frames, dtype=float)
    if motion.constant or g == 0:
        return s0[:, None] + v[:, None] * k, np.repeat(v[:, None], n_frames, 1)
    if motion.poiseuille:
        rel = np.asarray(offset_px, float) / np.asarray(half_width_px, float)
        v = v * np.clip(1.0 - rel**2, 0.0, 1.0)
    free, vel = _free_motion(motion, s0, v, k, fps)
    if motion.min_gap_um is None:
        return free, vel
    return _capped(free, vel, np.asarray(extent_px, float), np.asarray(channel),
                   motion.min_gap_um / um_per_px)


def _free_motion(motion: MotionSpec, s0, v, k, fps):
    """Positions and velocities with each group's smooth fluctuation (no constraint)."""
    a = motion.fluctuation
    if a == 0:
        return s0[:, None] + v[:, None] * k, np.repeat(v[:, None], len(k), 1)
    rng = np.random.default_rng(motion.seed)
    g = len(s0)
    period = motion.fluctuation_time_s * fps * np.exp(rng.uniform(-math.log(2), math.log(2),
                                                                  (g, _N_MODES)))
    w = 2 * np.pi / period                                  # rad per frame
    phase = rng.uniform(0, 2 * np.pi, (g, _N_MODES))
    c = rng.standard_normal((g, _N_MODES))
    c *= a / np.abs(c).sum(1, keepdims=True)                # |fluctuation| <= a
    arg = w[..., None] * k + phase[..., None]               # (G, M, T)
    rel = (c[..., None] * np.sin(arg)).sum(1)
    integral = (c[..., None] / w[..., None] * (np.cos(phase)[..., None] - np.cos(arg))).sum(1)
    return s0[:, None] + v[:, None] * (k + integral), v[:, None] * (1 + rel)


def _capped(free, vel, extent, channel, gap_px):
    """Frame-by-frame integration of the free steps under the minimum-gap constraint."""
    g, n = free.shape
    front = np.empty_like(free)
    velocity = np.empty_like(vel)
    pos = free[:, 0].copy()
    for ch in np.unique(channel):
        idx = np.flatnonzero(channel == ch)
        idx = idx[np.argsort(-free[idx, 0], kind="stable")]     # front of the train first
        # cap offset of each follower to the one ahead: its rear minus own front and gap
        step = extent[idx[:-1], 0] - extent[idx[1:], 1] - gap_px
        d = np.r_[0.0, np.cumsum(step)]
        order = np.arange(len(idx))
        cur = pos[idx]
        for t in range(n):
            if t:
                cur = cur + (free[idx, t] - free[idx, t - 1])
            x = cur - d
            cap = np.minimum.accumulate(x)
            own = x <= cap                                      # not held back
            leader = np.maximum.accumulate(np.where(own, order, 0))
            cur = d + cap
            front[idx, t] = cur
            velocity[idx, t] = vel[idx[leader], t]
    return front, velocity
