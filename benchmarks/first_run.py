"""The first ``rbcvision process`` after a fresh install: compiling the numba kernels.

    python benchmarks/first_run.py [--runs 3] [--video PATH] [--top 30]
        [--jobs N] [--no-kernels | --kernels-only] [--signatures] [--plan]

A fresh install has no numba caches: the first run compiles every kernel it
calls (``cache=True`` then writes them to disk), the next ones load them. Each of
``--runs`` runs gets a fresh ``NUMBA_CACHE_DIR`` and runs, as shell commands,
``rbcvision process VIDEO --out DIR`` twice: cold (compiling) then warm
(loading). Printed, as medians: wall and CPU seconds of each (CPU of the
command and its children: the machine may be shared, CPU is the steadier
figure), the compile CPU (cold minus warm), and the warm run's CPU per frame
inside ``process_video`` (serial, in-process: the hot path, which a faster
compile must not slow down).

Then a per-kernel table from one more cold run, in-process, with a listener on
numba's ``numba:compile`` events: for each dispatcher (our kernels and the
overloads of numpy functions that numba compiles as dispatchers of their own,
e.g. ``np.median``'s), compilations, CPU seconds of its own (nested compiles of
the kernels it calls subtracted) and in all, largest first. Thread CPU time is
used, not wall time, so that a loaded machine does not inflate it. That run
compiles everything itself (no helper process), the commands above compile as a
user's would (with the helper of ``rbcvision._compile.compile_ahead`` where a
core is spare).
``--signatures`` lists, after the table, the argument types of every dispatcher
compiled more than once (each is a full compile: the call sites to unify);
``--kernels-only`` prints the table alone.

``--plan`` prints ``rbcvision._compile.PLAN`` for ``--video`` instead (the kernels
a serial run calls from Python, in the order it first calls them, with their
signatures), to paste into ``rbcvision/_compile.py`` after kernels change.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "rbc_30fps_1p39mm_s.tif"


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _run(cmd: list[str], env: dict) -> tuple[float, float, str]:
    """Wall and CPU seconds of ``cmd`` (and its children), and its stderr."""
    c0, t0 = _children_cpu(), time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr}")
    return wall, cpu, proc.stderr


def _env(cache: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    env.setdefault("PYTHONPATH", str(ROOT))
    return env


def _cli(video: Path, out: str, jobs: int | None) -> list[str]:
    # (not -q: the cold run's stderr shows the line saying it compiles)
    cmd = [sys.executable, "-m", "rbcvision", "process", str(video), "--out", out]
    if jobs is not None:
        cmd += ["--config", _jobs_config(jobs)]
    return cmd


def _jobs_config(jobs: int) -> str:
    path = Path(tempfile.gettempdir()) / f"rbcvision_first_run_jobs{jobs}.toml"
    path.write_text(f"[run]\njobs = {jobs}\n")
    return str(path)


def one_run(video: Path, jobs: int | None) -> dict:
    """A cold and a warm command, and the warm hot path, in a fresh cache dir."""
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache, \
            tempfile.TemporaryDirectory(prefix="first-run-out-") as out:
        env = _env(cache)
        cold_wall, cold_cpu, cold_err = _run(_cli(video, out, jobs), env)
        warm_wall, warm_cpu, warm_err = _run(_cli(video, out, jobs), env)
        hot = subprocess.run([sys.executable, __file__, "--child-hot", str(video)],
                             env=env, capture_output=True, text=True, check=True)
    return {"cold_wall_s": cold_wall, "cold_cpu_s": cold_cpu, "warm_wall_s": warm_wall,
            "warm_cpu_s": warm_cpu, "compile_cpu_s": cold_cpu - warm_cpu,
            "hot_cpu_ms_frame": json.loads(hot.stdout)["cpu_ms_frame"],
            "cold_stderr": cold_err.strip(), "warm_stderr": warm_err.strip()}


def child_hot(video: Path, repeat: int = 3) -> None:
    """Print the warm serial ``process_video`` CPU ms per frame (median of ``repeat``)."""
    import warnings

    from rbcvision.pipeline import process_video

    warnings.simplefilter("ignore")
    process_video(video, threads=False)   # loads (or compiles) every kernel first
    per_frame = []
    for _ in range(repeat):
        c0 = time.process_time()
        res = process_video(video, threads=False)
        per_frame.append((time.process_time() - c0) * 1e3 / res.summary["frames_read"])
    print(json.dumps({"cpu_ms_frame": statistics.median(per_frame)}))


class _CompileListener:
    """Thread CPU seconds of every ``numba:compile`` event, per dispatcher."""

    def __init__(self):
        from numba.core import event

        class Listener(event.Listener):
            def on_start(inner, ev):
                self._stack.append((ev.data["dispatcher"], time.thread_time(), 0.0))
                self.signatures.setdefault(_name(ev.data["dispatcher"]), []).append(
                    ", ".join(map(str, ev.data["args"])))

            def on_end(inner, ev):
                disp, t0, nested = self._stack.pop()
                total = time.thread_time() - t0
                name = _name(disp)
                row = self.rows.setdefault(name, [0, 0.0, 0.0])
                row[0] += 1
                row[1] += total - nested
                row[2] += total
                if self._stack:
                    d, t, n = self._stack[-1]
                    self._stack[-1] = (d, t, n + total)
                    self.parents.setdefault(name, set()).add(_name(d))
                else:
                    self.top[name] = disp

        self._stack: list = []
        self.top: dict[str, object] = {}   # dispatchers compiled first-hand (not nested)
        self.rows: dict[str, list] = {}
        self.parents: dict[str, set] = {}
        self.signatures: dict[str, list[str]] = {}   # argument types of each compilation
        self.listener = Listener()
        event.register("numba:compile", self.listener)


def _name(disp) -> str:
    fn = getattr(disp, "py_func", None)
    if fn is None:
        return repr(disp)
    mod = fn.__module__ or "?"
    return f"{mod.removeprefix('rbcvision.')}.{fn.__qualname__}"


def child_kernels(video: Path, jobs: int | None) -> None:
    """Run the command in-process on a cold cache and print the compile table."""
    rec = _CompileListener()
    from rbcvision import _compile
    from rbcvision.cli import main

    _compile._start_helper = lambda: None   # the whole compile in this process, listened to

    with tempfile.TemporaryDirectory(prefix="first-run-out-") as out:
        c0 = time.process_time()
        argv = _cli(video, out, jobs)[3:]
        main(argv)
        cpu = time.process_time() - c0
    parents = {k: sorted(v) for k, v in rec.parents.items()}
    # numba's own timers (wall s, nested compiles included) of the top-level kernels:
    # the whole compile lock, and the part of it spent in LLVM
    timers = {"compiler_lock": 0.0, "llvm_lock": 0.0}
    for disp in rec.top.values():
        for cres in disp.overloads.values():
            for key in timers:
                timers[key] += cres.metadata.get("timers", {}).get(key, 0.0)
    print(json.dumps({"cpu_s": cpu, "rows": rec.rows, "parents": parents,
                      "timers": timers, "signatures": rec.signatures}))


def child_plan(video: Path) -> None:
    """Print :data:`rbcvision._compile.PLAN` for ``video``: the kernels a serial run
    compiles first-hand (called from Python), in that order, with their signatures."""
    import warnings

    rec = _CompileListener()
    from rbcvision.pipeline import process_video

    warnings.simplefilter("ignore")
    process_video(video, threads=False)
    print("PLAN: tuple[tuple[str, str, tuple[str, ...]], ...] = (")
    for disp in rec.top.values():
        fn = disp.py_func
        if not fn.__module__.startswith("rbcvision"):
            continue
        # literal arguments are those of calls from compiled code, not from Python
        sigs = [t for t in map(_sig_text, disp.signatures) if t is not None]
        print(f"    ({fn.__module__!r}, {fn.__qualname__!r}, (")
        for sig in sigs:
            lines = textwrap.wrap(sig, 78, break_on_hyphens=False)
            print("\n".join(f"        {line + (' ' if k < len(lines) - 1 else '')!r}"
                            for k, line in enumerate(lines)) + ",")
        print("    )),")
    print(")")


def _sig_text(sig: tuple) -> str | None:
    """``sig`` (numba types) as :func:`rbcvision._compile._signature` reads it back,
    or None if it does not come back the same (literal or read-only arguments)."""
    from numba import types

    from rbcvision._compile import _signature

    parts = []
    for t in sig:
        if isinstance(t, types.Array):
            dims = [":"] * t.ndim
            if t.layout == "C":
                dims[-1] = "::1"
            parts.append(f"{t.dtype}[{', '.join(dims)}]")
        else:
            parts.append(str(t))
    text = ", ".join(parts)
    try:
        return text if _signature(text) == tuple(sig) else None
    except Exception:
        return None


def write_plan(video: Path) -> None:
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
        proc = subprocess.run([sys.executable, __file__, "--child-plan", str(video)],
                              env=_env(cache), capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(proc.stderr)
    print(proc.stdout, end="")


def kernel_table(video: Path, jobs: int | None, top: int, signatures: bool = False) -> None:
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
        proc = subprocess.run([sys.executable, __file__, "--child-kernels", str(video)]
                              + ([] if jobs is None else ["--jobs", str(jobs)]),
                              env=_env(cache), capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(proc.stderr)
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    rows = sorted(data["rows"].items(), key=lambda kv: -kv[1][1])
    own = sum(r[1] for _, r in rows)
    print(f"\nper-kernel compile CPU (one cold in-process run: {data['cpu_s']:.1f} s CPU "
          f"in all, {own:.1f} s compiling, {len(rows)} dispatchers, "
          f"{sum(r[0] for _, r in rows)} compilations)")
    tm = data["timers"]
    if tm["compiler_lock"] > 0:
        print(f"LLVM's share of the compile (numba's timers, wall): "
              f"{tm['llvm_lock'] / tm['compiler_lock']:.0%} of {tm['compiler_lock']:.1f} s")
    print(f"{'dispatcher':64s} {'n':>3s} {'own_s':>7s} {'incl_s':>7s}  called from")
    for name, (n, self_s, incl) in rows[:top]:
        called = ", ".join(p.rsplit(".", 1)[-1] for p in data["parents"].get(name, []))
        print(f"{name[:64]:64s} {n:3d} {self_s:7.2f} {incl:7.2f}  {called[:60]}")
    if len(rows) > top:
        rest = rows[top:]
        print(f"{f'... {len(rest)} more':64s} {sum(r[0] for _, r in rest):3d} "
              f"{sum(r[1] for _, r in rest):7.2f}")
    if signatures:
        print("\ndispatchers compiled more than once, with the argument types of each:")
        for name, (n, _, _) in rows:
            if n > 1:
                print(f"{name}")
                for sig in data["signatures"].get(name, []):
                    print(f"    ({sig})")


def _first(text: str) -> str:
    return text.splitlines()[0] if text else ""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--video", type=Path, default=SAMPLE)
    ap.add_argument("--jobs", type=int, default=None,
                    help="the run's [run] jobs (default: automatic)")
    ap.add_argument("--top", type=int, default=30)
    ap.add_argument("--no-kernels", action="store_true", help="skip the per-kernel table")
    ap.add_argument("--signatures", action="store_true",
                    help="after the table, the argument types of every dispatcher "
                         "compiled more than once")
    ap.add_argument("--kernels-only", action="store_true",
                    help="only the per-kernel table (no cold/warm commands)")
    ap.add_argument("--plan", action="store_true",
                    help="print rbcvision._compile.PLAN for --video, and nothing else")
    ap.add_argument("--child-plan", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--child-hot", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--child-kernels", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_hot:
        return child_hot(args.child_hot)
    if args.child_kernels:
        return child_kernels(args.child_kernels, args.jobs)
    if args.child_plan:
        return child_plan(args.child_plan)
    if args.plan:
        return write_plan(args.video)
    if args.kernels_only:
        return kernel_table(args.video, args.jobs, args.top, args.signatures)

    load = os.getloadavg()[0]
    runs = [one_run(args.video, args.jobs) for _ in range(args.runs)]
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]
           if not k.endswith("stderr")}
    print(f"first run of `rbcvision process {args.video.name}` ({args.runs} runs, fresh "
          f"numba cache each; load average {load:.1f} at start, {os.getloadavg()[0]:.1f} "
          f"at end; medians)")
    print(f"  cold (compiling): {med['cold_wall_s']:6.1f} s wall {med['cold_cpu_s']:6.1f} s CPU")
    print(f"  warm (cached):    {med['warm_wall_s']:6.1f} s wall {med['warm_cpu_s']:6.1f} s CPU")
    print(f"  compile CPU (cold - warm): {med['compile_cpu_s']:.1f} s")
    print(f"  hot path, warm, serial in-process: {med['hot_cpu_ms_frame']:.2f} ms CPU/frame")
    print(f"  cold run's first stderr line: {_first(runs[0]['cold_stderr'])!r}")
    print(f"  warm run's first stderr line: {_first(runs[0]['warm_stderr'])!r}")
    if not args.no_kernels:
        kernel_table(args.video, args.jobs, args.top, args.signatures)


if __name__ == "__main__":
    main()
