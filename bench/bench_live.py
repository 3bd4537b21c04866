"""Live-view benchmark: ``bench(repeats) -> list[str]`` (markdown for BENCHMARKS.md).

A recorded lock-step graph (``railmr launch --controller test-linear --record``, every node its own
process) run four ways, interleaved, ``repeats`` times each: without ``--live``; with ``--live`` and no
viewer; with a viewer that reads everything (``websockets``, subscribed to every channel); with a
viewer that subscribes to every channel and then never reads (a hung Foxglove: TCP pushes back on
the server). Steps/s over the last ``WINDOW`` periods of each run, from the bag's first-accelerometer receive
times (the viewer must be watching the whole window: it subscribes while the graph starts, and the
window begins ``WINDOW`` periods before the end); each bag checked complete (every stamp of every
loop topic once); the live node's counts from its last ``/diagnostics`` in the bag.

Goal (issue 15): a viewer that never reads slows the run by at most 10 %, and the bag stays complete.
DDS stays on this host (LOCALHOST discovery; ROS_DOMAIN_ID 58 unless set); the viewers use 127.0.0.1.
"""
from __future__ import annotations

import datetime
import os
import re
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
sys.path.insert(0, str(ROOT / "tests" / "live"))
sys.path.insert(0, str(ROOT))
from bench.run_benchmarks import machine  # noqa: E402  (after the paths)
from railmr_msgs_py import topics as T  # noqa: E402

MODES = ("none", "idle", "reading", "stalled")
LABELS = {"none": "without `--live`", "idle": "`--live`, no viewer", "reading": "`--live`, a viewer reading everything",
          "stalled": "`--live`, a viewer that subscribed to everything and never reads"}
DURATION_S, WARMUP_S = 5.0, 0.5
#: periods at the end of each run whose pace is measured
WINDOW = 3000


def _env() -> dict:
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", "58")
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    return env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _bag_check(bag: Path) -> tuple[bool, dict, list[int]]:
    """(every loop topic has every stamp once and /clock every 10th, the live node's last diagnostics, the
    receive times of the first accelerometer's samples)."""
    from railmr_bringup import bag as B
    from railmr_bringup.stamps import stamp_of
    loop = {t.name for t in T.ALL_TOPICS if t.qos in (T.DATA, T.CLOCK)}
    every = {T.CLOCK_TOPIC.name: 10}                        # graph.clock_every_n
    stamps: dict[str, list] = {}
    live: dict = {}
    for topic, typ, _t, data in B.iter_messages(bag):
        if topic in loop:
            stamps.setdefault(topic, []).append(stamp_of(typ, data))
        elif topic == T.DIAGNOSTICS.name:
            for st in B.decode(typ, data).status:
                if st.name == "railmr/live":
                    live = {kv.key: kv.value for kv in st.values}
    n = int(round((DURATION_S + WARMUP_S) * 1000))
    complete = set(stamps) == loop and all(
        sorted(s) == list(range(0, n * 1_000_000, every.get(topic, 1) * 1_000_000)) for topic, s in stamps.items())
    first = T.ACCEL_TOPICS[0].name
    clock = sorted(t for topic, _typ, t, _d in B.iter_messages(bag) if topic == first)
    return complete, live, clock


def run(mode: str) -> dict:
    from foxglove_client import StalledViewer, watch_sync
    d = Path(tempfile.mkdtemp(prefix="railmr_bench_live_"))
    port = _free_port()
    cmd = [str(BIN / "railmr"), "launch", "--quiet-nodes", "--controller", "test-linear", "--duration", str(DURATION_S),
           "--set", f"simulation.warmup_s:={WARMUP_S}", "--record", str(d / "b")]
    if mode != "none":
        cmd += ["--live", "--live-port", str(port)]
    viewer, subscribed = None, [None]
    wall = time.time_ns() - time.monotonic_ns()            # monotonic -> wall clock (the bag's receive times)
    try:
        p = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if mode == "reading":
            def read():
                s = watch_sync(f"ws://127.0.0.1:{port}", n_channels=len(T.ALL_TOPICS), stop=lambda: p.poll() is not None)
                subscribed[0] = s.subscribed_at
            viewer = threading.Thread(target=read, daemon=True)
            viewer.start()
        elif mode == "stalled":
            viewer = StalledViewer(port, len(T.ALL_TOPICS))
            subscribed[0] = viewer.subscribed_at
        _, err = p.communicate(timeout=900)
        if isinstance(viewer, threading.Thread):
            viewer.join(30)
        if p.returncode != 0 or not re.search(r"\(\d+ periods, \d+ steps/s", err):
            raise RuntimeError(f"launch failed ({p.returncode}): {err[-2000:]}")
        complete, live, clock = _bag_check(d / "b")
        start = clock[-WINDOW]
        # watching the whole window: subscribed, and 0.5 s for the live node to follow (DDS matching)
        before = None if subscribed[0] is None else wall + int((subscribed[0] + 0.5) * 1e9) < start
        rate = (WINDOW - 1) / ((clock[-1] - start) * 1e-9)
        return {"steps_per_s": rate, "complete": complete, "watched_window": before, "live": live}
    finally:
        if isinstance(viewer, StalledViewer):
            viewer.close()
        shutil.rmtree(d, ignore_errors=True)


