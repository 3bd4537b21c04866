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
from railmr_msgs_py import faults as F
from railmr_msgs_py.reliability import ReliabilityParams
from railmr_plant.plant import Plant

from .engine import Chain, RunResult
from .kernels import observer_chain as K
from .kernels.components import KernelShapingController
from .kernels.monitor import predict_accelerometers, routine_step
from .params import RailmrParams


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

    def __init__(self, inner: KernelShapingController, rel: ReliabilityParams):
        self.inner = inner
        self.dt = inner.dt
        rep = inner.replica
        obs = rep.ref.observer
        self._L0 = rep.ob[4]
        _, sd_full = obs.filter_without(())
        self._gains: dict[tuple, np.ndarray] = {(): self._L0}
        sds: dict[tuple, np.ndarray] = {}
        for n in (1, 2, 3):                       # every filter on a subset of the sensors (~0.3 s here)
            for key in combinations(range(4), n):
                L, sd = obs.filter_without(key)
                self._gains[key], sds[key] = _c(L), sd
        self.monitor = SensorMonitor(MonitorSettings.from_reliability(rel), self.dt, sd_full, sds)
        self.monitor.fast = routine_step          # the routine period compiled (the same arithmetic)
        self.failsafe_current = np.full(2, float(rel.failsafe_current_a))
        self.n_reset = max(int(round(rel.monitor_reset_s / self.dt)), 1)
        self.accel_limit = rel.max_abs_accel_m_s2
        self._key: tuple = ()
        self.failsafe = False
        self._fs_run = 0

    # the SystemController interface
    def reset(self) -> None:
        self.inner.reset()
        self._set_gain(())
        self.monitor.reset()
        self.failsafe = False
        self._fs_run = 0

    def _restart(self, why: str) -> None:
        """Reset the observer (and the whole controller state) and the monitor; fail-safe until re-armed."""
        self.inner.reset()
        self._set_gain(())
        self.monitor.restart(why)
        self._fs_run = 0

    @property
    def predicted_piston_velocity_m_s(self) -> np.ndarray:
        return self.inner.predicted_piston_velocity_m_s

    def step(self, accelerometers) -> np.ndarray:
        return self.step_sample(accelerometers)

    def set_speed(self, speed_m_s: float) -> None:
        """Speed scheduling (issue 14) of the controller inside. The monitor's gains without a sensor are
        those of the design at the chain's nominal speed (``simulation.speed_kmh``): with a sensor excluded
        at another speed the observer runs on them (not scheduled; noted in docs/reliability.md)."""
        set_speed = getattr(self.inner, "set_speed", None)
        if set_speed is None:
            return
        key = self._key
        if key != ():       # the schedule blends the observer's matrices in place: into the full gain only
            r = self.inner.replica
            r.ob = (*r.ob[:4], self._L0, *r.ob[5:])
            self._key = ()
        set_speed(speed_m_s)
        if key != ():
            self._set_gain(key)                # the sensor stays excluded

    # monitoring
    def rejected(self, i: int, n: int = 1) -> None:
        self.monitor.rejected(i, n)

    def predicted_accelerometers(self) -> np.ndarray:
        """The observer's prediction of this period's accelerometers (before their update)."""
        r = self.inner.replica
        out = np.empty(4)
        predict_accelerometers(r.ob, r.x, r.st, K.FOBS, out)
        return out

    def _gain(self, key: tuple) -> np.ndarray:
        L = self._gains.get(key)
        if L is None:                             # all four out: the model alone
            L = self._gains[key] = np.zeros_like(self._L0)
        return L

    def _set_gain(self, key: tuple) -> None:
        if key != self._key:
            r = self.inner.replica
            r.ob = (*r.ob[:4], self._gain(key), *r.ob[5:])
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
        excluded = self.monitor.update(v, yp, t)
        self._set_gain(tuple(int(i) for i in np.flatnonzero(excluded)))
        acc = np.where(excluded, yp, v) if excluded.any() else v
        force = self.inner.step(acc)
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
    if getattr(chain.system_controller.replica.ref.observer, "n_bias", 0):
        # an observer with accelerometer-bias states (issue 14's hinf): without a sensor, that sensor's bias
        # state is undetectable and the reduced filters do not exist (the Riccati equation has no
        # stabilising solution); the monitor would have to drop the bias state with the sensor (not done)
        return None
    return MonitoredShapingController(chain.system_controller, params.reliability)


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
    row = 0
    while not plant.finished:
        out = plant.outputs()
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
                    "warmup_s": w0 * dt}
