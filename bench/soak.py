"""Real-time soak: `hinf` with the virtual plant at 1 kHz for a long run, recorded.

Starts ``railmr launch --mode realtime --controller hinf --duration S --record DIR [--compose]`` and,
while it runs, samples the resident memory (RSS) of every node process every few seconds. At the
end it reads the plant's and the damper controller's last ``/diagnostics`` from the bag (deadline
misses, period error and tick lateness percentiles, watchdog trips / fail-safe commands, rejected
inputs; the watchdog trips up to the plant's final diagnostics apart from the one its end causes) and
checks the recording (every sample stamp of the loop topics present once; the
recorder's own ``missing_samples``).

    python bench/soak.py --seconds 600 --out out/soak.json [--compose | --split]

``--split`` is the HIL layout: the virtual hardware (plant and MR dampers) composed in one ``railmr launch
--compose --nodes plant,mr_damper`` (with the recorder), the controller side in a second launch, each of its three
nodes its own process, as a bench runs them against real hardware.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of ``pid`` so far (/proc/PID/stat, all its threads)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _children(pid: int) -> list[int]:
    try:
        out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    except OSError:
        return []
    return [int(x) for x in out.split()]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--controller", default="hinf")
    layout = ap.add_mutually_exclusive_group()
    layout.add_argument("--compose", action="store_true", help="every node in one process")
    layout.add_argument("--split", action="store_true",
                        help="plant and MR dampers in one process, the controller side each its own")
    ap.add_argument("--sample-every", type=float, default=5.0, help="RSS sampling period, s")
    ap.add_argument("--set", action="append", default=[], metavar="KEY:=VALUE",
                    help="a parameter override for every launch (as railmr launch --set)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--keep-bag", default=None, help="keep the bag in this directory")
    ap.add_argument("--railmr", default=os.path.join(os.path.dirname(sys.executable), "railmr"))
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from railmr_bringup import bag as B
    from railmr_msgs_py import topics as T
    from railmr_msgs_py.process import PipeReader

    tmp = Path(tempfile.mkdtemp(prefix="railmr_soak_"))
    bag = Path(args.keep_bag) if args.keep_bag else tmp / "bag"
    launch = [args.railmr, "launch", "--mode", "realtime", "--controller", args.controller, "--quiet-nodes",
              "--ready-timeout", "120", "--set", "simulation.warmup_s:=0.0"]
    for kv in args.set:
        launch += ["--set", kv]
    cmd = launch + ["--duration", str(args.seconds), "--record", str(bag)]
    if args.compose:
        cmd.append("--compose")
    controller_side = None
    if args.split:
        cmd += ["--compose", "--nodes", "plant,mr_damper"]
        # the controller side first (it waits for the hardware's topics); it runs on for a while after the plant
        # has finished, and is stopped then
        controller_side = subprocess.Popen(
            launch + ["--duration", str(args.seconds + 120.0), "--nodes", "sensor_delay,system_controller,damper_controller"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(3.0)
    t_start = time.monotonic()
    p = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    rss: dict[int, list] = {}
    cpu_seen: dict[int, tuple] = {}      # pid -> ((t, cpu s) first seen, (t, cpu s) last seen)
    names: dict[int, str] = {}
    launch_log = PipeReader(p.stderr)
    try:
        next_sample = time.monotonic()
        while p.poll() is None:
            now = time.monotonic()
            if now >= next_sample:
                next_sample = now + args.sample_every
                for pid in _children(p.pid) + (_children(controller_side.pid) if controller_side else []):
                    kb = _rss_kb(pid)
                    if kb is None:
                        continue
                    if pid not in names:
                        try:
                            names[pid] = Path(f"/proc/{pid}/comm").read_text().strip()
                        except OSError:
                            names[pid] = str(pid)
                    rss.setdefault(pid, []).append((now - t_start, kb))
                    cpu = _cpu_s(pid)
                    if cpu is not None:
                        cpu_seen[pid] = (cpu_seen[pid][0] if pid in cpu_seen else (now, cpu), (now, cpu))
            time.sleep(0.2)
    finally:
        if p.poll() is None:
            p.kill()
        if controller_side is not None and controller_side.poll() is None:
            controller_side.terminate()
            try:
                controller_side.wait(30)
            except subprocess.TimeoutExpired:
                controller_side.kill()
    err = launch_log.text()
    result: dict = {"controller": args.controller, "compose": args.compose, "split": args.split, "seconds": args.seconds,
                    "set": list(args.set),
                    "launch_rc": p.returncode, "wall_s": time.monotonic() - t_start}
    m = re.search(r"deadline misses ([0-9.]+) %", err)
    result["launch_deadline_miss_pct"] = float(m.group(1)) if m else None
    # (the launch asks for no result file, so the plant keeps no run record: its memory must stay flat)
    # memory: growth from the first sample after 60 s of running (imports, caches, DDS discovery) to the end
    mem = {}
    for pid, series in rss.items():
        steady = [kb for t, kb in series if t >= min(60.0, 0.3 * args.seconds)] or [kb for _, kb in series]
        mem[f"{names[pid]}[{pid}]"] = {"first_mb": series[0][1] / 1024, "steady_start_mb": steady[0] / 1024,
                                      "end_mb": series[-1][1] / 1024,
                                      "growth_mb": (steady[-1] - steady[0]) / 1024, "samples": len(series),
                                      # (t s, MB) about every 30 s: a steady leak is a slope, a warm-up a step
                                      "series_mb": [(round(t, 1), round(kb / 1024, 2)) for t, kb in
                                                    series[::max(1, int(30 / args.sample_every))]]}
    result["rss"] = mem
    # CPU: the share of one core each process took between its first and last sample (where the 2 cores go)
    result["cpu_core_fraction"] = {f"{names[pid]}[{pid}]": round((c1 - c0) / (t1 - t0), 3)
                                   for pid, ((t0, c0), (t1, c1)) in cpu_seen.items() if t1 > t0}
    result["rss_growth_max_mb"] = max((v["growth_mb"] for v in mem.values()), default=None)
    # the bag: last diagnostics of each node, completeness of the loop topics
    diag: dict = {}
    stamps: dict[str, list] = {}
    loop = {t.name for t in T.ALL_TOPICS if t.qos == T.DATA and t not in (T.DESIRED_FORCE, T.PLANT_STATE)}
    trips_at_end = None      # the watchdogs' trips as of the plant's final diagnostics (done=True)

    def trips(d):
        return sum(int(d.get(f"railmr/{r}", {}).get("watchdog_trips", 0) or 0) for r in ("damper_controller",
                                                                                        "mr_damper"))
    try:
        for topic, typ, _t, data in B.iter_messages(bag):
            if topic == T.DIAGNOSTICS.name:
                for st in B.decode(typ, data).status:
                    diag[st.name] = {kv.key: kv.value for kv in st.values} | {"_level": int(st.level[0]),
                                                                             "_message": st.message}
                    if st.name == "railmr/plant" and trips_at_end is None and diag[st.name].get("done") == "True":
                        trips_at_end = trips(diag)
            elif topic in loop:
                stamps.setdefault(topic, []).append(B.cdr_stamp_ns(data))
    except Exception as exc:  # noqa: BLE001 - reported, not raised
        result["bag_error"] = repr(exc)
    result["diagnostics"] = diag
    plant_n = int(diag.get("railmr/plant", {}).get("steps", 0) or 0)
    complete = {}
    for topic, s in stamps.items():
        complete[topic] = {"messages": len(s), "unique": len(set(s))}
    result["bag_topics"] = complete
    result["plant_steps"] = plant_n
    rec = diag.get("railmr/recorder", {})
    result["recorder_missing_samples"] = int(rec.get("missing_samples", 0) or 0)
    dc = diag.get("railmr/damper_controller", {})
    result["watchdog_trips"] = trips(diag)
    # after the plant's last period the sensors stop and the damper controller's watchdog goes fail-safe, as
    # it must on a bench: that trip is the run's end, not a false alarm (the nodes' diagnostics say when)
    result["watchdog_trips_during_run"] = trips_at_end
    result["failsafe_commands"] = int(dc.get("failsafe_commands", 0) or 0)
    result["launch_stderr_tail"] = err[-3000:]
    with open(args.out, "w") as fh:
        json.dump(result, fh, indent=1)
    shutil.rmtree(tmp, ignore_errors=True)
    return 0 if p.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
