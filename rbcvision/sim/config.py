"""The TOML case file of ``rbcvision simulate`` as frozen dataclasses.

Physical units at this edge (um, mm/s, mPa s, J, uJ/m^2, nm, s); :meth:`SimConfig.scales`
turns them into the solver's units of ``R0``, ``kappa`` and ``eta_out``.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field

from ..errors import RbcVisionError
from ..params import dumps_toml, load_toml, params_from_dict, params_to_dict

# (eta_out in mPa s, epsilon in uJ/m^2) of the paper's solutions
SOLUTIONS = {"BS": (1.0, 0.0), "BS+Dex70": (1.67, 4.8), "BS+Dex150": (1.80, 12.0)}


@dataclass(frozen=True)
class ChannelParams:
    """Two parallel walls, periodic along the flow."""

    width_um: float = 12.0
    """Distance between the walls."""
    period_um: float = 60.0
    """Length of the periodic box (>= 5 widths behaves as an isolated channel)."""
    vmax_mm_s: float = 1.0
    """Centreline velocity of the undisturbed Poiseuille flow."""


@dataclass(frozen=True)
class FluidParams:
    eta_out_mPas: float = 1.0
    """Viscosity of the suspending fluid."""
    eta_in_mPas: float = 5.0
    """Viscosity inside the vesicles."""


@dataclass(frozen=True)
class MembraneParams:
    kappa_J: float = 4e-19
    """Bending rigidity."""


#: How ``adhesion.epsilon_uJ_m2`` sets the Lennard-Jones depth (docs/simulator.md,
#: "Adhesion calibration").
ADHESION_CALIBRATIONS = ("surface-energy", "pair-well-depth")


@dataclass(frozen=True)
class AdhesionParams:
    epsilon_uJ_m2: float = 0.0
    """Surface (adhesion) energy of the contact; 0 switches adhesion off."""
    zero_force_nm: float = 480.0
    """Distance of zero force of the point-pair potential, ``2^(1/6) sigma``."""
    calibration: typing.Literal["surface-energy", "pair-well-depth"] = "surface-energy"
    """'surface-energy' (default): the work to separate a flat contact per unit contact
    length equals epsilon; 'pair-well-depth': epsilon R0^2 / kappa is the well depth of
    the point-pair potential in solver units (the earlier scaling: the contact's work is
    then 0.257 epsilon at R0 = 3 um, 480 nm)."""


@dataclass(frozen=True)
class VesicleParams:
    """One vesicle: where it starts and its shape."""

    x_um: float = 0.0
    """Centre along the flow."""
    y_um: float = 0.0
    """Centre across the channel, from the channel axis."""
    radius_um: float = 3.0
    """Equivalent radius ``sqrt(area / pi)``."""
    reduced_area: float = 0.65
    """``4 pi A / L^2`` in (0, 1)."""
    angle_deg: float = 90.0
    """Long axis of the initial ellipse from the flow direction (90: across)."""
    outline_x_um: tuple[float, ...] | None = None
    """Optional initial outline (absolute x, counter-clockwise); replaces the ellipse."""
    outline_y_um: tuple[float, ...] | None = None
    """Optional initial outline (absolute y from the axis)."""


@dataclass(frozen=True)
class RunParams:
    t_end_s: float = 2.0
    """Physical time to simulate (the end, or the cap with until_steady)."""
    scheme: typing.Literal["semi-implicit", "sbdf2", "explicit"] = "semi-implicit"
    """Time stepping: 'semi-implicit' (default: first order, adaptive on the area error),
    'sbdf2' (semi-implicit, second order, adaptive with an error estimate: 14-235x
    faster than explicit Euler at equal error for one vesicle, slower than the default
    for pairs) or the paper's 'explicit' Euler (docs/simulator.md, "Adaptive SBDF2")."""
    points_per_vesicle: int = 64
    """Fourier nodes per outline (even, 16-1024)."""
    save_every_s: float = 0.01
    """Interval of the saved outlines."""
    until_steady: bool = False
    """Stop as soon as the run is steady (see docs/simulator.md)."""
    tolerance: float | None = None
    """Error allowed by the adaptive step. 'sbdf2': largest node error of one step in
    units of R0 (default 1e-5); first-order schemes: relative area error per tau
    (default 1e-3)."""
    steady_min_s: float | None = None
    """Shortest run that may be called steady; default: see docs/simulator.md ("Steady")."""
    correct_area: bool = True
    """Restore every vesicle's initial area after each step (``StepParams.correct_area``)."""


DEFAULT_TOLERANCE = {"sbdf2": 1e-5, "semi-implicit": 1e-3, "explicit": 1e-3}
"""``run.tolerance`` when not given, per scheme (their error measures differ)."""


@dataclass(frozen=True)
class Scales:
    """Units of the solver for a case."""

    r0_um: float
    tau_s: float
    """eta_out R0^3 / kappa."""
    force_density: float
    """kappa / R0^3 in N/m^2 (per unit depth)."""

    @property
    def velocity_mm_s(self) -> float:
        """One solver velocity unit, ``R0 / tau``, in mm/s."""
        return self.r0_um * 1e-3 / self.tau_s


