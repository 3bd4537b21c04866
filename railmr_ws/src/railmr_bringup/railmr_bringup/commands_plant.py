"""``railmr modes``, ``railmr sim``, ``railmr track`` and ``railmr compare`` (in-process engine)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from railmr_loop.chains import build_chain
from railmr_loop.engine import run
from railmr_loop.kernels.components import BATCH_SEEDS, run_many
from railmr_loop.params import RailmrParams, load_params
from railmr_loop.results import PAPER_RMS, UNITS, aggregate, metrics, reduction_pct, write_json
from railmr_msgs_py.errors import RailmrUserError
from railmr_plant import analysis
from railmr_plant.measured_track import random_track_profile, write_track_csv
from railmr_plant.parameters import SPECTRA
from railmr_plant.track import generate_track, psd_check
from railmr_plant.vehicle import DOF_LABELS

from . import plots
from .compare import run_compare
from .study import run_study


def add_params_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", metavar="FILE", default=None,
                   help="ROS 2 params YAML; a partial file overlays the shipped railmr.yaml (default: that file)")
    p.add_argument("--set", action="append", default=[], metavar="NAME:=VALUE",
                   help="override one parameter, e.g. --set sensors.noise_m_s2:=0.02 (repeatable)")


def load_run_params(args, **simulation) -> RailmrParams:
    """The typed parameters of ``--params`` with the command line's ``simulation`` overrides
    (speed_kmh, duration_s, seed; ``None`` = not given)."""
    p = load_params(args.params, list(getattr(args, "set", None) or []))
    return p.with_overrides({f"simulation.{k}": v for k, v in simulation.items() if v is not None})


def register(sub) -> None:
    p = sub.add_parser("modes", help="modal analysis and critical (hunting) speed of the 17-DOF vehicle")
    add_params_arg(p)
    p.add_argument("--speed", type=float, default=None, metavar="KMH", help="speed in km/h (default: params)")
    p.add_argument("--semi-active", action="store_true", help="without the passive lateral dampers (C2y = 0)")
    p.add_argument("--json", metavar="FILE", help="write modes and critical speed as JSON")
    p.set_defaults(func=cmd_modes)

    p = sub.add_parser("sim", help="simulate one controller in-process (RMS / p2p of all 17 DOF)")
    add_params_arg(p)
    p.add_argument("--controller", default="passive", help="controller name (default: passive)")
    p.add_argument("--speed", type=float, default=None, metavar="KMH")
    p.add_argument("--duration", type=float, default=None, metavar="S")
    p.add_argument("--seed", type=int, default=None, help="track seed (default: params)")
    p.add_argument("--seeds", type=int, default=1, metavar="N", help="run N seeds (seed, seed+1, ...)")
    p.add_argument("--method", choices=("time", "frequency"), default="time",
                   help="time-domain run or the frequency-domain expected RMS (passive only)")
    p.add_argument("--json", metavar="FILE")
    p.add_argument("--plots", metavar="DIR", help="write PSD (Fig 17) and time-history (Fig 18) figures")
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser("compare", help="compare controllers over many seeds (Tables 3-4, Figs 17-22)")
    add_params_arg(p)
    p.add_argument("--controllers", default="passive,hinf,skyhook",
                   help="comma-separated controller names (passive is always run as the baseline)")
    p.add_argument("--seeds", type=int, default=20, metavar="N", help="seeds seed..seed+N-1")
    p.add_argument("--seed", type=int, default=1, help="first seed")
    p.add_argument("--speed", type=float, default=None, metavar="KMH")
    p.add_argument("--duration", type=float, default=None, metavar="S")
    p.add_argument("--jobs", type=int, default=0, help="worker processes (default: CPU count)")
    p.add_argument("--out", metavar="DIR", default="out/compare")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("study", help="the main job: passive vs semi-active study with a report")
    add_params_arg(p)
    p.add_argument("--out", metavar="DIR", default="out/study")
    p.add_argument("--seeds", type=int, default=20, metavar="N", help="seeds 1..N for the in-process tables")
    p.add_argument("--reproduction-doc", metavar="FILE", default=None,
                   help="also regenerate docs/reproduction.md (figures go to its figures/ folder)")
    p.add_argument("--graph", default="passive,hinf,observer-skyhook", metavar="LIST",
                   help="controllers to run through the ROS 2 graph (lock-step, recorded, reported); "
                        "'' = none (default: passive,hinf,observer-skyhook)")
    p.add_argument("--graph-duration", type=float, default=None, metavar="S",
                   help="simulated seconds of each graph run (default: params, 10 s)")
    p.add_argument("--compose", action="store_true", help="graph runs with all nodes in one process")
    p.add_argument("--compare", default="", metavar="LIST",
                   help="also compare these controllers in-process over the same seeds (Tables 3-4, "
                        "Figs 17-22) and put the table into the reproduction doc")
    p.set_defaults(func=cmd_study)

    p = sub.add_parser("track", help="generate track irregularities; PSD check and Figs 3-4")
    add_params_arg(p)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--length", type=float, default=100_000.0, metavar="M", help="track length for the PSD check")
    p.add_argument("--out", metavar="DIR", default="out/track", help="figure directory")
    p.add_argument("--json", metavar="FILE")
    p.add_argument("--csv", metavar="FILE", help="also write --csv-length m of this random track as a CSV in the "
                   "measured-track format (track.spectrum: measured, docs/track.md)")
    p.add_argument("--csv-length", type=float, default=3000.0, metavar="M")
    p.add_argument("--csv-spacing", type=float, default=0.25, metavar="M")
    p.set_defaults(func=cmd_track)


def cmd_modes(args) -> int:
    pp = load_run_params(args, speed_kmh=args.speed).plant
    c2y = 0.0 if args.semi_active else None
    modes = analysis.modes(pp.vehicle, pp.simulation.speed_m_s, c2y=c2y)
    v_crit, unstable = analysis.critical_speed(pp.vehicle, c2y=c2y)
    print(f"17-DOF vehicle at {pp.simulation.speed_kmh:g} km/h"
          f"{' (semi-active: C2y = 0)' if args.semi_active else ''}: {len(modes)} modes")
    print(f"{'#':>3} {'freq [Hz]':>10} {'zeta':>8}  dominant DOF")
    for i, m in enumerate(modes, 1):
        kind = "" if m.eigenvalue.imag > 1e-9 else "  (real: corner frequency)"
        print(f"{i:3d} {m.freq_hz:10.3f} {m.zeta:8.3f}  {m.dominant:6s} {DOF_LABELS[m.dominant]}{kind}")
    if v_crit is None:
        print("critical speed: none below 1500 km/h")
    else:
        print(f"critical (hunting) speed: {v_crit:.1f} km/h — unstable mode {unstable.freq_hz:.3f} Hz, "
              f"dominant {unstable.dominant} ({DOF_LABELS[unstable.dominant]})")
    if args.json:
        write_json(args.json, {
            "speed_kmh": pp.simulation.speed_kmh,
            "modes": [{"freq_hz": m.freq_hz, "zeta": m.zeta, "dominant": m.dominant,
                       "eigenvalue": [m.eigenvalue.real, m.eigenvalue.imag]} for m in modes],
            "critical_speed_kmh": v_crit,
            "critical_mode": None if unstable is None else {
                "freq_hz": unstable.freq_hz, "dominant": unstable.dominant}})
    return 0


def _progress(total: int, desc: str):
    return tqdm(total=total, desc=desc, unit="run", disable=not sys.stderr.isatty() or total < 2)


def cmd_sim(args) -> int:
    params = load_run_params(args, speed_kmh=args.speed, duration_s=args.duration, seed=args.seed)
    pp = params.plant
    seed0 = pp.simulation.seed
    doc = {"controller": args.controller, "method": args.method, "speed_kmh": pp.simulation.speed_kmh,
           "duration_s": pp.simulation.duration_s, "control_period_s": pp.simulation.control_period_s,
           "seed": seed0, "track": {"spectrum": pp.track.spectrum, "psd_convention": pp.track.psd_convention}}
    if args.method == "frequency":
        if args.controller != "passive":
            raise RailmrUserError("--method frequency is the linear passive vehicle only (--controller passive)")
        doc["rms"] = analysis.frequency_response_rms(pp.vehicle, pp.track, pp.simulation.speed_m_s,
                                            dt=pp.simulation.control_period_s)
        doc["p2p"] = {k: None for k in doc["rms"]}  # no peak-to-peak from a spectrum
        doc["note"] = "expected (stationary) RMS from H(jw) and the track PSDs; p2p is not defined"
        _print_table(doc, None)
    else:
        seeds = list(range(seed0, seed0 + args.seeds))
        runs, base_runs, per_seed = [], [], []
        # one chain for every seed (the engine resets it per run); a kernel chain runs the seeds batched
        # (railmr_loop.kernels.components.run_many: equal to seed by seed to ~1e-11 relative)
        chain = build_chain(args.controller, params)
        base = build_chain("passive", params) if args.controller != "passive" else None
        with _progress(len(seeds), f"sim {args.controller}") as bar:
            for lo in range(0, len(seeds), BATCH_SEEDS):
                part = seeds[lo:lo + BATCH_SEEDS]
                for s, r in zip(part, run_many(pp, chain, part)):
                    m = metrics(r.accelerations)
                    if base is not None:
                        b = run(pp, base, seed=s)
                        base_runs.append(b)
                        bm = metrics(b.accelerations)
                        m["reduction_pct"] = {"rms": reduction_pct(m["rms"], bm["rms"]),
                                              "p2p": reduction_pct(m["p2p"], bm["p2p"])}
                        m["passive"] = bm
                    runs.append(r)
                    per_seed.append(m)
                    bar.update()
        if len(seeds) == 1:
            doc.update(per_seed[0])
            if args.controller != "passive":
                doc["time_series"] = _time_series(runs[0])
        else:
            flat = [{"rms": m["rms"], "p2p": m["p2p"]} for m in per_seed]
            doc.update(aggregate(flat))
            doc["seeds"] = seeds
            doc["per_seed"] = per_seed
            if args.controller != "passive":
                red = [{"rms": m["reduction_pct"]["rms"], "p2p": m["reduction_pct"]["p2p"]} for m in per_seed]
                agg = aggregate(red)
                doc["reduction_pct"] = {"rms": agg["rms"], "p2p": agg["p2p"],
                                        "rms_sd": agg["rms_sd"], "p2p_sd": agg["p2p_sd"]}
        _print_table(doc, len(seeds))
        if args.plots:
            out = Path(args.plots)
            sets = {args.controller: runs}
            if base_runs:
                sets = {"passive": base_runs, args.controller: runs}
            for key, (dofs, title) in plots.FIGS.items():
                plots.plot_psds(sets, dofs, title, out / f"psd_{key}.png")
            plots.plot_time_histories({k: v[0] for k, v in sets.items()}, ("yc", "phic", "thc"),
                                      f"Car-body accelerations, seed {seeds[0]} (cf. paper Fig. 18)",
                                      out / "time_carbody.png")
            if args.controller != "passive":
                plots.plot_damper_tracking(runs[0], out / "damper_tracking.png")
            print(f"figures in {out}/")
    if args.json:
        write_json(args.json, doc)
    return 0


def _time_series(r, every: int = 10) -> dict:
    """Down-sampled series for Figs 19-20 (every 10th sample = 100 Hz by default)."""
    sl = slice(None, None, every)
    return {"t": r.t[sl].tolist(),
            "desired_force_n": r.desired_force_n[sl].tolist(), "damper_force_n": r.damper_force_n[sl].tolist(),
            "active_force_n": r.active_force_n[sl].tolist(), "current_a": r.current_a[sl].tolist(),
            "carbody_accel": r.accelerations[sl, :3].tolist()}


def _print_table(doc: dict, n_seeds: int | None) -> None:
    paper = PAPER_RMS["passive" if doc["controller"] == "passive" else "semi-active"]
    sd = doc.get("rms_sd")
    red = doc.get("reduction_pct", {}).get("rms") if isinstance(doc.get("reduction_pct"), dict) else None
    head = f"{doc['controller']} at {doc['speed_kmh']:g} km/h, {doc['method']} domain"
    if n_seeds:
        head += f", {n_seeds} seed(s) from {doc['seed']}"
    print(head)
    print(f"{'DOF':7s} {'RMS':>10s} {'± sd':>8s} {'p2p':>9s} {'paper RMS':>10s} {'red. %':>7s}  unit")
    for k, v in doc["rms"].items():
        p2p = doc["p2p"].get(k)
        print(f"{k:7s} {v:10.4f} {'' if not sd else f'{sd[k]:8.4f}':>8s} "
              f"{'' if p2p is None else f'{p2p:9.4f}':>9s} {paper.get(k, float('nan')):10.4f} "
              f"{'' if red is None else f'{red[k]:7.1f}':>7s}  {UNITS[k]}  {DOF_LABELS[k]}")


def cmd_compare(args) -> int:
    params = load_run_params(args, speed_kmh=args.speed, duration_s=args.duration)
    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    seeds = list(range(args.seed, args.seed + args.seeds))
    out = Path(args.out)
    summary = run_compare(params, names, seeds, out, jobs=args.jobs or None)
    print(f"table: {out / 'compare.md'}; summary: {out / 'summary.json'}; figures in {out}/")
    return 0 if summary else 1


def cmd_study(args) -> int:
    params = load_run_params(args)
    out = Path(args.out)
    doc = Path(args.reproduction_doc) if args.reproduction_doc else None
    compare = [c.strip() for c in args.compare.split(",") if c.strip()]
    cmd = "railmr study" + (f" --reproduction-doc {args.reproduction_doc}" if doc else "") + \
        (f" --compare {','.join(compare)}" if compare else "") + \
        (f" --graph '{args.graph}'" if args.graph != "passive,hinf,observer-skyhook" else "")
    graph = [c.strip() for c in args.graph.split(",") if c.strip()]
    study = run_study(params, out, list(range(1, args.seeds + 1)), doc_path=doc, command=cmd,
                      graph_controllers=graph, params_file=args.params, graph_duration=args.graph_duration,
                      compose=args.compose, compare_controllers=compare)
    print(f"in-process passive tables: {out / 'report.md'}" + (f"; regenerated {doc}" if doc else ""))
    if "report" in study:
        print(f"report of the recorded ROS graph runs ({', '.join(graph)}): {study['report']['html']}")
    return 0


def cmd_track(args) -> int:
    pp = load_run_params(args).plant
    if pp.track.measured:
        raise RailmrUserError("railmr track generates random tracks: set track.spectrum to one of "
                              f"{', '.join(k for k in SPECTRA)} (a measured track is used as it is)")
    chk = psd_check(pp.vehicle, pp.track, seed=args.seed, length_m=args.length)
    sim = pp.simulation
    n = sim.n_steps
    ti = generate_track(pp.vehicle, pp.track, sim.speed_m_s, sim.control_period_s, n, args.seed)
    out = Path(args.out)
    plots.plot_track(ti.t, ti.alignment, chk.wavenumber, chk.alignment_sim, chk.alignment_analytic,
                     "lateral alignment y_a", "m", out / "track_alignment.png",
                     f"Lateral alignment at {sim.speed_kmh:g} km/h (cf. paper Fig. 3)")
    plots.plot_track(ti.t, ti.cross_level, chk.wavenumber, chk.cross_level_sim, chk.cross_level_analytic,
                     "cross-level θ_cl", "rad", out / "track_cross_level.png",
                     f"Cross-level at {sim.speed_kmh:g} km/h (cf. paper Fig. 4)")
    print(f"track: spectrum={pp.track.spectrum}, psd_convention={pp.track.psd_convention}")
    print(f"PSD check over {chk.band_rad_m[0]}-{chk.band_rad_m[1]} rad/m on {chk.length_m / 1e3:g} km: "
          f"max |Welch/analytic - 1| alignment {100 * chk.max_rel_error_alignment:.1f} %, "
          f"cross-level {100 * chk.max_rel_error_cross_level:.1f} %")
    print(f"10 s series: alignment RMS {1e3 * np.std(ti.alignment):.2f} mm, "
          f"cross-level RMS {1e3 * np.std(ti.cross_level):.3f} mrad; figures in {out}/")
    if args.csv:
        s, a, c = random_track_profile(pp.vehicle, pp.track, args.csv_length, args.csv_spacing, args.seed)
        path = write_track_csv(args.csv, s, a, c, comment=(
            f"railmr track: random track, spectrum {pp.track.spectrum}, psd_convention {pp.track.psd_convention}, "
            f"seed {args.seed}"))
        print(f"wrote {s[-1]:g} m of track at {args.csv_spacing:g} m spacing to {path}")
    if args.json:
        write_json(args.json, {"max_rel_error_alignment": chk.max_rel_error_alignment,
                               "max_rel_error_cross_level": chk.max_rel_error_cross_level,
                               "band_rad_m": list(chk.band_rad_m), "length_m": chk.length_m})
    return 0


