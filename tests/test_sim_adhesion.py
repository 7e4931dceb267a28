"""The adhesion's calibration: the work to separate a flat contact per unit length is epsilon.

The solver's force density on a membrane is the Lennard-Jones force integrated along the
partner's membrane and cut at 2.5 sigma; two flat membranes ``h`` apart then press on each
other with the line pressure ``F(h)``, and ``int_{h_eq}^{rcut} F dh`` is the work to
separate them per unit contact length (docs/simulator.md, "Adhesion calibration").
"""

import math

import numpy as np
import pytest

from rbcvision.errors import RbcVisionError
from rbcvision.sim import SimConfig, forces
from rbcvision.sim.run import build_case

SIG = 0.428 / 3.0  # 480 nm / 2^(1/6) in R0 = 3 um


def test_uncut_line_work_is_the_closed_form():
    work, h_eq = forces.lj_line_work(SIG)
    assert h_eq == pytest.approx((231 / 160) ** (1 / 6) * SIG, rel=1e-12)
    assert h_eq == pytest.approx(forces.lj_line_equilibrium(SIG), rel=1e-12)
    assert work == pytest.approx(9 * math.pi / 11 * (160 / 231) ** (5 / 6) * SIG, rel=1e-12)
    assert work == pytest.approx(-forces.lj_energy_line(h_eq, 1.0, SIG), rel=1e-12)


def _line_force(h, rcut):
    """Force per length on a node h above a straight membrane, by the solver's own kernel."""
    ds = SIG / 200
    sx = np.arange(-1.2 * rcut, 1.2 * rcut + ds / 2, ds)
    z = np.zeros_like(sx)
    fy = forces.lj_force(np.array([0.0]), np.array([h]), sx, z, np.full_like(sx, ds), z, z,
                         1.0, SIG, rcut)[1]
    return fy[0]


def test_line_work_of_the_cut_force_matches_the_solvers_line_integral():
    rcut = 2.5 * SIG
    work, h_eq = forces.lj_line_work(SIG, rcut)
    assert work == pytest.approx(1.8013587 * SIG, rel=1e-7)  # 4.8 % below the uncut 1.8927
    # the kernel's sum (nodes sig / 200 apart) sees the cut's jump to O(spacing): 6e-6
    for h in (h_eq, 1.2 * SIG, 2.0 * SIG, 2.4 * SIG):
        expected = forces.lj_line_pressure(h, SIG, rcut)
        assert _line_force(h, rcut) == pytest.approx(expected, rel=1e-5, abs=1e-6 / SIG)
    assert abs(forces.lj_line_pressure(h_eq, SIG, rcut)) < 1e-8 / SIG
    # the work, integrated from the kernel's forces (Gauss-Legendre on [h_eq, rcut])
    t, w = np.polynomial.legendre.leggauss(60)
    hs = h_eq + (rcut - h_eq) * (t + 1) / 2
    numeric = -sum(wi * _line_force(h, rcut) for h, wi in zip(hs, w, strict=True))
    numeric *= (rcut - h_eq) / 2
    assert numeric == pytest.approx(work, rel=1e-5)


def _case(solution, **adhesion):
    data = {"solution": solution, "vesicle": [{}], "adhesion": adhesion}
    return SimConfig.from_dict(data)


@pytest.mark.parametrize("solution, eps_uj", [("BS+Dex70", 4.8), ("BS+Dex150", 12.0)])
def test_default_depth_makes_the_contacts_work_the_surface_energy(solution, eps_uj):
    case = build_case(_case(solution))
    m = case.model
    eps_bar = eps_uj * 1e-6 * (3e-6) ** 2 / 4e-19  # J/m^2 in kappa / R0^2
    work, _ = forces.lj_line_work(m.sig, m.lj_cutoff * m.sig)
    assert m.eps * work == pytest.approx(eps_bar, rel=1e-12)
    assert m.eps / eps_bar == pytest.approx(3.894, rel=1e-3)
    old = build_case(_case(solution, calibration="pair-well-depth")).model
    assert old.eps == pytest.approx(eps_bar, rel=1e-12)
    assert build_case(_case("BS")).model.eps == 0.0


def test_calibration_is_validated_and_round_trips():
    cfg = _case("BS+Dex70", calibration="pair-well-depth")
    again = SimConfig.from_dict(cfg.to_dict())
    assert again.adhesion.calibration == "pair-well-depth"
    with pytest.raises(RbcVisionError, match="calibration"):
        _case("BS+Dex70", calibration="well")
