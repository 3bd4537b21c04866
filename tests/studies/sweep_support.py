"""Helpers of the sweep tests: a small plan, the same runs made one by one, processes killed by group.

Every Dask server a test starts binds 127.0.0.1 on a random port (``--port 0``; the address is read
from a scheduler file); every process is started in its own session and its group is killed at the end.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import psutil

from railmr_bringup.sweep.plan import SweepSpec, build_plan, cell_params
from railmr_bringup.sweep.runner import METRIC_COLUMNS, run_metrics
from railmr_loop.chains import build_chain
from railmr_loop.engine import run
from railmr_loop.params import load_params

BIN = Path(sys.executable).parent
RUN_IDENTITY = ["controller", "speed_kmh", "variation", "truth_key", "seed"]
#: short runs (comfort needs >= 5 s recorded) with a short run-in: a mini-sweep is a few seconds of work
SHORT = {"simulation.warmup_s": 1.0}


def mini_plan(controllers=("passive", "hinf"), speeds=(250.0, 300.0), seeds=(1, 2), duration=5.0, varies=(),
              design_keys=(), seeds_per_task=10, overrides=SHORT):
    base = load_params(overrides=dict(overrides))
    spec = SweepSpec(controllers=tuple(controllers), speeds_kmh=tuple(speeds), seeds=tuple(seeds),
                     varies=tuple(varies), design_keys=tuple(design_keys), duration_s=duration,
                     seeds_per_task=seeds_per_task)
    return build_plan(base, spec)


def serial_reference(plan) -> pd.DataFrame:
    """Every run of the plan with :func:`railmr_loop.engine.run` on a freshly built chain."""
    rows = []
    for task in plan.tasks:
        truth, design = cell_params(plan.base, task["speed_kmh"], task["assignment"], task["design_keys"])
        for seed in task["seeds"]:
            name = task["controller"]
            if name == "passive" or design == truth:
                chain = build_chain(name, truth)
            else:
                chain = build_chain(name, design, truth=truth)
            r = run(truth.plant, chain, seed=seed)
            rows.append({"controller": name, "speed_kmh": task["speed_kmh"], "variation": task["variation"],
                         "truth_key": task["truth_key"], "seed": seed, **run_metrics(truth, r)})
    return pd.DataFrame(rows)


def assert_equal_runs(got: pd.DataFrame, want: pd.DataFrame, rtol: float = 0.0) -> None:
    g = got.set_index(RUN_IDENTITY).sort_index()
    w = want.set_index(RUN_IDENTITY).sort_index()
    assert list(g.index) == list(w.index)
    a, b = g[METRIC_COLUMNS].to_numpy(float), w[METRIC_COLUMNS].to_numpy(float)
    if rtol == 0.0:
        assert np.array_equal(a, b, equal_nan=True), np.nanmax(np.abs(a - b) / np.abs(b))
    else:
        np.testing.assert_allclose(a, b, rtol=rtol, atol=0.0)


def assert_exactly_once(runs: pd.DataFrame, plan) -> None:
    assert len(runs) == plan.n_runs
    assert not runs.duplicated(RUN_IDENTITY).any()
    want = {(t["controller"], t["speed_kmh"], t["variation"], t["truth_key"], s) for t in plan.tasks for s in t["seeds"]}
    assert set(map(tuple, runs[RUN_IDENTITY].itertuples(index=False))) == want


def wait_for(cond, timeout: float, what: str, interval: float = 0.02):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def descendants(pid: int) -> list[psutil.Process]:
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def alive(pids) -> list[int]:
    out = []
    for pid in pids:
        try:
            if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                out.append(pid)
        except psutil.NoSuchProcess:
            pass
    return out


def _default_sigint() -> None:
    """The child takes SIGINT (a suite run from a non-interactive shell's background job inherits it ignored,
    and an interrupt test would then see its sweep run to the end)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class Procs:
    """Processes in their own sessions; at the end every group is killed and no descendant may survive."""

    def __init__(self, logdir: Path):
        self.logdir = logdir
        self.procs: list[subprocess.Popen] = []
        self.pids: set[int] = set()

    def start(self, name: str, args: list[str], env: dict | None = None, **kw) -> subprocess.Popen:
        with open(self.logdir / f"{name}.log", "w") as log:
            p = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                                 env=dict(os.environ, PYTHONUNBUFFERED="1", **(env or {})),
                                 preexec_fn=_default_sigint, **kw)
        self.procs.append(p)
        return p

    def log(self, name: str) -> str:
        return (self.logdir / f"{name}.log").read_text()

    def track(self) -> None:
        for p in self.procs:
            self.pids.add(p.pid)
            self.pids.update(c.pid for c in descendants(p.pid))

    def stop(self) -> list[int]:
        self.track()
        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        for p in self.procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                pass
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            p.wait(timeout=10)
        deadline = time.monotonic() + 15
        while alive(self.pids) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = alive(self.pids)
        for pid in left:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        return left


def start_scheduler(procs: Procs, tmp: Path, env: dict | None = None) -> str:
    """``dask scheduler`` on 127.0.0.1, a random port; its address (from the scheduler file)."""
    sfile = tmp / "scheduler.json"
    p = procs.start("scheduler", [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                                  "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(sfile),
                                  "--idle-timeout", "600"], env=env)
    wait_for(lambda: sfile.is_file() or p.poll() is not None, 60, "the scheduler file")
    assert p.poll() is None, procs.log("scheduler")
    wait_for(lambda: "address" in _read_json(sfile), 10, "the scheduler's address")
    return _read_json(sfile)["address"]


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def start_worker(procs: Procs, address: str, name: str, env: dict | None = None) -> subprocess.Popen:
    """``dask worker``: one process, one thread, every server on 127.0.0.1 (its HTTP server too)."""
    return procs.start(name, [str(BIN / "dask"), "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                              "--nworkers", "1", "--name", name, "--dashboard-address", "127.0.0.1:0",
                              "--death-timeout", "120"], env=env)
