"""Controller-side fault handling of the observer chains, and the engine run with a fault script (issue 16).

:class:`MonitoredShapingController` wraps the kernel system controller of an observer chain
(``hinf``, ``hinf-ideal-inverse``, ``observer-skyhook``: :class:`~.kernels.components.KernelShapingController`)
with a :class:`railmr_controller.sensor_monitor.SensorMonitor`: before each step it predicts the four
accelerometers from the observer replica's state, lets the monitor judge the sample, swaps the Kalman
gain without the sensors the monitor excludes into the kernel's observer tuple (the steady-state
gains of the filters on every subset of the sensors are solved once, here) and
feeds the excluded sensors' predictions in their place. With no sensor excluded the kernel runs
exactly as without the wrapper (the same gain object, the same values): fault-free numbers do not
change. :attr:`failsafe` asks the damper side for ``reliability.failsafe_current_a``.

:func:`run_with_faults` is :func:`railmr_loop.engine.run` of such a chain with a fault script
(:mod:`railmr_msgs_py.faults`): the accelerometer faults on the delayed samples, what a strictly
increasing stamp guard keeps of them, the monitored controller, the fail-safe current, the damper
faults on the currents the coils carry: the same steps, in the same order, as the lock-step graph.
"""
from __future__ import annotations

import math
from collections import deque
from itertools import combinations

import numpy as np

from railmr_controller.sensor_monitor import MonitorSettings, SensorMonitor
from railmr_damper.coil_monitor import CoilCurrentMonitor
from railmr_damper.velocity_estimator import ObserverParams
from railmr_msgs_py import faults as F
from railmr_msgs_py.reliability import ReliabilityParams
from railmr_plant.plant import Plant

from .engine import Chain, RunResult
from .kernels import observer_chain as K
from .kernels.components import KernelShapingController
from .kernels.monitor import detection_predict, detection_update, predict_accelerometers, routine_step
from .params import RailmrParams

#: the detection observer's accelerometer noise (m/s^2): the issue-4 observer's (velocity_estimator default)
DETECTION_NOISE_M_S2 = 0.01


