"""Many runs at once: seeds (and, for studies, parameter sets) spread over the cores.

:func:`run_batch` runs ``(chain, params, seed)`` jobs in worker processes (fork, one per core by
default). A worker builds each chain once and reuses it for every seed of that chain and parameter
set (building the ``hinf`` chain solves two Riccati equations, ~1 s; a kernel chain then runs the
whole period loop in one compiled call, :mod:`railmr_loop.kernels`), and returns what the caller's
``reduce(job, result)`` keeps of each run (by default the RMS / peak-to-peak metrics), so the full
time series do not cross process boundaries. The seeds of a kernel observer chain (``hinf`` and the
other chains :mod:`railmr_loop.kernels` compiles) with the same parameters run together, one matrix
product over the seeds per product of the period loop (:func:`railmr_loop.kernels.components.run_many`):
equal to the per-seed :func:`railmr_loop.engine.run` to rounding (~1e-11 relative; the sums inside the
products are in another order). Every other chain runs seed by seed, exactly the per-seed run (the
same chain objects, reset per run). tests/loop/test_batch.py checks both.
"""
from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

from railmr_msgs_py.process import limit_blas_threads

from .chains import build_chain
from .engine import Chain, RunResult, run
from .kernels.components import run_many
from .params import RailmrParams
from .results import metrics


@dataclass(frozen=True)
class Job:
    """One run: a chain name, its parameters, a seed (``key`` identifies it for the caller).

    ``design``: the parameters the controller is designed with when they differ from the plant's
    ``params`` (a robustness study, :func:`railmr_loop.chains.build_chain`'s ``truth``); ``None``: the same."""

    chain: str
    params: RailmrParams
    seed: int
    key: object = None
    design: RailmrParams | None = None


def metrics_of(job: Job, result: RunResult) -> dict:
    """The default reduction: RMS and peak-to-peak of the 17 accelerations."""
    return metrics(result.accelerations)


_CHAINS: dict = {}
#: chains a process keeps (a sweep over many parameter sets: the worker's memory stays bounded)
CHAIN_CACHE_SIZE = 16


def chain_for(job: Job, kernels: bool = True) -> Chain:
    """The chain of ``job``, built once per process for each (chain, params, design) and reused (the
    engine resets it at the start of every run, so a reused chain gives the numbers of a fresh one)."""
    ck = (job.chain, job.params, job.design, kernels)
    chain = _CHAINS.get(ck)
    if chain is None:
        if job.design is None or job.design == job.params:
            chain = build_chain(job.chain, job.params, kernels=kernels)
        else:
            chain = build_chain(job.chain, job.design, kernels=kernels, truth=job.params)
        if len(_CHAINS) >= CHAIN_CACHE_SIZE:
            _CHAINS.pop(next(iter(_CHAINS)))
        _CHAINS[ck] = chain
    return chain


def _run_job(job: Job, reduce: Callable[[Job, RunResult], object], kernels: bool):
    return reduce(job, run(job.params.plant, chain_for(job, kernels), seed=job.seed))


def _run_jobs(jobs: Sequence[Job], reduce: Callable[[Job, RunResult], object], kernels: bool) -> list:
    """``_run_job`` of each job; the seeds of a kernel observer chain with the same parameters run
    together (:func:`railmr_loop.kernels.components.run_many`)."""
    out: list = [None] * len(jobs)
    groups: dict = {}
    for i, j in enumerate(jobs):
        groups.setdefault((j.chain, j.params, j.design), []).append(i)
    for idx in groups.values():
        first = jobs[idx[0]]
        chain = chain_for(first, kernels)
        if kernels and len(idx) > 1 and chain.semi_active and chain.fused is not None:
            for i, res in zip(idx, run_many(first.params.plant, chain, [jobs[i].seed for i in idx])):
                out[i] = reduce(jobs[i], res)
        else:
            for i in idx:
                out[i] = _run_job(jobs[i], reduce, kernels)
    return out


def _worker_init() -> None:
    limit_blas_threads()


def _run_chunk(args):
    jobs, reduce, kernels = args
    return _run_jobs(jobs, reduce, kernels)


def _chunks(jobs: Sequence[Job], n: int) -> list[list[Job]]:
    """Jobs of the same chain and parameters together (a worker reuses the chain), ~n jobs a chunk."""
    groups: dict = {}
    for j in jobs:
        groups.setdefault((j.chain, j.params, j.design), []).append(j)
    out = []
    for g in groups.values():
        out.extend(g[i:i + n] for i in range(0, len(g), n))
    return out


def run_batch(jobs: Iterable[Job], *, workers: int | None = None,
              reduce: Callable[[Job, RunResult], object] = metrics_of,
              kernels: bool = True, chunk: int | None = None,
              progress: Callable[[int, int], None] | None = None) -> list:
    """``reduce(job, run(...))`` of every job, in the order given. ``workers``: processes (default: one per
    core; 1 = in this process). ``reduce`` must be picklable (a module-level function). ``chunk``: jobs a
    worker takes at a time (default: about a quarter of an even share, so a slow chunk does not hold
    the others up)."""
    jobs = list(jobs)
    if not jobs:
        return []
    workers = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
    index = {id(j): i for i, j in enumerate(jobs)}
    out: list = [None] * len(jobs)
    done = 0
    if workers == 1:
        for c in _chunks(jobs, chunk or 8):
            for j, r in zip(c, _run_jobs(c, reduce, kernels)):
                out[index[id(j)]] = r
            done += len(c)
            if progress:
                progress(done, len(jobs))
        return out
    n = chunk or max(1, -(-len(jobs) // (workers * 4)))
    chunks = _chunks(jobs, n)
    ctx = mp.get_context("fork")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init) as pool:
        futures = {pool.submit(_run_chunk, (c, reduce, kernels)): c for c in chunks}
        for fut in as_completed(futures):
            for j, r in zip(futures[fut], fut.result()):
                out[index[id(j)]] = r
            done += len(futures[fut])
            if progress:
                progress(done, len(jobs))
    return out
