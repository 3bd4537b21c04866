#!/usr/bin/env python
"""Runs one live-view / topic-tool scenario inside one network namespace (the graph, the viewer and
the topic commands must share its loopback) and writes what it saw to ``OUT`` for the tests.

    live_driver.py view   OUT --params FILE          # lock-step graph --live --record, two viewers
    live_driver.py replay OUT --bag BAG              # railmr replay BAG --live, one viewer
    live_driver.py topic  OUT --params FILE          # railmr topic list/echo/hz against a running graph

``OUT/result.pkl``: a dict (viewer session, command outputs, launch stderr and exit status).
"""
from __future__ import annotations

import argparse
import pickle
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from foxglove_client import StalledViewer, watch_sync

from railmr_msgs_py import topics as T

RAILMR = str(Path(sys.executable).parent / "railmr")
#: every contract topic is a channel of the live node. (It was a literal 17 after the contract had grown to 18:
#: a viewer that connected between the 17th and the 18th channel's advertisement subscribed to 17, and the
#: live node's diagnostics then said 17, a failure seen twice in suite runs.)
N_CONTRACT_TOPICS = len(T.ALL_TOPICS)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Background:
    """A command in the background, its stderr collected line by line."""

    def __init__(self, cmd: list[str]):
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self.connected = threading.Event()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.lines.append(line)
            if line.startswith("railmr launch: graph connected"):
                self.connected.set()
        self.connected.set()

    def finish(self, timeout_s: float = 300.0, sig: int | None = None) -> tuple[int, str]:
        if sig is not None and self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            rc = self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
        self.thread.join(10)
        return rc, "".join(self.lines)


def run(cmd: list[str], timeout_s: float = 120.0) -> dict:
    t0 = time.time_ns()
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    return {"cmd": cmd, "rc": p.returncode, "stdout": p.stdout, "stderr": p.stderr, "t0_ns": t0,
            "t1_ns": time.time_ns()}


def interrupted(cmd: list[str], after_s: float) -> dict:
    """Start ``cmd``, send SIGINT (Ctrl-C) once it has printed something (or after ``after_s``)."""
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = p.stdout.readline()                # blocks until the command prints (or exits)
    time.sleep(after_s)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    return {"cmd": cmd, "rc": p.returncode, "stdout": first + out, "stderr": err}


def graph_cmd(params: str, bag: Path, duration: float, port: int | None) -> list[str]:
    cmd = [RAILMR, "launch", "--params", params, "--controller", "test-linear", "--duration", str(duration),
           "--quiet-nodes", "--ready-timeout", "240", "--record", str(bag)]
    # at normal priority: at nice 19 (the default) a machine loaded by others may starve the live node,
    # and this checks what it forwards, not how much it gets (that is the benchmark's)
    return cmd + (["--live", "--live-port", str(port), "--set", "live.low_priority:=false"] if port else [])


def view(args) -> dict:
    """One viewer that reads everything and, beside it, one that subscribes to everything and never reads."""
    port = free_port()
    t0 = time.monotonic()
    g = Background(graph_cmd(args.params, args.out / "bag", args.duration, port))
    hung: list = []
    stalled = threading.Thread(target=lambda: hung.append(StalledViewer(port, N_CONTRACT_TOPICS)), daemon=True)
    stalled.start()
    session = watch_sync(f"ws://127.0.0.1:{port}", n_channels=N_CONTRACT_TOPICS, stop=lambda: g.proc.poll() is not None)
    rc, err = g.finish()
    stalled.join(10)
    for v in hung:
        v.close()
    return {"session": session, "launch_rc": rc, "launch_stderr": err, "port": port, "stalled": bool(hung),
            "subscribed_s": None if session.subscribed_at is None else session.subscribed_at - t0}


def replay(args) -> dict:
    port = free_port()
    r = Background([RAILMR, "replay", str(args.bag), "--live", "--live-port", str(port)])
    # the replayed channels: the bag's topics but /railmr/ready (never replayed) and /clock (only with --clock)
    session = watch_sync(f"ws://127.0.0.1:{port}", n_channels=N_CONTRACT_TOPICS - 2,
                         stop=lambda: r.proc.poll() is not None)
    rc, err = r.finish()
    return {"session": session, "replay_rc": rc, "replay_stderr": err, "port": port}


def topic(args) -> dict:
    out: dict = {"no_graph": run([RAILMR, "topic", "echo", "/railmr/damper/force", "--timeout", "2"]),
                 "no_graph_hz": run([RAILMR, "topic", "hz", "/railmr/damper/force", "--timeout", "2"])}
    g = Background(graph_cmd(args.params, args.out / "bag", 3600, None))
    try:
        if not g.connected.wait(300) or g.proc.poll() is not None:
            out["launch_rc"], out["launch_stderr"] = g.finish(30, signal.SIGINT)
            return out
        out["list"] = run([RAILMR, "topic", "list", "-v", "--spin-time", "4"])   # discovery of every node, under load
        out["echo_imu"] = run([RAILMR, "topic", "echo", "/railmr/accel/carbody_front", "--once"])
        out["echo_field"] = run([RAILMR, "topic", "echo", "/railmr/accel/carbody_front", "--field",
                                 "linear_acceleration.y", "--once"])
        out["echo_state"] = run([RAILMR, "topic", "echo", "/railmr/plant/state", "--field",
                                 "points[0].accelerations[0]", "--once"])
        out["echo_current"] = run([RAILMR, "topic", "echo", "/railmr/damper_current_controller/commands", "--once"])
        out["hz"] = run([RAILMR, "topic", "hz", "/railmr/accel/carbody_front", "--duration", "5"])
        out["echo_ctrl_c"] = interrupted([RAILMR, "topic", "echo", "/railmr/damper/force"], 0.5)
        out["hz_ctrl_c"] = interrupted([RAILMR, "topic", "hz", "/railmr/damper/force"], 0.5)
    finally:
        out["launch_rc"], out["launch_stderr"] = g.finish(60, signal.SIGINT)
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenario", choices=("view", "replay", "topic"))
    ap.add_argument("out", type=Path)
    ap.add_argument("--params")
    ap.add_argument("--bag")
    ap.add_argument("--duration", type=float, default=2.0)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    res = {"view": view, "replay": replay, "topic": topic}[args.scenario](args)
    with open(args.out / "result.pkl", "wb") as fh:
        pickle.dump(res, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