def _c(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def note_current(damper_controller, current) -> None:
    """Tell a kernel damper controller (or replica) which current the coils actually got (the fail-safe
    one): its rate limit continues from it and its observer's damper model uses it."""
    note = getattr(damper_controller, "note_current", None)
    if note is not None:
        note(current)


class MonitoredShapingController:
    """A ``SystemController`` (see the module docstring); :meth:`step_sample` takes NaN for a missing
    sample, :meth:`rejected` counts stamps the node's guard rejected."""

    monitored = True

    def __init__(self, inner: KernelShapingController, rel: ReliabilityParams, nominal_speed_m_s: float | None = None):
        self.inner = inner
        self.dt = inner.dt
        rep = inner.replica
        control_obs = rep.ref.observer
        # speed-scheduled observers (issue 14): the filters without a sensor, and the monitor's sds, are those
        # of the grid design nearest the chain's nominal speed (simulation.speed_kmh)
        grid = getattr(control_obs, "grid", None) or [control_obs]
        self._schedule = getattr(control_obs, "schedule", None)
        g = 0
        if self._schedule is not None and nominal_speed_m_s is not None:
            i, j, a = self._schedule.weights(float(nominal_speed_m_s))
            g = i if a < 0.5 else j
        control_nominal = grid[g]
        # the filter the monitor judges the accelerometers on: the control observer itself, unless it models
        # accelerometer biases (the scheduled hinf: noise 0.08 m/s^2 and a bias walk per sensor, built to
        # ride through sensor errors, so a bias step is partly taken as the sensor's bias and a bogie
        # sensor's innovation is ~0.1 m/s^2 RMS: measured, bias 0.3 m/s^2 on a bogie sensor undetected);
        # then a detection observer beside it: the issue-4 filter (no bias states, DETECTION_NOISE_M_S2) on
        # the same design model and speed grid (its matrices blended in V like the control observer's), the
        # same damper-model forces and the monitor's choice of sensors
        self.detection = None
        obs = control_nominal
        if getattr(control_obs, "n_bias", 0):
            settings = ObserverParams(noise_m_s2=DETECTION_NOISE_M_S2, track_scale=control_obs.params.track_scale)
            det_grid = [o.twin(settings) for o in grid]
            obs = self.detection = det_grid[g]
            self._det_stacks = tuple(_c(np.stack([getattr(o, k) for o in det_grid]))
                                     for k in ("Phi", "_GF", "Cy", "_DF", "L"))
            self._det_ob = tuple(_c(st[g]) for st in self._det_stacks[:4])
            self._det_L0 = _c(self._det_stacks[4][g])
            self._det_speed = None
            self._det_gains: dict[tuple, np.ndarray] = {(): self._det_L0}
            self._det_x, self._det_xp, self._det_yp = np.zeros(obs.n), np.zeros(obs.n), np.zeros(4)
        # the full gain: kept on the replica, so that a controller wrapped again after a run that ended with a
        # sensor excluded (its reduced gain still in the tuple) starts from the full one
        self._L0 = getattr(rep, "unmonitored_gain", None)
        if self._L0 is None:
            self._L0 = rep.unmonitored_gain = rep.ob[4]
        _, sd_full = obs.filter_without(())
        self._gains: dict[tuple, np.ndarray] = {(): self._L0}
        sds: dict[tuple, np.ndarray] = {}
        for n in (1, 2, 3):                       # every filter on a subset of the sensors (~0.3 s here)
            for key in combinations(range(4), n):
                L, sd = obs.filter_without(key)
                sds[key] = sd
                if self.detection is None:
                    self._gains[key] = _c(L)
                else:                             # the control observer's own reduced filters (bias walks frozen)
                    self._det_gains[key] = _c(L)
                    self._gains[key] = _c(control_nominal.filter_without(key)[0])
        self.monitor = SensorMonitor(MonitorSettings.from_reliability(rel), self.dt, sd_full, sds)
        self.monitor.fast = routine_step          # the routine period compiled (the same arithmetic)
        self.failsafe_current = np.full(2, float(rel.failsafe_current_a))
        # coil feedback (reliability.coil_feedback): the replica's observer-timeline damper model takes the
        # reported coil current where it differs from its own by more than the tolerance
        self.coil_feedback = bool(rel.coil_feedback)
        rep.cfg[K.C_COILTOL] = float(rel.coil_feedback_tolerance_a)
        self.coil_reports_used = 0
        self.n_reset = max(int(round(rel.monitor_reset_s / self.dt)), 1)
        self.accel_limit = rel.max_abs_accel_m_s2
        self._key: tuple = ()
        self.failsafe = False
        self._fs_run = 0
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load) the monitor's kernels now, not inside the first period of a real-time run."""
        m = self.monitor
        z4 = np.zeros(4)
        routine_step(z4, z4, z4.copy(), np.zeros(4, dtype=np.int64), np.zeros(4, dtype=np.int64), np.ones(4),
                     z4.copy(), np.zeros((4, 5), dtype=bool), np.zeros(4, dtype=np.int64),
                     np.ones(4, dtype=np.int64), z4.copy(), np.zeros(4, dtype=np.int64), m._cfg, m._icfg)
        if self.detection is not None:
            n = self._det_x.size
            detection_predict(self._det_ob, np.zeros(n), np.zeros(2), np.zeros(n), np.zeros(4))
            detection_update(self._det_L0, np.zeros(n), z4, z4, np.zeros(4, dtype=bool), np.zeros(n))

    # the SystemController interface
    def reset(self) -> None:
        self.inner.reset()
        self._key = None                          # put the full gain in, whatever the tuple holds
        self._set_gain(())
        self._reset_detection()
        self.monitor.reset()
        self.failsafe = False
        self._fs_run = 0
        self.coil_reports_used = 0

    def _restart(self, why: str) -> None:
        """Reset the observer (and the whole controller state) and the monitor; fail-safe until re-armed. A coil
        report given for this sample (:meth:`report_coil_current`) is kept."""
        report = self.inner.replica.st[K.OREP:K.OREP + 2].copy()
        self.inner.reset()
        self.inner.replica.st[K.OREP:K.OREP + 2] = report
        self._set_gain(())
        self._reset_detection()
        self.monitor.restart(why)
        self._fs_run = 0

    @property
    def predicted_piston_velocity_m_s(self) -> np.ndarray:
        return self.inner.predicted_piston_velocity_m_s

    def note_coil_current(self, current) -> None:
        """:meth:`KernelShapingController.note_coil_current` (the damper side's fail-safe for another reason)."""
        self.inner.note_coil_current(current)

    def step(self, accelerometers) -> np.ndarray:
        return self.step_sample(accelerometers)

    def set_speed(self, speed_m_s: float) -> None:
        """Speed scheduling (issue 14) of the controller inside. The monitor's gains without a sensor are
        those of the design at the chain's nominal speed (``simulation.speed_kmh``): with a sensor excluded
        at another speed the observer runs on them (not scheduled; noted in docs/reliability.md)."""
        set_speed = getattr(self.inner, "set_speed", None)
        if set_speed is None:
            return
        if self.detection is not None and self._schedule is not None and speed_m_s != self._det_speed:
            self._det_speed = speed_m_s            # the detection filter blended in V (in place)
            i, j, a = self._schedule.weights(float(speed_m_s))
            for out, st in zip((*self._det_ob, self._det_L0), self._det_stacks):
                np.add((1.0 - a) * st[i], a * st[j], out=out)
        key = self._key
        if key != ():       # the schedule blends the observer's matrices in place: into the full gain only
            r = self.inner.replica
            r.ob = (*r.ob[:4], self._L0, *r.ob[5:])
            self._key = ()
        set_speed(speed_m_s)
        if key != ():
            self._set_gain(key)                # the sensor stays excluded

    def report_coil_current(self, current) -> None:
        """The coil current the drivers report for the period this controller's observers model next: the
        period whose force the *next* sample holds, i.e. the report stamped ``t_(k - d_s)`` before the sample
        stamped ``t_k`` is stepped (``loop.sensing_delay_s`` = ``d_s`` periods; the report of a period comes when
        its force acts). Call it before :meth:`step_sample`; without a report (a bench without current
        feedback) the observers model the commanded current. Off with ``reliability.coil_feedback: false``."""
        if self.coil_feedback:
            self.inner.replica.report_coil_current(current)

    # monitoring
    def rejected(self, i: int, n: int = 1) -> None:
        self.monitor.rejected(i, n)

    def predicted_accelerometers(self) -> np.ndarray:
        """The observer's prediction of this period's accelerometers (before their update)."""
        r = self.inner.replica
        out = np.empty(4)
        predict_accelerometers(r.ob, r.x, r.st, K.FOBS, out)
        return out

    def _reset_detection(self) -> None:
        if self.detection is not None:
            self._det_x[:] = 0.0

    def _detection_predicted(self) -> np.ndarray:
        """The detection observer's prediction of this period's accelerometers (its own buffer, its prior kept
        for its update), with the replica's damper-model force over the last period, as the control observer's."""
        detection_predict(self._det_ob, self._det_x, self.inner.replica.st[K.FOBS:K.FOBS + 2], self._det_xp,
                          self._det_yp)
        return self._det_yp

    @staticmethod
    def _reduced(gains: dict, key: tuple, full: np.ndarray) -> np.ndarray:
        """The gain without the sensors ``key`` from ``gains`` (all four out: zero, the model alone)."""
        L = gains.get(key)
        if L is None:
            L = gains[key] = np.zeros_like(full)
        return L

    def _set_gain(self, key: tuple) -> None:
        if key != self._key:
            r = self.inner.replica
            r.ob = (*r.ob[:4], self._reduced(self._gains, key, self._L0) if key else self._L0, *r.ob[5:])
            self._key = key

    def step_sample(self, values, t: float | None = None) -> np.ndarray:
        v = np.asarray(values, dtype=float).reshape(-1)
        yp = self.predicted_accelerometers()
        if not (np.all(np.isfinite(yp)) and np.max(np.abs(yp)) <= self.accel_limit):
            self._restart("its prediction is absurd")
            yp = self.predicted_accelerometers()
        elif self._fs_run >= self.n_reset and not self.monitor.hold_failsafe:
            # the fail-safe has lasted: the observer has been running on its model for long (the semi-active
            # plant model without the passive dampers drifts): start it over from the sensors
            self._restart(f"fail-safe for {self._fs_run * self.dt:g} s")
            yp = self.predicted_accelerometers()
        if self.detection is not None:
            yp_mon = self._detection_predicted()
            if not (np.all(np.isfinite(yp_mon)) and np.max(np.abs(yp_mon)) <= self.accel_limit):
                self._restart("its detection filter's prediction is absurd")
                yp, yp_mon = self.predicted_accelerometers(), self._detection_predicted()
        else:
            yp_mon = yp
        excluded = self.monitor.update(v, yp_mon, t)
        key = tuple(int(i) for i in np.flatnonzero(excluded))
        self._set_gain(key)
        acc = np.where(excluded, yp, v) if excluded.any() else v
        force = self.inner.step(acc)
        st = self.inner.replica.st
        if st[K.OREPUSED] != 0.0:                 # a coil report replaced the modelled current this period
            st[K.OREPUSED] = 0.0
            self.coil_reports_used += 1
        if self.detection is not None:            # (the excluded sensors' values, NaN if missing, are not read)
            detection_update(self._reduced(self._det_gains, key, self._det_L0), self._det_xp, v, self._det_yp,
                             excluded, self._det_x)
        self.failsafe = self.monitor.failsafe
        self._fs_run = self._fs_run + 1 if self.failsafe and not self.monitor.hold_failsafe else 0
        if self.failsafe:
            note_current(self.inner.replica, self.failsafe_current)
        return force


