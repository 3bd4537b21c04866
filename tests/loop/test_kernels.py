"""The compiled kernels equal their readable numpy references (railmr_loop.kernels).

Matrix-vector products in the kernels are the same BLAS routine numpy's ``@`` calls and the scalar
code the same operations in the same order, so on this machine every comparison below is exact;
the tests allow 1e-12 relative (the issue's bound) so that two BLAS builds that differ in their
last bit on another CPU do not fail them. Whole runs are compared at 1e-9 relative of each
signal's scale (the lock-step standard).
"""
import dataclasses

import numpy as np
import pytest

from railmr_damper import bouc_wen as bw
from railmr_damper.anfis import LOOP_MODEL_FILE, AnfisScalar, load_anfis
from railmr_loop.chains import build_chain
from railmr_loop.engine import run
from railmr_loop.kernels import anfis as kan
from railmr_loop.kernels import bouc_wen as kbw
from railmr_loop.kernels import observer_chain as K
from railmr_loop.kernels.components import KernelDamperController, KernelMRDampers, KernelShapingController, kernelize
from railmr_loop.params import load_params
from railmr_plant.discrete import PlantDivergedError

PARAMS = load_params()
RTOL = 1e-12


def close(a, b, rtol=RTOL):
    np.testing.assert_allclose(a, b, rtol=rtol, atol=1e-300)


def test_bouc_wen_kernels_equal_the_reference_on_random_states():
    p = PARAMS.damper
    ref, k = bw._Coefs(p), kbw.coefs(p)
    rng = np.random.default_rng(1)
    for _ in range(5000):
        z, y = rng.normal(0, 2), rng.normal(0, 5)
        v0, v1, i = rng.normal(0, 100) * (1e3 if rng.random() < 0.01 else 1), rng.normal(0, 100), rng.uniform(0, 1.2)
        close(kbw.advance_mm(k, z, y, v0, v1, i, 1e-3), bw._advance_mm(ref, z, y, v0, v1, i, 1e-3))
        close(kbw.force_mm(k, z, v0, i), bw._force_mm(ref, z, v0, i))
        fd = rng.normal(0, 3000)
        close(kbw.current_for_force_mm(k, 0.0, 1.2, z, v0, fd), bw._current_for_force_mm(ref, 0.0, 1.2, z, v0, fd))


def test_anfis_kernel_equals_the_reference_including_bad_inputs():
    model = load_anfis(LOOP_MODEL_FILE)
    ref, arrays = AnfisScalar(model), kan.model_arrays(model)
    rng = np.random.default_rng(2)
    for _ in range(3000):
        x = np.array([*rng.normal(0, 0.1, 3), *rng.normal(0, 3000, 2)])
        if rng.random() < 0.05:
            x[rng.integers(5)] = rng.choice([np.nan, np.inf, 1e12])
        close(kan.evaluate(arrays, x), ref(tuple(x.tolist())))


def test_table_current_equals_numpy_interp_on_the_shaping_table():
    """Current shaping's table inversion without building the table: the same float as ``np.interp`` on
    ``fz + cv * |v|``, at the table's points and edges, outside it and for NaN."""
    ti, fz, cv = build_chain("hinf", PARAMS).system_controller.tables
    rng = np.random.default_rng(7)
    for k in range(20000):
        speed = 0.0 if k % 9 == 0 else abs(rng.normal(0, 0.1))
        table = fz + cv * speed
        force = (table[rng.integers(table.size)] if k % 3 == 0 else
                 np.nan if k % 101 == 0 else rng.uniform(table[0] - 200.0, table[-1] + 200.0))
        got, want = K.table_current(force, fz, cv, speed, ti), np.interp(force, table, ti)
        assert got == want or (np.isnan(got) and np.isnan(want)), (force, speed, got, want)


def test_shaping_kernel_with_a_non_monotone_table_equals_the_reference():
    """With current_max_a beyond the identified damper's force peak (~1.7 A) the shaping table is not
    monotone: the kernel then interpolates as the reference does (np.interp), not by its bisection (on a
    non-monotone table the two searches can pick different intervals, as on the small table below)."""
    fz, cv, cur = np.array([0.0, 10.0, 5.0, 20.0, 30.0]), np.zeros(5), np.arange(5.0)
    assert K.table_current(7.0, fz, cv, 0.0, cur) != np.interp(7.0, fz, cur)
    params = load_params(overrides={"damper.current_max_a": 2.5})
    ref = build_chain("hinf", params, kernels=False).system_controller
    k = KernelShapingController(ref)
    assert k.hcfg[K.H_MONO] == 0.0
    assert build_chain("hinf", PARAMS).system_controller.hcfg[K.H_MONO] == 1.0
    acc, _ = _signals(1500, 8)
    for a in acc * 3.0:                          # strong enough to reach the high currents
        close(k.step(a), ref.step(a))
        close(k.current, ref.current)
    assert ref.current.max() > 0.0


