"""Real-time HIL with the paper's controller (issue 12): the goals table, measured in one invocation.

Rows: in-process `hinf` (reference numpy components vs the compiled kernels), batched seeds on the
cores, the lock-step graph (composed / every node its own process), real time at 1 kHz with the
virtual plant (deadline misses), the controller side alone against a 1 kHz streaming bench
(bench/hil_stream.py), a real-time soak (bench/soak.py), start-up (kernel compile / cache load,
graph discovery), and where the time goes per component (µs per period).

    .venv/bin/python bench/run_benchmarks.py --only hil [--repeats N]
    .venv/bin/python bench/bench_hil.py --quick        # short runs, prints the markdown
"""
from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
RAILMR = str(BIN / "railmr")


def _load() -> str:
    return " / ".join(f"{x:.1f}" for x in os.getloadavg())


def _inprocess(repeats: int) -> dict:
    import dataclasses

    import numpy as np

    from railmr_loop.chains import build_chain
    from railmr_loop.engine import run
    from railmr_loop.params import load_params
    from railmr_plant.plant import Plant
    m = load_params()
    pp0 = dataclasses.replace(m.plant, simulation=dataclasses.replace(m.plant.simulation, warmup_s=0.0))
    ref, ker = build_chain("hinf", m, kernels=False), build_chain("hinf", m)
    run(pp0, ker, seed=1)                                 # kernels loaded
    t_ref, t_ker = [], []
    for _ in range(max(1, min(repeats, 3))):
        t0 = time.perf_counter()
        run(pp0, ref, seed=1)
        t_ref.append(time.perf_counter() - t0)
    for _ in range(repeats):
        t0 = time.perf_counter()
        run(pp0, ker, seed=1)
        t_ker.append(time.perf_counter() - t0)
    # where the time goes, µs per call, period by period (outside the timed runs)
    comp = {}
    for label, chain in (("reference", ref), ("kernels", ker)):
        plant = Plant(pp0, semi_active=True, seed=1)
        for c in (chain.system_controller, chain.damper_controller, chain.actuator):
            c.reset()
        t = dict.fromkeys(("plant (outputs + step)", "system controller", "damper controller", "MR dampers"), 0.0)
        n = 2000
        one = getattr(chain.damper_controller, "accepts_predicted_velocity", False)
        for _ in range(n):
            t0 = time.perf_counter()
            out = plant.outputs()
            t1 = time.perf_counter()
            fa = chain.system_controller.step(out.accelerometers)
            t2 = time.perf_counter()
            if one:
                cmd = chain.damper_controller.step(out.accelerometers, fa, predicted_velocity_m_s=chain.system_controller
                                                   .predicted_piston_velocity_m_s)
            else:
                cmd = chain.damper_controller.step(out.accelerometers, fa)
            t3 = time.perf_counter()
            f = chain.actuator.step(out.piston_displacement_m, out.piston_velocity_m_s, cmd.current_a)
            t4 = time.perf_counter()
            plant.step(np.asarray(f))
            t5 = time.perf_counter()
            t["plant (outputs + step)"] += (t1 - t0) + (t5 - t4)
            t["system controller"] += t2 - t1
            t["damper controller"] += t3 - t2
            t["MR dampers"] += t4 - t3
        comp[label] = {k: 1e6 * v / n for k, v in t.items()}
    fused_us = 1e6 * statistics.median(t_ker) / pp0.simulation.n_steps
    return {"sim_s": pp0.simulation.duration_s, "ref_s": statistics.median(t_ref), "ker_s": statistics.median(t_ker),
            "ref_runs": len(t_ref), "ker_runs": len(t_ker), "components": comp, "fused_us_per_period": fused_us}


def _batched(n_seeds: int) -> dict:
    import dataclasses

    from railmr_loop.batch import Job, run_batch
    from railmr_loop.params import load_params
    m = load_params(overrides={"simulation.warmup_s": 0.0})
    jobs = [Job("hinf", m, s) for s in range(1, n_seeds + 1)]
    t0 = time.perf_counter()
    run_batch(jobs, workers=os.cpu_count())
    wall = time.perf_counter() - t0
    del dataclasses
    return {"seeds": n_seeds, "wall_s": wall, "aggregate_x": n_seeds * m.simulation.duration_s / wall,
            "workers": os.cpu_count()}