@dataclass(frozen=True)
class SimConfig:
    """Everything ``rbcvision simulate`` needs for one case."""

    solution: str | None = None
    """'BS', 'BS+Dex70' or 'BS+Dex150': sets eta_out and epsilon as in the paper."""
    channel: ChannelParams = field(default_factory=ChannelParams)
    fluid: FluidParams = field(default_factory=FluidParams)
    membrane: MembraneParams = field(default_factory=MembraneParams)
    adhesion: AdhesionParams = field(default_factory=AdhesionParams)
    vesicle: tuple[VesicleParams, ...] = ()
    run: RunParams = field(default_factory=RunParams)

    @classmethod
    def from_dict(cls, data: dict | None) -> SimConfig:
        """Build and validate from a TOML-like mapping; ``solution`` fills eta_out and epsilon."""
        data = dict(data or {})
        solution = data.get("solution")
        if solution is not None:
            if solution not in SOLUTIONS:
                raise RbcVisionError(f"solution must be one of {list(SOLUTIONS)}, got "
                                     f"{solution!r}")
            eta, eps = SOLUTIONS[solution]
            for table, key, value in (("fluid", "eta_out_mPas", eta),
                                      ("adhesion", "epsilon_uJ_m2", eps)):
                given = dict(data.get(table) or {})
                if key in given and float(given[key]) != value:
                    raise RbcVisionError(
                        f"solution = {solution!r} sets [{table}] {key} = {value}, but the "
                        f"config also gives {given[key]}; remove one of them")
                given[key] = value
                data[table] = given
        cfg = params_from_dict(cls, data, "")
        cfg.validate()
        return cfg

    @classmethod
    def from_toml(cls, path) -> SimConfig:
        return cls.from_dict(load_toml(path))

    def to_dict(self) -> dict:
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "vesicle":
                out[f.name] = [params_to_dict(v) for v in value]
            elif dataclasses.is_dataclass(value):
                out[f.name] = params_to_dict(value)
            elif value is not None:
                out[f.name] = value
        return out

    def to_toml(self) -> str:
        return dumps_toml(self.to_dict())

    def replace(self, **changes) -> SimConfig:
        return dataclasses.replace(self, **changes)

    def scales(self) -> Scales:
        r0 = self.vesicle[0].radius_um if self.vesicle else 3.0
        eta = self.fluid.eta_out_mPas * 1e-3
        tau = eta * (r0 * 1e-6) ** 3 / self.membrane.kappa_J
        return Scales(r0, tau, self.membrane.kappa_J / (r0 * 1e-6) ** 3)

    def validate(self) -> None:
        """Raise :class:`RbcVisionError` for an unphysical case (one message per problem)."""
        ch, fl = self.channel, self.fluid
        _positive("channel.width_um", ch.width_um)
        _positive("channel.period_um", ch.period_um)
        if ch.vmax_mm_s < 0:
            raise RbcVisionError(f"channel.vmax_mm_s must be >= 0, got {ch.vmax_mm_s}; "
                                 "the flow runs towards +x")
        _positive("fluid.eta_out_mPas", fl.eta_out_mPas)
        _positive("fluid.eta_in_mPas", fl.eta_in_mPas)
        _positive("membrane.kappa_J", self.membrane.kappa_J)
        if self.adhesion.epsilon_uJ_m2 < 0:
            raise RbcVisionError(f"adhesion.epsilon_uJ_m2 must be >= 0, got "
                                 f"{self.adhesion.epsilon_uJ_m2}")
        _positive("adhesion.zero_force_nm", self.adhesion.zero_force_nm)
        if self.adhesion.calibration not in ADHESION_CALIBRATIONS:
            raise RbcVisionError(f"adhesion.calibration must be one of "
                                 f"{list(ADHESION_CALIBRATIONS)}, got "
                                 f"{self.adhesion.calibration!r}")
        r = self.run
        _positive("run.t_end_s", r.t_end_s)
        _positive("run.save_every_s", r.save_every_s)
        if r.tolerance is not None:
            _positive("run.tolerance", r.tolerance)
        if r.steady_min_s is not None:
            _positive("run.steady_min_s", r.steady_min_s)
        if r.points_per_vesicle < 16 or r.points_per_vesicle > 1024 or r.points_per_vesicle % 2:
            raise RbcVisionError(f"run.points_per_vesicle must be even and in 16..1024, got "
                                 f"{r.points_per_vesicle}")
        if not self.vesicle:
            raise RbcVisionError("the case has no vesicle; add at least one [[vesicle]] table")
        for i, v in enumerate(self.vesicle):
            _positive(f"vesicle[{i}].radius_um", v.radius_um)
            if not 0.0 < v.reduced_area < 1.0:
                raise RbcVisionError(f"vesicle[{i}].reduced_area must be in (0, 1), got "
                                     f"{v.reduced_area}; 1 is a circle, RBCs are ~0.65")
            if (v.outline_x_um is None) != (v.outline_y_um is None):
                raise RbcVisionError(f"vesicle[{i}]: give both outline_x_um and outline_y_um "
                                     "or neither")
            if v.outline_x_um is not None and len(v.outline_x_um) != len(v.outline_y_um):
                raise RbcVisionError(f"vesicle[{i}]: outline_x_um and outline_y_um differ in "
                                     "length")
        if ch.period_um < 2 * ch.width_um:
            import warnings

            warnings.warn(f"channel.period_um = {ch.period_um} is below 2 widths: periodic "
                          "images will interact (>= 5 widths behaves as isolated)", stacklevel=2)


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise RbcVisionError(f"{name} must be a positive number, got {value}")