def _signals(n, seed):
    """Smooth random accelerometers and forces (a vehicle-like excitation, with spikes)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    acc = np.column_stack([0.3 * np.sin(2 * np.pi * f * t + ph) for f, ph in rng.uniform(0.5, 8, (4, 2))])
    acc += rng.normal(0, 0.05, acc.shape)
    fa = 3000 * np.column_stack([np.sin(2 * np.pi * 0.9 * t), np.cos(2 * np.pi * 1.1 * t)]) + rng.normal(0, 300, (n, 2))
    return acc, fa


@pytest.fixture(scope="module")
def hinf_reference():
    return build_chain("hinf", PARAMS, kernels=False)


def test_damper_controller_kernel_equals_the_reference(hinf_reference):
    ref = hinf_reference.damper_controller
    ref.reset()
    k = KernelDamperController(ref)
    given = KernelDamperController(ref)          # the same, fed the reference's own velocity prediction
    acc, fa = _signals(2000, 3)
    for a, f in zip(acc, fa):
        r = ref.step(a, f)
        for cmd in (k.step(a, f), given.step(a, f, predicted_velocity_m_s=r.velocity_estimate_m_s)):
            close(cmd.current_a, r.current_a)
            close(cmd.desired_force_n, r.desired_force_n)
            close(cmd.velocity_estimate_m_s, r.velocity_estimate_m_s)
    close(k.force_bounds_n, ref.force_bounds_n)
    close(k.x, ref.observer.x)


def test_shaping_controller_kernel_equals_the_reference(hinf_reference):
    ref = hinf_reference.system_controller
    ref.reset()
    k = KernelShapingController(ref)
    acc, _ = _signals(2000, 4)
    for a in acc:
        close(k.step(a), ref.step(a))
        close(k.current, ref.current)
        close(k.demand_n, ref.demand_n)
        close(k.predicted_piston_velocity_m_s, ref.replica.observer.damper_rows @ ref.replica.predicted_state)


def test_mr_damper_kernel_equals_the_reference():
    ref = bw.MRDamperPair(PARAMS.damper, 1e-3)
    k = KernelMRDampers(ref)
    rng = np.random.default_rng(5)
    x, v = np.cumsum(rng.normal(0, 1e-4, (3000, 2)), 0), np.cumsum(rng.normal(0, 5e-3, (3000, 2)), 0)
    cur = rng.uniform(-0.2, 1.5, (3000, 2))                       # outside the range too: clipped
    for xi, vi, ci in zip(x, v, cur):
        close(k.step(xi, vi, ci), ref.step(xi, vi, ci))
    with pytest.raises(bw.DamperInputError):
        k.step([0.0, 0.0], [np.nan, 0.0], [0.5, 0.5])


def _compare_runs(a, b, rtol=1e-9):
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            scale = np.max(np.abs(x)) if x.size else 0.0
            np.testing.assert_allclose(y, x, rtol=0, atol=rtol * scale + 1e-300, err_msg=f.name)


@pytest.mark.parametrize("name,duration", [("hinf", 3.0), ("hinf-ideal-inverse", 1.0), ("hinf-unscheduled", 1.0),
                                           ("observer-skyhook", 1.0)])
def test_whole_run_on_kernels_equals_the_reference_engine(name, duration):
    p = PARAMS.with_overrides({"simulation.duration_s": duration})
    ref = run(p.plant, build_chain(name, p, kernels=False), seed=2)
    chain = build_chain(name, p)
    assert chain.info.get("kernels") and chain.fused is not None
    fused = run(p.plant, chain, seed=2)
    stepped = run(p.plant, dataclasses.replace(build_chain(name, p), fused=None), seed=2)   # components, one by one
    _compare_runs(ref, fused)
    _compare_runs(ref, stepped)
    assert np.array_equal(fused.current_a, stepped.current_a)     # the same kernels: the same bits


RAMP = {"simulation.duration_s": 2.0, "simulation.warmup_s": 0.5, "simulation.speed_profile": "points",
        "simulation.speed_profile_t_s": [0.0, 2.0], "simulation.speed_profile_kmh": [240.0, 320.0],
        "controller.schedule_yaw_priority": [1.0, 2.0, 1.0, 3.0],
        "controller.schedule_current_rate_a_per_s": [10.0, 12.0, 15.0, 20.0],
        "controller.schedule_yaw_velocity_gain": [40.0, 45.0, 50.0, 55.0]}


@pytest.mark.parametrize("name", ["hinf", "hinf-ideal-inverse"])
def test_scheduled_chain_on_a_ramp_on_kernels_equals_the_reference(name):
    """Issue 14: the speed-scheduled chain through a ramp that crosses grid speeds (blended observer, H-infinity
    designs, allocation yaw weight != 1 in between, rate limit): kernels == reference."""
    p = PARAMS.with_overrides(RAMP)
    ref = run(p.plant, build_chain(name, p, kernels=False), seed=2)
    chain = build_chain(name, p)
    assert chain.info.get("kernels") and chain.info.get("scheduled") and chain.system_controller.scheduled
    _compare_runs(ref, run(p.plant, chain, seed=2))
    _compare_runs(ref, run(p.plant, dataclasses.replace(build_chain(name, p), fused=None), seed=2))


def test_unscheduled_allocation_on_kernels_equals_the_reference():
    """The force allocation with a yaw weight != 1 (semi_yaw_priority) runs on the kernels too."""
    p = PARAMS.with_overrides({"simulation.duration_s": 1.0, "controller.semi_yaw_priority": 2.0})
    chain = build_chain("hinf-unscheduled", p)
    assert chain.info.get("kernels")
    _compare_runs(run(p.plant, build_chain("hinf-unscheduled", p, kernels=False), seed=3), run(p.plant, chain, seed=3))


def test_chains_without_kernels_stay_on_the_reference():
    assert not build_chain("hinf-observer", PARAMS).info.get("kernels")
    with pytest.raises(ValueError, match="observer replica"):
        kernelize(build_chain("skyhook", PARAMS))


def test_a_diverging_run_stops_with_the_same_error():
    p = PARAMS.with_overrides({"simulation.speed_kmh": 600.0, "simulation.duration_s": 4.0,
                               "simulation.warmup_s": 0.0})
    msgs = []
    for kernels in (False, True):
        with pytest.raises(PlantDivergedError) as ei:
            run(p.plant, build_chain("hinf", p, kernels=kernels), seed=1)
        msgs.append(str(ei.value).split(":")[0])
    assert msgs[0] == msgs[1] and "600 km/h" in msgs[0]