def _launch(args: list[str], timeout: float) -> dict:
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "run.json"
        p = subprocess.run([RAILMR, "launch", "--json", str(out), "--quiet-nodes", "--set", "simulation.warmup_s:=0.0",
                            *args], capture_output=True, text=True, timeout=timeout)
        if p.returncode != 0:
            raise RuntimeError(f"launch failed ({p.returncode}): {p.stderr[-2000:]}")
        doc = json.loads(out.read_text())
    return {"connect_s": doc["graph"]["connect_s"], "plant": doc["graph"]["plant"],
            "reduction": doc.get("reduction_pct", {}).get("rms", {})}


def _lockstep(repeats: int, sim_s: float) -> dict:
    out = {}
    for layout, extra in (("composed", ["--compose"]), ("processes", [])):
        runs = [_launch(["--controller", "hinf", "--duration", str(sim_s), *extra], sim_s * 30 + 120)
                for _ in range(repeats)]
        out[layout] = {"steps_per_s": statistics.median(r["plant"]["steps_per_s"] for r in runs),
                       "connect_s": statistics.median(r["connect_s"] for r in runs), "runs": len(runs)}
    return out


def _realtime(rt_s: float) -> dict:
    out = {}
    for layout, extra in (("composed", ["--compose"]), ("processes", [])):
        r = _launch(["--controller", "hinf", "--mode", "realtime", "--duration", str(rt_s), *extra], rt_s * 3 + 120)
        pl = r["plant"]
        out[layout] = {k: pl.get(k) for k in ("steps", "deadline_miss_fraction", "period_error_ms.p50",
                                              "period_error_ms.p99", "tick_lateness_ms.p99", "resyncs")}
        out[layout]["reduction"] = {k: r["reduction"].get(k) for k in ("yc", "phic", "thc")}
    return out


def _script(name: str, args: list[str], timeout: float) -> dict:
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "out.json"
        subprocess.run([sys.executable, str(ROOT / "bench" / name), "--out", str(out), *args],
                       capture_output=True, text=True, timeout=timeout)
        return json.loads(out.read_text()) if out.exists() else {"error": "no output"}


def _startup() -> dict:
    """Cold compile of the kernels (an empty numba cache) vs loading the cache, in fresh processes."""
    code = ("import time; t=time.perf_counter(); from railmr_loop.params import load_params; "
            "from railmr_loop.chains import build_chain; from railmr_loop.kernels.components import warm_up; "
            "c=build_chain('hinf', load_params()); t1=time.perf_counter(); w=warm_up(c); "
            "print(t1-t, w)")
    res = {}
    cache = tempfile.mkdtemp(prefix="railmr_numba_")
    try:
        for label, env in (("cold (empty numba cache)", {"NUMBA_CACHE_DIR": cache}),
                           ("warm (cache of make venv)", {})):
            p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
                               env={**os.environ, **env})
            build, warm = (float(x) for x in p.stdout.split()[-2:])
            res[label] = {"build_s": build, "kernels_s": warm}
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    return res


def measure(repeats: int = 3, quick: bool = False) -> dict:
    rt_s, stream_s, soak_s = (10.0, 5.0, 30.0) if quick else (60.0, 30.0, 600.0)
    res = {"load_before": _load()}
    res["inprocess"] = _inprocess(repeats)
    res["batched"] = _batched(20 if quick else 100)
    res["lockstep"] = _lockstep(1 if quick else repeats, 10.0)
    res["realtime"] = _realtime(rt_s)
    res["stream"] = {layout: _script("hil_stream.py", ["--controller", "hinf", "--seconds", str(stream_s),
                                                         *(["--compose"] if layout == "composed" else [])],
                                     stream_s * 3 + 180)
                     for layout in ("composed", "processes")}
    res["soak"] = _script("soak.py", ["--seconds", str(soak_s), "--compose"], soak_s * 2 + 300)
    res["startup"] = _startup()
    res["load_after"] = _load()
    return res


