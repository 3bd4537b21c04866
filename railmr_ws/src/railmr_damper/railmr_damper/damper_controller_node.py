"""The damper-controller node: accelerometers + active force -> coil-current commands.

The damper controller of the observer chains (``hinf``, ``hinf-ideal-inverse``, ``observer-skyhook``)
takes the piston velocity the system controller's observer predicts (``active_force.velocity``: one
observer per estimate) and subscribes to the active force only; an active force without that
velocity is then rejected (``active_force_without_velocity``). The other chains' damper controllers
estimate the velocity from the four delayed accelerometers.

It is handed its component in a :class:`DamperControllerSetup` (the chain's damper controller:
force limiter, eq 38, with the piston-velocity estimate, + ANFIS inverse model) by its entry
point (``railmr_bringup.nodes``); no physics here. For one sample (one stamp) it
needs the four delayed accelerometers and the active force, steps the core once and
publishes the current command (``Float64MultiArray``, forward-command style, stamp in the
layout) and, for monitoring, the desired force and velocity estimate.

A speed-scheduled damper controller (``hinf``: its observer and current rate limit, issue 14) also takes
the vehicle speed of the sample (``/railmr/vehicle/speed``) as one more input of it. A missing (NaN),
out-of-range or jumping speed is replaced by the last plausible one for up to ``reliability.speed_hold_s``
(issue 16: WARN); after that its samples get the fail-safe current (ERROR, ``speed_failsafe_commands``)
until a plausible speed is back; outside the design grid the schedule is clamped (``speed_outside_schedule``).

In real time it also measures sensor-to-command latency (ROS now - sample stamp) into
``/diagnostics``.

Reliability (issue 7, ``reliability`` section of the params file):

* **Garbage in.** Every input is checked before it reaches the core: not decodable, wrong
  shape / names, NaN / Inf, absurd (``max_abs_accel_m_s2``, ``max_abs_force_n``), a
  duplicated or out-of-order stamp, or a stamp more than ``max_stamp_lead_s`` ahead of the
  node's clock: rejected and counted (``inputs_rejected`` + the reason). The current that
  leaves the node is always finite and, for a real damper chain, inside
  ``[damper.current_min_a, damper.current_max_a]`` (a last guard after the core).
* **Watchdog.** Once the first sample has been processed, if no complete fresh sample
  arrives for ``sensor_timeout_s`` (measured in the stamps' time base: the node clock minus
  the newest processed stamp in lock-step, i.e. sim time; in real time the time since the
  newest complete sample arrived, so a bench whose clock is offset is not penalised), the
  node commands ``failsafe_current_a`` on both dampers, one command per control period on
  the samples' grid (the first at the period the watchdog wakes in, one after the timeout on an
  idle machine, later by the wake-up latency under load), and reports ERROR on
  ``/diagnostics``. In lock-step a sample older than the timeout (sim time) when it arrives
  is rejected as stale. When fresh
  samples return, normal control resumes (a sample whose stamp is not newer than the last
  fail-safe command is computed but not published, so commands stay in stamp order).
  In lock-step the timeout is at least ``actuation_delay + 2`` periods: a healthy
  lock-step graph cannot lag that much, so the watchdog never fires there.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from railmr_msgs_py import reliability as R
from railmr_msgs_py import topics as T
from railmr_msgs_py.cdr import (
    JointStateDecoder,
    JointStateEncoder,
    decode_current,
    decode_imu,
    encode_current,
    joint_field,
)
from railmr_msgs_py.convert import period_ns
from railmr_msgs_py.node_runtime import GraphNode, SubscriberCount
from railmr_msgs_py.streams import StampCollector, StampDelay

from .coil_monitor import CoilCurrentMonitor


@dataclass(frozen=True)
class DamperControllerSetup:
    """What the damper-controller node is handed."""

    controller: object | None           # a railmr_plant.interfaces.DamperController, or None (the active
                                        # force goes out as the command: ideal-actuator chains)
    control_period_s: float
    actuation_delay_steps: int          # the lock-step watchdog never fires within this lag (+2 periods)
    current_limits: tuple[float, float] | None   # last guard on the output (None: a test chain, unbounded)
    reliability: R.ReliabilityParams
    #: periods this node holds each command before it goes out (``loop.actuation_delay_at:
    #: damper_controller``): on sample k the command of k - d is published, stamped k
    output_delay_steps: int = 0
    #: subscribe to the delayed accelerometers (False: the controller takes the system controller's
    #: piston-velocity prediction, ``active_force.velocity``, and needs nothing else)
    accelerometers: bool = True
    #: the design speeds (m/s) of a speed-scheduled damper controller: it subscribes to /railmr/vehicle/speed
    speed_grid_m_s: tuple[float, ...] | None = None
    #: the controller's model of the current driver, ``exp(-dt / driver_time_constant_s)`` (0: none): with
    #: ``current_limits``, what the coil current feedback should read (railmr_damper.coil_monitor)
    driver_lag: float = 0.0


class DamperControllerNode(GraphNode):
    role = T.DAMPER_CONTROLLER

    def __init__(self, configure, **kw):
        super().__init__(configure=configure, **kw)
        setup = self.setup
        self.controller = setup.controller
        if self.controller is not None:
            self.controller.reset()
        #: the controller can use the piston velocity the system controller predicts (one observer)
        self.takes_velocity = getattr(self.controller, "accepts_predicted_velocity", False)
        self.dt_ns = period_ns(setup.control_period_s)
        rel = self.reliability
        # the last guard on the output: a real damper's current range (the test chain's are unbounded)
        self.current_limits = setup.current_limits
        self.failsafe = np.full(2, float(rel.failsafe_current_a))
        self.speed_lost_reaction = f"fail-safe current {rel.failsafe_current_a:g} A"
        timeout_ns = int(round(rel.sensor_timeout_s * 1e9))
        if self.lockstep:
            timeout_ns = max(timeout_ns, (int(setup.actuation_delay_steps) + 2) * self.dt_ns)
        self.timeout_ns = timeout_ns
        self.accel_limit, self.force_limit = rel.max_abs_accel_m_s2, rel.max_abs_force_n
        self.measure_latency = not self.lockstep
        qos, wqos = T.qos(T.DATA), self.data_writer_qos()
        self.cur_pub = self.require_output(self.create_publisher(T.CURRENT_COMMAND.msg, T.CURRENT_COMMAND.name, wqos),
                                           T.CURRENT_COMMAND)
        self.des_pub = self.create_publisher(T.DESIRED_FORCE.msg, T.DESIRED_FORCE.name, wqos)
        self.des_w = JointStateEncoder(T.DESIRED_FORCE.frame_id, ("effort", "velocity"))
        self.force_dec = JointStateDecoder(T.ACTIVE_FORCE.frame_id,
                                           ("velocity", "effort") if self.takes_velocity else ("effort",))
        self.des_readers = SubscriberCount(self.des_pub)
        self.uses_accelerometers = bool(setup.accelerometers) or not self.takes_velocity
        self.speed_grid = setup.speed_grid_m_s
        self.n_slots = 5 if self.uses_accelerometers else 1
        self.collector = (self.speed_collector(self.n_slots + 1, self.n_slots, self.dt_ns) if self.speed_grid
                          else StampCollector(self.n_slots))
        self._no_acc = np.zeros(4)
        # the actuation delay, if this node applies it (in the stamps, like the sensing relay)
        self.output_delay = StampDelay(setup.output_delay_steps * self.dt_ns, self.dt_ns // 2) \
            if setup.output_delay_steps else None
        self._stamp_guards = [self.stamp_guard() for _ in range(6)]
        if self.uses_accelerometers:
            for i, t in enumerate(T.ACCEL_DELAYED_TOPICS):
                self.require_input(self.create_subscription(t.msg, t.name, self.guarded(self._make_cb(i)), qos,
                                                            raw=True))
        self.require_input(self.create_subscription(T.ACTIVE_FORCE.msg, T.ACTIVE_FORCE.name,
                                                    self.guarded(self._on_force), qos, raw=True))
        if self.speed_grid:
            self.require_input(self.create_subscription(T.VEHICLE_SPEED.msg, T.VEHICLE_SPEED.name,
                                                        self.guarded(self._on_speed), qos, raw=True))
        # damper faults (issue 16): the coil currents the driver reports against what the commands give;
        # optional (a bench without current feedback publishes none): not waited for
        self.coil_monitor = None
        if self.controller is not None and setup.current_limits is not None:
            self.coil_monitor = CoilCurrentMonitor(
                *setup.current_limits, setup.driver_lag, rel.coil_tolerance_a, rel.coil_window_samples,
                rel.coil_bad_samples, max(1, int(round(rel.coil_recover_s / setup.control_period_s))))
            # what is published stamped c acts at c + (the part of the actuation delay the MR damper applies)
            self.act_shift_ns = (setup.actuation_delay_steps - setup.output_delay_steps) * self.dt_ns
            self._coil_guard = self.stamp_guard()
            self._coil_origin: int | None = None        # the first command's stamp (events: t since it)
            self.create_subscription(T.COIL_CURRENT.msg, T.COIL_CURRENT.name, self.guarded(self._on_coil), qos,
                                     raw=True)
        # watchdog state
        self.last_fresh_ns: int | None = None       # stamp of the newest processed sample
        self.last_fresh_mono: int | None = None     # monotonic ns that stamp corresponds to (real time)
        self.last_pub_ns: int | None = None         # stamp of the newest command published
        self.newest_input_ns: int | None = None     # newest stamp of any admitted input (complete or not)
        self.in_failsafe = False
        self.counters.update(steps=0, inputs_rejected=0, watchdog_trips=0, failsafe_commands=0,
                             commands_superseded=0, outputs_clamped=0)
        if self.speed_grid:
            self.counters.update(speed_outside_schedule=0, speed_failsafe_commands=0, speed_messages_missing=0)
        self.get_logger().info(f"watchdog: sensor timeout {self.timeout_ns * 1e-9:g} s, "
                               f"fail-safe current {rel.failsafe_current_a:g} A")

    # ----------------------------------------------------------------- inputs
    def _make_cb(self, i: int):
        guard = self._stamp_guards[i]

        def cb(data: bytes):
            ns, y = decode_imu(data)
            if self.admit(guard, ns, (y,), self.accel_limit):
                self._put(ns, i, y)
        return cb

    def _on_force(self, data: bytes) -> None:
        decoded = self.force_dec.decode(data)
        fa = joint_field(decoded, "effort")
        # the predicted piston velocity, if the system controller sends one (it is checked like an input)
        v = joint_field(decoded, "velocity") if decoded[3] and self.takes_velocity else None
        # the system controller's sensor monitor asks for the fail-safe current (issue 16): position = [1, 1]
        fs = bool(decoded[2]) and len(decoded[2]) == 2 and decoded[2][0] >= 0.5
        if v is None and not self.uses_accelerometers:
            self.reject(R.REJECT_NO_VELOCITY)    # this controller has nothing else to estimate it from
            return
        values = fa if v is None else np.concatenate([fa, v])
        if self.admit(self._stamp_guards[4], decoded[0], values, self.force_limit):
            self._put(decoded[0], 4 if self.uses_accelerometers else 0, (fa, v, fs))

    def _on_speed(self, data: bytes) -> None:
        got = self.admit_speed(self._stamp_guards[5], data)
        if got is not None:                      # (NaN: no plausible speed: this sample gets the fail-safe)
            self._put(got[0], self.n_slots, math.nan if got[1] is None else got[1])

    def _put(self, ns: int, slot: int, value) -> None:
        if self.newest_input_ns is None or ns > self.newest_input_ns:
            self.newest_input_ns = ns
        vals = self.collector.put(ns, slot, value)
        if vals is None:
            return
        now = self.now_ns()
        if self.lockstep and self.last_fresh_ns is not None and now - ns > self.timeout_ns:
            self.reject(R.REJECT_STALE)          # sim time has moved on: too late to be used for control
            return
        if self.uses_accelerometers:
            acc, (fa, v_pred, fs) = np.array(vals[:4]), vals[4]
        else:
            acc, (fa, v_pred, fs) = self._no_acc, vals[0]
        no_speed = False                                 # no plausible speed: the schedule stays, fail-safe below
        if self.speed_grid:
            speed = vals[self.n_slots]
            if speed is None:                    # its message did not come in time (real time): missing
                self.count("speed_messages_missing")
                speed = self.judge_speed(ns, math.nan)
                speed = math.nan if speed is None else speed
            no_speed = not math.isfinite(speed)
            if not no_speed:
                if not self.speed_grid[0] <= speed <= self.speed_grid[-1]:
                    self.count("speed_outside_schedule")     # the schedule is clamped at its ends
                if self.controller is not None:
                    self.controller.set_speed(speed)
        if self.controller is not None:
            if v_pred is not None:
                cmd = self.controller.step(acc, fa, predicted_velocity_m_s=v_pred)
            else:
                cmd = self.controller.step(acc, fa)
            cur, fd, ve = cmd.current_a, cmd.desired_force_n, cmd.velocity_estimate_m_s
        else:                       # the engine's convention: the actuator gets the force itself
            cur, fd, ve = fa, fa, np.zeros(2)
        if (fs or no_speed) and self.controller is not None:
            # asked for by the system controller's sensor monitor, or no plausible speed for speed_hold_s
            cur = self.failsafe.copy()
            note = getattr(self.controller, "note_current", None)
            if note is not None:
                note(cur)
            self.count("failsafe_requested_commands" if fs else "speed_failsafe_commands")
        cur = self._safe(cur)
        self.last_fresh_ns = ns
        self.last_fresh_mono = time.monotonic_ns()
        if self.in_failsafe:
            self.in_failsafe = False
            self.set_fault("", source="watchdog")
        if self.output_delay is not None:        # the command of ns - d (zeros before the first one)
            held = self.output_delay.push(ns, cur)
            cur = np.zeros(2) if held is None else held
        if self.last_pub_ns is not None and ns <= self.last_pub_ns:
            self.count("commands_superseded")    # a fail-safe command already went out for this stamp
        else:
            self._publish(ns, cur)
            if self.des_readers.any():            # monitoring only: skipped while nobody reads it
                self.des_pub.publish(self.des_w.encode(ns, fd, ve))
        self.count("steps")
        if self.measure_latency:
            self.timing("sensor_to_command").add((now - ns) * 1e-9)

    def _safe(self, cur) -> np.ndarray:
        """Last guard: finite, and inside the damper's current range (real damper chains)."""
        c = np.asarray(cur, dtype=float)
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            self.count("outputs_clamped")
            return self.failsafe.copy()
        if self.current_limits is not None:
            lo, hi = self.current_limits
            if c.min() < lo or c.max() > hi:
                self.count("outputs_clamped")
                c = np.clip(c, lo, hi)
        return c

    def _publish(self, ns: int, cur) -> None:
        self.cur_pub.publish(encode_current(ns, cur))
        self.last_pub_ns = ns
        if self.coil_monitor is not None:
            if self._coil_origin is None:
                self._coil_origin = ns
            self.coil_monitor.commanded(ns + self.act_shift_ns, cur)

    def _on_coil(self, data: bytes) -> None:
        ns, cur = decode_current(data)
        if not self.admit(self._coil_guard, ns, cur, self.reliability.max_abs_current_a):
            return
        m = self.coil_monitor
        events = m.reported(ns, cur)
        if not events:
            return
        for _ns, damper, what, why in events:
            if what == "detected":
                self.get_logger().warning(f"{damper}: {why}")
            else:
                self.get_logger().info(f"{damper}: {why}")
        self.set_warning(m.message(), source="coil")

    # ----------------------------------------------------------------- watchdog
    def _watch(self) -> None:
        if self.last_fresh_ns is None or not self.ready:
            return
        if self.lockstep:
            age = self.now_ns() - self.last_fresh_ns
        else:
            age = time.monotonic_ns() - self.last_fresh_mono
        if age <= self.timeout_ns:
            return
        if not self.in_failsafe:
            self.in_failsafe = True
            self.count("watchdog_trips")
            self.set_fault(f"sensor inputs stale for {age * 1e-9:.3f} s (> {self.timeout_ns * 1e-9:g} s): "
                           f"fail-safe current {self.failsafe[0]:g} A", source="watchdog")
        # one fail-safe command per control period, on the samples' grid: at the newest input stamp while
        # some inputs still arrive (e.g. the accelerometers while the system controller restarts), so the
        # complete samples that come back are newer than the fail-safe commands and control resumes at
        # once (a wall-clock grid ran ahead of a plant slower than real time and held the fail-safe for
        # good: seen under load); with no input at all, the wall-clock grid from the last fresh sample
        m = age // self.dt_ns
        ns = self.last_fresh_ns + m * self.dt_ns
        if not self.lockstep and self.newest_input_ns is not None and self.newest_input_ns > self.last_fresh_ns:
            ns = self.newest_input_ns
        if self.last_pub_ns is None or ns > self.last_pub_ns:
            self._publish(ns, self.failsafe)
            self.count("failsafe_commands")

    def next_wake_ns(self):
        if self.last_fresh_ns is None or not self.ready:
            return None
        mono = time.monotonic_ns()
        if self.lockstep:                       # sim time: look again soon while waiting for a sample
            return mono + 2 * self.dt_ns
        if self.in_failsafe:
            return mono + self.dt_ns
        return self.last_fresh_mono + self.timeout_ns + 1

    def poll(self) -> None:
        super().poll()
        self._watch()

    def status(self) -> dict:
        out = {**super().status(), "incomplete_samples_dropped": self.collector.dropped,
               "failsafe": self.in_failsafe}
        m = self.coil_monitor
        if m is not None:
            out["coil_samples_compared"] = m.compared
            out["coil_reports_unmatched"] = m.unmatched
            for name, n, r, bad in zip(m.names, m.detections, m.residual_max_a, m.faulty):
                out[f"coil_detections.{name}"] = n
                out[f"coil_residual_max_a.{name}"] = round(r, 4)
                out[f"coil_faulty.{name}"] = bad
            t0 = self._coil_origin or 0
            out["coil_events"] = " | ".join(f"{(ns - t0) * 1e-9:.3f} {d}: {'recovered' if what == 'recovered' else why}"
                                            for ns, d, what, why in m.events)
        return out

