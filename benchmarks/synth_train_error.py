"""Error of the reduced train model (rbcvision/synth/train.py) against full simulator runs.

The virtual experiments follow cells down the channel with a one-dimensional
train model: each neighbour pair's relative velocity is the pair law h(gap)
measured on isolated two-vesicle runs. This benchmark checks that reduction on
a case the boundary-integral simulator can afford:

1. one BS vesicle relaxes from an ellipse (``--t-relax``); every later run
   starts from copies of its outline, so no run has a shape transient;
2. pair law: two vesicles (adhesion off), released at several gaps
   (:func:`rbcvision.synth.library.simulated_pair_law`);
3. full run: ``--vesicles`` vesicles at random gaps in a periodic channel
   (the ring closes on itself, so every vesicle has two neighbours);
4. train model from the same start (the gaps of the full run's first saved
   frame after ``--relax``, its median length), integrated with
   :func:`rbcvision.synth.train.advance` on nine copies of the ring laid end
   to end (the model has no periodic option; the middle copy is far enough
   from the open ends for the run time);
5. errors: gap(t) of each pair, the final gap distribution, and the cluster
   sizes n (the pipeline's criterion: centre distance < 1.5 cell lengths);
   beside them the error of "frozen gaps" (no interaction at all), so the
   reader sees how much of the gap change the model explains.

Identical vesicles have identical free velocities, so this measures the pair
law and its nearest-neighbour assumption, not the velocity spread of real
cells. Simulator outputs are cached in ``--out`` (rerun with ``--fresh``).

    nice -n 10 python benchmarks/synth_train_error.py \
        [--vesicles 8] [--points 32] [--vmax 0.5] [--t-end 1.0] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

from rbcvision.synth.library import _sim_config, flat_head, simulated_pair_law, train_of
from rbcvision.synth.train import PairLaw, advance

CLUSTER_FACTOR = 1.5  # the pipeline's ClusterParams.length_factor
COPIES = 9
#: Start gaps of the two-vesicle runs of the pair law, um.
START_GAPS_UM = (0.3, 1.0, 2.0, 3.5, 5.5)


def ring_case(n: int, rng: np.random.Generator, outline_um: np.ndarray, *,
              gaps_um=(0.3, 6.0)) -> tuple[list[dict], float, np.ndarray]:
    """``n`` copies of a relaxed outline on the axis at random gaps, closed into a ring.

    Returns the simulator's vesicle tables (numbered upstream to downstream, as
    :func:`ring_gaps` expects), the period and the drawn gaps.
    """
    gaps = rng.uniform(*gaps_um, size=n)
    period = float(n * np.ptp(outline_um[:, 0]) + gaps.sum())
    return train_of(outline_um, gaps[:-1])[::-1], period, gaps


def ring_gaps(outlines: pd.DataFrame, period: float) -> tuple[np.ndarray, np.ndarray,
                                                               np.ndarray]:
    """Axial surface gap ahead of each vesicle (to the next one downstream), per saved time.

    Returns
    -------
    t : (T,) ndarray
    gaps : (T, n) ndarray
        ``gaps[:, i]``: clearance between vesicle i's front and vesicle i+1's rear
        (vesicle numbers increase downstream; the last one's leader is vesicle 0
        one period on).
    lengths : (T, n) ndarray
        Axial length of each vesicle.
    """
    g = outlines.groupby(["t_s", "vesicle"])["x_um"]
    cx = g.mean().unstack()
    front = g.max().unstack() - cx
    rear = cx - g.min().unstack()
    t = cx.index.to_numpy(float)
    c = cx.to_numpy(float)
    dist = np.mod(np.roll(c, -1, axis=1) - c, period)  # centre of the next vesicle ahead
    gaps = dist - front.to_numpy(float) - np.roll(rear.to_numpy(float), -1, axis=1)
    return t, gaps, (front + rear).to_numpy(float)


def train_gaps(gaps0: np.ndarray, law: PairLaw, *, length: float, t: np.ndarray) -> np.ndarray:
    """The train model from ring gaps ``gaps0`` (same convention as :func:`ring_gaps`)."""
    n = gaps0.size
    # advance() numbers cells from the front: cell 0 leads. Ring vesicle i+1 leads i,
    # so cell k of a copy is ring vesicle n-1-k, and the gap behind cell k is ring
    # gap n-2-k (k = n-1: the wrap gap to the next copy's cell 0).
    behind = np.roll(gaps0[::-1], -1)
    spacing = np.tile(length + behind, COPIES)
    s0 = -np.concatenate([[0.0], np.cumsum(spacing[:-1])])
    s0 = s0 - s0.min() + 1.0  # all inside the channel (s > 0 interacts)
    cells = pd.DataFrame({"cell": np.arange(s0.size), "s0_um": s0,
                          "v_free_um_s": np.full(s0.size, 1000.0),
                          "aggregate": np.full(s0.size, -1)})
    s = advance(cells, law, t_s=t - t[0], length_um=length)
    mid = slice((COPIES // 2) * n, (COPIES // 2 + 1) * n + 1)
    cell_gaps = s[:, mid][:, :-1] - s[:, mid][:, 1:] - length  # behind cell k
    return np.roll(cell_gaps, 1, axis=1)[:, ::-1]  # back to ring numbering


def cluster_sizes(gaps: np.ndarray, length: float) -> np.ndarray:
    """Sizes n of the clusters of a ring (centre distance < 1.5 lengths joins)."""
    joined = gaps + length < CLUSTER_FACTOR * length
    if joined.all():
        return np.array([joined.size])
    start = int(np.flatnonzero(~joined)[0]) + 1  # a vesicle that starts a cluster
    run, sizes = 1, []
    for j in np.roll(joined, -start):
        if j:
            run += 1
        else:
            sizes.append(run)
            run = 1
    return np.sort(np.array(sizes))[::-1]


def simulate(args, out: Path):
    """Pair law and full ring run (cached); returns law, outlines, period, wall times."""
    from rbcvision.sim.run import run_case

    meta_path = out / "meta.json"
    if meta_path.is_file() and not args.fresh:
        meta = json.loads(meta_path.read_text())
        if meta["args"] == _key(args):
            law = PairLaw(tuple(meta["law"]["gap_um"]), tuple(meta["law"]["rate_um_s"]))
            return law, pd.read_parquet(out / "ring.parquet"), meta["period"], meta["wall"]
    out.mkdir(parents=True, exist_ok=True)
    wall = {}
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    single = run_case(_sim_config("BS", args.vmax, [{"y_um": 0.0}], args.t_relax, args.points,
                                  adhesion=False))
    last = single.outlines[single.outlines["t_s"] == single.outlines["t_s"].max()]
    shape = last[["x_um", "y_um"]].to_numpy(float)
    wall["relaxed single vesicle"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    law = simulated_pair_law("BS", args.vmax, outline_um=shape, t_end_s=args.t_end,
                             points=args.points, start_gaps_um=START_GAPS_UM, flat=False)
    wall[f"pair law ({len(START_GAPS_UM)} two-vesicle runs)"] = time.perf_counter() - t0
    print("pair law  gap:", np.round(law.gap_um, 2), "\n          rate:",
          np.round(law.rate_um_s, 2), flush=True)
    vesicles, period, _ = ring_case(args.vesicles, rng, shape)
    cfg = _sim_config("BS", args.vmax, vesicles, args.t_end, args.points, adhesion=False,
                      period_um=period)
    t0 = time.perf_counter()
    res = run_case(cfg)
    wall[f"full run ({args.vesicles} vesicles)"] = time.perf_counter() - t0
    if res.summary["stopped"]:
        print("warning: the full run stopped early:", res.summary["stopped"])
    res.outlines.to_parquet(out / "ring.parquet")
    meta = {"args": _key(args), "law": {"gap_um": law.gap_um, "rate_um_s": law.rate_um_s},
            "period": period, "wall": wall, "steps": res.summary["steps"]}
    meta_path.write_text(json.dumps(meta, indent=1))
    return law, res.outlines, period, wall


def _key(args) -> dict:
    return {k: getattr(args, k) for k in ("vesicles", "points", "vmax", "t_end", "seed",
                                          "t_relax")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vesicles", type=int, default=8)
    ap.add_argument("--points", type=int, default=32)
    ap.add_argument("--vmax", type=float, default=0.5,
                    help="centreline velocity, mm/s (the step shrinks steeply with it)")
    ap.add_argument("--t-end", type=float, default=1.0, help="simulated time, s")
    ap.add_argument("--t-relax", type=float, default=0.3,
                    help="run of the single vesicle whose relaxed outline every run starts "
                         "from, s")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--relax", type=float, default=0.05,
                    help="fraction of the run left out (the start's own transient)")
    ap.add_argument("--out", default="benchmarks/out/train_error")
    ap.add_argument("--fresh", action="store_true", help="ignore cached simulator runs")
    args = ap.parse_args(argv)
    law, outlines, period, wall = simulate(args, Path(args.out))

    t, sim, lengths = ring_gaps(outlines, period)
    keep = t >= t[0] + args.relax * (t[-1] - t[0])
    t, sim = t[keep], sim[keep]
    length = float(np.median(lengths[keep]))
    model = train_gaps(sim[0], law, length=length, t=t)
    # the measured law rises with the gap below its peak, which makes a chain
    # unstable in the model; library.flat_head (what the virtual experiments use)
    # holds the rate at its peak value below the peak
    model_flat = train_gaps(sim[0], flat_head(law), length=length, t=t)
    frozen = np.broadcast_to(sim[0], sim.shape)
    travel_um = args.vmax * 1000 * (t[-1] - t[0])

    def errors(pred):
        return {"gap_err_median_um": float(np.median(np.abs(pred - sim)[1:])),
                "gap_err_final_max_um": float(np.abs(pred[-1] - sim[-1]).max()),
                "sorted_final_gap_err_um": float(np.abs(np.sort(pred[-1]) -
                                                        np.sort(sim[-1])).max())}

    rows = {"measured law": errors(model), "flat head": errors(model_flat),
            "frozen gaps": errors(frozen)}
    change = np.abs(sim[-1] - sim[0])
    print(f"\n{args.vesicles} BS vesicles, N = {args.points}, vmax = {args.vmax} mm/s, "
          f"period {period:.1f} um, compared over {t[-1] - t[0]:.3f} s "
          f"(~{travel_um:.0f} um of centreline travel), cell length {length:.2f} um")
    for k, v in wall.items():
        print(f"  wall {k}: {v:.0f} s")
    print("  gap change in the full run, median / max: "
          f"{np.median(change):.2f} / {change.max():.2f} um")
    print(f"  {'':<12} {'median |gap err| um':>20} {'max final err um':>17} "
          f"{'final sorted err um':>20}")
    for name, e in rows.items():
        print(f"  {name:<12} {e['gap_err_median_um']:>20.3f} {e['gap_err_final_max_um']:>17.3f} "
              f"{e['sorted_final_gap_err_um']:>20.3f}")
    print("  final gaps, full run :", np.round(sim[-1], 2))
    print("  final gaps, measured :", np.round(model[-1], 2))
    print("  final gaps, flat head:", np.round(model_flat[-1], 2))
    same = np.mean([np.array_equal(cluster_sizes(a, length), cluster_sizes(b, length))
                    for a, b in zip(model, sim, strict=True)])
    same_flat = np.mean([np.array_equal(cluster_sizes(a, length), cluster_sizes(b, length))
                         for a, b in zip(model_flat, sim, strict=True)])
    print(f"  cluster sizes n at the end: full run {cluster_sizes(sim[-1], length).tolist()}, "
          f"measured law {cluster_sizes(model[-1], length).tolist()}, flat head "
          f"{cluster_sizes(model_flat[-1], length).tolist()}; same partition as the full run "
          f"in {100 * same:.0f} % / {100 * same_flat:.0f} % of the saved times")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
