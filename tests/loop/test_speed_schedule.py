"""Speed scheduling (issue 14): the schedule's weights, no transient at the grid points, the speed as a loop
input, the unscheduled chain unchanged."""
from __future__ import annotations

import numpy as np
import pytest

from railmr_bringup.envelope_study import markdown, schedule_jumps
from railmr_controller.hinf_controller import ScheduledHinfController
from railmr_loop.chains import build_chain, speed_consumers
from railmr_loop.engine import run
from railmr_loop.params import load_params
from railmr_loop.results import CARBODY
from railmr_msgs_py import reliability as R
from railmr_plant.plant import Plant
from railmr_plant.speed import SpeedSchedule

PARAMS = load_params()
GRID = SpeedSchedule.from_kmh(PARAMS.controller.schedule_speeds_kmh)


def test_weights_are_continuous_exact_at_the_grid_and_clamped():
    g = GRID.speeds_m_s
    for k, v in enumerate(g):
        i, j, a = GRID.weights(v)
        assert (1 - a) * (i == k) + a * (j == k) == 1.0            # the design itself at a grid speed
    assert GRID.weights(g[0] - 5) == (0, 0, 0.0) and GRID.weights(g[-1] + 5) == (3, 3, 0.0)
    vals = [1.0, 2.0, 4.0, 8.0]
    eps = 1e-9
    for v in g[1:-1]:
        assert abs(GRID.interpolate(vals, v - eps) - GRID.interpolate(vals, v + eps)) < 1e-6
    assert GRID.interpolate(vals, float("nan")) == 1.0             # NaN: the lowest design (inputs are guarded)


def _hinf_system(p):
    chain = build_chain("hinf", p, kernels=False)
    demand = chain.system_controller.demand
    assert isinstance(demand, ScheduledHinfController) and demand.n_designs == 4
    return demand


def test_scheduled_hinf_has_no_jump_when_the_speed_crosses_a_grid_point():
    """The H-infinity designs all run on the same inputs; the schedule only blends their outputs. Over a
    ramp through the 250 and 300 km/h grid points the force change the schedule itself causes in one period
    (the same state and input, this period's speed against the last one's) stays below 5 N (measured 1.2 N
    with these deliberately different designs, on a ramp 5x the issue's 60 s one); switching to the nearest
    design instead would jump by the designs' difference (measured ~3 kN here, > 1000x). (The shipped
    designs differ only where their gains do: the semi-active H-infinity models, the car body's yaw and
    rolling pendulum, do not depend on the speed; the observer does.)"""
    demand = _hinf_system(PARAMS.with_overrides({"controller.schedule_yaw_velocity_gain": [30.0, 45.0, 60.0, 45.0],
                                                 "controller.schedule_lateral_velocity_gain": [60.0, 40.0, 30.0, 40.0]}))
    rng = np.random.default_rng(3)
    dt = demand.dt
    n = 4000
    speeds = np.linspace(240.0, 320.0, n) / 3.6            # 80 km/h in 4 s: 5x the issue's 60 s ramp's rate
    y = np.cumsum(rng.normal(scale=0.02, size=(n, 2)), axis=0) * dt * 50   # a wandering damper-point velocity
    induced, switched = [], []
    demand.reset()
    demand.set_speed(speeds[0])

    def blend(r, w):
        i, j, a = w
        return (1.0 - a) * r[2 * i:2 * i + 2] + a * r[2 * j:2 * j + 2]

    for k in range(n):
        state, w_prev = demand.state.copy(), demand.weights
        demand.set_speed(speeds[k])
        f = demand.step(y[k])
        r = demand._M @ state + demand._N @ y[k]              # the same period's designs' outputs
        np.testing.assert_allclose(blend(r, demand.weights), f, rtol=1e-12, atol=1e-9)
        induced.append(np.abs(f - blend(r, w_prev)).max())  # this period's speed against the last one's
        i, j, a = demand.weights
        switched.append(np.abs(r[2 * i:2 * i + 2] - r[2 * j:2 * j + 2]).max())   # nearest-design switching
    print(f"largest schedule-induced step {max(induced):.3g} N, nearest-design switching {max(switched):.4g} N")
    assert max(induced) < 5.0
    assert max(induced) < 1e-3 * max(switched)


