"""Across the operating envelope (issue 14, docs/controller.md "Across the envelope"): ``hinf`` against
passive, the MR dampers at 0 A and at the best constant current, per speed, and on a truth plant that
differs from the design model.

``python -m railmr_bringup.envelope_study acceptance [--seeds 201:220] [--speeds 200,250,300,350]
[--chains hinf,hinf-unscheduled] [--json FILE]``: per speed, the car-body reductions (mean ± sd over the
seeds of the per-seed RMS reduction) of each chain against passive, against ``constant-0A`` and against the
best constant current (``constant-0A`` or ``constant-current`` at :data:`CURRENTS`, best per axis on the
same seeds: the strictest reading), and the worst bogie / wheelset DOF (its mean RMS against passive's).

``... robust [--speed 300]``: the same at one speed on truth plants (:data:`ROBUST_CASES`, the keys of
``railmr_loop.variations``: the controller keeps its nominal design; a chain named ``NAME@truth`` is
re-designed for the truth instead: the bound of what estimating the load / damper scale online could buy).

``... tune [--seeds 21:24] --set KEY=VALUE ...``: a quick look on the tuning seeds.

``... bands [--speed 300] [--seeds 21:24] [--chains hinf]``: where in frequency a chain wins or loses against
passive and the MR dampers at 0 A: the mean over the seeds of each car-body acceleration's power in the bands of
:data:`BANDS` (Welch).

Every run is ``railmr_loop.engine.run`` through ``railmr_loop.batch.run_batch`` (both cores, 10 s runs).
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
import yaml
from scipy.signal import welch

from railmr_loop.batch import Job, run_batch
from railmr_loop.chains import build_chain
from railmr_loop.engine import run
from railmr_loop.params import RailmrParams, load_params
from railmr_loop.results import CARBODY
from railmr_loop.variations import apply_variations
from railmr_plant.plant import Plant
from railmr_plant.vehicle import DOF_NAMES

#: constant coil currents of the best-constant-current reference (A)
CURRENTS = (0.2, 0.5, 0.8)
#: the issue's truth plants at 300 km/h (the design stays nominal)
SENSORS = {"sensors.noise_m_s2": 0.02, "sensors.bias_m_s2": 0.01}
ROBUST_CASES = {
    "nominal": {},
    "damper +15 %": {"damper.force_scale": 1.15},
    "damper -15 %": {"damper.force_scale": 0.85},
    "car body +20 %": {"vehicle.m_c_scale": 1.2},
    "sensors": SENSORS,
    "all, damper +15 %": {"damper.force_scale": 1.15, "vehicle.m_c_scale": 1.2, **SENSORS},
    "all, damper -15 %": {"damper.force_scale": 0.85, "vehicle.m_c_scale": 1.2, **SENSORS},
}
OTHER = DOF_NAMES[3:]
#: frequency bands of ``bands`` (Hz; the last one up to Nyquist)
BANDS = ((0.0, 1.0), (1.0, 2.0), (2.0, 3.0), (3.0, 5.0), (5.0, 10.0), (10.0, float("inf")))


def band_powers(signals: np.ndarray, dt: float, bands=BANDS, nperseg: int = 4096) -> np.ndarray:
    """Power of each column of ``signals`` (n, m) in each band, (len(bands), m): the Welch one-sided PSD
    (Hann window, segments of ``nperseg`` samples, half overlap, mean removed) integrated over the band.
    Over bands that cover 0 to Nyquist the powers sum to the signals' variance (Parseval, within the
    window's leakage)."""
    f, pxx = welch(signals, fs=1.0 / dt, nperseg=min(nperseg, signals.shape[0]), axis=0)
    df = f[1] - f[0]
    return np.array([pxx[(f >= lo) & (f < hi)].sum(axis=0) * df for lo, hi in bands])


def _carbody_bands(job: Job, result) -> np.ndarray:
    """``run_batch`` reduce: the car-body accelerations' band powers (module level: picklable)."""
    return band_powers(result.accelerations[:, :len(CARBODY)], result.dt)


def bands_study(base: RailmrParams, speed: float, seeds, chains) -> dict:
    """``label -> (len(BANDS), 3)`` mean band powers over ``seeds`` of ÿc, φ̈c, θ̈c at ``speed``."""
    p = speed_params(base, speed)
    labels = ["passive", "constant-0A", *chains]
    jobs = [Job(c, p, s, key=c) for c in labels for s in seeds]
    out = {c: np.zeros((len(BANDS), len(CARBODY))) for c in labels}
    for j, r in zip(jobs, run_batch(jobs, reduce=_carbody_bands)):
        out[j.key] += r / len(seeds)
    return out