def bench(repeats: int = 5) -> list[str]:
    repeats = max(1, int(repeats))
    runs: dict[str, list[dict]] = {m: [] for m in MODES}
    for _ in range(repeats):
        for mode in MODES:                       # interleaved: load drifts hit every mode alike
            runs[mode].append(run(mode))
    med = {m: statistics.median(r["steps_per_s"] for r in runs[m]) for m in MODES}
    rows = []
    for m in MODES:
        rs = runs[m]
        before = [r["watched_window"] for r in rs if r["watched_window"] is not None]
        live = rs[-1]["live"]
        counts = (f"logged {live.get('logged', '-')}, lost {live.get('lost', '-')}, "
                  f"viewer_queue_full {live.get('viewer_queue_full', '-')}") if live else "-"
        each = ", ".join(f"{r['steps_per_s']:.0f}" for r in rs)
        seen = f"{sum(before)}/{len(before)}" if before else "-"
        rows.append(f"| {LABELS[m]} | {med[m]:,.0f} | {each} | {100 * (med[m] / med['none'] - 1):+.1f} % | "
                    f"{100 * (med[m] / med['idle'] - 1):+.1f} % | {sum(r['complete'] for r in rs)}/{len(rs)} | "
                    f"{seen} | {counts} |")
    slow_idle, slow_none = 1 - med["stalled"] / med["idle"], 1 - med["stalled"] / med["none"]
    complete = sum(r["complete"] for r in runs["stalled"])

    def verdict(slow: float, than: str) -> str:
        return f"{'met' if slow <= 0.10 else 'NOT met'} against {than} ({100 * slow:.1f} % slower)"
    return [
        "## Live view (issue 15)", "",
        f"Lock-step graph, test-linear chain, every node its own process, recorded (`--record`), "
        f"{DURATION_S:g} s simulated + {WARMUP_S:g} s warm-up ({int((DURATION_S + WARMUP_S) * 1000)} periods, "
        f"~15 messages each); steps/s over the last {WINDOW} periods of each run (the bag's first-accelerometer receive "
        f"times); the four ways interleaved, {repeats} runs each, medians. Measured {datetime.date.today()} on "
        f"{machine()}.", "",
        "| run | steps/s (median) | runs | vs without `--live` | vs `--live`, no viewer | bag complete | "
        "viewer watching the whole window | live node, last run (`/diagnostics`) |",
        "|---|---|---|---|---|---|---|---|",
        *rows, "",
        f"Goal, a viewer that never reads slows the run by at most 10 % and the bag stays complete: "
        f"{verdict(slow_idle, '`--live` with no viewer')}, {verdict(slow_none, 'a run without `--live`')}; "
        f"bags complete {complete}/{len(runs['stalled'])}.", "",
        "The live node (nice 19) reads best effort and hands each message to the SDK, which never blocks (a",
        "bounded drop-oldest queue per viewer): a hung viewer costs the loop only the CPU the live process",
        "takes to forward every topic, on the shared 2 cores; short of CPU the live node loses samples",
        "(`lost`), not the loop. The reading viewer is a Python client on the same 2 cores, most of its",
        "cost is its own (a Foxglove app on the same machine would use CPU too). With nobody watching the",
        "live node has no subscriptions at all.", ""]


if __name__ == "__main__":
    print("\n".join(bench(int(sys.argv[1]) if len(sys.argv) > 1 else 1)))
