#!/usr/bin/env python3
"""railmr benchmarks: writes BENCHMARKS.md (machine, medians of several runs, ratios to baselines
measured in the same invocation). Timing goals are checked here, never in unit tests.

    .venv/bin/python bench/run_benchmarks.py --out BENCHMARKS.md [--only plant,semi,synth,graph,recorder,live,hil,sweep]
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        kb = int(Path("/proc/meminfo").read_text().split()[1])
        mem = f", {kb / 2**20:.0f} GiB RAM"
    except (OSError, ValueError, IndexError):
        pass
    import numpy
    import scipy
    return (f"{platform.node()}: {cpu}, {os.cpu_count()} logical cores{mem}; Linux {platform.release()}; "
            f"Python {platform.python_version()}, numpy {numpy.__version__}, scipy {scipy.__version__}")


def timed(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def rk23_fixed_passive(pp, span_s: float, h: float = 1e-5) -> float:
    """The paper's way: Bogacki-Shampine (RK23) with a fixed 1e-5 s step on the continuous model.

    Track inputs interpolated linearly between the 1 kHz samples (the same inputs the exact
    discretisation sees). Returns the wall time for ``span_s`` of simulated time.
    """
    from railmr_plant.plant import Plant

    plant = Plant(pp, semi_active=False, seed=1)
    ss = plant.discrete.ss
    A, Bw = ss.A, ss.B_w
    w = plant.track.w
    dt = plant.dt
    x = np.zeros(A.shape[0])

    def f(t, x):
        k = int(t / dt)
        a = t / dt - k
        return A @ x + Bw @ (w[k] * (1 - a) + w[k + 1] * a)

    n = int(round(span_s / h))
    t = 0.0
    t0 = time.perf_counter()
    k1 = f(t, x)
    for _ in range(n):
        k2 = f(t + 0.5 * h, x + 0.5 * h * k1)
        k3 = f(t + 0.75 * h, x + 0.75 * h * k2)
        x = x + h * (2 * k1 + 3 * k2 + 4 * k3) / 9
        t += h
        k1 = f(t, x)   # FSAL
    return time.perf_counter() - t0


def bench_plant(repeats: int) -> list[str]:
    from railmr_loop.engine import Chain, run
    from railmr_loop.params import load_params

    pp = load_params().plant
    sim = pp.simulation
    run(pp, Chain("passive"), seed=1)  # warm caches / imports
    t_ours = timed(lambda: run(pp, Chain("passive"), seed=1), repeats)
    pp0 = dataclasses.replace(pp, simulation=dataclasses.replace(sim, warmup_s=0.0))
    t_ours0 = timed(lambda: run(pp0, Chain("passive"), seed=1), repeats)
    span = 0.05
    t_rk = [rk23_fixed_passive(pp0, span) for _ in range(3)]
    rk_10s = statistics.median(t_rk) * sim.duration_s / span
    med, med0 = statistics.median(t_ours), statistics.median(t_ours0)
    simulated = sim.duration_s + sim.warmup_s
    return [
        "## Passive vehicle, in-process (issue 2)", "",
        f"Passive 10 s at 1 kHz, 300 km/h, exact discretisation (one 34×34 product per period), including "
        f"track generation. Median of {repeats} runs.", "",
        "| scenario | median wall time | × real time | ratio to the paper's RK23 |",
        "|---|---|---|---|",
        f"| railmr, 10 s recorded (no run-in) | {1e3 * med0:.1f} ms | {sim.duration_s / med0:.0f}× | "
        f"{rk_10s / med0:.0f}× faster |",
        f"| railmr, 10 s recorded + {sim.warmup_s:g} s run-in (the default) | {1e3 * med:.1f} ms | "
        f"{simulated / med:.0f}× (of {simulated:g} s simulated) | {rk_10s * simulated / sim.duration_s / med:.0f}× faster |",
        f"| paper's way: fixed-step RK23 (Bogacki–Shampine) at 1e-5 s, numpy | {rk_10s:.1f} s "
        f"(measured on {span} s, median of 3, scaled ×{sim.duration_s / span:g}) | {sim.duration_s / rk_10s:.2f}× | 1 |",
        "", f"Goal ≥ 200× real time: {'met' if sim.duration_s / med0 >= 200 else 'NOT met'} "
        f"({sim.duration_s / med0:.0f}× without run-in).", ""]


SECTIONS = {"plant": bench_plant}


def extra_sections():
    """Benchmarks contributed by other parts (each a module with ``bench(repeats) -> list[str]``)."""
    import importlib
    for key, mod in (("semi", "bench.bench_semi"), ("synth", "bench.bench_synth"),
                     ("graph", "bench.bench_graph"), ("recorder", "bench.bench_recorder"),
                     ("live", "bench.bench_live"), ("hil", "bench.bench_hil"),
                     ("sweep", "bench.bench_sweep"), ("batch", "bench.bench_batch")):
        try:
            m = importlib.import_module(mod)
        except ModuleNotFoundError:
            continue
        if hasattr(m, "bench"):
            SECTIONS[key] = m.bench


def _sections(path: Path) -> dict[str, list[str]]:
    """The ``## `` sections of an existing BENCHMARKS.md, by their title line, in file order."""
    out: dict[str, list[str]] = {}
    if not path.exists():
        return out
    cur = None
    for line in path.read_text().splitlines():
        if line.startswith("## "):
            cur = line
            out[cur] = []
        if cur is not None:
            out[cur].append(line)
    return out