def seed_range(text: str) -> list[int]:
    a, _, b = text.partition(":")
    return list(range(int(a), int(b or a) + 1))


def rms_runs(jobs: list[Job]) -> dict:
    """``key -> {seed: rms dict}``."""
    out: dict = {}
    for job, res in zip(jobs, run_batch(jobs)):
        out.setdefault(job.key, {})[job.seed] = res["rms"]
    return out


def compare(ctrl: dict, base: dict) -> dict:
    """Per-seed reductions of ``ctrl`` against ``base`` (both ``seed -> rms``): car-body mean / sd, the
    worst other DOF's mean RMS against the baseline's (%, positive = better)."""
    seeds = sorted(ctrl)
    red = {k: np.array([100.0 * (base[s][k] - ctrl[s][k]) / base[s][k] for s in seeds]) for k in DOF_NAMES}
    mean_rms = {k: (np.mean([ctrl[s][k] for s in seeds]), np.mean([base[s][k] for s in seeds])) for k in DOF_NAMES}
    worse = {k: 100.0 * (b - c) / b for k, (c, b) in mean_rms.items()}
    worst = min(OTHER, key=lambda k: worse[k])
    return {"mean": {k: float(red[k].mean()) for k in DOF_NAMES},
            "sd": {k: float(red[k].std(ddof=1)) if len(seeds) > 1 else 0.0 for k in DOF_NAMES},
            "mean_rms_change": {k: float(v) for k, v in worse.items()}, "worst": worst,
            "worst_pct": float(worse[worst]), "n": len(seeds)}


def speed_params(base: RailmrParams, kmh: float) -> RailmrParams:
    return base.with_overrides({"simulation.speed_kmh": float(kmh)})


def envelope(base: RailmrParams, speeds, seeds, chains, currents=CURRENTS, variation=None) -> dict:
    """Per speed: passive, constant 0 A, the constant currents and ``chains`` on the same seeds."""
    jobs = []
    for v in speeds:
        p = speed_params(base, v)
        truth, design = apply_variations(p, variation or {})
        refs = [("passive", truth, None), ("constant-0A", truth, None)]
        refs += [(f"I={c:g}", truth.with_overrides({"controller.constant_current_a": c}), None) for c in currents]
        # "NAME@truth": the chain re-designed for the truth (what perfect online estimation would give)
        ctrl = [(c, truth, None if c.endswith("@truth") else design) for c in chains]
        for label, q, d in refs + ctrl:
            chain = "constant-current" if label.startswith("I=") else label.removesuffix("@truth")
            jobs += [Job(chain, q, s, key=(v, label), design=d if d is not None and d != q else None) for s in seeds]
    runs = rms_runs(jobs)
    out = {}
    for v in speeds:
        base_r, zero = runs[(v, "passive")], runs[(v, "constant-0A")]
        cur = {c: runs[(v, f"I={c:g}")] for c in currents}
        cur_red = {c: compare(r, base_r) for c, r in cur.items()}
        cur[0.0], cur_red[0.0] = zero, compare(zero, base_r)           # 0 A is a constant current too
        best = {k: max(cur, key=lambda c: cur_red[c]["mean"][k]) for k in CARBODY} if currents else {}
        cell = {"constant-0A": {"vs_passive": compare(zero, base_r)},
                "constant": {f"{c:g}": {"vs_passive": cur_red[c]} for c in currents},
                "best_current_a": dict(best)}
        for c in chains:
            r = runs[(v, c)]
            cell[c] = {"vs_passive": compare(r, base_r), "vs_0A": compare(r, zero),
                       "vs_best_current": {k: compare(r, cur[best[k]])["mean"][k] for k in best}}
        out[f"{v:g}"] = cell
    return out


RAMP = {"simulation.speed_profile": "points", "simulation.speed_profile_t_s": [0.0, 60.0],
        "simulation.speed_profile_kmh": [200.0, 350.0], "simulation.duration_s": 60.0}


