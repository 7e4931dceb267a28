"""Random trains of cells for the scenes, and the measurement issue's accuracy scenes.

:func:`random_train` fills a channel with singles, hydrodynamic and adhering pairs
and clusters; :func:`preset_scene` builds the measurement issue's accuracy scenes
(:data:`PRESETS`). Both return specs of :mod:`rbcvision.render.scene`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import RbcVisionError
from ..shapes import BULLET, PARACHUTE, SLIPPER
from .optics import Optics
from .scene import ChannelSpec, GroupSpec, SceneSpec
from .shapes import default_shape

# ---------------------------------------------------------------------------
# random trains
# ---------------------------------------------------------------------------
#: group kinds of :func:`random_train` and what they hold
TRAIN_KINDS = ("single", "hydrodynamic", "adhering", "cluster3")


def random_train(rng: np.random.Generator, *, view_length_um: float, duration_s: float,
                 velocity_um_s: float, channel: int = 0,
                 mix: dict | None = None, kinds=(PARACHUTE,), adhering_kinds=None,
                 spacing_um: tuple[float, float] = (25.0, 60.0),
                 hydro_gap_um: tuple[float, float] = (1.0, 3.0),
                 adhering_gap_um: tuple[float, float] = (0.025, 0.3),
                 offset_sd_um: float = 0.3, size_sd: float = 0.04,
                 velocity_sd: float = 0.0) -> tuple[GroupSpec, ...]:
    """Groups of cells filling a channel for ``duration_s``, at random headways.

    Parameters
    ----------
    rng : numpy.random.Generator
    view_length_um : float
        Axis length inside the view.
    duration_s : float
        Recording length; groups are placed so that the channel stays fed.
    velocity_um_s : float
        Mean velocity of the groups (> 0).
    mix : dict, optional
        Probabilities of :data:`TRAIN_KINDS` (default mostly singles, some pairs).
    kinds : sequence of str
        Shape kinds drawn (uniformly; repeat one to weight it) for singles and
        hydrodynamic pairs.
    adhering_kinds : sequence of str, optional
        Kinds for the cells of adhering clusters (one kind per cluster);
        default ``kinds``.
    spacing_um : (float, float)
        Range of the free distance between the rear of one group and the front of
        the next: keep it well above 1.5 cell lengths so groups stay separate.
    hydro_gap_um, adhering_gap_um : (float, float)
        Ranges of the surface gaps inside hydrodynamic pairs and adhering clusters.
    offset_sd_um : float
        Spread of the cells' offsets from the axis (slippers sit off-axis by
        their default +-1.5 um).
    size_sd : float
        Relative spread of the cell sizes.
    velocity_sd : float
        Relative standard deviation of the groups' velocities about
        ``velocity_um_s`` (normal, clipped to 3 SD; the paper's Table 1 gives means
        +- such spreads); in [0, 0.3). 0: one velocity for all, which keeps groups
        from colliding; otherwise give the scene a :class:`MotionSpec` with a
        ``min_gap_um`` so followers cannot pass through their leaders. The layout
        of the train is the same for every ``velocity_sd``.

    Returns
    -------
    tuple of GroupSpec
    """
    if velocity_um_s <= 0 or duration_s <= 0 or view_length_um <= 0:
        raise RbcVisionError("random_train needs velocity_um_s, duration_s and "
                             "view_length_um > 0")
    if not 0 <= velocity_sd < 0.3:
        raise RbcVisionError(f"random_train velocity_sd must lie in [0, 0.3), got {velocity_sd!r}")
    mix = mix or {"single": 0.6, "hydrodynamic": 0.2, "adhering": 0.15, "cluster3": 0.05}
    names = list(mix)
    bad = sorted(set(names) - set(TRAIN_KINDS))
    if bad:
        raise RbcVisionError(f"unknown train kinds {bad}; expected some of {TRAIN_KINDS}")
    prob = np.array([mix[n] for n in names], float)
    prob /= prob.sum()

    def cell(kind, off=0.0):
        sh = default_shape(kind)
        if off < 0:  # mirrored: the side nearer its wall trails, on either side
            sh = replace(sh, asymmetry=-sh.asymmetry, tilt_deg=-sh.tilt_deg)
        f = float(np.clip(1 + size_sd * rng.standard_normal(), 0.85, 1.15))
        return sh.scaled(f)

    def offset(kind):
        base = {SLIPPER: 1.5 * rng.choice((-1, 1))}.get(kind, 0.0)
        return base + offset_sd_um * rng.standard_normal()

    groups = []
    rear = view_length_um + 10.0  # the first group starts just past the view
    end = -velocity_um_s * duration_s - 20.0
    while rear > end:
        what = names[int(rng.choice(len(names), p=prob))]
        if what == "single":
            k = str(rng.choice(kinds))
            off = offset(k)
            g = GroupSpec(0.0, velocity_um_s, (cell(k, off),), (), (off,), 0.0, channel)
        elif what == "hydrodynamic":
            ks = [str(rng.choice(kinds)) for _ in range(2)]
            offs = [offset(k) for k in ks]
            g = GroupSpec(0.0, velocity_um_s, tuple(cell(k, o) for k, o in zip(ks, offs,
                                                                              strict=True)),
                          (float(rng.uniform(*hydro_gap_um)),), tuple(offs), 0.0, channel)
        else:
            n = 2 if what == "adhering" else 3
            k = str(rng.choice(adhering_kinds or kinds))
            off = offset(k)
            gaps = tuple(float(x) for x in rng.uniform(*adhering_gap_um, size=n - 1))
            if what == "cluster3":  # one adhering contact and one hydrodynamic one
                gaps = (gaps[0], float(rng.uniform(*hydro_gap_um)))
            g = GroupSpec(0.0, velocity_um_s, tuple(cell(k, off) for _ in range(n)), gaps,
                          tuple(off + 0.1 * rng.standard_normal() for _ in range(n)),
                          0.8, channel)
        outs = g.outlines_um()
        front = max(o[:, 0].max() for o in outs)
        s0 = rear - float(rng.uniform(*spacing_um)) - front if groups else rear
        groups.append(replace(g, s0_um=s0))
        rear = s0 + min(o[:, 0].min() for o in outs)
    if velocity_sd > 0:   # drawn after the layout, so that it does not depend on the spread
        z = np.clip(rng.standard_normal(len(groups)), -3, 3)
        groups = [replace(g, velocity_um_s=float(velocity_um_s * (1 + velocity_sd * zi)))
                  for g, zi in zip(groups, z, strict=True)]
    return tuple(groups)


#: the accuracy scenes of the measurement issue: fps, velocity (um/s), flow, train
PRESETS = {
    # base solution at 100 mbar: parachutes and hydrodynamic pairs
    "bs_30fps": {"fps": 30.0, "velocity_um_s": 1390.0, "flow": 1, "exposure_s": 2e-4,
                 "kinds": (PARACHUTE,), "adhering_kinds": None,
                 "mix": {"single": 0.6, "hydrodynamic": 0.4}},
    # dextran at 50 mbar: half the pairs adhering (nested parachutes and bullets)
    "dex_30fps": {"fps": 30.0, "velocity_um_s": 900.0, "flow": 1, "exposure_s": 2e-4,
                  "kinds": (PARACHUTE,), "adhering_kinds": (PARACHUTE, BULLET),
                  "mix": {"single": 0.5, "hydrodynamic": 0.2, "adhering": 0.2,
                          "cluster3": 0.1}},
    # 1000 mbar: off-axis slippers, flow right to left, short exposure
    "fast_300fps": {"fps": 300.0, "velocity_um_s": 15750.0, "flow": -1, "exposure_s": 5e-5,
                    "kinds": (SLIPPER,), "adhering_kinds": None,
                    "mix": {"single": 0.6, "hydrodynamic": 0.4}},
}


def preset_scene(name: str, *, n_frames: int = 300, um_per_px: float = 0.25,
                 width_px: int = 960, height_px: int = 88, tilt_deg: float = 0.3,
                 optics: Optics | None = None, seed: int = 0) -> SceneSpec:
    """One of the measurement issue's accuracy scenes (:data:`PRESETS`).

    Parameters
    ----------
    name : str
        ``bs_30fps`` (1.39 mm/s, parachutes, hydrodynamic pairs), ``dex_30fps``
        (0.9 mm/s, half the pairs adhering) or ``fast_300fps`` (15.75 mm/s,
        off-axis slippers, flow right to left).
    n_frames, um_per_px, width_px, height_px, tilt_deg
        The view; the issue asks for 0.2-0.35 um/px.
    optics : Optics, optional
        Default: :class:`Optics` with the preset's exposure.
    seed : int
        Draws the train (``np.random.default_rng(seed)``).
    """
    if name not in PRESETS:
        raise RbcVisionError(f"unknown preset {name!r}; expected one of {list(PRESETS)}")
    p = PRESETS[name]
    rng = np.random.default_rng(seed)
    groups = random_train(rng, view_length_um=width_px * um_per_px,
                          duration_s=n_frames / p["fps"], velocity_um_s=p["velocity_um_s"],
                          mix=p["mix"], kinds=p["kinds"], adhering_kinds=p["adhering_kinds"])
    optics = optics or Optics(exposure_s=p["exposure_s"])
    return SceneSpec(width_px=width_px, height_px=height_px, um_per_px=um_per_px,
                     fps=p["fps"], n_frames=n_frames,
                     channels=(ChannelSpec(tilt_deg=tilt_deg, flow=p["flow"]),),
                     groups=groups, optics=optics)


#: the end-to-end scenes A-C of the pipeline's tests and of the golden tables
#: (benchmarks/golden_tables.py): pixel size (um), fps, velocity (um/s), view width
#: (px), flow direction, frames, train mix and cell kinds
END_TO_END_SCENES = {
    "A": {"um": 0.25, "fps": 30.0, "v": 1390.0, "w": 960, "flow": 1, "n": 150,
          "mix": {"single": 0.5, "hydrodynamic": 0.5}, "kinds": ("parachute",)},
    "B": {"um": 0.3, "fps": 30.0, "v": 900.0, "w": 800, "flow": 1, "n": 150,
          "mix": {"single": 0.4, "hydrodynamic": 0.3, "adhering": 0.3},
          "kinds": ("parachute", "bullet")},
    "C": {"um": 0.2, "fps": 300.0, "v": 15750.0, "w": 960, "flow": -1, "n": 200,
          "mix": {"single": 0.6, "hydrodynamic": 0.4}, "kinds": ("slipper",)},
}


def end_to_end_scene(name: str, *, n_frames: int | None = None, seed: int = 0) -> SceneSpec:
    """One of :data:`END_TO_END_SCENES` as a scene (a 22-um-high view of one channel).

    Parameters
    ----------
    name : str
        ``A``, ``B`` or ``C``.
    n_frames : int, optional
        Frames to render (default the table's); the train fills their duration.
    seed : int
        Draws the train (``np.random.default_rng(seed)``).
    """
    if name not in END_TO_END_SCENES:
        raise RbcVisionError(f"unknown scene {name!r}; expected one of "
                             f"{list(END_TO_END_SCENES)}")
    sc = END_TO_END_SCENES[name]
    n = sc["n"] if n_frames is None else n_frames
    rng = np.random.default_rng(seed)
    groups = random_train(rng, view_length_um=sc["w"] * sc["um"], duration_s=n / sc["fps"],
                          velocity_um_s=sc["v"], mix=sc["mix"], kinds=sc["kinds"])
    return SceneSpec(width_px=sc["w"], height_px=int(round(22 / sc["um"])),
                     um_per_px=sc["um"], fps=sc["fps"], n_frames=n,
                     channels=(ChannelSpec(flow=sc["flow"]),), groups=groups)
