"""What a worker does with a sweep task: its seeds through the in-process engine, one row per run.

:func:`run_task` rebuilds the cell's truth and design from the task (:func:`.plan.cell_params`, the
same function the plan used), takes the chain from the process's cache
(:func:`railmr_loop.batch.chain_for`: built once per worker for each chain and parameter set, reset by
the engine before each run, so the numbers are those of a fresh chain) and runs each seed with
:func:`railmr_loop.engine.run`. A run whose plant diverges (above the hunting speed) is a row with
``status = "diverged"`` and the engine's message; its metrics are NaN. Any other exception fails the
task (the executor reports it; its part is not written, so a rerun tries it again).

Row columns (:data:`METRIC_COLUMNS` and the rest): ``controller, speed_kmh``, one column per varied key,
``seed, status, message``, ``rms_<dof>, p2p_<dof>`` (17 DOFs, SI), ``cc_p95_<point>, cc_max_<point>,
wz_<point>`` (front, centre, rear; NaN for runs shorter than the 5 s window of EN 12299),
``wall_s`` (the run and its metrics; a batched task's run time shared equally by its seeds), ``build_s``
(building the chain and loading its compiled kernels, on the task's first row; 0 when the worker had it
already), ``worker, host, pid``, ``variation, truth_key``.

Per worker process: BLAS single-threaded (:class:`SweepWorkerPlugin` on every Dask worker, and
:func:`railmr_loop.engine.run` itself), so the results do not depend on the number of cores; the
compiled kernels are loaded once (:func:`railmr_loop.kernels.components.warm_up` on the first kernel
chain of the process).
"""
from __future__ import annotations

import json
import math
import os
import socket
import time

import distributed
from distributed.diagnostics.plugin import WorkerPlugin

from railmr_loop.batch import Job, chain_for
from railmr_loop.engine import run
from railmr_loop.kernels.components import run_many, warm_up
from railmr_loop.params import RailmrParams
from railmr_loop.results import comfort_metrics, metrics
from railmr_msgs_py.process import limit_blas_threads
from railmr_plant.comfort import FLOOR_POINTS, T_CC
from railmr_plant.discrete import PlantDivergedError
from railmr_plant.vehicle import DOF_NAMES

from .plan import SWEEP_FORMAT, cell_params

COMFORT = ("cc_p95", "cc_max", "wz")
#: every metric column of a run row, in order
METRIC_COLUMNS = ([f"rms_{d}" for d in DOF_NAMES] + [f"p2p_{d}" for d in DOF_NAMES]
                  + [f"{m}_{p}" for m in COMFORT for p in FLOOR_POINTS])

_PARAMS: dict[str, RailmrParams] = {}
_WARM: set[str] = set()


class SweepWorkerPlugin(WorkerPlugin):
    """Set up each Dask worker process once: one BLAS thread (the nanny's environment already asks for
    it; a worker started otherwise gets it here)."""

    name = "railmr-sweep"

    def setup(self, worker) -> None:
        limit_blas_threads()


def _base(mapping: dict) -> RailmrParams:
    key = json.dumps(mapping, sort_keys=True)
    p = _PARAMS.get(key)
    if p is None:
        if len(_PARAMS) > 8:
            _PARAMS.clear()
        p = _PARAMS[key] = RailmrParams.from_mapping(mapping, defaults=False)
    return p


def worker_name() -> str:
    """The Dask worker's name (its address if unnamed), or ``local`` outside Dask."""
    try:
        w = distributed.get_worker()
    except ValueError:
        return "local"
    return str(w.name) if w.name is not None else w.address


def _nan_metrics() -> dict:
    return dict.fromkeys(METRIC_COLUMNS, math.nan)


def run_metrics(truth: RailmrParams, result) -> dict:
    """The metric columns of one run (comfort NaN when the run is shorter than the 5 s window)."""
    m = metrics(result.accelerations)
    row = {f"rms_{d}": m["rms"][d] for d in DOF_NAMES}
    row.update({f"p2p_{d}": m["p2p"][d] for d in DOF_NAMES})
    if truth.simulation.duration_s >= T_CC:
        c = comfort_metrics(result.accelerations, result.dt, truth.vehicle.l, truth.comfort)
        row.update({f"{k}_{p}": float(c[k][p]) for k in COMFORT for p in FLOOR_POINTS})
    else:
        row.update({f"{k}_{p}": math.nan for k in COMFORT for p in FLOOR_POINTS})
    return row


def run_task(task: dict) -> list[dict]:
    """The rows of one task (see the module docstring)."""
    if task.get("format") != SWEEP_FORMAT:
        raise ValueError(f"sweep task of format {task.get('format')!r}, this railmr reads {SWEEP_FORMAT}")
    limit_blas_threads()
    base = _base(task["params"])
    truth, design = cell_params(base, task["speed_kmh"], task["assignment"], task["design_keys"])
    name = task["controller"]
    passive = name == "passive"
    where = {"worker": worker_name(), "host": socket.gethostname(), "pid": os.getpid()}
    rows = []
    seeds = [int(q) for q in task["seeds"]]
    t0 = time.perf_counter()
    chain = chain_for(Job(name, truth, seeds[0], design=None if passive or design == truth else design))
    if chain.info.get("kernels") and name not in _WARM:
        warm_up(chain)
        _WARM.add(name)
    build_s = time.perf_counter() - t0
    batched = _batched(truth, chain, seeds)
    for i, seed in enumerate(seeds):
        t1 = time.perf_counter()
        if batched is not None:
            result = batched[0][i]
        try:
            if batched is None:
                result = run(truth.plant, chain, seed=seed)
            status, message, values = "ok", "", run_metrics(truth, result)
        except PlantDivergedError as exc:
            status, message, values = "diverged", str(exc), _nan_metrics()
        t2 = time.perf_counter()
        wall = t2 - t1 + (batched[1] if batched is not None else 0.0)
        rows.append({"controller": name, "speed_kmh": float(task["speed_kmh"]), **task["labels"],
                     "seed": seed, "status": status, "message": message, **values,
                     "wall_s": wall, "build_s": build_s if i == 0 else 0.0, **where,
                     "variation": int(task["variation"]), "truth_key": task["truth_key"]})
    return rows


def _batched(truth: RailmrParams, chain, seeds: list[int]):
    """``(results, seconds per seed)`` of the task's seeds run together on the batched kernel
    (:func:`railmr_loop.kernels.components.run_many`), or ``None``: a chain without it, one seed, or a seed
    that diverged (then every seed runs alone, so each row gets its own status)."""
    if len(seeds) < 2 or not chain.semi_active or chain.fused is None:
        return None
    t0 = time.perf_counter()
    try:
        results = run_many(truth.plant, chain, seeds)
    except PlantDivergedError:
        return None
    return results, (time.perf_counter() - t0) / len(seeds)
