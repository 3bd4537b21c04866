"""The accelerometer monitor on synthetic innovations (issue 16): the arming sd, the jump rule over one or
more samples, with and without the compiled routine period."""
from __future__ import annotations

import numpy as np
import pytest

from railmr_controller.sensor_monitor import SIGMA_PRIOR_SAMPLES, MonitorSettings, SensorMonitor
from railmr_loop.kernels.monitor import routine_step

DT = 1e-3
SD = np.array([0.01, 0.01, 0.02, 0.02])          # the innovations' real sd
MODEL_SD = 8 * SD                                # a filter's pessimistic model sd (the scheduled hinf's kind)


def monitor(fast: bool, **settings) -> SensorMonitor:
    s = MonitorSettings(**{"arm_s": 0.2, **settings})
    m = SensorMonitor(s, DT, MODEL_SD, {(i,): MODEL_SD * 1.5 for i in range(4)})
    if fast:
        m.fast = routine_step
    return m


def feed(m: SensorMonitor, n: int, rng, spike=None) -> list:
    """``n`` samples of innovations with sd SD (prediction 0), ``spike``: {sample: [(sensor, value), ...]}."""
    spike = spike or {}
    out = []
    for k in range(n):
        v = rng.normal(0.0, SD) + 1.0 + 1e-3 * k        # never flat
        for i, a in spike.get(k, ()):
            v[i] += a
        m.update(v, np.full(4, 1.0 + 1e-3 * k))
        out.append(m.faulty.copy())
    return out


#: a late (held) damper force's kind, as measured in real time with every node its own process: one sample,
#: both bogie sensors far out (22 and 13 sd there; 30 and 15 sd here)
LATE_FORCE = [(2, 0.6), (3, 0.3)]


@pytest.mark.parametrize("fast", [False, True])
def test_arming_learns_the_real_sd_not_the_models(fast):
    m = monitor(fast, arm_s=1.0)
    feed(m, 1000, np.random.default_rng(1))
    assert m.armed
    learned = np.sqrt(m.var)
    # the mean square over the arming samples, the model's sd weighted as SIGMA_PRIOR_SAMPLES of them (an EWMA
    # of 1 s from the model's sd would still be at ~4.9 SD here)
    bound = np.sqrt((SIGMA_PRIOR_SAMPLES * MODEL_SD ** 2 + 1000 * (1.2 * SD) ** 2) / (SIGMA_PRIOR_SAMPLES + 1000))
    assert np.all(learned < bound) and np.all(learned > 0.8 * SD), (learned / SD)


@pytest.mark.parametrize("fast", [False, True])
def test_one_sample_spike_on_several_sensors_flags_only_with_the_single_sample_rule(fast):
    rng_seed = 2
    spike = {400: LATE_FORCE}
    single = monitor(fast, z_jump_samples=1)
    faulty = feed(single, 420, np.random.default_rng(rng_seed), spike)
    assert not any(f.any() for f in faulty[:400]) and faulty[400][2] and faulty[400].sum() == 1
    double = monitor(fast, z_jump_samples=2)
    faulty = feed(double, 420, np.random.default_rng(rng_seed), spike)
    assert not any(f.any() for f in faulty)
    # a jump that lasts two samples is found by the two-sample rule at its second sample
    double = monitor(fast, z_jump_samples=2)
    faulty = feed(double, 420, np.random.default_rng(rng_seed), {400: LATE_FORCE, 401: LATE_FORCE})
    assert not faulty[400].any() and faulty[401][2] and faulty[401].sum() == 1


@pytest.mark.parametrize("fast", [False, True])
@pytest.mark.parametrize("z_jump_samples", [1, 2])
def test_isolated_step_flags_its_sensor_at_the_next_sample(fast, z_jump_samples):
    """~10 learnt sd on one sensor alone (a bias step's onset on a bogie sensor: 8-12 sd, measured), above
    monitor_z, below monitor_z_jump, with either jump rule: a step (the next innovation of the same sign) is
    faulty at its second sample; a one-sample spike that rebounds (a force the model missed for a sample) is
    not; without the confirmation the spike is faulty at once; with the isolation off neither."""
    step = {k: [(3, 0.35)] for k in range(400, 420)}
    m = monitor(fast, z_jump_samples=z_jump_samples)
    faulty = feed(m, 420, np.random.default_rng(3), step)
    assert not any(f.any() for f in faulty[:401]) and faulty[401][3] and faulty[401].sum() == 1
    assert "sd alone (others carbody_front" in m.events[0][2] and "the same sign in the next sample" in m.events[0][2]
    rebound = {400: [(3, 0.35)], 401: [(3, -0.1)]}
    m = monitor(fast, z_jump_samples=z_jump_samples)
    assert not any(f.any() for f in feed(m, 420, np.random.default_rng(3), rebound))
    at_once = monitor(fast, z_jump_samples=z_jump_samples, isolated_confirm_z=0.0)
    faulty = feed(at_once, 420, np.random.default_rng(3), rebound)
    assert not any(f.any() for f in faulty[:400]) and faulty[400][3] and faulty[400].sum() == 1
    off = monitor(fast, z_jump_samples=z_jump_samples, isolated_others_z=0.0)
    assert not any(f.any() for f in feed(off, 420, np.random.default_rng(3), rebound))
    # the same step with a second sensor beyond the isolation level is not isolated (the 3-of-5 rule finds it)
    m = monitor(fast, z_jump_samples=2)
    faulty = feed(m, 420, np.random.default_rng(3), {k: [(3, 0.35), (2, 0.2)] for k in range(400, 420)})
    assert not faulty[401].any() and faulty[402][3]


def test_use_z_jump_samples_sets_the_rule_of_both_paths():
    m = monitor(True)
    m.use_z_jump_samples(2)
    assert m.s.z_jump_samples == 2 and m._icfg[3] == 2
    faulty = feed(m, 420, np.random.default_rng(2), {400: LATE_FORCE})
    assert not any(f.any() for f in faulty)