def schedule_jumps(result, speed_m_s, grid_m_s, window_s: float = 0.01) -> dict:
    """The largest per-sample change of the damper force and of the coil current within ``window_s`` of each
    crossing of a grid speed, against the largest change elsewhere in the run (a bump at a grid point would
    stand out of the rest)."""
    dt = result.dt
    d_force = np.abs(np.diff(result.damper_force_n, axis=0)).max(axis=1)
    d_current = np.abs(np.diff(result.current_a, axis=0)).max(axis=1)
    near = np.zeros(d_force.size, dtype=bool)
    crossings = []
    w = int(round(window_s / dt))
    for g in grid_m_s:
        ks = np.flatnonzero((speed_m_s[:-1] < g) & (speed_m_s[1:] >= g))
        for k in ks:
            crossings.append((float(g * 3.6), float(k * dt)))
            near[max(0, k - w):k + w + 1] = True
    rest = ~near
    return {"crossings_kmh_t_s": crossings,
            "max_force_step_near_n": float(d_force[near].max()) if near.any() else 0.0,
            "max_force_step_elsewhere_n": float(d_force[rest].max()),
            "p999_force_step_n": float(np.percentile(d_force, 99.9)),
            "max_current_step_near_a": float(d_current[near].max()) if near.any() else 0.0,
            "max_current_step_elsewhere_a": float(d_current[rest].max()),
            "p999_current_step_a": float(np.percentile(d_current, 99.9))}


def ramp_run(base: RailmrParams, seed: int, chain: str = "hinf", overrides: dict | None = None):
    """``chain`` on the 200 -> 350 km/h ramp over 60 s (:data:`RAMP`); returns (result, speed m/s per sample)."""
    p = base.with_overrides({**RAMP, **(overrides or {})})
    res = run(p.plant, build_chain(chain, p), seed=seed)
    plant = Plant(p.plant, semi_active=True, seed=seed)
    speed = plant.speed_samples[plant.n_warmup:plant.n_warmup + res.t.size]
    return p, res, speed


