"""Cost of the paper sweep's critical path: an adhered Dex150 pair at N = 96.

The sweep (`rbcvision simulate --paper`) spends most of its time on the adhered cases of
the Dex150 chain, which run at the adhesion step bound (`lj_step_factor_implicit /
rate`, docs/simulator.md "The paper sweep with the calibrated adhesion"). This script
builds that pair (one vesicle relaxed alone at the case's flow, two copies nested at the
line equilibrium of the adhesion, as the virtual experiment's adhering pair), lets the
contact settle for ``--settle`` tau, then times ``--tau`` of it, for each step setting
given, ``--repeat`` times in one process (medians; CPU = process time, so the ratios
hold on a shared machine). ``--profile`` prints a pyinstrument profile of the
first setting. ``--sweep`` times the whole sweep once (wall and CPU) instead; with
``--serial`` its three chains run one after the other in this process, each timed on
its own (CPU seconds, the BS chain's stable-gap starts included), and the wall on two
idle cores is estimated as ``run_paper``'s two workers would share them (the chains in
its order, each to the first free worker).

    python benchmarks/sim_sweep_time.py [--v 1] [--tau 0.2] [--settle 0.2] [--repeat 3]
        [--factor 4 8 16] [--profile] [--shape-cache NPY] [--sweep DIR [--serial]]
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from rbcvision.sim import forces
from rbcvision.sim.paper import paper_case
from rbcvision.sim.run import build_case, relaxed_outline
from rbcvision.sim.solver import Simulation


def adhered_case(v: float, settle: float, cache: str | None = None):
    """Case and settled adhered state (outlines, R0) of the Dex150 pair at ``v`` mm/s.

    The copies start :data:`rbcvision.synth.library.ADHESION_START_UM` apart, as the
    virtual experiment's adhering pair (nested at the line equilibrium itself, 0.455 um,
    the N = 96 run blew up within 0.003 tau). ``cache``: a .npy file keeping the relaxed
    single outline (um) between runs.
    """
    from rbcvision.synth.library import ADHESION_START_UM, nested_pair

    case = build_case(paper_case("BS+Dex150", v))
    r0 = case.scales.r0_um
    if cache and Path(cache).is_file():
        shape = np.load(cache)
    else:
        shape = relaxed_outline(case.model, case.config.run.points_per_vesicle) * r0
        if cache:
            np.save(cache, shape)
    pair = [np.column_stack([ves["outline_x_um"], ves["outline_y_um"]]) + [15.0, 0.0]
            for ves in nested_pair(shape, ADHESION_START_UM)]
    case = build_case(paper_case("BS+Dex150", v, start=pair))
    sim = Simulation(case.model, case.outlines, case.step_params())
    sim.advance(settle)
    return case, [x.copy() for x in sim.state.X]


def timed_run(case, start, tau: float, factor: float | None):
    params = case.step_params()
    if factor is not None:
        params = replace(params, lj_step_factor_implicit=factor)
    sim = Simulation(case.model, start, params)
    c0, w0 = time.process_time(), time.perf_counter()
    sim.advance(tau)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    X = sim.state.X
    gap = float(np.sqrt(((X[0][:, None] - X[1][None]) ** 2).sum(-1)).min())
    h0 = forces.lj_line_equilibrium(case.model.sig)
    da, dl = sim.drift()
    return {"cpu_s": cpu, "wall_s": wall, "steps": sim.steps, "rejected": sim.rejected,
            "gap_h0": gap / h0, "area_drift": da, "perimeter_drift": dl}


def two_worker_wall(cpu_s: list[float]) -> float:
    """Wall of jobs taken in order by the first free of two workers (idle cores)."""
    free = [0.0, 0.0]
    for c in cpu_s:
        k = free.index(min(free))
        free[k] += c
    return max(free)


def serial_sweep(out: str) -> None:
    """The sweep's chains one at a time in this process, each chain's CPU on its own."""
    from rbcvision.sim.paper import run_paper

    chains = []

    def mapper(fn, jobs):
        values = []
        for job in jobs:
            c0, w0 = time.process_time(), time.perf_counter()
            values.append(fn(job))
            chains.append((job[0], time.process_time() - c0, time.perf_counter() - w0))
            print(f"chain {job[0]}: CPU {chains[-1][1]:.0f} s, wall {chains[-1][2]:.0f} s",
                  flush=True)
        return values

    c0, w0 = time.process_time(), time.perf_counter()
    table = run_paper(out, mapper=mapper)
    print(table.to_string())
    cpu = [c for _, c, _ in chains]
    print(f"sweep, chains one after the other: wall {time.perf_counter() - w0:.0f} s, CPU "
          f"{time.process_time() - c0:.0f} s (chains {sum(cpu):.0f} s: "
          + ", ".join(f"{n} {c:.0f}" for n, c, _ in chains)
          + f"); estimated wall on two idle cores {two_worker_wall(cpu):.0f} s")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--v", type=float, default=1.0, help="centreline velocity, mm/s")
    ap.add_argument("--tau", type=float, default=0.2, help="timed simulated time, tau")
    ap.add_argument("--settle", type=float, default=0.2, help="untimed start, tau")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--factor", type=float, nargs="*", default=[None],
                    help="lj_step_factor_implicit values (default: the sweep's)")
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--shape-cache", metavar="NPY", help="keep the relaxed outline here")
    ap.add_argument("--sweep", metavar="DIR", help="time the whole sweep into DIR instead")
    ap.add_argument("--serial", action="store_true",
                    help="--sweep: the chains one after the other, each timed")
    a = ap.parse_args()
    if a.sweep and a.serial:
        serial_sweep(a.sweep)
        return
    if a.sweep:
        from rbcvision.sim.paper import run_paper

        c0, w0 = time.process_time(), time.perf_counter()
        table = run_paper(a.sweep)
        print(table.to_string())
        print(f"sweep: wall {time.perf_counter() - w0:.0f} s, CPU of this process "
              f"{time.process_time() - c0:.0f} s, cases' CPU {table['cpu_s'].sum():.0f} s")
        return
    case, start = adhered_case(a.v, a.settle, a.shape_cache)
    if a.profile:
        from pyinstrument import Profiler

        prof = Profiler()
        prof.start()
        timed_run(case, start, a.tau, a.factor[0])
        prof.stop()
        print(prof.output_text(unicode=False, color=False, show_all=False))
    print(f"Dex150 at {a.v:g} mm/s, adhered start, {a.tau:g} tau, N = 96; medians of "
          f"{a.repeat}")
    print(f"{'factor':>7} {'cpu_s':>7} {'wall_s':>7} {'steps':>6} {'rej':>4} {'gap/h0':>7} "
          f"{'area':>8} {'perim':>8}")
    for f in a.factor:
        runs = [timed_run(case, start, a.tau, f) for _ in range(a.repeat)]
        med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
        print(f"{'default' if f is None else f:>7} {med['cpu_s']:7.1f} {med['wall_s']:7.1f} "
              f"{med['steps']:6.0f} {med['rejected']:4.0f} {med['gap_h0']:7.4f} "
              f"{med['area_drift']:8.1e} {med['perimeter_drift']:8.1e}", flush=True)


if __name__ == "__main__":
    main()
