"""The vehicle speed signal of a speed-scheduled chain (issue 16): missing or implausible, held, lost,
recovered, through the lock-step graph (processes, DDS).

The plant injects the fault script's speed faults on ``/railmr/vehicle/speed``; the system and the damper
controller judge every speed (:class:`railmr_msgs_py.reliability.SpeedSignal`): an implausible one (a jump
faster than ``reliability.max_speed_rate_m_s2``, out of range, NaN) is replaced by the last plausible speed
for up to ``reliability.speed_hold_s`` (WARN), then the damper controller commands the fail-safe current
(ERROR) until a plausible speed is back. At a constant speed the held speed is the true one, so the run
equals the fault-free engine run until the hold runs out.
"""
from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest
from reliability_support import (  # noqa: F401
    RAILMR,
    bag_diagnostics,
    bag_status_sequence,
    launch_lockstep_with_faults,
    ns,
    ros_env,
    write_params,
)

from railmr_msgs_py import faults as F
from railmr_msgs_py.errors import RailmrUserError

I_FS, I_MAX = 0.5, 1.2
COMMANDS = "/railmr/damper_current_controller/commands"
SPEED = "/railmr/vehicle/speed"


def test_speed_fault_script_and_injector():
    script = F.fault_script_from([{"t_s": 0.5, "duration_s": 0.3, "target": "speed", "kind": "speed_offset",
                                   "value": 30.0},
                                  {"t_s": 1.0, "duration_s": 0.2, "target": "speed", "kind": "speed_lost"}])
    inj = F.SpeedFaultInjector(script, 1e-3)
    assert inj.apply(499, 83.0) == 83.0 and inj.apply(500, 83.0) == 113.0 and inj.apply(800, 83.0) == 83.0
    assert np.isnan(inj.apply(1000, 83.0)) and inj.apply(1200, 83.0) == 83.0
    assert "speed_offset 30 on speed" in script.faults[0].describe()
    assert not F.SpeedFaultInjector(F.fault_script_from([]), 1e-3)
    for bad, word in (({"kind": "speed_lost", "target": "carbody_front"}, "target"),
                      ({"kind": "speed_offset", "target": "speed"}, "value"),
                      ({"kind": "bias", "target": "speed", "value": 1.0}, "target")):
        with pytest.raises(RailmrUserError, match=word):
            F.fault_script_from([{"t_s": 0.0, "duration_s": 0.1, **bad}])


@pytest.mark.ros
def test_lockstep_speed_faults_held_lost_recovered(ros_env, tmp_path):
    from railmr_bringup import bag as B
    from railmr_loop.chains import build_chain
    from railmr_loop.engine import run
    from railmr_loop.params import load_params
    from railmr_msgs_py.cdr import decode_current
    dur, seed = 4.0, 7
    # with the sensor monitor (hinf's default): its replica is told the fail-safe current of a lost speed per
    # sample, so the monitor blames no sensor for it
    params = write_params(tmp_path / "p.yaml")
    _script, bag, npz = launch_lockstep_with_faults(
        ros_env, tmp_path, params, "hinf", dur, seed,
        "faults:\n"
        "  - {t_s: 0.5, duration_s: 0.3, target: speed, kind: speed_offset, value: 30.0}\n"
        "  - {t_s: 1.0, duration_s: 2.5, target: speed, kind: speed_lost}\n")
    prm = load_params(params, {"simulation.duration_s": dur, "simulation.seed": seed})
    ref = run(prm.plant, build_chain("hinf", prm), seed=seed)
    warm = prm.simulation.warmup_s
    with np.load(npz) as z:
        got = z["damper_force_n"]
    want = ref.damper_force_n
    assert got.shape == want.shape
    # held at the true (constant) speed: the fault-free run, bit for bit up to a tolerance, until the hold
    # of the lost speed runs out (2 s after the last plausible speed at t = 1 s)
    k_end = int(round((2.95 - warm) / 1e-3))
    assert np.abs(got[:k_end] - want[:k_end]).max() <= 1e-9 * np.abs(want).max()
    assert np.abs(got[k_end:] - want[k_end:]).max() > 1e-3 * np.abs(want).max()     # then fail-safe: another run
    cmds = [decode_current(data) for _top, _typ, _t, data in B.iter_messages(bag, [COMMANDS])]
    stamps = np.array([c[0] for c in cmds])
    cur = np.array([c[1] for c in cmds])
    assert np.all(np.isfinite(cur)) and cur.min() >= 0.0 and cur.max() <= I_MAX
    t = (stamps - stamps.min()) * 1e-9
    lost = (t > 3.1) & (t < 3.45)
    assert lost.sum() > 300 and np.all(cur[lost] == I_FS)           # no speed: the fail-safe current
    assert np.any(cur[t > 3.6] != I_FS)                             # a plausible speed again: control
    assert np.any(cur[(t > 2.0) & (t < 2.9)] != I_FS)               # held: control went on
    seen, last = bag_diagnostics(bag)
    for role in ("system_controller", "damper_controller"):
        msgs = seen[f"railmr/{role}"]
        assert any(lv == 1 and "vehicle speed a jump of +30 m/s" in m and "holding the last plausible speed 300.0 km/h"
                   in m for lv, m in msgs), msgs
        assert any(lv == 1 and "vehicle speed missing" in m for lv, m in msgs), msgs
        assert any(lv == 2 and "no plausible speed for more than 2 s" in m for lv, m in msgs), msgs
        assert int(last[f"railmr/{role}"]["speed_lost"]) in range(450, 551)
        assert int(last[f"railmr/{role}"]["speed_held"]) in range(2250, 2351)
    assert any("fail-safe current 0.5 A" in m for _, m in seen["railmr/damper_controller"])
    assert int(last["railmr/damper_controller"]["speed_failsafe_commands"]) in range(450, 551)


