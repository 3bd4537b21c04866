#!/usr/bin/env python
"""Batched studies (issue 12): many seeds of ``hinf`` over the cores, batched kernel vs seed by seed.

``run_batch`` of ``hinf`` jobs (100 seeds × 10 s at 1 kHz, 300 km/h, no run-in; one worker process per
core), run two ways, interleaved so the machine's noise hits both alike, median of the repeats:

* **batched** (the default): the seeds of a worker's chunk run together in one compiled loop
  (:mod:`railmr_loop.kernels.observer_batch`, one matrix product over the seeds per product);
* **seed by seed** (``chunk=1``): each seed its own compiled run (:func:`railmr_loop.engine.run`), as before.

Then, in this process, where the time of one batch of 32 seeds goes, µs per seed and period: the inputs
(``Plant``: track generation, sensor errors; the batched loop forms the track forcing itself), the compiled loop, and inside it the scalar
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
    run_batch(jobs[:4], workers=1)                     # kernels loaded in this process (forked workers inherit):
    run_batch(jobs[:2], workers=1, chunk=1)            # the batched one and the per-seed one (a cold cache compiles)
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
    out["products_us"] = _products_only(chain, Plant(m.plant, semi_active=True, seed=1), n_seeds)
    return out


def _products_only(chain, plant, n_seeds: int, periods: int = 5000) -> float:
    """µs per seed and period of the batched loop's matrix products alone (the same ``np.dot`` calls on the
    same matrices and shapes as :func:`railmr_loop.kernels.observer_batch.run`, on random states)."""
    from numba import njit

    from railmr_loop.kernels.observer_batch import _add, derived
    r = chain.system_controller.replica
    s = chain.system_controller
    d = plant.discretisations[0]
    n_dof = plant.damper_vectors.shape[1]
    c = np.ascontiguousarray
    cout = c(np.hstack([d.ss.C_acc.T, np.zeros((2 * n_dof, 4))]))
    du, dw = c(np.hstack([d.ss.D_acc_u.T, np.zeros((2, 4))])), c(np.hstack([d.ss.D_acc_w.T, np.zeros((16, 4))]))
    mats = (c(d.Phi.T), c(d.Gamma_u.T), c(d.Gamma_w0.T), c(d.Gamma_w1.T), cout, du, dw,
            *derived(r.ob, r.carbody_rows), c(s.hM.T), c(s.hN.T))

    @njit
    def products(n, S, PhiT, GuT, G0T, G1T, Cout, Du, Dw, OPhiT, GFT, CyT, DFT, LT, drT, RPkT, RGsT, hMT, hNT):
        XP, X, HX = np.random.rand(S, PhiT.shape[0]), np.random.rand(S, OPhiT.shape[0]), np.random.rand(S, hMT.shape[0])
        U, W, dW, F = np.random.rand(S, 2), np.random.rand(S, 16), np.random.rand(S, 16), np.random.rand(S, 2)
        FO, Y = np.random.rand(S, RGsT.shape[0]), np.random.rand(S, 2)
        OUT, T = np.empty((S, Cout.shape[1])), np.empty((S, Cout.shape[1]))
        XPR, To = np.empty((S, OPhiT.shape[0])), np.empty((S, OPhiT.shape[0]))
        T4, T4b, VM, RP, T8 = np.empty((S, 4)), np.empty((S, 4)), np.empty((S, 2)), np.empty((S, 8)), np.empty((S, 8))
        HR, Th = np.empty((S, hMT.shape[1])), np.empty((S, hMT.shape[1]))
        XN, Tx, Tf0, Tf1 = (np.empty((S, PhiT.shape[0])), np.empty((S, PhiT.shape[0])), np.empty((S, PhiT.shape[0])),
                            np.empty((S, PhiT.shape[0])))
        for _ in range(n):
            np.dot(XP, Cout, OUT)
            np.dot(U, Du, T)
            _add(OUT, T)
            np.dot(W, Dw, T)
            _add(OUT, T)
            np.dot(X, OPhiT, XPR)
            np.dot(F, GFT, To)
            _add(XPR, To)
            np.dot(XPR, CyT, T4)
            np.dot(F, DFT, T4b)
            np.dot(T4, LT, To)
            np.dot(X, drT, VM)
            np.dot(X, RPkT, RP)
            np.dot(FO, RGsT, T8)
            _add(RP, T8)
            np.dot(HX, hMT, HR)
            np.dot(Y, hNT, Th)
            _add(HR, Th)
            np.dot(XP, PhiT, XN)
            np.dot(U, GuT, Tx)
            np.dot(W, G0T, Tf0)
            np.dot(dW, G1T, Tf1)
            for i in range(S):                 # bounded states, data dependence between periods, no allocation
                for q in range(XP.shape[1]):
                    XP[i, q] = 0.5 * XN[i, q] + 1e-9 * (Tx[i, q] + Tf0[i, q] + Tf1[i, q])
                for q in range(X.shape[1]):
                    X[i, q] = 0.5 * XPR[i, q] + 1e-9 * To[i, q]
                for q in range(HX.shape[1]):
                    HX[i, q] = 0.5 * HR[i, HR.shape[1] - HX.shape[1] + q]
        return XP.sum()

    products(10, n_seeds, *mats)
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        products(periods, n_seeds, *mats)
        times.append(time.perf_counter() - t0)
    return 1e6 * statistics.median(times) / (periods * n_seeds)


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
        box = np.empty(4)
        for i in range(n):
            v = 0.05 * np.sin(i * 0.01)
            K.shaping_core(sh, hcfg, ti, tf, tc, bw, v, -v, v, -v, 3000.0 * np.sin(i * 0.02), 2000.0, out, box)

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


def _pow_floor(seconds: float = 2.0) -> dict:
    """What the ``pow`` calls alone cost per seed-period: how many the batched loop makes, counted on a run of
    the readable reference (its Bouc-Wen sub-steps and ANFIS calls; the batched loop runs 3 of the
    reference's 5 non-integer-n damper models per damper, "one observer per estimate"), times the
    throughput of independent scalar ``pow`` calls in a compiled loop on this machine."""
    from numba import njit

    import railmr_damper.anfis as an
    import railmr_damper.bouc_wen as bw
    from railmr_loop.chains import build_chain
    from railmr_loop.engine import run
    m = _params(seconds)
    counts = {"advances": 0, "substeps": 0, "anfis": 0}
    orig_ns, orig_call = bw._n_substeps, an.AnfisScalar.__call__

    def n_substeps(k, *a):
        r = orig_ns(k, *a)
        if not k.n_is_2:                                  # n = 2 (the plant's Table 2 dampers): no pow
            counts["advances"] += 1
            counts["substeps"] += r
        return r

    def call(self, x):
        counts["anfis"] += 1
        return orig_call(self, x)
    bw._n_substeps, an.AnfisScalar.__call__ = n_substeps, call
    try:
        run(m.plant, build_chain("hinf", m, kernels=False), seed=1)
    finally:
        bw._n_substeps, an.AnfisScalar.__call__ = orig_ns, orig_call
    periods = m.plant.simulation.n_steps
    bells = int(np.prod(build_chain("hinf", m).system_controller.replica.anfis[4].shape))
    substeps_per_advance = counts["substeps"] / max(counts["advances"], 1)
    # per seed-period in the batched loop: 6 advances with n != 2 (observer model, current shaping, damper
    # controller; 2 dampers each), 4 pow per RK4 sub-step; 2 ANFIS evaluations, one pow per bell
    pows = 6 * 4 * substeps_per_advance + 2 * bells

    @njit
    def independent_pows(reps, x, b, out):
        for _ in range(reps):
            for i in range(x.size):
                out[i] = abs(x[i]) ** b

    x, out = np.random.default_rng(0).uniform(0.1, 2.0, 64), np.empty(64)
    independent_pows(1, x, 2.0003, out)
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        independent_pows(20_000, x, 2.0003, out)
        times.append((time.perf_counter() - t0) / (20_000 * x.size))
    ns = 1e9 * statistics.median(times)
    return {"substeps_per_advance": substeps_per_advance, "anfis_per_period_reference": counts["anfis"] / periods,
            "bells": bells, "pows": pows, "pow_ns": ns, "pow_us": pows * ns * 1e-3}


def measure(repeats: int = 3, n_seeds: int = 100) -> dict:
    from railmr_loop.engine import limit_blas_once
    limit_blas_once()
    load0 = os.getloadavg()
    res = {"aggregate": _aggregate(n_seeds, repeats), "breakdown": _breakdown(), "pow": _pow_floor()}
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
              f"(track generation, sensor errors) {bd['inputs_us']:.1f} and the compiled loop "
              f"{bd['kernel_us']:.1f}; inside the loop the scalar per-seed functions (each alone, µs per call):", "",
              "| per-seed function | µs |", "|---|---|"]
    tot = 0.0
    for k, v in bd["scalar_us"].items():
        lines.append(f"| {k} | {v:.2f} |")
        tot += v
    lines += [f"| sum | {tot:.2f} |", f"| rest of the loop: the matrix products over the seeds, the delay lines, "
              f"records | {bd['kernel_us'] - tot:.2f} |",
              f"| of which the matrix products alone (the loop's `np.dot` calls on its matrices, random states) | "
              f"{bd['products_us']:.2f} |", ""]
    goal, cores = 2000.0, ag["workers"]
    pw = r["pow"]
    budget = cores * 1000.0 / goal
    lines += [f"Goal ≥ {goal:,.0f}× aggregate: {'met' if b >= goal else 'NOT met'} ({b:.0f}×, "
              f"{b / s:.1f}× the seed-by-seed aggregate). {goal:,.0f}× on {cores} cores needs ≤ {budget:.1f} µs per "
              "seed-period in all. Batching turned the products, seed by seed memory-bound matrix-vector products "
              "(~17,000 multiply-adds per period), into matrix-matrix products over the seeds (~10,700 multiply-adds "
              "per seed-period, the 50 ms prediction folded); what is left is "
              f"per-seed scalar arithmetic, latency-bound, and its `pow` calls: per seed-period 6 Bouc–Wen RK4 "
              f"advances with the identified n = 2.0003 ({pw['substeps_per_advance']:.2f} sub-steps each, 4 `pow` per "
              f"sub-step; the plant's own dampers have Table 2's n = 2 and need none) and 2 ANFIS evaluations "
              f"({pw['bells']} generalised bells, one `pow` each): **{pw['pows']:.0f} `pow` calls, at "
              f"{pw['pow_ns']:.1f} ns each** (independent calls in a compiled loop, median of 5, this machine) "
              f"**{pw['pow_us']:.2f} µs**; with the matrix products alone ({bd['products_us']:.2f} µs, table) "
              f"**{pw['pow_us'] + bd['products_us']:.2f} µs** against the {budget:.1f} µs, before the inputs, the "
              "Bouc–Wen and ANFIS arithmetic besides `pow`, the delay lines and the records. numba vectorises "
              "`pow` over the seeds only with Intel's SVML, and the llvmlite wheel here is not built with it "
              "(`numba -s`: \"LLVM SVML Patched: False\"); the products are OpenBLAS's. Reaching the goal would "
              "take a hand-written vectorised `pow` and hand-written structured (sparse) products in place of BLAS, "
              "with every scalar part rewritten seeds-innermost; not done.", ""]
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
