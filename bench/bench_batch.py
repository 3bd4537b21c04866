#!/usr/bin/env python
"""Batched studies (issue 12): many seeds of ``hinf`` over the cores, batched kernel vs seed by seed.

``run_batch`` of ``hinf`` jobs (100 seeds × 10 s at 1 kHz, 300 km/h, no run-in; one worker process per
core), run two ways, interleaved so the machine's noise hits both alike, median of the repeats:

* **batched** (the default): the seeds of a worker's chunk run together in one compiled loop
  (:mod:`railmr_loop.kernels.observer_batch`, one matrix product over the seeds per product);
* **seed by seed** (``chunk=1``): each seed its own compiled run (:func:`railmr_loop.engine.run`), as before.

Then, in this process, where the time of one batch of 32 seeds goes, µs per seed and period: the inputs
(``Plant``: track generation, its forcing, sensor errors), the compiled loop, and inside it the scalar
per-seed functions (each timed alone in a compiled loop of 200,000 calls on states from a real run),
the rest being the matrix products and the loop itself.

    .venv/bin/python bench/bench_batch.py [--repeats 3] [--seeds 100]
    .venv/bin/python bench/run_benchmarks.py --only batch
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np


def _params(duration_s: float = 10.0):
    from railmr_loop.params import load_params
    return load_params(overrides={"simulation.warmup_s": 0.0, "simulation.duration_s": duration_s})


def _aggregate(n_seeds: int, repeats: int) -> dict:
    from railmr_loop.batch import Job, run_batch
    m = _params()
    jobs = [Job("hinf", m, s) for s in range(1, n_seeds + 1)]
    run_batch(jobs[:4], workers=1)                     # kernels loaded in this process (forked workers inherit)
    times: dict[str, list[float]] = {"batched": [], "seed by seed": []}
    for _ in range(repeats):
        for label, chunk in (("batched", None), ("seed by seed", 1)):
            t0 = time.perf_counter()
            run_batch(jobs, workers=os.cpu_count(), chunk=chunk)
            times[label].append(time.perf_counter() - t0)
    sim = n_seeds * m.simulation.duration_s
    return {"seeds": n_seeds, "workers": os.cpu_count(), "times": times,
            "median_s": {k: statistics.median(v) for k, v in times.items()},
            "aggregate_x": {k: sim / statistics.median(v) for k, v in times.items()}}


def _breakdown(n_seeds: int = 32) -> dict:
    """µs per seed and period of one batch, in this process."""
    from railmr_loop.chains import build_chain
    from railmr_loop.engine import run
    from railmr_loop.kernels import components
    from railmr_plant.plant import Plant
    m = _params()
    chain = build_chain("hinf", m)
    seeds = list(range(1, n_seeds + 1))
    components.run_many(m.plant, chain, seeds[:2])
    periods = n_seeds * m.plant.simulation.n_steps
    t0 = time.perf_counter()
    for q in seeds:
        p = Plant(m.plant, semi_active=True, seed=q)
        components._forcing(p)
        p.sensor_errors(0, p.n_steps)
    t_inputs = time.perf_counter() - t0
    kernel = []
    orig = components.batch_run                   # (observer_batch.run, as components calls it)

    def timed(*a):
        t = time.perf_counter()
        out = orig(*a)
        kernel.append(time.perf_counter() - t)
        return out
    components.batch_run = timed
    try:
        t0 = time.perf_counter()
        components.run_many(m.plant, chain, seeds)
        t_all = time.perf_counter() - t0
    finally:
        components.batch_run = orig
    t0 = time.perf_counter()
    for q in seeds[:8]:
        run(m.plant, chain, seed=q)
    t_one = (time.perf_counter() - t0) / 8
    out = {"seeds": n_seeds, "total_us": 1e6 * t_all / periods, "inputs_us": 1e6 * t_inputs / periods,
           "kernel_us": 1e6 * kernel[0] / periods, "seed_by_seed_us": 1e6 * t_one / m.plant.simulation.n_steps}
    out["scalar_us"] = _scalar_parts(chain)
    return out


def _scalar_parts(chain) -> dict:
    """The per-seed scalar functions of the batched loop, each alone, µs per call (one seed-period)."""
    from numba import njit

    import railmr_loop.kernels.observer_chain as K
    s, r, a = chain.system_controller, chain.system_controller.replica, chain.actuator

    @njit
    def t_obs(n, st, c_hist, bw, cfg, nd):
        for i in range(n):
            K.observer_damper_model(st, 0.05 * np.sin(i * 0.01), 0.04 * np.cos(i * 0.01), c_hist, bw, cfg, nd)

    @njit
    def t_shape(n, sh, hcfg, ti, tf, tc, bw, out):
        f_tab, box = np.empty(tf.size), np.empty(4)
        for i in range(n):
            v = 0.05 * np.sin(i * 0.01)
            K.shaping_core(sh, hcfg, ti, tf, tc, bw, v, -v, v, -v, 3000.0 * np.sin(i * 0.02), 2000.0, out, f_tab, box)

    @njit
    def t_damp(n, st, f_hist, c_hist, bw, cfg, anfis, fa, ve, cur, fd):
        xin = np.empty(5)
        for i in range(n):
            ve[0] = 0.05 * np.sin(i * 0.01)
            ve[1] = -ve[0]
            fa[0] = 3000.0 * np.sin(i * 0.02)
            K.damper_core(st, f_hist, c_hist, bw, cfg, anfis, False, fa, ve, cur, fd, xin)

    @njit
    def t_act(n, sa, bw, lo, hi, dt, lag, mult, out):
        xs, vs, cs = np.zeros(2), np.zeros(2), np.ones(2)
        for i in range(n):
            vs[0] = 0.05 * np.sin(i * 0.01)
            vs[1] = -vs[0]
            K.dampers_step(sa, bw, lo, hi, dt, lag, mult, xs, vs, cs, out)

    z2 = lambda: np.zeros(2)  # noqa: E731
    cases = {
        "observer's damper model (2 Bouc–Wen RK4)": (t_obs, (r.st.copy(), r.c_hist.copy(), r.bw, r.cfg, r.n_delay)),
        "current shaping S1 (2 Bouc–Wen RK4, 2 table inversions)": (t_shape, (s.sh.copy(), s.hcfg, *s.tables, r.bw,
                                                                               np.empty(2))),
        "damper controller: limiter eq 38, 2 ANFIS, 2 Bouc–Wen RK4": (t_damp, (r.st.copy(), r.f_hist.copy(),
                                                                                r.c_hist.copy(), r.bw, r.cfg, r.anfis,
                                                                                z2(), z2(), z2(), z2())),
        "virtual MR dampers (2 Bouc–Wen RK4)": (t_act, (a.sa.copy(), a.bw, a.i_lo, a.i_hi, r.cfg[0], a.lag, a.mult,
                                                         np.empty(2))),
    }
    n = 200_000
    out = {}
    for name, (fn, args) in cases.items():
        fn(10, *args)
        t0 = time.perf_counter()
        fn(n, *args)
        out[name] = 1e6 * (time.perf_counter() - t0) / n
    return out


def measure(repeats: int = 3, n_seeds: int = 100) -> dict:
    from railmr_loop.engine import limit_blas_once
    limit_blas_once()
    load0 = os.getloadavg()
    res = {"aggregate": _aggregate(n_seeds, repeats), "breakdown": _breakdown()}
    res["load"] = (load0, os.getloadavg())
    return res


def markdown(r: dict) -> list[str]:
    ag, bd = r["aggregate"], r["breakdown"]
    la = " → ".join(" / ".join(f"{x:.1f}" for x in lv) for lv in r["load"])
    b, s = ag["aggregate_x"]["batched"], ag["aggregate_x"]["seed by seed"]
    lines = ["## Batched studies (issue 12)", "",
             f"`run_batch` of `hinf` (the default, speed-scheduled), {ag['seeds']} seeds × 10 s at 1 kHz, 300 km/h, no "
             f"run-in, {ag['workers']} worker processes; batched (the seeds of a chunk in one compiled loop, "
             "railmr_loop/kernels/observer_batch.py) against seed by seed (each seed its own compiled run, as before), "
             f"interleaved, median of {len(ag['times']['batched'])}. Load average (1/5/15 min) before → after: {la}.", "",
             "| mode | wall time (all repeats) | aggregate × real time | ratio |", "|---|---|---|---|"]
    for k in ("seed by seed", "batched"):
        rep = ", ".join(f"{t:.2f}" for t in ag["times"][k])
        lines.append(f"| {k} | {ag['median_s'][k]:.2f} s ({rep}) | **{ag['aggregate_x'][k]:.0f}×** | "
                     f"{ag['aggregate_x'][k] / s:.2f}× |")
    lines += ["", f"Where the time goes, one batch of {bd['seeds']} seeds in one process, µs per seed and period: "
              f"**{bd['total_us']:.1f}** in all (seed by seed: {bd['seed_by_seed_us']:.1f}), of which the inputs "
              f"(track generation, its forcing, sensor errors) {bd['inputs_us']:.1f} and the compiled loop "
              f"{bd['kernel_us']:.1f}; inside the loop the scalar per-seed functions (each alone, µs per call):", "",
              "| per-seed function | µs |", "|---|---|"]
    tot = 0.0
    for k, v in bd["scalar_us"].items():
        lines.append(f"| {k} | {v:.2f} |")
        tot += v
    lines += [f"| sum | {tot:.2f} |", f"| rest of the loop: the matrix products over the seeds, the delay lines, "
              f"records | {bd['kernel_us'] - tot:.2f} |", ""]
    goal, cores = 2000.0, ag["workers"]
    lines += [f"Goal ≥ {goal:,.0f}× aggregate: {'met' if b >= goal else 'NOT met'} ({b:.0f}×, "
              f"{b / s:.1f}× the seed-by-seed aggregate). Batching turned the products, which seed by seed are "
              "memory-bound matrix-vector products (~17,000 multiply-adds per period), into matrix-matrix products; "
              "what is left is per-seed scalar arithmetic: 8 Bouc–Wen RK4 steps (each ~4 `pow` with the identified "
              "n = 2.0003) and 2 ANFIS evaluations (10 generalised bells, `pow` again) per period, ~5 µs, which "
              f"with the inputs caps {cores} cores near {cores * 1000.0 / (tot + bd['inputs_us']):.0f}×. "
              f"{goal:,.0f}× needs ≤ {cores * 1000.0 / goal:.1f} µs per seed-period in all: the scalar parts "
              "vectorised over the seeds (SIMD `pow`, which numba gives only with Intel's SVML) or cheaper damper "
              "and inverse models; not done.", ""]
    return lines


def bench(repeats: int = 3) -> list[str]:
    return markdown(measure(max(1, min(repeats, 3))))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=100)
    args = ap.parse_args()
    print("\n".join(markdown(measure(args.repeats, args.seeds))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