@pytest.mark.ros
def test_a_profile_steeper_than_the_plausible_rate_is_one_error(ros_env, tmp_path):
    params = write_params(tmp_path / "p.yaml", simulation={"speed_profile": "points", "speed_profile_t_s": [0.0, 1.0],
                                                         "speed_profile_kmh": [200.0, 300.0]})   # 27.8 m/s^2
    p = subprocess.run(ns([RAILMR, "launch", "--params", params, "--controller", "hinf", "--duration", 0.5,
                           "--quiet-nodes"]), env=ros_env, capture_output=True, text=True, timeout=200)
    assert p.returncode == 2, p.stderr[-2000:]
    assert "reliability.max_speed_rate_m_s2" in p.stderr and "27.8 m/s^2" in p.stderr
    assert "started" not in p.stderr                                 # before any node


@pytest.mark.ros
def test_realtime_speed_messages_that_stop_are_held_then_fail_safe(ros_env, tmp_path):
    """Real time: the speed topic falls silent (``speed_silent``). Both speed-scheduled nodes give a sample's
    speed up once it is ``speed_gap_samples`` overdue and judge it missing: the last plausible speed for
    ``speed_hold_s`` (control goes on, WARN), then the fail-safe current (ERROR), control again when
    messages are back; the input watchdog does not trip on the silent topic."""
    from railmr_msgs_py.cdr import decode_current
    # with the sensor monitor (hinf's default), as a bench runs it
    params = write_params(tmp_path / "p.yaml")
    script = tmp_path / "faults.yaml"
    script.write_text("faults:\n"
                      "  - {t_s: 1.0, duration_s: 0.8, target: speed, kind: speed_silent}\n"
                      "  - {t_s: 2.5, duration_s: 3.0, target: speed, kind: speed_silent}\n")
    bag = tmp_path / "bag"
    p = subprocess.run(ns([RAILMR, "launch", "--params", params, "--controller", "hinf", "--mode", "realtime",
                           "--compose", "--duration", 6.5, "--faults", script, "--record", bag, "--quiet-nodes",
                           "--ready-timeout", 120]), env=ros_env, capture_output=True, text=True, timeout=400)
    assert p.returncode == 0, p.stderr[-3000:]
    from railmr_bringup import bag as B
    cmds = [decode_current(data) for _top, _typ, _t, data in B.iter_messages(bag, [COMMANDS])]
    stamps = np.array([c[0] for c in cmds])
    cur = np.array([c[1] for c in cmds])
    assert np.all(np.isfinite(cur)) and cur.min() >= 0.0 and cur.max() <= I_MAX
    t = (stamps - stamps.min()) * 1e-9
    held = (t > 1.2) & (t < 1.7)
    assert held.sum() > 300 and np.mean(np.all(cur[held] == I_FS, axis=1)) < 0.2     # held: control went on
    lost = (t > 4.7) & (t < 5.3)                     # 2 s after the last speed at 2.5 s, before it is back
    assert lost.sum() > 300 and np.all(cur[lost] == I_FS)
    assert np.mean(np.all(cur[t > 5.8] == I_FS, axis=1)) < 0.2                       # back: control
    seen, last = bag_diagnostics(bag)
    statuses = bag_status_sequence(bag)
    speed_t = np.array([t * 1e-9 for _top, _typ, t, _d in B.iter_messages(bag, [SPEED])])
    resumed = speed_t[np.argmax(np.diff(speed_t)) + 1]       # the first speed message after the long silence
    for role in ("system_controller", "damper_controller"):
        msgs, vals = seen[f"railmr/{role}"], last[f"railmr/{role}"]
        assert any(lv == 1 and "vehicle speed missing" in m and "holding the last plausible speed" in m
                   for lv, m in msgs), msgs
        assert any(lv == 2 and "no plausible speed for more than 2 s" in m for lv, m in msgs), msgs
        # the ERROR lasts until the speed is back: no other source's OK clears it (the sensor monitor's periodic
        # status did, 2 ms after it was set). How long that is depends on the load (on a loaded CI machine the
        # ERROR came 0.14 s before the speed was back: the silence 2.58 s in the bag, the hold ending 2.44 s in).
        seq = statuses[f"railmr/{role}"]
        t_err = next(t for t, lv, m in seq if lv == 2 and "no plausible speed" in m)
        t_ok = next((t for t, lv, _m in seq if t > t_err and lv < 2), math.inf)
        assert t_err < resumed <= t_ok + 0.05 and t_ok < math.inf, (role, t_err, resumed, t_ok, seq)
        assert int(vals["speed_messages_missing"]) in range(3000, 3801), vals      # 3.8 s silent, 5 each given up
        assert int(vals["speed_lost"]) in range(600, 1100), vals
    dc = last["railmr/damper_controller"]
    assert int(dc["speed_failsafe_commands"]) in range(600, 1100), dc
    assert int(dc.get("watchdog_trips", 0)) == 0, dc


@pytest.mark.ros
def test_a_silent_speed_in_lockstep_is_one_error(ros_env, tmp_path):
    script = tmp_path / "faults.yaml"
    script.write_text("faults:\n  - {t_s: 1.0, duration_s: 0.5, target: speed, kind: speed_silent}\n")
    p = subprocess.run(ns([RAILMR, "launch", "--controller", "hinf", "--duration", 2.0, "--faults", script]),
                       env=ros_env, capture_output=True, text=True, timeout=200)
    assert p.returncode == 2, p.stderr[-2000:]
    assert "speed_silent needs --mode realtime" in p.stderr and "started" not in p.stderr
