"""Damper faults from the current driver's feedback (railmr_damper.coil_monitor, issue 16)."""
import dataclasses
import math

import numpy as np

from railmr_damper.bouc_wen import MRDamperPair
from railmr_damper.coil_monitor import CoilCurrentMonitor
from railmr_loop.params import load_params
from railmr_msgs_py import faults as F

P = load_params()
DT = 1e-3
MS = 1_000_000


def _monitor(lag=0.0, **kw):
    args = dict(tol_a=0.1, window=20, bad=10, recover_samples=500)
    args.update(kw)
    return CoilCurrentMonitor(0.0, 1.2, lag, **args)


def _run(commands, script=None, lag_tau=0.0, delay=25, **kw):
    """Commands through a delay of ``delay`` samples and the virtual dampers (with the fault script's damper
    faults, as the MR damper node applies them), their coil currents reported to a monitor: the events."""
    damper = dataclasses.replace(P.damper, driver_time_constant_s=lag_tau)
    pair = MRDamperPair(damper, DT)
    inj = F.ActuatorFaultInjector(F.fault_script_from(script or []), DT)
    mon = _monitor(lag=math.exp(-DT / lag_tau) if lag_tau > 0 else 0.0, **kw)
    events = []
    for k, cmd in enumerate(commands):
        mon.commanded((k + delay) * MS, cmd)                   # what is sent for sample k acts at k + delay
        j = k - delay
        applied = commands[j] if j >= 0 else np.zeros(2)
        if inj:
            applied = inj.apply(k, applied)
        pair.step(np.zeros(2), np.full(2, 0.05 * math.sin(k * 0.01)), applied)
        events += mon.reported(k * MS, pair.coil_current_a)
    return mon, events


def _commands(n=4000, seed=3):
    rng = np.random.default_rng(seed)
    c = np.clip(0.6 + 0.5 * np.sin(np.arange(n)[:, None] * np.array([0.007, 0.011])) + rng.normal(0, 0.05, (n, 2)),
                0.0, 1.2)
    return c


def test_a_healthy_driver_is_never_flagged_with_or_without_its_lag():
    for tau in (0.0, 0.01):
        mon, events = _run(_commands(), lag_tau=tau)
        assert events == [] and (mon.compared, mon.unmatched) == (4000 - 25, 25), tau   # none sent for 0..24
        assert max(mon.residual_max_a) < 1e-9, tau


def test_an_open_coil_is_detected_named_and_recovered():
    script = [{"t_s": 1.0, "duration_s": 1.0, "target": "damper_front", "kind": "coil_open"}]
    mon, events = _run(_commands(), script)
    assert [(e[1], e[2]) for e in events] == [("damper_front", "detected"), ("damper_front", "recovered")]
    t_det = events[0][0] / 1e9
    assert 1.0 <= t_det <= 1.0 + 0.011                       # 10 bad samples: 10 ms at these currents
    assert "no coil current (open coil?)" in events[0][3]
    assert 2.49 <= events[1][0] / 1e9 <= 2.52                  # 0.5 s clean after the fault's end
    assert mon.detections == [1, 0] and mon.faulty == [False, False]
    assert mon.message() == ""


def test_a_lagging_driver_is_detected_when_the_current_moves():
    script = [{"t_s": 1.0, "duration_s": 1.0, "target": "damper_rear", "kind": "driver_lag", "value": 0.05}]
    steps = np.repeat(np.array([[0.2, 0.2], [1.0, 1.0]]), 100, axis=0)
    cmds = np.tile(steps, (20, 1))                             # a command stepping 0.2 <-> 1.0 A every 0.1 s
    mon, events = _run(cmds, script)
    det = [e for e in events if e[2] == "detected"]
    assert [e[1] for e in det] == ["damper_rear"] and 1.0 <= det[0][0] / 1e9 <= 1.15
    assert "off its command" in det[0][3]
    assert mon.faulty == [False, False] or events[-1][2] == "recovered"


def test_a_fault_while_nothing_is_commanded_is_not_an_alarm():
    script = [{"t_s": 1.0, "duration_s": 1.0, "target": "damper_front", "kind": "coil_open"}]
    mon, events = _run(np.zeros((3000, 2)), script)
    assert events == []


def test_reports_without_a_command_and_lost_reports():
    mon = _monitor()
    assert mon.reported(5 * MS, [0.0, 0.0]) == [] and mon.unmatched == 1
    for k in range(10):
        mon.commanded(k * MS, [1.0, 1.0])
    assert mon.reported(7 * MS, [1.0, 1.0]) == [] and mon.compared == 1    # 0..6 never reported: skipped
    assert mon.reported(9 * MS, [1.0, math.nan]) == [] and mon.residual_max_a == [0.0, 0.0]


def test_the_bad_count_is_over_the_window_only():
    """``coil_bad_samples`` (10) of the last ``coil_window_samples`` (20): an off sample that has left the window
    no longer counts (the monitor keeps a running count beside the window)."""
    m = CoilCurrentMonitor(0.0, 1.2, 0.0, 0.1, 20, 10, 500)
    events = []
    # 9 off, 11 within the tolerance, then off again and again: every window holds exactly 9 off samples
    pattern = [True] * 9 + [False] * 11 + [True] * 9 + [False] * 11
    for k, off in enumerate(pattern):
        m.commanded(k, [0.5, 0.5])
        events += m.reported(k, [0.0 if off else 0.5, 0.5])
    assert events == [] and m.faulty == [False, False] and m.compared == len(pattern)
    k = len(pattern)
    for off in [False] * 9 + [True] * 9:                          # the old offs leave, 9 new ones: still none
        m.commanded(k, [0.5, 0.5])
        events += m.reported(k, [0.0 if off else 0.5, 0.5])
        k += 1
    assert events == []
    m.commanded(k, [0.5, 0.5])                                    # the tenth off in the window: found
    events = m.reported(k, [0.0, 0.5])
    assert [e[1:3] for e in events] == [("damper_front", "detected")] and "10 of the last 20" in events[0][3]
    assert m.residual_max_a == [0.5, 0.0]
