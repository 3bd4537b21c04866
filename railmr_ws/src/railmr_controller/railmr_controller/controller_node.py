"""The system-controller node: the four (delayed) accelerometers -> active damper forces.

It is handed its component in a :class:`SystemControllerSetup` (the chain's system controller:
the H-infinity controller, or any controller of the registry, by ``graph.controller``) by its
entry point (``railmr_bringup.nodes``); it holds no control law of its own. The four accelerometers
of one sample (same stamp) are collected, the controller is stepped once, and the active forces go
out with that stamp; a controller that predicts the piston velocity for the damper side (the
observer chains: ``predicted_piston_velocity_m_s``) sends it in the message's ``velocity`` field.
Garbage in (not decodable, NaN / Inf, beyond ``reliability.max_abs_accel_m_s2``, duplicated
or out-of-order stamps) is rejected and counted before it reaches the controller.

A speed-scheduled controller (``hinf``, issue 14) also takes the vehicle speed of the sample
(``/railmr/vehicle/speed``, undelayed, as in the engine) and is scheduled at it before it steps; a sample
is computed only once its speed is in. A speed that is missing (NaN), out of range or jumps faster than a
train can change speed is replaced by the last plausible one for up to ``reliability.speed_hold_s``
(issue 16, :meth:`railmr_msgs_py.node_runtime.GraphNode.admit_speed`: WARN), then the controller stays
scheduled there (ERROR) while the damper controller commands the fail-safe current; a speed outside the
design grid is used clamped to it (the schedule's ends) and counted (``speed_outside_schedule``).

A monitored controller (issue 16) also takes the coil currents the drivers report (``/railmr/damper/coil_current``,
``reliability.coil_feedback``): the report stamped ``t_m`` goes with the sample stamped ``t_(m + d_s)``, whose
observer step models period ``m``'s damper force (:meth:`railmr_loop.fault_tolerance.MonitoredShapingController.
report_coil_current`); optional (never awaited before its first delivery; in real time never awaited at all).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from railmr_msgs_py import reliability as R
from railmr_msgs_py import topics as T
from railmr_msgs_py.cdr import JointStateEncoder, decode_current, decode_imu
from railmr_msgs_py.convert import period_ns
from railmr_msgs_py.node_runtime import GraphNode
from railmr_msgs_py.streams import GapCollector, StampCollector

#: ``position`` of the active force while the sensor monitor asks for the fail-safe current (issue 16)
FAILSAFE_REQUEST = (1.0, 1.0)
#: at most this many missing periods are run through on the observer's model after a stall (5 s at 1 kHz)
MAX_BACKFILL = 5000
#: real time: at most this many coil-current reports kept for samples not handed out yet (0.5 s at 1 kHz)
MAX_COIL_REPORTS = 500


@dataclass(frozen=True)
class SystemControllerSetup:
    """What the system-controller node is handed."""

    controller: object | None           # a railmr_plant.interfaces.SystemController (None: zero force)
    reliability: R.ReliabilityParams
    control_period_s: float = 0.001
    #: the design speeds (m/s) of a speed-scheduled controller: it subscribes to /railmr/vehicle/speed
    speed_grid_m_s: tuple[float, ...] | None = None
    #: loop.sensing_delay_s in periods (the coil feedback of a monitored controller: the report stamped
    #: t_(k - d_s) goes with the sample stamped t_k)
    sensing_delay_steps: int = 0


class SystemControllerNode(GraphNode):
    role = T.SYSTEM_CONTROLLER

    def __init__(self, configure, **kw):
        super().__init__(configure=configure, **kw)
        self.controller = self.setup.controller
        if self.controller is not None:
            self.controller.reset()
        qos = T.qos(T.DATA)
        pub = self.create_publisher(T.ACTIVE_FORCE.msg, T.ACTIVE_FORCE.name, self.data_writer_qos())
        self.pub = self.require_output(pub,
                                       T.ACTIVE_FORCE)
        # a controller that predicts the piston velocity for the damper side (the observer chains) sends it
        # with the force, so the damper controller needs no observer of its own (one observer per estimate)
        self.predicts_velocity = hasattr(self.controller, "predicted_piston_velocity_m_s")
        fields = ("effort", "velocity") if self.predicts_velocity else ("effort",)
        self.writer = JointStateEncoder(T.ACTIVE_FORCE.frame_id, fields)
        self.speed_grid = self.setup.speed_grid_m_s
        # a monitored controller (issue 16: railmr_loop.fault_tolerance) judges every sample, missing ones
        # included: samples are handed out in stamp order with the missing sensors as NaN
        self.monitored = getattr(self.controller, "monitored", False)
        if self.monitored:
            dt_ns = period_ns(self.setup.control_period_s)
            # how far the other sensors may run ahead before a sample is given up: in lock-step within the
            # loop's slack (the actuation delay); in real time more (a loaded host delivers the four streams
            # with skews of many periods: 10 turned that jitter into missing samples and fail-safes)
            rel = self.reliability
            gap = (rel.monitor_gap_samples if self.lockstep else rel.monitor_realtime_gap_samples) * dt_ns
            if not self.lockstep:
                self.controller.monitor.use_z_jump_samples(rel.monitor_realtime_z_jump_samples)
            # (a speed-scheduled chain: the speed is the fifth slot of a sample, as in the plain collector)
            # (its speed does not pace the gaps; in real time a speed speed_gap_samples overdue is given up
            # at once, as by the plain speed collector: judged missing, held, then fail-safe)
            release = None if self.lockstep or not self.speed_grid else rel.speed_gap_samples * dt_ns
            # (in real time a sensor given up for the gap is not waited for again until it delivers: only the first
            # monitor_realtime_gap_samples of its outage are late)
            # coil feedback (issue 16, reliability.coil_feedback): the coil current the drivers report for period
            # m goes with the sample stamped t_(m + d_s), whose observer step models that period (it comes d_s
            # periods before that sample). Lock-step: a slot of the collector, optional (a bench without current
            # feedback: no sample waits for it), waited for once delivered (deterministic). Real time: kept beside
            # the collector by that stamp and looked up at the hand-out, never waited for: the report comes from the
            # MR damper, which waits for this loop's commands (waiting for it locked a composed run behind), and a
            # collector entry for a stamp no sensor delivered would be handed out as a sample after an outage
            n_slots = 5 if self.speed_grid else 4
            self.coil_shift_ns: int | None = None            # None: no coil feedback
            self.coil_slot: int | None = None                # lock-step: the reports' slot in the collector
            self._coil_reports: dict[int, np.ndarray] = {}   # real time: the reports by the sample stamp they go with
            if getattr(self.controller, "coil_feedback", False) and self.setup.sensing_delay_steps > 0:
                self.coil_shift_ns = self.setup.sensing_delay_steps * dt_ns
                if self.lockstep:
                    self.coil_slot, n_slots = n_slots, n_slots + 1
            self.collector = GapCollector(n_slots, gap, pacing=4, release_ns=release, hold_given_up=not self.lockstep,
                                          optional=() if self.coil_slot is None else (self.coil_slot,))
            self.fs_writer = JointStateEncoder(T.ACTIVE_FORCE.frame_id, ("position", *fields))
            self.counters.update(failsafe_requests=0)
            self.origin_ns: int | None = None       # the first sample's stamp (monitor events: t since it)
            self.last_ns: int | None = None
            self.dt_ns = dt_ns
            self._diag_key, self._diag_n = None, 0
        elif self.speed_grid:
            self.collector = self.speed_collector(5, 4, period_ns(self.setup.control_period_s))
        else:
            self.collector = StampCollector(4)
        self._stamp_guards = [self.stamp_guard() for _ in range(5)]
        self.accel_limit = self.reliability.max_abs_accel_m_s2
        for i, t in enumerate(T.ACCEL_DELAYED_TOPICS):
            self.require_input(self.create_subscription(t.msg, t.name, self.guarded(self._make_cb(i)), qos, raw=True))
        self.counters.update(steps=0, inputs_rejected=0)
        if self.speed_grid:
            self.require_input(self.create_subscription(T.VEHICLE_SPEED.msg, T.VEHICLE_SPEED.name,
                                                        self.guarded(self._on_speed), qos, raw=True))
            self.counters.update(speed_outside_schedule=0, speed_messages_missing=0)
        if self.monitored and self.coil_shift_ns is not None:     # optional input: not required for "ready"
            self._coil_guard = self.stamp_guard()
            self.create_subscription(T.COIL_CURRENT.msg, T.COIL_CURRENT.name, self.guarded(self._on_coil), qos,
                                     raw=True)
            self.counters.update(coil_reports=0, coil_reports_late=0)

    def _make_cb(self, i: int):
        guard = self._stamp_guards[i]

        def cb(data: bytes):
            ns, y = decode_imu(data)
            if not self.admit(guard, ns, (y,), self.accel_limit):
                if self.monitored:
                    self.controller.rejected(i)
                return              # garbage in: rejected and counted (issue 7)
            if self.monitored:
                self._put_monitored(ns, i, y)
                return
            vals = self.collector.put(ns, i, y)
            if vals is not None:
                self._step(ns, np.array(vals[:4]), self._speed_of(ns, vals[4]) if self.speed_grid else None)
        return cb

    def _speed_of(self, ns: int, v: float | None) -> float:
        """The speed a sample steps with: as judged on arrival, or (``None``: its message did not come in
        time, real time) judged now as missing; NaN: no plausible speed (the schedule stays)."""
        if v is None:
            self.count("speed_messages_missing")
            v = self.judge_speed(ns, math.nan)
        return math.nan if v is None else v

    def _put_monitored(self, ns: int, slot: int, value: float) -> None:
        for k, vals in self.collector.put(ns, slot, value):
            acc = np.array([np.nan if v is None else v for v in vals[:4]])
            speed = None
            if self.speed_grid:
                speed = self._speed_of(k, vals[4])              # (not come: the gap collector gave it up)
                if math.isfinite(speed):                        # (NaN: no plausible speed, the schedule stays)
                    if not self.speed_grid[0] <= speed <= self.speed_grid[-1]:
                        self.count("speed_outside_schedule")
                    self.controller.set_speed(speed)
            coil = vals[self.coil_slot] if self.coil_slot is not None else self._coil_reports.pop(k, None)
            self._step_monitored(k, acc, coil)
            self._note_speed_failsafe(speed)

    def _note_speed_failsafe(self, speed: float | None) -> None:
        """This sample has no plausible speed (NaN: lost for longer than the hold): the damper controller
        commands the fail-safe current for it (it judges the same speeds, per sample), so the controller's
        replica of the damper side is told the coils carry it (its damper model, which the observers' force
        input comes from, follows the real current). Per sample, not from the speed signal's state: that
        changes when a speed message arrives, which in lock-step may be many samples ahead (a
        timing-dependent run: seen in a suite run)."""
        note = getattr(self.controller, "note_coil_current", None)
        if speed is not None and not math.isfinite(speed) and note is not None:
            note(np.full(2, float(self.reliability.failsafe_current_a)))

    def _step_monitored(self, ns: int, acc: np.ndarray, coil=None) -> None:
        c = self.controller
        if self.origin_ns is None:
            self.origin_ns = ns
        last = self.last_ns
        if last is not None and ns - last > (3 * self.dt_ns) // 2:
            # whole periods of which no sensor arrived (this node or its host stalled and the readers'
            # history overflowed, or the relay did): the observer runs on through them on its model (every
            # sensor missing: the monitor finds them all faulty and asks for the fail-safe current until
            # they have been plausible again for monitor_recover_s); nothing is published for them
            n = min(int(round((ns - last) / self.dt_ns)) - 1, MAX_BACKFILL)
            nan4 = np.full(4, np.nan)
            for j in range(1, n + 1):
                c.step_sample(nan4, (last + j * self.dt_ns - self.origin_ns) * 1e-9)
            self.count("periods_backfilled", n)
        self.last_ns = ns
        if coil is not None:                    # (after the backfill: the report is this sample's)
            c.report_coil_current(coil)
        fa = c.step_sample(acc, (ns - self.origin_ns) * 1e-9)
        if c.failsafe:
            self.count("failsafe_requests")
            self.pub.publish(self.fs_writer.encode(ns, FAILSAFE_REQUEST, fa, *(
                (c.predicted_piston_velocity_m_s,) if self.predicts_velocity else ())))
        else:
            self.pub.publish(self.writer.encode(ns, fa, *(
                (c.predicted_piston_velocity_m_s,) if self.predicts_velocity else ())))
        self.count("steps")
        m = c.monitor
        # the /diagnostics state: again on a new event or a fail-safe change, else every 100 samples
        key = (len(m.events), c.failsafe)
        self._diag_n -= 1
        if key == self._diag_key and self._diag_n > 0:
            return
        self._diag_key, self._diag_n = key, 100
        level = m.level()
        text = m.message() if level else ""
        if level == 2:
            self.set_fault(text, source="monitor")
            self.set_warning("", source="monitor")
        else:
            self.set_warning(text, source="monitor")
            self.set_fault("", source="monitor")

    def _on_speed(self, data: bytes) -> None:
        got = self.admit_speed(self._stamp_guards[4], data)
        if got is None:
            return
        ns, v = got
        v = math.nan if v is None else v         # no plausible speed (issue 16): the sample still steps
        if self.monitored:
            self._put_monitored(ns, 4, v)
            return
        vals = self.collector.put(ns, 4, v)
        if vals is not None:
            self._step(ns, np.array(vals[:4]), v)

    def _on_coil(self, data: bytes) -> None:
        ns, cur = decode_current(data)
        if not self.admit(self._coil_guard, ns, cur, self.reliability.max_abs_current_a):
            return
        self.count("coil_reports")
        key, done = ns + self.coil_shift_ns, self.collector.done_ns
        late = done is not None and key <= done
        if late:
            self.count("coil_reports_late")      # its sample has been computed (real time: the MR damper behind)
        if self.coil_slot is not None:           # lock-step: a late one too (the stream then counts as delivered)
            self._put_monitored(key, self.coil_slot, cur)
        elif not late:                           # real time: looked up when its sample is handed out
            reports = self._coil_reports
            reports[key] = cur
            if len(reports) > MAX_COIL_REPORTS:  # (those of backfilled periods are never looked up)
                del reports[min(reports)]

    def _step(self, ns: int, acc: np.ndarray, speed: float | None = None) -> None:
        if speed is not None and math.isfinite(speed):     # (NaN: no plausible speed; the schedule stays)
            if not self.speed_grid[0] <= speed <= self.speed_grid[-1]:
                self.count("speed_outside_schedule")     # the schedule is clamped at its ends
            self.controller.set_speed(speed)
        if self.controller is None:
            self.pub.publish(self.writer.encode(ns, np.zeros(2)))
        elif self.predicts_velocity:
            fa = self.controller.step(acc)
            self.pub.publish(self.writer.encode(ns, fa, self.controller.predicted_piston_velocity_m_s))
        else:
            self.pub.publish(self.writer.encode(ns, self.controller.step(acc)))
        self._note_speed_failsafe(speed)
        self.count("steps")

    def status(self) -> dict:
        if self.monitored:
            # late_samples: the sensors' and the speed's late deliveries (a late coil report, which lock-step puts
            # into the collector too, is counted once, in coil_reports_late)
            col = self.collector
            late = col.late - (0 if self.coil_slot is None else col.late_by_stream[self.coil_slot])
            return {**super().status(), "late_samples": late,
                    "coil_reports_used": self.controller.coil_reports_used, **self.controller.monitor.status()}
        return {**super().status(), "incomplete_samples_dropped": self.collector.dropped}