def _pct(x) -> str:
    return "-" if x is None else f"{100 * float(x):.3f} %"


def markdown(r: dict) -> list[str]:
    ip, b, ls, rt, st, so = r["inprocess"], r["batched"], r["lockstep"], r["realtime"], r["stream"], r["soak"]
    ref_x, ker_x = ip["sim_s"] / ip["ref_s"], ip["sim_s"] / ip["ker_s"]
    sc, sp = st.get("composed", {}), st.get("processes", {})
    lines = ["## Real-time HIL with the paper's controller (issue 12)", "",
             f"`hinf` (semi-active H∞ on the Kalman observer's prediction, current shaping, limiter eq 38, ANFIS, "
             f"Bouc–Wen, 50 ms), 1 kHz, 300 km/h, seed 1, no run-in. Load average (1/5/15 min) before: "
             f"{r['load_before']}, after: {r['load_after']} (other agents' work on the same 2 cores: figures are "
             f"pessimistic). Real-time runs use SCHED_FIFO (the launcher's default where allowed: plant and MR "
             f"damper 50, controller side 49, recorder 49; the streaming bench 60).", "",
             "| what | before this issue (BENCHMARKS.md of git cf206b2) | measured now | acceptance | goal |",
             "|---|---|---|---|---|",
             f"| in-process `hinf`, 10 s at 1 kHz, one seed | 3.5× | **{ker_x:.0f}×** (kernels; the numpy reference "
             f"{ref_x:.1f}× in this invocation) | ≥ 50× | ≥ 200× |",
             f"| batched `hinf`, {b['seeds']} seeds × 10 s, {b['workers']} cores, aggregate | — | "
             f"**{b['aggregate_x']:.0f}×** ({b['wall_s']:.1f} s) | ≥ 2,000× | ≥ 5,000× |",
             f"| lock-step graph `hinf`, composed / every node its own process | 0.84× / 0.70× | "
             f"**{ls['composed']['steps_per_s'] / 1000:.2f}× / {ls['processes']['steps_per_s'] / 1000:.2f}×** "
             f"(median of {ls['composed']['runs']}) | ≥ 3× / ≥ 1× | ≥ 5× / ≥ 1.5× |",
             f"| real time 1 kHz `hinf` with the virtual plant, {rt['composed'].get('steps', 0) / 1000:.0f} s: deadline "
             f"misses, composed / processes | 100 % / 88 % | **{_pct(rt['composed'].get('deadline_miss_fraction'))} / "
             f"{_pct(rt['processes'].get('deadline_miss_fraction'))}** | < 0.5 % / < 2 % | < 0.1 % / < 0.5 % |",
             f"| controller side only (streaming bench at 1 kHz): samples answered in time / latency p99, "
             f"composed; 3 processes | 12.8 % / 5 s (independent bench); 3.6 ms (own stand-in) | "
             f"**{100 * sc.get('answered_in_time_fraction', 0):.2f} % / {sc.get('latency', {}).get('p99_ms', 0):.2f} ms; "
             f"{100 * sp.get('answered_in_time_fraction', 0):.2f} % / {sp.get('latency', {}).get('p99_ms', 0):.2f} ms** | "
             f"100 % / ≤ 2 ms | 100 % / ≤ 1 ms |",
             f"| {so.get('seconds', 0) / 60:.0f}-minute soak (composed, recorded): RSS growth, fail-safe false alarms, "
             f"recorder completeness | — | **{so.get('rss_growth_max_mb', 0):.1f} MB, {so.get('watchdog_trips', 0)} trips, "
             f"{so.get('recorder_missing_samples', 0)} samples missing at the recorder; deadline misses "
             f"{so.get('launch_deadline_miss_pct')} %** | < 5 MB, 0, 100 % | same |", ""]
    lines += ["Real time, detail (plant's diagnostics): period error p50 / p99, tick lateness p99 (ms), and the car-body "
              "RMS reduction of that run against passive (ÿc / φ̈c / θ̈c):", "",
              "| layout | steps | deadline misses | period error p50 / p99 | tick lateness p99 | reduction |",
              "|---|---|---|---|---|---|"]
    for layout in ("composed", "processes"):
        x = rt[layout]
        red = " / ".join("-" if v is None else f"{v:.1f}" for v in x["reduction"].values())
        lines.append(f"| {layout} | {x.get('steps')} | {_pct(x.get('deadline_miss_fraction'))} | "
                     f"{float(x.get('period_error_ms.p50') or 0):.3f} / {float(x.get('period_error_ms.p99') or 0):.3f} | "
                     f"{float(x.get('tick_lateness_ms.p99') or 0):.2f} | {red} % |")
    lines += ["", "Controller side against the streaming bench (bench/hil_stream.py: virtual vehicle and dampers "
              "stepping on a 1 kHz wall clock, each command applied at its step or replaced by the one held):", "",
              "| controller side | samples | answered in time | late | latency p50 / p99 / max (ms) | reduction "
              "(engine, same seed) |", "|---|---|---|---|---|---|"]
    for layout, x in (("composed", sc), ("3 processes", sp)):
        lat = x.get("latency", {})
        red = " / ".join(f"{v:.1f}" for v in x.get("reduction_pct", []))
        eng = " / ".join(f"{v:.1f}" for v in x.get("engine_reduction_pct", []))
        lines.append(f"| {layout} | {x.get('samples')} | {100 * x.get('answered_in_time_fraction', 0):.2f} % | "
                     f"{x.get('commands_late')} | {lat.get('p50_ms', 0):.2f} / {lat.get('p99_ms', 0):.2f} / "
                     f"{lat.get('max_ms', 0):.1f} | {red} % ({eng} %) |")
    lines += ["", "Where the time goes, µs per control period (mean over 2,000 periods, component by component; the "
              f"fused kernel run, which the engine uses, costs {ip['fused_us_per_period']:.1f} µs per period "
              "including the plant):", "", "| component | numpy reference | kernels |", "|---|---|---|"]
    for k in ip["components"]["reference"]:
        lines.append(f"| {k} | {ip['components']['reference'][k]:.1f} | {ip['components']['kernels'][k]:.1f} |")
    tot = {lab: sum(v.values()) for lab, v in ip["components"].items()}
    lines.append(f"| total | {tot['reference']:.1f} | {tot['kernels']:.1f} |")
    lines += ["", "Start-up (reported apart from the runs):", "", "| | chain build (design cache, observer) | kernels "
              "compile / load |", "|---|---|---|"]
    for k, v in r["startup"].items():
        lines.append(f"| {k} | {v['build_s']:.2f} s | {v['kernels_s']:.2f} s |")
    lines.append(f"| graph discovery (lock-step, connect) | composed {ls['composed']['connect_s']:.2f} s, processes "
                 f"{ls['processes']['connect_s']:.2f} s | |")
    lines += ["", "Not met, and why: the batched aggregate is bound by the per-seed period loop (~10 µs per period per "
              "core on the kernels: BLAS calls on 34- and 54-state vectors, the Bouc–Wen RK4 steps and ANFIS); 2,000× on "
              "2 cores needs ~1 µs per seed-period: the seeds run batched (one matrix product over the seeds, "
              "railmr_loop/kernels/observer_batch.py), the per-seed scalar arithmetic is the bound (section "
              "\"Batched studies\", bench/bench_batch.py). "
              "Across processes each DDS hop costs ~0.2-0.4 ms of wake-up on these 2 cores; the controller side's "
              "4 hops put its p99 above 2 ms while composed it stays below (docs/ros_graph.md).", ""]
    return lines


def bench(repeats: int = 3) -> list[str]:
    return markdown(measure(repeats))


def main(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    r = measure(args.repeats, args.quick)
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=1, default=str))
    print("\n".join(markdown(r)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
