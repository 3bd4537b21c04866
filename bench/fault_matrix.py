"""The fault matrix of docs/reliability.md (issue 16): every fault, in lock-step and in real time at 1 kHz.

Per fault (``--controller``, default ``hinf-unscheduled``, 300 km/h, seed 1, no warm-up, the fault from ``t = 3 s`` for 1 s (a gap 200 ms), run
``6 s``):

* **lock-step**: ``railmr_loop.fault_tolerance.run_with_faults`` (the engine with the lock-step graph's
  injection, stamp guard, monitor and fail-safe; ``tests/reliability/test_rel_sensor_faults.py`` checks
  the lock-step graph against it);
* **real time**: ``railmr launch --mode realtime --faults F --record BAG --npz N``; the monitor's events
  from the system controller's last ``/diagnostics`` in the bag, the car body from the plant's series,
  what the recorder kept from the bag (messages per loop topic against the plant's periods).

Detection: the first event of the target after the fault's first effective sample (a clipped sample
for ``saturate``), ms; recovery: the target's ``recovered`` after the fault's end, ms. Car-body RMS
(ÿc, φ̈c, θ̈c) over the fault window against passive and against the fail-safe current (0.5 A held
over the same window) of the same seed.

    python bench/fault_matrix.py --out out/fault_matrix.json [--only lockstep|realtime] [--faults a,b] [--compose]
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

T0, D, DUR = 3.0, 1.0, 6.0
#: the chain under test (``--controller``); the tables of docs/reliability.md name theirs
CONTROLLER = "hinf-unscheduled"

FAULTS = {   # name -> (kind, target, value, duration)
    "stuck carbody_front": ("stuck", "carbody_front", None, D),
    "stuck bogie_front": ("stuck", "bogie_front", None, D),
    "saturate 0.3 carbody_rear": ("saturate", "carbody_rear", 0.3, D),
    "saturate 1.0 bogie_rear": ("saturate", "bogie_rear", 1.0, D),
    "noise 0.05 carbody_front": ("noise", "carbody_front", 0.05, D),
    "noise 0.1 bogie_front": ("noise", "bogie_front", 0.1, D),
    "bias 0.1 carbody_rear": ("bias", "carbody_rear", 0.1, D),
    "bias 0.3 bogie_rear": ("bias", "bogie_rear", 0.3, D),
    "bias 0.1 bogie_rear": ("bias", "bogie_rear", 0.1, D),
    "drop 1% carbody_front": ("drop", "carbody_front", 0.01, D),
    "drop 10% bogie_front": ("drop", "bogie_front", 0.1, D),
    "gap 200 ms carbody_rear": ("drop", "carbody_rear", 1.0, 0.2),
    "duplicate bogie_rear": ("duplicate", "bogie_rear", None, D),
    "reorder carbody_front": ("reorder", "carbody_front", None, D),
    "stamp_back bogie_front": ("stamp_back", "bogie_front", 2.0, D),
    "coil_open damper_front": ("coil_open", "damper_front", None, D),
    "driver_lag 50 ms damper_rear": ("driver_lag", "damper_rear", 0.05, D),
    "stall system_controller 100 ms": ("stall", "system_controller", None, 0.1),
    "stall damper_controller 200 ms": ("stall", "damper_controller", None, 0.2),
    "stall mr_damper 50 ms": ("stall", "mr_damper", None, 0.05),
}


def script_doc(name: str) -> dict:
    kind, target, value, dur = FAULTS[name]
    f = {"kind": kind, "target": target, "t_s": T0, "duration_s": dur}
    if value is not None:
        f["value"] = value
    return {"seed": 1, "faults": [f]}


def params(**overrides):
    from railmr_loop.params import load_params
    return load_params(None, {"simulation.duration_s": DUR, "simulation.warmup_s": 0.0, "simulation.seed": 1,
                              **overrides})


def window(t: np.ndarray, dur: float) -> np.ndarray:
    return (t >= T0) & (t < T0 + dur)


def rms3(acc: np.ndarray, w: np.ndarray) -> list[float]:
    return [float(v) for v in np.sqrt(np.mean(acc[w, :3] ** 2, axis=0))]


def references() -> dict:
    """Car-body series of passive and of the fail-safe current (two accelerometers stuck from t = 0: the
    monitor asks for the fail-safe from its arming, 1 s, on) on the same seed."""
    from railmr_loop.chains import build_chain
    from railmr_loop.engine import run
    from railmr_loop.fault_tolerance import run_with_faults
    from railmr_msgs_py import faults as F
    p = params()
    passive = run(p.plant, build_chain("passive", p), seed=1)
    both = F.fault_script_from([{"kind": "stuck", "target": s, "t_s": 0.0, "duration_s": DUR}
                                for s in ("carbody_front", "carbody_rear")])
    fs, log = run_with_faults(p, build_chain("hinf-unscheduled", p), both, seed=1)
    assert log["failsafe"][int(1.1e3):].all()
    fault_free, _ = run_with_faults(p, build_chain(CONTROLLER, p), F.FaultScript(), seed=1)
    return {"t": passive.t, "passive": passive.accelerations, "failsafe": fs.accelerations,
            "hinf": fault_free.accelerations}


def onset_s(name: str, t: np.ndarray, accelerometers: np.ndarray, ds: int) -> float:
    kind, target, value, dur = FAULTS[name]
    if kind != "saturate":
        return T0
    from railmr_msgs_py.topics import ACCELEROMETERS
    seen = np.concatenate([np.zeros(ds), accelerometers[:-ds or None, ACCELEROMETERS.index(target)]])
    k = np.flatnonzero(window(t, dur) & (np.abs(seen) > value))
    return float(t[k[0]]) if k.size else T0


def summarize(name: str, events: list, t, acc, accelerometers, ref: dict, ds: int, failsafe_s=None,
              unmonitored=None) -> dict:
    kind, target, value, dur = FAULTS[name]
    start = onset_s(name, t, accelerometers, ds)
    mine = [(float(te), s, w) for te, s, w in events]
    det = next(((te, w) for te, s, w in mine if s == target and te >= start - 0.0015 and w != "recovered"), None)
    others = sorted({s for te, s, w in mine if s != target and te >= T0 - 0.01})
    rec = next((te for te, s, w in mine if s == target and w == "recovered" and te >= T0 + dur), None)
    w = window(t, dur)
    out = {"fault": name, "detected_ms": None if det is None else round((det[0] - start) * 1e3, 1),
           "detection": None if det is None else det[1], "other_sensors_flagged": others,
           "recovered_ms_after_end": None if rec is None else round((rec - T0 - dur) * 1e3, 1),
           "rms": rms3(acc, w), "rms_passive": rms3(ref["passive"], w), "rms_failsafe": rms3(ref["failsafe"], w),
           "rms_fault_free": rms3(ref["hinf"], w), "onset_s": start}
    out["vs_passive_pct"] = [round(100 * (a / b - 1), 1) for a, b in zip(out["rms"], out["rms_passive"])]
    out["vs_failsafe_pct"] = [round(100 * (a / b - 1), 1) for a, b in zip(out["rms"], out["rms_failsafe"])]
    out["no_worse_than_failsafe"] = all(a <= b for a, b in zip(out["rms"], out["rms_failsafe"]))
    if failsafe_s is not None:
        out["failsafe_s"] = failsafe_s
    if unmonitored is not None:                  # the same chain and fault with reliability.monitor off
        out["rms_unmonitored"] = rms3(unmonitored, w)
        out["vs_unmonitored_pct"] = [round(100 * (a / b - 1), 1) for a, b in zip(out["rms"], out["rms_unmonitored"])]
    return out


def lockstep(names, ref) -> list[dict]:
    from railmr_loop.chains import build_chain
    from railmr_loop.fault_tolerance import run_with_faults
    from railmr_msgs_py import faults as F
    p = params()
    chain = build_chain(CONTROLLER, p)
    p_off = params(**{"reliability.monitor": False})
    chain_off = build_chain(CONTROLLER, p_off)
    rows = []
    for name in names:
        if FAULTS[name][0] == "stall":
            rows.append({"fault": name, "lockstep": "n/a: sim time waits for the stopped node (same numbers)"})
            continue
        res, log = run_with_faults(p, chain, F.fault_script_from(script_doc(name)), seed=1)
        off, _ = run_with_faults(p_off, chain_off, F.fault_script_from(script_doc(name)), seed=1)
        row = summarize(name, log["events"] + log.get("coil_events", []), res.t, res.accelerations, res.accelerometers, ref,
                        chain.sensing_delay_steps, failsafe_s=float(log["failsafe"].sum() * 1e-3),
                        unmonitored=off.accelerations)
        row["current_finite_in_range"] = bool(np.all(np.isfinite(res.current_a)) and res.current_a.min() >= 0
                                              and res.current_a.max() <= 1.2)
        rows.append(row)
        print("lockstep", json.dumps(row), flush=True)
    return rows


def _diag_from_bag(bag: Path) -> tuple[dict, dict]:
    from railmr_bringup import bag as B
    from railmr_msgs_py import topics as T
    from railmr_msgs_py.cdr import decode_current
    diag, counts, levels, currents = {}, {}, {}, []
    loop = {t.name for t in T.ALL_TOPICS if t.qos == T.DATA and t not in (T.DESIRED_FORCE, T.PLANT_STATE)}
    for topic, typ, _t, data in B.iter_messages(bag):
        if topic == T.DIAGNOSTICS.name:
            for st in B.decode(typ, data).status:
                diag[st.name] = {kv.key: kv.value for kv in st.values}
                levels.setdefault(st.name, set()).add(int(st.level[0]))
        elif topic in loop:
            counts[topic] = counts.get(topic, 0) + 1
            if topic == T.CURRENT_COMMAND.name:
                currents.append(decode_current(data)[1])
    return diag, {"counts": counts, "levels": {k: sorted(v) for k, v in levels.items()},
                  "currents": np.array(currents).reshape(-1, 2)}


def _events(text: str) -> list:
    out = []
    for part in (text or "").split(" | "):
        if not part.strip():
            continue
        t, rest = part.split(" ", 1)
        sensor, what = rest.split(": ", 1)
        out.append((float(t), sensor, what))
    return out


def realtime(names, ref, railmr: str, compose: bool = False) -> list[dict]:
    rows = []
    for name in names:
        if compose and FAULTS[name][0] == "stall":
            continue                         # a stall stops one node's process: not with --compose
        tmp = Path(tempfile.mkdtemp(prefix="railmr_fm_"))
        script = tmp / "f.yaml"
        import yaml
        script.write_text(yaml.safe_dump(script_doc(name)))
        bag, npz = tmp / "bag", tmp / "run.npz"
        cmd = [railmr, "launch", "--mode", "realtime", "--controller", CONTROLLER, "--duration", str(DUR), "--seed", "1",
               "--faults", str(script), "--record", str(bag), "--npz", str(npz), "--quiet-nodes",
               "--ready-timeout", "120", "--set", "simulation.warmup_s:=0.0"] + (["--compose"] if compose else [])
        t0 = time.monotonic()
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        row: dict = {"fault": name, "launch_rc": p.returncode, "wall_s": round(time.monotonic() - t0, 1),
                     "compose": compose}
        m = re.search(r"deadline misses ([0-9.]+) %", p.stderr)
        row["deadline_miss_pct"] = float(m.group(1)) if m else None
        if p.returncode != 0 or not npz.exists():
            row["error"] = p.stderr[-1500:]
            rows.append(row)
            print("realtime", json.dumps(row), flush=True)
            continue
        diag, bag_info = _diag_from_bag(bag)
        sc = diag.get("railmr/system_controller", {})
        with np.load(npz) as z:
            acc, sens = z["accelerations"], z["accelerometers"]
        t = 1e-3 * np.arange(len(acc))
        cur = bag_info["currents"]
        ds = 25
        dc = diag.get("railmr/damper_controller", {})
        row.update(summarize(name, _events(sc.get("monitor_events", "")) + _events(dc.get("coil_events", "")),
                             t, acc, sens, ref, ds))
        n = len(t)
        row["recorder"] = {k: v for k, v in bag_info["counts"].items()}
        row["recorder_complete_min_pct"] = round(100 * min(bag_info["counts"].values()) / n, 2) if n else None
        row["diag_levels_system_controller"] = bag_info["levels"].get("railmr/system_controller")
        md = diag.get("railmr/mr_damper", {})
        row["damper_controller"] = {k: dc.get(k) for k in ("watchdog_trips", "failsafe_commands",
                                                           "failsafe_requested_commands", "commands_superseded")}
        row["mr_damper"] = {k: md.get(k) for k in ("watchdog_trips", "failsafe_samples", "commands_missing")}
        row["system_controller"] = {k: sc.get(k) for k in ("failsafe_requests", "periods_backfilled", "late_samples",
                                                            "coil_reports", "coil_reports_late", "coil_reports_used")}
        stalls = [ln for ln in p.stderr.splitlines() if "stalled" in ln]
        row["stall_log"] = stalls
        if cur.size:
            row["current_finite_in_range"] = bool(np.all(np.isfinite(cur)) and cur.min() >= 0 and cur.max() <= 1.2)
        rows.append(row)
        print("realtime", json.dumps(row), flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--only", choices=("lockstep", "realtime"), default=None)
    ap.add_argument("--faults", default=None, help="comma-separated names (default: all)")
    ap.add_argument("--railmr", default=os.path.join(os.path.dirname(sys.executable), "railmr"))
    ap.add_argument("--compose", action="store_true", help="real time: every node in one process (no stalls)")
    ap.add_argument("--controller", default=CONTROLLER, help=f"the chain (default {CONTROLLER})")
    args = ap.parse_args(argv)
    globals()["CONTROLLER"] = args.controller
    names = [n.strip() for n in args.faults.split(",")] if args.faults else list(FAULTS)
    ref = references()
    out = {"T0_s": T0, "duration_s": DUR, "machine": os.uname().nodename, "cpus": os.cpu_count(),
           "controller": CONTROLLER}
    if args.only in (None, "lockstep"):
        out["lockstep"] = lockstep(names, ref)
    if args.only in (None, "realtime"):
        out["realtime"] = realtime(names, ref, args.railmr, compose=args.compose)
    Path(args.out).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
