"""What the sensor monitor costs the real-time loop (issue 16): `hinf` at 1 kHz with the virtual plant, with
the monitor (the default since it runs on the speed-scheduled `hinf`) and without it
(``reliability.monitor:=false``), each layout, interleaved in one invocation.

    .venv/bin/python bench/monitor_cost.py [--seconds 60] [--repeats 1] [--json FILE]

Per run: the plant's deadline-miss fraction, period error p99 and the car-body RMS reduction against passive
(the monitor's events are not read: a run with `--record` and its bag's /diagnostics give them).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

RAILMR = str(Path(sys.executable).parent / "railmr")


def launch(seconds: float, compose: bool, monitor: bool) -> dict:
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "run.json"
        cmd = [RAILMR, "launch", "--mode", "realtime", "--controller", "hinf", "--duration", str(seconds),
               "--json", str(out), "--quiet-nodes", "--set", "simulation.warmup_s:=0.0"]
        if compose:
            cmd.append("--compose")
        if not monitor:
            cmd += ["--set", "reliability.monitor:=false"]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds * 4 + 180)
        if p.returncode != 0:
            raise RuntimeError(f"launch failed ({p.returncode}): {p.stderr[-2000:]}")
        doc = json.loads(out.read_text())
    pl = doc["graph"]["plant"]
    red = doc.get("reduction_pct", {}).get("rms", {})
    return {"deadline_miss_fraction": pl.get("deadline_miss_fraction"), "period_error_ms.p99": pl.get("period_error_ms.p99"),
            "steps": pl.get("steps"), "reduction": [red.get(k) for k in ("yc", "phic", "thc")]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    rows: dict[str, list] = {}
    print(f"load average before: {os.getloadavg()}", flush=True)
    for _ in range(args.repeats):
        for compose in (True, False):
            for monitor in (True, False):
                key = f"{'composed' if compose else 'processes'} / monitor {'on' if monitor else 'off'}"
                r = launch(args.seconds, compose, monitor)
                rows.setdefault(key, []).append(r)
                print(key, json.dumps(r), flush=True)
    print(f"load average after: {os.getloadavg()}", flush=True)
    for key, runs in rows.items():
        miss = statistics.median(r["deadline_miss_fraction"] for r in runs)
        print(f"| {key} | {100 * miss:.3f} % | {' / '.join(f'{x:+.1f}' for x in runs[-1]['reduction'])} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
