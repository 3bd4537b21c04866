"""Faults on a running bench (issue 16): fault scripts, injection, detection, reaction, recovery.

Each fault type is injected into the ``hinf`` chain with ``railmr_loop.fault_tolerance.run_with_faults``
(the engine with the same injection, stamp guard, monitor and fail-safe as the lock-step graph: the
lock-step test at the end checks the graph against it), and its detection, reaction and recovery
are asserted. Times below are the run's (s since the first sample; these params have a 10 ms warm-up).
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from reliability_support import bag_diagnostics, launch_lockstep_with_faults, ros_env, write_params  # noqa: F401

from railmr_msgs_py import faults as F
from railmr_msgs_py.errors import RailmrUserError
from railmr_msgs_py.streams import GapCollector

DUR, T0, D = 2.2, 1.2, 0.4          # run length, fault start, fault length (s)
I_MAX = 1.2


@pytest.fixture(scope="module")
def setup():
    from railmr_loop.chains import build_chain
    from railmr_loop.params import load_params
    p = load_params(None, {"simulation.duration_s": DUR, "simulation.warmup_s": 0.01, "simulation.seed": 4})
    return p, build_chain("hinf-unscheduled", p)


def run(setup, *faults, seed=5):
    from railmr_loop.fault_tolerance import run_with_faults
    p, chain = setup
    script = F.fault_script_from({"seed": seed, "faults": [dict(f) for f in faults]})
    return run_with_faults(p, chain, script, seed=4)


def fault(kind, target, value=None, t_s=T0, duration_s=D):
    d = {"kind": kind, "target": target, "t_s": t_s, "duration_s": duration_s}
    if value is not None:
        d["value"] = value
    return d


def events(log, sensor=None):
    return [(t, s, w) for t, s, w in log["events"] if sensor is None or s == sensor]


def first(log, sensor, what):
    return next((t for t, s, w in log["events"] if s == sensor and w.startswith(what)), None)


def assert_valid_currents(res):
    assert np.all(np.isfinite(res.current_a)) and res.current_a.min() >= 0.0 and res.current_a.max() <= I_MAX


def rows(t0, t1, dt=1e-3, warmup=0.01):
    return slice(int(round((t0 - warmup) / dt)), int(round((t1 - warmup) / dt)))


# ------------------------------------------------------------------ the script and the injectors

def test_fault_script_parsed_and_checked(tmp_path):
    path = tmp_path / "f.yaml"
    path.write_text("seed: 2\nfaults:\n  - {t_s: 1, duration_s: 0.5, target: bogie_front, kind: bias, value: 0.2}\n"
                    "  - {t_s: 2, duration_s: 0.1, target: system_controller, kind: stall}\n")
    s = F.load_fault_script(path)
    assert s.seed == 2 and len(s.sensor_faults) == 1 and len(s.stalls) == 1
    assert s.faults[0] == F.Fault("bias", "bogie_front", 1.0, 0.5, 0.2)
    for bad, why in [({"kind": "melt", "target": "bogie_front", "t_s": 0, "duration_s": 1}, "kind"),
                     ({"kind": "bias", "target": "bogie_front", "t_s": 0, "duration_s": 1}, "needs a value"),
                     ({"kind": "bias", "target": "damper_front", "t_s": 0, "duration_s": 1, "value": 1}, "target"),
                     ({"kind": "drop", "target": "bogie_rear", "t_s": 0, "duration_s": 1, "value": 2}, "probability"),
                     ({"kind": "stamp_back", "target": "bogie_rear", "t_s": 0, "duration_s": 1, "value": 0.5},
                      "more than its duration"),
                     ({"kind": "stall", "target": "plant", "t_s": 0, "duration_s": 0.1}, "target"),
                     ({"kind": "stuck", "target": "bogie_rear", "t_s": 0, "duration_s": 1, "when": 3}, "unknown")]:
        with pytest.raises(RailmrUserError, match=why):
            F.fault_script_from([bad])
    with pytest.raises(RailmrUserError, match="not YAML|expected"):
        path.write_text("faults: [")
        F.load_fault_script(path)


def test_sensor_injector_deliveries():
    dt, ns = 1e-3, 1_000_000
    inj = F.SensorFaultInjector(F.fault_script_from([
        fault("stuck", "carbody_front", t_s=0.002, duration_s=0.003),
        fault("duplicate", "carbody_rear", t_s=0.001, duration_s=0.001),
        fault("reorder", "bogie_front", t_s=0.001, duration_s=0.002),
        fault("stamp_back", "bogie_rear", 1.0, t_s=0.001, duration_s=0.002)]), dt)
    out = {i: [inj.deliver(i, k, k * ns, float(k)) for k in range(6)] for i in range(4)}
    assert out[0] == [[(0, 0.0)], [(ns, 1.0)], [(2 * ns, 2.0)], [(3 * ns, 2.0)], [(4 * ns, 2.0)], [(5 * ns, 5.0)]]
    assert out[1][1] == [(ns, 1.0), (ns, 1.0)] and out[1][2] == [(2 * ns, 2.0)]
    assert out[2][1] == [] and out[2][2] == [(2 * ns, 2.0), (ns, 1.0)] and out[2][3] == [(3 * ns, 3.0)]
    assert out[3][1] == [(ns - 10 ** 9, 1.0)] and out[3][3] == [(3 * ns, 3.0)]
    # what a strictly increasing stamp guard keeps: the duplicate and the late / back-stamped samples go
    assert F.received([(ns, 1.0), (ns, 1.0)], 0, ns) == (1.0, ns, 1)
    assert F.received([(2 * ns, 2.0), (ns, 1.0)], 0, 2 * ns) == (2.0, 2 * ns, 1)
    assert F.received([(ns - 10 ** 9, 1.0)], 0, ns) == (None, 0, 1)


def test_noise_and_drops_are_seeded_per_sample():
    script = F.fault_script_from({"seed": 9, "faults": [fault("noise", "bogie_rear", 0.1, 0.0, 1.0),
                                                        fault("drop", "bogie_front", 0.3, 0.0, 1.0)]})
    a, b = F.SensorFaultInjector(script, 1e-3), F.SensorFaultInjector(script, 1e-3)
    va = [a.deliver(3, k, k, 0.0)[0][1] for k in range(500)]
    vb = [b.deliver(3, k, k, 0.0)[0][1] for k in reversed(range(500))][::-1]   # any order: the same draws
    assert va == vb and 0.08 < np.std(va) < 0.12
    lost = sum(not a.deliver(2, k, k, 0.0) for k in range(1000))
    assert 240 < lost < 360


def test_actuator_injector_coil_open_and_driver_lag():
    dt = 1e-3
    inj = F.ActuatorFaultInjector(F.fault_script_from([fault("coil_open", "damper_front", t_s=0.01, duration_s=0.01),
                                                       fault("driver_lag", "damper_rear", 0.02, 0.01, 0.05)]), dt)
    assert list(inj.apply(0, [1.0, 1.0])) == [1.0, 1.0]
    assert inj.apply(10, [1.0, 0.0])[0] == 0.0
    lagged = [inj.apply(11 + k, [1.0, 1.0])[1] for k in range(60)]
    a = np.exp(-dt / 0.02)
    np.testing.assert_allclose(lagged[:19], 1.0 - a ** np.arange(1, 20), rtol=1e-12)
    assert lagged[-1] == 1.0 and inj.apply(30, [0.7, 0.7])[0] == 0.7     # the fault is over


def test_gap_collector_hands_out_every_stamp_in_order():
    c = GapCollector(3, gap_ns=3)
    assert c.put(1, 0, "a") == [] and c.put(1, 1, "b") == []
    assert c.put(2, 1, "b2") == []
    assert c.put(2, 2, "c2") == [(1, ["a", "b", None])]             # stream 2 is past stamp 1: it missed it
    assert c.put(3, 1, "b3") == [] and c.put(4, 1, "b4") == []
    assert c.put(5, 1, "b5") == [(2, [None, "b2", "c2"])]          # stream 1 is 3 ahead: a gap
    assert c.put(2, 0, "late") == [] and c.late == 1 and c.late_by_stream == [1, 0, 0]
    # the speed slot (undelayed, ahead of the accelerometers) does not pace: accelerometers late are not lost
    c = GapCollector(3, gap_ns=3, pacing=2)
    assert c.put(9, 2, "v9") == [] and c.put(1, 2, "v1") == []
    assert c.put(1, 0, "a") == [] and c.put(1, 1, "b") == [(1, ["a", "b", "v1"])]
    # real time: a speed more than release_ns overdue is given up at once (never delivered, or far behind)
    c = GapCollector(3, gap_ns=40, pacing=2, release_ns=5)
    assert c.put(1, 0, "a") == [] and c.put(1, 1, "b") == [(1, ["a", "b", None])]
    assert c.put(2, 2, "v2") == [] and c.put(9, 0, "a") == []
    assert c.put(9, 1, "b") == [(2, [None, None, "v2"]), (9, ["a", "b", None])]     # speed at 2: 7 behind 9
    assert c.put(10, 2, "v10") == [] and c.put(11, 0, "a") == []
    assert c.put(11, 1, "b") == [(10, [None, None, "v10"])]         # speed at 10: 11 waits for its own
    assert c.put(11, 2, "v11") == [(11, ["a", "b", "v11"])]


def test_gap_collector_a_speed_stream_whose_first_delivery_is_late_is_waited_for_after():
    """Real time: a stream's delivery that comes after its stamp was handed out (late, dropped) still tells the
    collector the stream is alive, so the next stamps wait for it (a speed: up to ``release_ns``). Before, a late
    delivery did not count: a speed stream whose deliveries had all come late counted as never delivered, no
    stamp waited for it, and each of its messages came late in turn. Seen on the streaming bench
    (``bench/hil_stream.py``, composed, 15 s): from the start on the speed of every sample given up (16,999 of
    ~17,000), the speed WARN flapping with every sample; with this, 1 (the first)."""
    c = GapCollector(3, gap_ns=40, pacing=2, release_ns=5)
    assert c.put(1, 0, "a1") == [] and c.put(1, 1, "b1") == [(1, ["a1", "b1", None])]   # never delivered yet
    assert c.put(1, 2, "v1") == [] and c.late == 1                     # its first message: late, dropped
    # each speed comes just after its accelerometers: stamp 2 on waits for its speed
    for k in (2, 3, 4):
        assert c.put(k, 0, f"a{k}") == [] and c.put(k, 1, f"b{k}") == []
        assert c.put(k, 2, f"v{k}") == [(k, [f"a{k}", f"b{k}", f"v{k}"])]
    assert c.late == 1


@pytest.mark.parametrize("hold", [False, True])
def test_gap_collector_waits_for_a_silent_stream_once_in_real_time(hold):
    """A stream silent for many samples: without ``hold_given_up`` (lock-step) every stamp of the outage waits the
    gap; with it (real time) only the first does, and the stream is waited for again once it delivers (even late)."""
    c = GapCollector(2, gap_ns=3, hold_given_up=hold)
    assert c.put(1, 0, "a1") == [] and c.put(1, 1, "b1") == [(1, ["a1", "b1"])]
    got = [c.put(k, 0, f"a{k}") for k in range(2, 10)]             # stream 1 silent from stamp 2 on
    assert got[:3] == [[], [], []]                                  # stamps 2-4 wait (the gap)
    if hold:
        assert got[3] == [(k, [f"a{k}", None]) for k in (2, 3, 4, 5)]   # 2 given up: 3-5 no longer wait
        assert got[4:] == [[(k, [f"a{k}", None])] for k in (6, 7, 8, 9)]   # then each at once, as it comes
        assert c.put(9, 1, "b9") == [] and c.late == 1             # back, its first sample late: dropped...
    else:
        assert got[3:] == [[(k - 3, [f"a{k - 3}", None])] for k in (5, 6, 7, 8, 9)]   # each waits the gap
        assert c.put(9, 1, "b9") == [(7, ["a7", None]), (8, ["a8", None]), (9, ["a9", "b9"])]
    assert c.put(10, 0, "a10") == []                                # ...but the next stamps wait for it again
    assert c.put(10, 1, "b10") == [(10, ["a10", "b10"])]


def test_gap_collector_an_optional_stream_is_waited_for_only_once_it_has_delivered():
    """The coil currents (issue 16): a bench without current feedback never sends them, and no sample waits;
    once the stream has delivered, lock-step waits for it like for any other."""
    c = GapCollector(2, gap_ns=3, pacing=1, optional=(1,))
    assert c.put(0, 0, "a0") == [(0, ["a0", None])]                 # never delivered: not waited for
    assert c.put(2, 1, "c2") == []                                  # (a report for a later sample)
    assert c.put(1, 0, "a1") == [(1, ["a1", None])]                 # it skipped 1 (delivered 2: in order)
    assert c.put(2, 0, "a2") == [(2, ["a2", "c2"])]
    assert c.put(3, 0, "a3") == []                                  # delivered once: waited for now
    assert c.put(3, 1, "c3") == [(3, ["a3", "c3"])]
    assert c.put(4, 0, "a4") == [] and c.put(5, 0, "a5") == [] and c.put(6, 0, "a6") == []
    assert c.put(7, 0, "a7")[0] == (4, ["a4", None])                # ...until the gap, as the others


# ------------------------------------------------------------------ each fault: detection, reaction, recovery

def test_no_fault_run_identical_to_the_engine(setup):
    from railmr_loop.engine import run as engine_run
    p, chain = setup
    res, log = run(setup)
    ref = engine_run(p.plant, chain, seed=4)
    assert log["events"] == [] and not log["failsafe"].any()
    assert np.array_equal(res.accelerations, ref.accelerations) and np.array_equal(res.current_a, ref.current_a)


@pytest.mark.parametrize("kind,target,value,how", [
    ("stuck", "carbody_front", None, "flat"),
    ("stuck", "bogie_rear", None, "flat"),
    ("saturate", "bogie_front", 1.0, ""),
    ("noise", "bogie_rear", 0.1, "implausible"),
    ("noise", "carbody_front", 0.05, "implausible"),
    ("bias", "carbody_rear", 0.1, "implausible"),
    ("bias", "bogie_front", 0.3, "implausible"),
    ("drop", "carbody_front", 1.0, "no samples"),
    ("stamp_back", "bogie_front", 1.0, "no samples"),
])
def test_sensor_fault_detected_excluded_and_recovered(setup, kind, target, value, how):
    res, log = run(setup, fault(kind, target, value))
    i = F.ACCELEROMETERS.index(target)
    t_det = next((t for t, s, w in events(log, target) if w != "recovered" and w.startswith(how)
                  and not w.startswith(("samples missing", "stamps rejected"))), None)
    onset = T0
    if kind == "saturate":                          # detectable from the first clipped sample on
        k = np.flatnonzero(np.abs(res.accelerometers[rows(T0, T0 + D), i]) > value)
        onset = T0 + k[0] * 1e-3
    assert t_det is not None and onset - 1e-9 <= t_det <= onset + 0.1, events(log)     # within 100 ms
    ex = log["excluded"][rows(t_det + 0.002, T0 + D), i]
    assert ex.mean() > 0.9                          # reaction: left out of the observer update
    assert not log["failsafe"].any()                # one faulty sensor: degrade, no fail-safe
    others = [s for t, s, w in log["events"] if s != target]
    assert others == []                             # no other sensor blamed
    t_rec = [t for t, s, w in events(log, target) if w == "recovered" and t >= T0 + D]
    assert t_rec and t_rec[0] <= T0 + D + 0.5 * 8 + 0.01
    assert not log["excluded"][rows(t_rec[-1] + 0.01, DUR), i].any()
    assert_valid_currents(res)


@pytest.mark.parametrize("kind,value", [("drop", 0.01), ("drop", 0.1), ("reorder", None), ("duplicate", None)])
def test_lost_and_misordered_samples_updated_from_the_other_three(setup, kind, value):
    target = "bogie_rear"
    res, log = run(setup, fault(kind, target, value))
    first_event = events(log, target)[0]
    # (a rejected stamp is seen before its sample is processed: the event carries the previous sample's time)
    assert T0 - 0.0015 <= first_event[0] <= T0 + 0.1 and not log["failsafe"].any()
    what = {e[2].split(" (")[0] for e in events(log, target)}
    if kind == "duplicate":          # the second copy is rejected: the run is the fault-free run
        assert what == {"stamps rejected"}
        ref, _ = run(setup)
        assert np.array_equal(res.accelerations, ref.accelerations)
    else:
        assert "samples missing" in what
    assert_valid_currents(res)


def test_two_faulty_sensors_fail_safe_then_recover(setup):
    res, log = run(setup, fault("stuck", "carbody_front"), fault("drop", "bogie_front", 1.0, T0 + 0.1, 0.2))
    fs = np.flatnonzero(log["failsafe"])
    assert fs.size and abs((fs[0] * 1e-3 + 0.01) - (T0 + 0.1 + 0.01)) <= 0.002     # 10 ms: the gap found
    np.testing.assert_array_equal(res.current_a[fs], 0.5)                        # the fail-safe current
    assert (fs[-1] * 1e-3 + 0.01) < T0 + 0.3 + 0.6        # back to one faulty sensor: degraded control
    assert not log["failsafe"][rows(T0 + D + 1.0, DUR)].any()
    assert_valid_currents(res)


def test_single_sensor_fault_no_worse_than_fail_safe(setup):
    """The goal of issue 16 on one case per sensor class: car-body RMS during the fault vs the
    fail-safe current (0.5 A throughout the same window)."""
    from railmr_loop.fault_tolerance import run_with_faults
    p, chain = setup
    always = F.fault_script_from([fault("stuck", "carbody_front", t_s=0.0, duration_s=DUR),
                                  fault("stuck", "carbody_rear", t_s=0.0, duration_s=DUR)])
    fs, _ = run_with_faults(p, chain, always, seed=4)           # fail-safe from the monitor's arming on
    w = rows(T0, T0 + D)
    rms_fs = np.sqrt(np.mean(fs.accelerations[w, :3] ** 2, axis=0))
    for f in (fault("bias", "bogie_front", 0.3), fault("stuck", "carbody_rear")):
        res, _ = run(setup, f)
        rms = np.sqrt(np.mean(res.accelerations[w, :3] ** 2, axis=0))
        assert np.all(rms <= rms_fs), (f, rms, rms_fs)


@settings(max_examples=12, deadline=None, derandomize=True,          # the same examples on every run (CI)
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.sampled_from(F.SENSOR_KINDS + F.ACTUATOR_KINDS), st.integers(0, 3),
                          st.floats(0.0, 2.0), st.floats(0.005, 1.0), st.floats(0.001, 5.0)),
                min_size=1, max_size=5), st.integers(0, 2 ** 16))
def test_random_fault_scripts_never_give_an_invalid_current(setup, spec, seed):
    random_script_check(setup, spec, seed)


def random_script_check(setup, spec, seed):
    faults = []
    for kind, j, t_s, dur, v in spec:
        target = F.DAMPERS[j % 2] if kind in F.ACTUATOR_KINDS else F.ACCELEROMETERS[j]
        value = {"drop": min(v / 5.0, 1.0), "stamp_back": dur + v, "driver_lag": v / 50.0}.get(kind, v)
        faults.append(fault(kind, target, value, t_s, dur))
    res, log = run(setup, *faults, seed=seed)
    assert_valid_currents(res)
    assert np.all(np.isfinite(res.damper_force_n)) and np.all(np.isfinite(res.accelerations))


# ------------------------------------------------------------------ the speed-scheduled hinf (a detection observer)

HINF_DUR = 2.6


@pytest.fixture(scope="module")
def setup_hinf():
    from railmr_loop.chains import build_chain
    from railmr_loop.params import load_params
    p = load_params(None, {"simulation.duration_s": HINF_DUR, "simulation.warmup_s": 0.01, "simulation.seed": 4})
    return p, build_chain("hinf", p)


def test_hinf_monitored_with_a_detection_observer_and_fault_free_unchanged(setup_hinf):
    """The scheduled hinf's observer has accelerometer-bias states: the monitor judges the sensors on a
    detection observer beside it (no bias states), the control observer's reduced filters freeze the excluded
    sensors' bias states; without a fault the run is the engine's, bit for bit."""
    from railmr_loop.engine import run as engine_run
    from railmr_loop.fault_tolerance import monitored
    p, chain = setup_hinf
    ctrl = monitored(chain, p)
    assert ctrl is not None and ctrl.detection is not None and ctrl.detection.n_bias == 0
    obs = chain.system_controller.replica.ref.observer
    n_first_bias = obs.n - obs.n_bias
    L, sd = obs.grid[0].filter_without((2,))
    assert np.all(L[:, 2] == 0.0) and np.all(L[n_first_bias + 2] == 0.0)      # its column, its bias state's row
    assert np.abs(L[n_first_bias + np.array([0, 1, 3])]).max() > 0 and np.all(np.isfinite(sd))
    res, log = run(setup_hinf)
    ref = engine_run(p.plant, chain, seed=4)
    assert log["events"] == [] and not log["failsafe"].any()
    assert np.array_equal(res.accelerations, ref.accelerations) and np.array_equal(res.current_a, ref.current_a)


@pytest.mark.parametrize("kind,target,value,how", [
    ("stuck", "carbody_front", None, "flat"),
    ("stuck", "bogie_front", None, "flat"),
    ("noise", "carbody_rear", 0.1, "implausible"),
    ("noise", "bogie_front", 0.1, "implausible"),
    ("bias", "carbody_rear", 0.1, "implausible"),
    ("bias", "bogie_rear", 0.3, "implausible"),
    ("drop", "carbody_front", 1.0, "no samples"),
])
def test_hinf_sensor_fault_detected_excluded_and_recovered(setup_hinf, kind, target, value, how):
    res, log = run(setup_hinf, fault(kind, target, value))
    i = F.ACCELEROMETERS.index(target)
    t_det = next((t for t, s, w in events(log, target) if w != "recovered" and w.startswith(how)), None)
    assert t_det is not None and T0 - 1e-9 <= t_det <= T0 + 0.1, events(log)     # within 100 ms
    assert log["excluded"][rows(t_det + 0.002, T0 + D), i].mean() > 0.9          # left out of the update
    assert not log["failsafe"].any()
    t_rec = [t for t, s, w in events(log, target) if w == "recovered" and t >= T0 + D]
    assert t_rec and t_rec[0] <= HINF_DUR - 0.05, events(log)
    # no other sensor blamed while the faulty one is out (after it is back, the car-body sensor of a bogie
    # sensor's end is sometimes flagged ~0.3 s later: docs/reliability.md)
    assert [s for t, s, w in log["events"] if s != target and t < t_rec[0]] == []
    assert_valid_currents(res)


@pytest.mark.parametrize("chain_name", ["hinf-unscheduled", "hinf"])
@pytest.mark.parametrize("kind,target,value", [("coil_open", "damper_front", None), ("driver_lag", "damper_rear", 0.05)])
def test_damper_fault_with_coil_feedback_blames_no_sensor(setup, setup_hinf, chain_name, kind, target, value):
    """Coil feedback (reliability.coil_feedback): the observers' damper model takes the coil current the drivers
    report where it is off the modelled one, so a damper fault is named by the coil-current check and no
    accelerometer is blamed for the force it changes (no sensor left out, no fail-safe); without the feedback
    the sensors of that end are flagged (the behaviour before)."""
    from railmr_loop.chains import build_chain
    from railmr_loop.fault_tolerance import run_with_faults
    from railmr_loop.params import load_params
    p, chain = setup if chain_name == "hinf-unscheduled" else setup_hinf
    script = F.fault_script_from({"seed": 5, "faults": [fault(kind, target, value)]})
    res, log = run_with_faults(p, chain, script, seed=4)
    coil = [e for e in log["coil_events"] if e[2] != "recovered"]
    assert [e[1] for e in coil] == [target] and T0 <= coil[0][0] <= T0 + 0.3, log["coil_events"]
    assert log["events"] == [] and not log["failsafe"].any() and not log["excluded"].any()
    assert log["coil_reports_used"] > 0.5 * D * 1000                     # the model followed the reports
    assert_valid_currents(res)
    off = load_params(None, {"simulation.duration_s": p.plant.simulation.duration_s, "simulation.warmup_s": 0.01,
                             "simulation.seed": 4, "reliability.coil_feedback": False})
    res_off, log_off = run_with_faults(off, build_chain(chain_name, off), script, seed=4)
    end = target.split("_")[1]
    assert log_off["coil_reports_used"] == 0
    assert {s for t, s, w in log_off["events"] if w != "recovered"} & {f"carbody_{end}", f"bogie_{end}"}, \
        log_off["events"]


@pytest.mark.parametrize("target,value", [("bogie_front", 0.1), ("bogie_rear", 0.1), ("bogie_front", 0.2)])
def test_hinf_real_time_jump_rule_finds_small_bogie_biases_as_isolated_jumps(setup_hinf, target, value):
    """Real time judges the 12-sd jump over 2 samples (late forces give one-sample spikes); a bias step of
    0.1-0.2 m/s^2 on a bogie sensor (8-12 sd at its onset, then absorbed by the detection filter) was then not
    found on its own sensor (this seed: the car-body sensor of that end flagged instead). The isolated jump
    (that sensor alone beyond monitor_z, the next sample of the same sign) finds it within a few ms."""
    from railmr_loop.params import load_params
    p, chain = setup_hinf
    p_rt = load_params(None, {"simulation.duration_s": HINF_DUR, "simulation.warmup_s": 0.01, "simulation.seed": 4,
                              "reliability.monitor_z_jump_samples": 2})
    res, log = run((p_rt, chain), fault("bias", target, value))
    t_det = next((t for t, s, w in events(log, target) if w.startswith("implausible")), None)
    assert t_det is not None and T0 - 1e-9 <= t_det <= T0 + 0.01, events(log)
    why = next(w for t, s, w in events(log, target) if t == t_det)
    assert "alone (others" in why and "the same sign in the next sample" in why, why
    assert [s for t, s, w in log["events"] if s != target and t < T0 + D] == [], events(log)
    assert not log["failsafe"].any()
    assert_valid_currents(res)


@settings(max_examples=8, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.sampled_from(F.SENSOR_KINDS + F.ACTUATOR_KINDS), st.integers(0, 3),
                          st.floats(0.0, 2.0), st.floats(0.005, 1.0), st.floats(0.001, 5.0)),
                min_size=1, max_size=5), st.integers(0, 2 ** 16))
def test_hinf_random_fault_scripts_never_give_an_invalid_current(setup_hinf, spec, seed):
    random_script_check(setup_hinf, spec, seed)


# ------------------------------------------------------------------ the lock-step graph

@pytest.mark.ros
@pytest.mark.parametrize("chain_name", ["hinf-unscheduled", "hinf"])
def test_lockstep_graph_faults_equal_the_engine_and_are_reported(ros_env, tmp_path, chain_name):
    """The graph with a fault script (sensing relay and MR damper inject, the system controller's monitor
    detects and reacts, the damper controller commands the fail-safe current when asked) gives the
    engine's numbers; /diagnostics says WARN (one sensor excluded) and ERROR (two: fail-safe). ``hinf``: the
    speed-scheduled chain, its monitor on the detection observer."""
    from railmr_loop.chains import build_chain
    from railmr_loop.fault_tolerance import run_with_faults
    from railmr_loop.params import load_params
    dur, seed = 1.0, 3
    params = write_params(tmp_path / "p.yaml", reliability={"monitor_arm_s": 0.3})
    script, bag, npz = launch_lockstep_with_faults(
        ros_env, tmp_path, params, chain_name, dur, seed,
        "seed: 1\nfaults:\n"
        "  - {t_s: 0.4, duration_s: 0.3, target: carbody_front, kind: stuck}\n"
        "  - {t_s: 0.5, duration_s: 0.1, target: bogie_rear, kind: drop, value: 1.0}\n"
        "  - {t_s: 0.45, duration_s: 0.2, target: carbody_rear, kind: drop, value: 0.1}\n"
        "  - {t_s: 0.6, duration_s: 0.2, target: damper_front, kind: coil_open}\n")
    prm = load_params(params, {"simulation.duration_s": dur, "simulation.seed": seed})
    ref, log = run_with_faults(prm, build_chain(chain_name, prm), F.load_fault_script(script), seed=seed)
    assert log["failsafe"].any() and log["excluded"].any()
    with np.load(npz) as z:
        for key in ("accelerations", "damper_force_n"):
            got, want = z[key], getattr(ref, key)
            assert got.shape == want.shape
            assert np.abs(got - want).max() <= 1e-8 * np.abs(want).max(), key
    seen, last_of = bag_diagnostics(bag)
    levels = {lv for lv, _ in seen["railmr/system_controller"]}
    texts = [m for _, m in seen["railmr/system_controller"]]
    last = last_of["railmr/system_controller"]
    assert {1, 2} <= levels, levels
    assert any("carbody_front excluded (flat" in t for t in texts)
    assert any("fail-safe current" in t for t in texts)
    assert "bogie_rear: no samples for 10 ms" in last["monitor_events"]
    assert int(last["samples_missing.carbody_rear"]) > 0
    # the open coil (0.6-0.8 s): the damper controller sees it in the coil-current feedback (WARN, the damper
    # named), at the stamp the engine's monitor finds it; the commands are unchanged by it (equal above)
    dc = last_of["railmr/damper_controller"]
    assert (int(dc["coil_detections.damper_front"]), int(dc["coil_detections.damper_rear"])) == (1, 0), dc
    assert any(lv == 1 and "damper fault: damper_front: no coil current (open coil?)" in m
               for lv, m in seen["railmr/damper_controller"]), seen["railmr/damper_controller"]
    t_graph = float(dc["coil_events"].split(" ", 1)[0])
    eng = [e for e in log["coil_events"] if e[1] == "damper_front"]
    assert len(eng) == 1 and "no coil current" in eng[0][2]
    assert abs(t_graph - eng[0][0]) < 1.5e-3 and 0.6 <= t_graph < 0.65      # t from the first sample, both
    # coil feedback: the system controller's observers took the MR damper's reports for the open coil's periods,
    # as many as the engine's (the reports are collected with their sample: the numbers equal above)
    assert int(last["coil_reports_used"]) == log["coil_reports_used"] > 100, (last["coil_reports_used"], log)
    assert int(last["coil_reports"]) > 900


def test_all_sensors_lost_fail_safe_observer_reset_and_back():
    """Nothing arrives for 0.6 s (a stalled relay): every sensor faulty, fail-safe; after monitor_reset_s
    of fail-safe the observer starts over and the fail-safe holds until the monitor has armed again on
    complete samples; then normal control."""
    from railmr_loop.chains import build_chain
    from railmr_loop.fault_tolerance import run_with_faults
    from railmr_loop.params import load_params
    p2 = load_params(None, {"simulation.duration_s": DUR, "simulation.warmup_s": 0.01, "simulation.seed": 4,
                            "reliability.monitor_reset_s": 0.3, "reliability.monitor_arm_s": 0.4})
    # its own chain: the module's shared one has run the hypothesis-drawn scripts before, and once (a suite
    # run) this test then saw detections right after arming that it does not see alone
    chain = build_chain("hinf-unscheduled", p2)
    script = F.fault_script_from([fault("drop", s, 1.0, 0.9, 0.6) for s in F.ACCELEROMETERS])
    res, log = run_with_faults(p2, chain, script, seed=4)
    resets = [t for t, s, w in log["events"] if s == "observer"]
    assert len(resets) == 1 and abs(resets[0] - (0.9 + 0.01 + 0.3)) < 0.005, log["events"]
    fs = np.flatnonzero(log["failsafe"]) * 1e-3 + 0.01
    assert abs(fs[0] - 0.91) < 0.002 and abs(fs[-1] - (1.5 + 0.4)) < 0.005       # re-armed 0.4 s after
    np.testing.assert_array_equal(res.current_a[np.flatnonzero(log["failsafe"])], 0.5)
    assert_valid_currents(res)