def ramp_figure(res, speed, grid_kmh, path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    ax[0].plot(res.t, speed * 3.6, "k")
    ax[0].set_ylabel("speed km/h")
    for j, name in enumerate(("front", "rear")):
        ax[1].plot(res.t, res.damper_force_n[:, j] / 1e3, lw=0.4, label=name)
        ax[2].plot(res.t, res.current_a[:, j], lw=0.4, label=name)
    ax[1].set_ylabel("damper force kN")
    ax[2].set_ylabel("coil current A")
    ax[2].set_xlabel("t s")
    for a in ax:
        for g in grid_kmh:
            k = np.flatnonzero(speed * 3.6 >= g - 1e-9)
            if k.size and 0 < k[0] < speed.size - 1:
                a.axvline(res.t[k[0]], color="r", lw=0.8, ls="--")
    ax[1].legend(loc="upper right")
    ax[0].set_title("hinf, speed-scheduled, accelerating 200 -> 350 km/h in 60 s (grid speeds dashed)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def fmt(d: dict) -> str:
    m, s = d["mean"], d["sd"]
    return " / ".join(f"{m[k]:+.1f} ± {s[k]:.1f}" for k in CARBODY)


def markdown(res: dict, chains) -> str:
    rows = ["| speed km/h | chain | vs passive ÿc / φ̈c / θ̈c % | worst bogie/wheelset (mean RMS) | vs 0 A | "
            "vs best constant current (A per axis) |", "|---|---|---|---|---|---|"]
    for v, cell in res.items():
        z = cell["constant-0A"]["vs_passive"]
        rows.append(f"| {v} | constant-0A | {fmt(z)} | {z['worst']} {z['worst_pct']:+.1f} | - | - |")
        for c, rec in cell["constant"].items():
            rr = rec["vs_passive"]
            rows.append(f"| {v} | constant {c} A | {fmt(rr)} | {rr['worst']} {rr['worst_pct']:+.1f} | - | - |")
        best = cell["best_current_a"]
        for c in chains:
            r = cell[c]
            vb = r["vs_best_current"]
            rows.append(f"| {v} | **{c}** | {fmt(r['vs_passive'])} | {r['vs_passive']['worst']} "
                        f"{r['vs_passive']['worst_pct']:+.1f} | "
                        + " / ".join(f"{r['vs_0A']['mean'][k]:+.1f}" for k in CARBODY) + " | "
                        + (" / ".join(f"{vb[k]:+.1f} ({best[k]:g})" for k in CARBODY) if vb else "-") + " |")
    return "\n".join(rows)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("what", choices=("acceptance", "robust", "tune", "ramp", "bands"))
    ap.add_argument("--figure", default=None, help="ramp: the figure (.png)")
    ap.add_argument("--seeds", default=None, help="a:b (default 201:220; tune, bands: 21:24)")
    ap.add_argument("--speeds", default="200,250,300,350")
    ap.add_argument("--speed", type=float, default=300.0)
    ap.add_argument("--chains", default="hinf,hinf-unscheduled")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--no-currents", action="store_true", help="skip the constant-current references")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    seeds = seed_range(a.seeds or ("21:24" if a.what in ("tune", "bands") else "201:220"))
    over = {k: yaml.safe_load(v) for k, _, v in (s.partition("=") for s in a.set)}
    if a.duration is not None:
        over["simulation.duration_s"] = a.duration
    base = load_params(overrides=over or None)
    chains = a.chains.split(",")
    currents = () if a.no_currents else CURRENTS
    t0 = time.time()
    if a.what == "ramp":
        seed = seeds[0]
        p, res, speed = ramp_run(base, seed)
        grid = p.controller.schedule_speeds_kmh
        jumps = schedule_jumps(res, speed, [g / 3.6 for g in grid])
        if a.figure:
            ramp_figure(res, speed, grid, a.figure)
        print(json.dumps(jumps, indent=1))
        print(f"seed {seed}, {time.time() - t0:.0f} s")
        return
    if a.what == "bands":
        res = bands_study(base, a.speed, seeds, chains)
        head = " | ".join(f"{lo:g}-{hi:g} Hz" if np.isfinite(hi) else f"> {lo:g} Hz" for lo, hi in BANDS)
        for k, axis in enumerate(CARBODY):
            print(f"\n{axis} at {a.speed:g} km/h, band power (SI units squared), "
                  f"mean over seeds {seeds[0]}-{seeds[-1]}")
            print(f"| chain | RMS | {head} |\n|---|---|" + "---|" * len(BANDS))
            for c, pw in res.items():
                print(f"| {c} | {np.sqrt(pw[:, k].sum()):.4f} | " + " | ".join(f"{x:.2e}" for x in pw[:, k]) + " |")
        print(f"\n({time.time() - t0:.0f} s)")
        if a.json:
            bands_hz = [[lo, hi if np.isfinite(hi) else None] for lo, hi in BANDS]
            with open(a.json, "w") as f:
                json.dump({"seeds": seeds, "speed_kmh": a.speed, "bands_hz": bands_hz,
                           "axes": list(CARBODY), "power": {c: pw.tolist() for c, pw in res.items()}}, f, indent=1)
        return
    if a.what == "robust":
        res = {}
        for name, variation in ROBUST_CASES.items():
            res[name] = envelope(base, [a.speed], seeds, chains, currents, variation)[f"{a.speed:g}"]
            print(name, {c: fmt(res[name][c]["vs_passive"]) for c in chains}, f"({time.time() - t0:.0f} s)", flush=True)
        rows = ["| truth | chain | vs passive ÿc / φ̈c / θ̈c % | worst bogie/wheelset | vs 0 A |",
                "|---|---|---|---|---|"]
        for name, cell in res.items():
            for c in chains:
                r = cell[c]
                rows.append(f"| {name} | {c} | {fmt(r['vs_passive'])} | {r['vs_passive']['worst']} "
                            f"{r['vs_passive']['worst_pct']:+.1f} | "
                            + " / ".join(f"{r['vs_0A']['mean'][k]:+.1f}" for k in CARBODY) + " |")
        text = "\n".join(rows)
    else:
        res = {}
        for v in [float(v) for v in a.speeds.split(",")]:      # speed by speed: partial results show
            res.update(envelope(base, [v], seeds, chains, currents))
            print(markdown({f"{v:g}": res[f"{v:g}"]}, chains), f"\n({time.time() - t0:.0f} s)\n", flush=True)
        text = markdown(res, chains)
    print(text)
    print(f"\nseeds {seeds[0]}-{seeds[-1]}, {time.time() - t0:.0f} s", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"seeds": seeds, "overrides": {k: str(v) for k, v in over.items()}, "results": res}, f,
                      indent=1)


if __name__ == "__main__":
    main()
