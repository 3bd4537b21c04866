"""Many runs at once give the per-seed runs (railmr_loop.batch, railmr_loop.kernels.observer_batch).

Chains without a batched kernel run seed by seed in the workers: bit-identical to running them one by
one. The seeds of a kernel observer chain (``hinf``) run together, one matrix product over the seeds per
product of the period loop: the sums inside the products are in another order, so they equal the
per-seed runs to rounding (measured ~1e-11 of each signal's scale on 10 s runs); the tests hold them
to the lock-step standard, 1e-9 of each signal's scale.
"""
import dataclasses

import numpy as np
import pytest

from railmr_loop.batch import Job, run_batch
from railmr_loop.chains import build_chain
from railmr_loop.engine import run
from railmr_loop.kernels import components
from railmr_loop.kernels.components import run_many
from railmr_loop.params import load_params
from railmr_loop.results import metrics
from railmr_plant.discrete import PlantDivergedError

P = load_params(overrides={"simulation.duration_s": 1.0, "simulation.warmup_s": 1.0})
RTOL = 1e-9


def _close_runs(a, b, rtol=RTOL):
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            scale = np.max(np.abs(x)) if x.size else 0.0
            np.testing.assert_allclose(y, x, rtol=0, atol=rtol * scale + 1e-300, err_msg=f.name)
        else:
            assert x == y, f.name


def _close_metrics(got, want, rtol=RTOL, where=""):
    if isinstance(want, dict):
        assert got.keys() == want.keys(), where
        for k in want:
            _close_metrics(got[k], want[k], rtol, f"{where}/{k}")
    else:
        np.testing.assert_allclose(got, want, rtol=rtol, atol=1e-300, err_msg=where)


def test_batch_equals_the_runs_one_by_one():
    q = P.with_overrides({"simulation.speed_kmh": 250.0})
    jobs = [Job(name, params, seed) for name in ("hinf", "skyhook", "passive") for params in (P, q) for seed in (3, 1, 2)]
    got = run_batch(jobs, workers=2)
    for job, m in zip(jobs, got):
        want = metrics(run(job.params.plant, build_chain(job.chain, job.params), seed=job.seed).accelerations)
        if job.chain == "hinf":                                   # batched kernel: equal to rounding
            _close_metrics(m, want)
        else:
            assert m == want, (job.chain, job.seed)               # seed by seed: the same arithmetic
    one = run_batch(jobs, workers=1)                              # in this process, the same batches
    for a, b in zip(one, got):
        _close_metrics(a, b)


def test_batched_kernel_equals_the_per_seed_runs_in_every_series():
    chain = build_chain("hinf", P)
    seeds = [5, 1, 9, 2]
    before = run(P.plant, chain, seed=5)
    many = run_many(P.plant, chain, seeds)
    assert [r.seed for r in many] == seeds
    for seed, got in zip(seeds, many):
        _close_runs(run(P.plant, chain, seed=seed), got)
    # the batch leaves the chain as a run leaves it: a run after it is the run before it, bit for bit
    assert np.array_equal(run(P.plant, chain, seed=5).current_a, before.current_a)


def test_batched_kernel_on_a_speed_ramp_with_noisy_sensors(monkeypatch):
    """Issue 14's scheduled chain through a ramp that crosses grid speeds (observer matrices blended in the
    batch loop), accelerometer noise and bias drawn per seed, more seeds than one batch holds."""
    p = P.with_overrides({"simulation.speed_profile": "points", "simulation.speed_profile_t_s": [0.0, 2.0],
                          "simulation.speed_profile_kmh": [240.0, 320.0],
                          "sensors.noise_m_s2": 0.02, "sensors.bias_m_s2": 0.01})
    chain = build_chain("hinf", p)
    assert chain.system_controller.scheduled
    monkeypatch.setattr(components, "BATCH_SEEDS", 2)            # 3 seeds: a batch of 2, then one alone
    many = run_many(p.plant, chain, [4, 6, 8])
    for seed, got in zip([4, 6, 8], many):
        want = run(p.plant, chain, seed=seed)
        _close_runs(want, got)
    assert not np.allclose(many[0].accelerometers, many[1].accelerometers)


def test_a_diverging_seed_in_a_batch_raises_the_per_seed_error():
    p = P.with_overrides({"simulation.speed_kmh": 600.0, "simulation.duration_s": 4.0, "simulation.warmup_s": 0.0})
    chain = build_chain("hinf", p)
    with pytest.raises(PlantDivergedError) as batched:
        run_many(p.plant, chain, [1, 2])
    with pytest.raises(PlantDivergedError) as alone:
        run(p.plant, chain, seed=1)
    assert str(batched.value) == str(alone.value) and "600 km/h" in str(alone.value)


def test_chains_without_a_batched_kernel_run_seed_by_seed():
    chain = build_chain("skyhook", P)
    for seed, got in zip([2, 3], run_many(P.plant, chain, [2, 3])):
        want = run(P.plant, chain, seed=seed)
        assert np.array_equal(got.accelerations, want.accelerations)


def test_a_seeds_numbers_do_not_depend_on_the_seeds_it_runs_with():
    """Each seed is its own rows of the products: its numbers are the same in any batch (exact with the BLAS
    of these machines; 1e-12 allowed for a BLAS whose kernel depends on the number of rows)."""
    chain = build_chain("hinf", P)
    alone_pair = run_many(P.plant, chain, [7, 1])[0]
    for company in ([7, 2, 3], [4, 5, 6, 7, 8, 9, 10, 11, 12]):
        got = run_many(P.plant, chain, company)[company.index(7)]
        _close_runs(alone_pair, got, rtol=1e-12)