def _header(path: Path) -> list[str]:
    """The lines of an existing BENCHMARKS.md before its first ``## `` section."""
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        if line.startswith("## "):
            break
        out.append(line)
    return out


def _scheduling_note() -> str:
    """Said in the header when the benchmark ran under a real-time policy (``chrt -r 30 make bench``,
    to keep other users' load on a shared machine off the measurement; real-time graph nodes still set
    their own SCHED_FIFO priority above it)."""
    pol = os.sched_getscheduler(0)
    names = {os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    if pol not in names:
        return ""
    prio = os.sched_getparam(0).sched_priority
    return (f" This invocation ran under {names[pol]} priority {prio} (inherited by every process it started), "
            "so that the machine's other load (load average above) did not share the cores with it.")


def main() -> int:
    sys.path.insert(0, str(ROOT))
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="BENCHMARKS.md")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--only", default="", help="comma-separated subset of sections")
    args = ap.parse_args()
    extra_sections()
    only = [s for s in args.only.split(",") if s]
    rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    lines = ["# railmr benchmarks", "",
             f"Written by `bench/run_benchmarks.py` (`make bench`) on {datetime.date.today().isoformat()}, "
             f"git {rev or 'unknown'}.", "", f"Machine: {machine()}.", "",
             "Shared, noisy 2-core machines: figures are medians of several runs in one invocation; ratios "
             "compare runs made in that same invocation.", "",
             "Load average (1 min) when each section started: {LOADS}." + _scheduling_note(), ""]
    loads = []
    kept = _sections(Path(args.out)) if only else {}
    for key, fn in SECTIONS.items():
        if only and key not in only:
            continue
        print(f"bench: {key} ...", file=sys.stderr)
        loads.append(f"{key} {os.getloadavg()[0]:.1f}")
        new = fn(args.repeats)
        if only:        # the file's header names another invocation: this section says where it was measured
            new = [new[0], "", f"Measured by `bench/run_benchmarks.py --only {key}` on {datetime.date.today().isoformat()}, "
                   f"git {rev or 'unknown'}, load average (1 min) {os.getloadavg()[0]:.1f} at its end. Machine: "
                   f"{machine()}.{_scheduling_note()}", *new[1:]]
        kept[new[0]] = new
    # with --only, the sections not run now stay as they were in the file, under the file's own header
    header = _header(Path(args.out)) if only else None
    lines = header if header else [ln.replace("{LOADS}", ", ".join(loads)) for ln in lines]
    lines += [ln for block in kept.values() for ln in block]
    Path(args.out).write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
