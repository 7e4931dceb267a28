"""The TOML file of ``rbcvision synth``: ``[recording]``, ``[optics]``, ``[train]``."""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field

from ..errors import RbcVisionError
from ..params import load_toml, params_from_dict, params_to_dict
from ..render.optics import Optics

SOLUTIONS = ("BS", "BS+Dex70", "BS+Dex150")

#: Mean RBC velocity per (solution, pressure drop in mbar), mm/s: the paper's
#: Table 1 (label tab:table1), measured by image analysis.
TABLE1_V_MEAN_MM_S = {
    ("BS", 20): 0.25, ("BS", 50): 0.73, ("BS", 100): 1.39, ("BS", 1000): 15.75,
    ("BS+Dex70", 50): 0.45, ("BS+Dex70", 100): 0.92, ("BS+Dex70", 1000): 10.47,
    ("BS+Dex150", 50): 0.35, ("BS+Dex150", 100): 0.76, ("BS+Dex150", 1000): 8.75,
}
#: The paper's positions along the channel, mm from the entrance.
POSITIONS_MM = (0.0, 1.0, 2.0, 10.0)


@dataclass(frozen=True)
class RecordingParams:
    """What the virtual camera records (names fixed by the virtual-experiment issue)."""

    solution: typing.Literal["BS", "BS+Dex70", "BS+Dex150"] = "BS"
    """Suspending medium: sets the outer viscosity and the adhesion energy."""
    dp_mbar: float = 100.0
    """Pressure drop: with the solution, picks the mean cell velocity of Table 1."""
    position_mm: float = 1.0
    """Distance of the field of view from the channel entrance."""
    fps: float | None = None
    """Frame rate; default as in the paper: 300 fps at 1000 mbar, else 30 fps."""
    um_per_px: float = 0.25
    """Pixel size."""
    frames: int = 300
    """Number of frames."""
    width_px: int = 1000
    """Image width (along the channel); 1000 px at 0.25 um/px is the paper's 0.25 mm."""
    height_px: int = 88
    """Image height (across the channel)."""
    hematocrit_pct: float = 0.6
    """Tube hematocrit, 0.4-0.8 % as in the paper."""
    seed: int = 0
    """Seed of every random choice."""
    format: typing.Literal["tif", "avi"] = "tif"
    """Container of the recording."""
    velocity_mm_s: float | None = None
    """Override the Table 1 mean velocity (for sweeps beyond the paper's conditions)."""

    def __post_init__(self):
        if self.velocity_mm_s is None and (self.solution, self.dp_mbar) not in TABLE1_V_MEAN_MM_S:
            known = sorted(dp for s, dp in TABLE1_V_MEAN_MM_S if s == self.solution)
            raise RbcVisionError(
                f"no mean velocity for {self.solution} at {self.dp_mbar:g} mbar in the paper's "
                f"Table 1 (known: {known} mbar); pick one or set velocity_mm_s")
        if not 0.4 <= self.hematocrit_pct <= 0.8:
            raise RbcVisionError(f"hematocrit_pct must lie in 0.4-0.8 (the paper's range), "
                                 f"got {self.hematocrit_pct}")
        if self.position_mm < 0:
            raise RbcVisionError(f"position_mm must be >= 0, got {self.position_mm}")
        for name in ("um_per_px", "fps", "velocity_mm_s"):
            v = getattr(self, name)
            if v is not None and not v > 0:
                raise RbcVisionError(f"{name} must be > 0, got {v}")
        if self.frames < 1 or self.width_px < 64 or self.height_px < 32:
            raise RbcVisionError("frames must be >= 1, width_px >= 64 and height_px >= 32")

    @property
    def v_mean_mm_s(self) -> float:
        if self.velocity_mm_s is not None:
            return self.velocity_mm_s
        return TABLE1_V_MEAN_MM_S[(self.solution, self.dp_mbar)]

    @property
    def frame_rate(self) -> float:
        if self.fps is not None:
            return self.fps
        return 300.0 if self.dp_mbar >= 1000 else 30.0


@dataclass(frozen=True)
class TrainOptions:
    """The reduced model of the train along the channel (see :mod:`.train`)."""

    v_spread_rel: float = 0.015
    """Relative spread of the cells' free velocities (cell-to-cell variability)."""
    aggregate_fraction: float | None = None
    """Fraction of cells entering in aggregates; default by solution (0, 0.3, 0.5)."""
    shapes: typing.Literal["simulator", "parametric"] = "parametric"
    """The renderer's parametric shapes and an assumed pair law (stable gap 3 um), or
    outlines and pair law from the vesicle simulator (cached on disk; a one-off cost
    per condition, docs/virtual_experiment.md). Its 2D BS pairs settle 13.4 um apart,
    not a cluster by the 1.5-length criterion, where the paper's 3D ones cluster at
    ~1-2 um, so "parametric" stays the default."""
    sim_points: int = 96
    """Points per vesicle in the simulator runs that give shapes and the pair law
    (48 blows up at the 1000 mbar velocities; rbcvision.synth.library.SIM_POINTS)."""


@dataclass(frozen=True)
class SynthConfig:
    """A whole ``rbcvision synth`` file."""

    recording: RecordingParams = field(default_factory=RecordingParams)
    optics: Optics = field(default_factory=Optics)
    train: TrainOptions = field(default_factory=TrainOptions)

    @classmethod
    def from_dict(cls, data: dict | None) -> SynthConfig:
        data = dict(data or {})
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise RbcVisionError(f"unknown table(s) {unknown} in the synth config; "
                                 f"known: {sorted(known)}")
        if "recording" not in data:
            raise RbcVisionError("the synth config needs a [recording] table")
        return params_from_dict(cls, data, "")

    @classmethod
    def from_toml(cls, path) -> SynthConfig:
        return cls.from_dict(load_toml(path))

    def to_dict(self) -> dict:
        return params_to_dict(self)
