"""2D vesicle simulator: the boundary-integral model of the paper's "Numerical" section.

Vesicles (RBC models) with Helfrich bending and a tension that keeps every
membrane element at its length, in Poiseuille flow between two walls (periodic
box), with viscosity contrast and Lennard-Jones adhesion. Units inside the
solver are ``R0``, ``kappa`` and ``eta_out``; the case file and the outputs are
physical (um, mm/s, s). docs/simulator.md explains the numerics.

Typical use from a notebook::

    from rbcvision import sim
    cfg = sim.SimConfig.from_dict({
        "solution": "BS+Dex70", "channel": {"vmax_mm_s": 1.0},
        "vesicle": [{"x_um": 10.0}, {"x_um": 15.0}], "run": {"t_end_s": 0.2}})
    result = sim.run_case(cfg)          # SimResult: .outlines, .summary, .series
    result.outlines                     # t_s, vesicle, node, x_um, y_um
    sim.write_outputs(result, "out/")   # summary.json, outlines.parquet, PNG

Lower level: :class:`Model`, :class:`Simulation` (``advance(t)``, ``velocity_at``)
and :func:`ellipse` work in solver units.
"""

from .config import (
    SOLUTIONS,
    AdhesionParams,
    ChannelParams,
    FluidParams,
    MembraneParams,
    RunParams,
    SimConfig,
    VesicleParams,
)
from .outline import ellipse, geometry, reduced_area
from .run import Case, SimResult, build_case, run_case, simulate, write_outputs
from .solver import Model, Simulation, SimulationError, StepParams

__all__ = [
    "SOLUTIONS", "AdhesionParams", "Case", "ChannelParams", "FluidParams", "MembraneParams",
    "Model", "RunParams", "SimConfig", "SimResult", "Simulation", "SimulationError",
    "StepParams", "VesicleParams", "build_case", "ellipse", "geometry", "reduced_area",
    "run_case", "simulate", "write_outputs",
]