def test_scheduled_chain_on_a_ramp_has_no_bump_at_the_grid_points():
    """The whole chain (kernels) on a 3 s ramp 240 -> 320 km/h: the largest one-period change of the damper
    force within 10 ms of a grid crossing is no larger than the largest elsewhere in the run."""
    p = PARAMS.with_overrides({"simulation.duration_s": 3.0, "simulation.warmup_s": 1.0,
                               "simulation.speed_profile": "points", "simulation.speed_profile_t_s": [0.0, 3.0],
                               "simulation.speed_profile_kmh": [240.0, 320.0]})
    res = run(p.plant, build_chain("hinf", p), seed=5)
    plant = Plant(p.plant, semi_active=True, seed=5)
    speed = plant.speed_samples[plant.n_warmup:plant.n_warmup + res.t.size]
    j = schedule_jumps(res, speed, GRID.speeds_m_s)
    assert [round(c[0]) for c in j["crossings_kmh_t_s"]] == [250, 300]
    assert j["max_force_step_near_n"] <= j["max_force_step_elsewhere_n"]
    # near each crossing the current moves at most by the rate limit of that grid speed (250 km/h: 20 A/s, the
    # largest of the run, so the run's largest step may be there; 300 km/h: 15 A/s)
    rates = dict(zip(p.controller.schedule_speeds_kmh, p.controller.schedule_current_rate_a_per_s))
    dt = p.control_period_s
    steps = np.abs(np.diff(res.current_a, axis=0)).max(axis=1)
    for kmh, t_c in j["crossings_kmh_t_s"]:
        near = np.abs(res.t[1:] - t_c) <= 0.01
        assert near.any() and steps[near].max() <= rates[round(kmh)] * dt * 1.01 + 1e-12, kmh   # (V moves 0.3 km/h)


def test_unscheduled_hinf_is_the_issue_4_chain():
    """``hinf-unscheduled`` keeps the issue-4 numbers: one design, no speed input (a constant profile:
    bit-identical to the run before the speed profiles)."""
    p = PARAMS.with_overrides({"simulation.duration_s": 0.5})
    chain = build_chain("hinf-unscheduled", p)
    assert not getattr(chain.system_controller, "scheduled", False)
    assert speed_consumers("hinf-unscheduled", p) == () and speed_consumers("passive", p) == ()
    assert speed_consumers("hinf", p) == ("system_controller", "damper_controller")
    one = p.with_overrides({"controller.schedule_speeds_kmh": [300.0], "controller.schedule_yaw_velocity_gain": [45.0],
                            "controller.schedule_lateral_velocity_gain": [40.0], "controller.schedule_yaw_priority": [1.0],
                            "controller.schedule_current_rate_a_per_s": [15.0]})
    assert speed_consumers("hinf", one) == ()


@pytest.mark.parametrize("v,ok", [(83.3, True), (0.0, True), (-1.0, False), (151.0, False), (float("nan"), False),
                                  (float("inf"), False)])
def test_speed_input_guard(v, ok):
    rel = R.ReliabilityParams()
    sig = R.SpeedSignal(rel.max_speed_m_s, rel.max_speed_rate_m_s2, rel.speed_hold_s)
    assert (sig.reason(0.0, v) == "") == ok


def test_speed_signal_holds_then_loses_then_recovers():
    """Issue 16: a jumping or missing speed is replaced by the last plausible one for speed_hold_s, then
    there is none; a speed reachable from the last plausible one at the rate bound ends it."""
    sig = R.SpeedSignal(max_speed_m_s=150.0, max_rate_m_s2=5.0, hold_s=2.0)
    dt, v0 = 1e-3, 83.0
    for k in range(100):                                   # a train accelerating at 1 m/s^2: plausible
        assert sig.judge(k * dt, v0 + k * dt) == (v0 + k * dt, R.SPEED_OK, "")
    good = v0 + 99 * dt
    use, state, why = sig.judge(0.100, good + 20.0)        # +20 m/s in 1 ms: a jump
    assert (use, state) == (good, R.SPEED_HELD) and "jump" in why
    use, state, why = sig.judge(0.5, float("nan"))
    assert (use, state) == (good, R.SPEED_HELD) and "missing" in why
    use, state, _ = sig.judge(0.099 + 1.95, -3.0)          # still within the hold
    assert state == R.SPEED_HELD
    use, state, why = sig.judge(0.099 + 2.01, float("nan"))
    assert (use, state) == (None, R.SPEED_LOST)
    # 3 s after the last plausible speed, 10 m/s more is reachable at 5 m/s^2: plausible again
    assert sig.judge(3.099, good + 10.0) == (good + 10.0, R.SPEED_OK, "")
    assert (sig.implausible, sig.held, sig.lost) == (4, 3, 1)
    fresh = R.SpeedSignal(150.0, 5.0, 2.0)
    assert fresh.judge(0.0, float("nan"))[:2] == (None, R.SPEED_LOST)   # nothing plausible yet: no speed


def test_envelope_table_without_the_constant_current_references():
    """``envelope_study ... --no-currents``: the table shows '-' for the best-constant-current column (it raised
    KeyError before)."""
    red = {"mean": {k: 40.0 + i for i, k in enumerate(CARBODY)}, "sd": {k: 3.0 for k in CARBODY},
           "worst": "yt2", "worst_pct": -5.0}
    cell = {"constant-0A": {"vs_passive": red}, "constant": {}, "best_current_a": {},
            "hinf": {"vs_passive": red, "vs_0A": red, "vs_best_current": {}}}
    row = markdown({"350": cell}, ["hinf"]).splitlines()[-1]
    assert row.startswith("| 350 | **hinf** | +40.0 ± 3.0 / +41.0 ± 3.0 / +42.0 ± 3.0 | yt2 -5.0 |")
    assert row.endswith("| - |")
