"""The paper's figures and tables from the output tables of many recordings.

:func:`make_figures` reads a manifest and the results ``rbcvision batch`` wrote,
computes :func:`rbcvision.stats.statistics.paper_statistics` and writes one PNG
and one PDF per figure, named after the paper's labels, plus every table as CSV
and Markdown. One module per figure group: :mod:`.distributions`,
:mod:`.clusters`, :mod:`.montage`; :mod:`.tables` writes the tables.
"""

from __future__ import annotations

import logging
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import RbcVisionError

log = logging.getLogger(__name__)

FIGURES = ("dist", "cluster_occ", "inter", "pdf_CT2", "pure_hydro", "macro_shape_clas",
           "pure_hydro_clas_shape", "geo_clust", "shape", "shape_clas", "simulations")


@dataclass
class FiguresResult:
    """What :func:`make_figures` wrote."""

    out: Path
    files: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    stats: dict = field(default_factory=dict)


def make_figures(manifest, results_dir, out_dir, *, sim_dir=None, params=None,
                 dpi: int = 300) -> FiguresResult:
    """Write every figure (PNG + PDF) and table (CSV + Markdown) of the paper.

    Parameters
    ----------
    manifest : str or Path
        Manifest CSV (see :mod:`rbcvision.manifest`).
    results_dir : str or Path
        Folder with one result sub-folder per recording key.
    out_dir : str or Path
        Where the figures and tables go (created).
    sim_dir : str or Path, optional
        Output of ``rbcvision simulate --paper``; its PNG whose name contains
        "simulations" is copied as ``simulations.png`` (skipped with a note if absent).
    params : StatsParams, optional
    dpi : int
        Resolution of the PNG files.

    Returns
    -------
    FiguresResult
    """
    from ..manifest import read_manifest
    from ..stats.results import load_results
    from ..stats.statistics import paper_statistics
    from . import clusters, distributions, montage
    from .style import save
    from .tables import write_tables

    man = read_manifest(manifest)
    sim_png = _find_simulations(sim_dir)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise RbcVisionError(f"--out {out} exists and is not a folder; give a folder path")
    results = load_results(man, results_dir)
    stats = paper_statistics(results, params=params)
    res = FiguresResult(out=out, stats=stats)
    res.files += write_tables(stats, out)
    hydro_sols = ("BS+Dex70", "BS+Dex150")
    figures = {
        "dist": lambda: distributions.dist_figure(stats),
        "cluster_occ": lambda: clusters.cluster_occ_figure(stats),
        "inter": lambda: clusters.inter_figure(stats),
        "pdf_CT2": lambda: distributions.length_pdf_figure(
            stats, "pdf_CT2", solutions=("BS", "BS+Dex70", "BS+Dex150"),
            title="n = 2 cluster length, all clusters", cells=cells, source=source),
        "pure_hydro": lambda: distributions.length_pdf_figure(
            stats, "pure_hydro", solutions=hydro_sols,
            title="n = 2 cluster length, hydrodynamic clusters"),
        "macro_shape_clas": lambda: clusters.macro_shape_clas_figure(stats),
        "pure_hydro_clas_shape": lambda: clusters.pure_hydro_clas_shape_figure(stats),
    }
    source = montage.FrameSource(man)
    try:
        cells = results["cells"]
        figures.update({
            "geo_clust": lambda: montage.geo_clust_figure(stats, cells, source),
            "shape": lambda: montage.shape_figure(stats, cells, source),
            "shape_clas": lambda: montage.shape_clas_figure(stats, cells, source),
        })
        for label, build in figures.items():
            res.files += save(build(), out, label, dpi=dpi)
        res.notes += source.notes
    finally:
        source.close()
    if sim_png is None:
        res.notes.append("simulations: skipped (" + ("no --sim folder given" if sim_dir is None
                         else f"no PNG named *simulations* in {sim_dir}") + ")")
    else:
        res.files += _copy_simulations(sim_png, out)
    return res


def _find_simulations(sim_dir) -> Path | None:
    """The simulator's figure in ``sim_dir`` (None if not given or not there)."""
    if sim_dir is None:
        return None
    sim = Path(sim_dir)
    if not sim.is_dir():
        raise RbcVisionError(f"no simulation folder {sim}; run 'rbcvision simulate --paper "
                             "--out DIR' and give --sim DIR, or leave --sim out")
    found = sorted(p for p in sim.rglob("*.png") if "simulations" in p.name)
    return found[0] if found else None


def _copy_simulations(png: Path, out: Path) -> list:
    """Copy the PNG (and its PDF twin, else a PDF made from the PNG) as simulations.*."""
    from .style import new_figure, save

    out.mkdir(parents=True, exist_ok=True)
    pdf = png.with_suffix(".pdf")
    if pdf.is_file():
        shutil.copyfile(png, out / "simulations.png")
        shutil.copyfile(pdf, out / "simulations.pdf")
        return [out / "simulations.png", out / "simulations.pdf"]
    import matplotlib.image as mpimg

    try:
        img = mpimg.imread(png)
    except (OSError, ValueError, SyntaxError) as exc:
        raise RbcVisionError(f"{png} is not a readable PNG ({exc}); rerun "
                             "'rbcvision simulate --paper'") from None
    h, w = img.shape[:2]
    fig = new_figure(width_in=6.8, height_in=6.8 * h / w)
    fig.set_layout_engine("none")
    ax = fig.add_axes((0, 0, 1, 1))
    ax.imshow(img)
    ax.set_axis_off()
    shutil.copyfile(png, out / "simulations.png")
    save(fig, out / ".sim-pdf", "simulations")
    (out / ".sim-pdf" / "simulations.pdf").replace(out / "simulations.pdf")
    shutil.rmtree(out / ".sim-pdf")
    return [out / "simulations.png", out / "simulations.pdf"]