def monitored(chain: Chain, params: RailmrParams):
    """The chain's system controller with the sensor monitor, or None if it cannot have one (no kernel
    observer) or ``reliability.monitor`` is off."""
    if not params.reliability.monitor or not isinstance(chain.system_controller, KernelShapingController):
        return None
    return MonitoredShapingController(chain.system_controller, params.reliability,
                                      nominal_speed_m_s=params.plant.simulation.speed_m_s)


def run_with_faults(params: RailmrParams, chain: Chain, script: F.FaultScript, seed: int | None = None
                    ) -> tuple[RunResult, dict]:
    """One run of ``chain`` with ``script`` (see the module docstring); returns the result and a log:
    ``failsafe`` (bool per recorded sample), ``excluded`` ((n, 4) bool), ``events`` (the monitor's
    detections and recoveries, ``(t_s since the first sample, sensor, what)``), ``coil_events`` (the damper
    faults the coil-current feedback shows, ``(t_s, damper, why | "recovered")``)."""
    ctrl = monitored(chain, params)
    system = ctrl or chain.system_controller
    damper, actuator = chain.damper_controller, chain.actuator
    plant = Plant(params.plant, semi_active=chain.semi_active, seed=seed)
    for comp in (system, damper, actuator):
        if comp is not None:
            comp.reset()
    dt = plant.dt
    sensors = F.SensorFaultInjector(script, dt)
    act_faults = F.ActuatorFaultInjector(script, dt)
    dt_ns = int(round(dt * 1e9))
    failsafe_i = np.full(2, float(params.reliability.failsafe_current_a))
    n, w0 = plant.n_steps, plant.n_warmup
    rec = {k: np.zeros((n, w)) for k, w in (
        ("acc", 17), ("sens", 4), ("x", 2), ("v", 2), ("fa", 2), ("fd", 2), ("f", 2), ("i", 2), ("ve", 2))}
    log_fs, log_ex = np.zeros(n, dtype=bool), np.zeros((n, 4), dtype=bool)
    sense = deque(np.zeros(4) for _ in range(chain.sensing_delay_steps))
    act = deque(np.zeros(2) for _ in range(chain.actuation_delay_steps))
    last_ns: list[int | None] = [None] * 4
    # damper faults (issue 16): the coil current the dampers carry against what the commands give, as the
    # damper controller node judges the driver's feedback (railmr_damper.coil_monitor)
    coil_mon = None
    if damper is not None and hasattr(actuator, "coil_current_a"):
        rel, dp = params.reliability, params.damper
        lag = math.exp(-dt / dp.driver_time_constant_s) if dp.driver_time_constant_s > 0 else 0.0
        coil_mon = CoilCurrentMonitor(dp.current_min_a, dp.current_max_a, lag, rel.coil_tolerance_a,
                                      rel.coil_window_samples, rel.coil_bad_samples,
                                      max(1, int(round(rel.coil_recover_s / dt))))
    # coil feedback into the observers (reliability.coil_feedback): the current each coil carried in the
    # period whose force the sample holds, as the graph's system controller collects /railmr/damper/coil_current
    d_s = chain.sensing_delay_steps
    coil_fed = deque(maxlen=max(d_s, 1)) if (ctrl is not None and d_s > 0 and hasattr(actuator, "coil_current_a")
                                            and params.reliability.coil_feedback) else None
    # speed scheduling (issue 14), as in railmr_loop.engine.run: the controllers read the present sample's speed
    schedule = [c.set_speed for c in (system, damper) if c is not None and hasattr(c, "set_speed")]
    row = 0
    while not plant.finished:
        out = plant.outputs()
        if schedule:
            v = plant.speed_m_s
            for set_speed in schedule:
                set_speed(v)
        sense.append(out.accelerometers.copy())
        seen = sense.popleft()
        ns = row * dt_ns
        vals = np.empty(4)
        for i in range(4):
            value, last_ns[i], rejected = F.received(sensors.deliver(i, row, ns, seen[i]), last_ns[i], ns)
            vals[i] = np.nan if value is None else value
            if rejected and ctrl is not None:
                ctrl.rejected(i, rejected)
        if ctrl is not None:
            if coil_fed is not None and len(coil_fed) == d_s:
                ctrl.report_coil_current(coil_fed[0])           # the coils' current of row - d_s
            fa = ctrl.step_sample(vals, row * dt)
            fs = ctrl.failsafe
        else:
            fa, fs = system.step(np.where(np.isfinite(vals), vals, 0.0)), False
        filled = np.where(np.isfinite(vals), vals, 0.0)
        cmd = damper.step(filled, fa, predicted_velocity_m_s=system.predicted_piston_velocity_m_s)
        cur, fd, ve = cmd.current_a, cmd.desired_force_n, cmd.velocity_estimate_m_s
        if fs:
            cur = failsafe_i.copy()
            note_current(damper, cur)
        act.append(np.array(cur))
        applied = act.popleft()
        coil = act_faults.apply(row, applied)
        force = actuator.step(out.piston_displacement_m, out.piston_velocity_m_s, coil)
        if coil_fed is not None:
            coil_fed.append(np.array(actuator.coil_current_a))
        if coil_mon is not None:
            coil_mon.commanded((row + chain.actuation_delay_steps) * dt_ns, cur)
            coil_mon.reported(row * dt_ns, actuator.coil_current_a)
        j = plant.k
        if j >= 0:
            rec["acc"][j], rec["sens"][j] = out.accelerations, out.accelerometers
            rec["x"][j], rec["v"][j] = out.piston_displacement_m, out.piston_velocity_m_s
            rec["fa"][j], rec["fd"][j], rec["f"][j], rec["i"][j], rec["ve"][j] = fa, fd, force, cur, ve
            log_fs[j] = fs
            if ctrl is not None:
                log_ex[j] = ctrl.monitor.faulty
        plant.step(force)
        row += 1
    events = [] if ctrl is None else list(ctrl.monitor.events)
    result = RunResult(controller=chain.name, seed=plant.seed, dt=dt, t=dt * np.arange(n),
                       accelerations=rec["acc"], accelerometers=rec["sens"], piston_displacement_m=rec["x"],
                       piston_velocity_m_s=rec["v"], active_force_n=rec["fa"], desired_force_n=rec["fd"],
                       damper_force_n=rec["f"], current_a=rec["i"], velocity_estimate_m_s=rec["ve"],
                       alignment_m=plant.track.alignment[w0:w0 + n], cross_level_rad=plant.track.cross_level[w0:w0 + n])
    coil_events = [] if coil_mon is None else [(ns * 1e-9, d, "recovered" if what == "recovered" else why)
                                                 for ns, d, what, why in coil_mon.events]
    return result, {"failsafe": log_fs, "excluded": log_ex, "events": events, "coil_events": coil_events,
                    "coil_reports_used": 0 if ctrl is None else ctrl.coil_reports_used,
                    "warmup_s": w0 * dt}
