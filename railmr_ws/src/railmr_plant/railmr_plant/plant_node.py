"""The plant node: vehicle + track (:class:`railmr_plant.plant.Plant`) on topics.

Publishes, per period, the four accelerometers, the piston motion, the vehicle speed
(``/railmr/vehicle/speed``: the speed profile's speed at the sample), the 17-DOF ground
truth and (lock-step) ``/clock``; applies the damper forces it receives.

* lock-step (``graph.mode: lockstep``): the plant owns the clock. It publishes sample
  ``j`` (stamp ``j dt``), waits for the damper forces stamped ``j``, steps, publishes
  ``j + 1``; ``/clock`` goes out with every ``graph.clock_every_n``-th sample (default 10:
  sim time in 10 ms steps; the samples carry their exact stamps). Time starts only when the
  graph is connected: its own topics are matched and
  every role of ``graph.roles`` has announced itself on ``/railmr/ready``.
* real time (``graph.mode: realtime``): a 1 kHz wall-clock loop; the forces stamped ``j - 1``
  must have arrived by tick ``j``, otherwise the last force is held (zero-order hold) and the
  miss is counted. Stamps are ``t0 + j dt`` in ROS (system) time; loop-timing statistics
  and the counts go to ``/diagnostics``.

With ``graph.result_file`` set, the samples it published (t >= 0) and the forces it
applied are written there (``.npz``) when the run ends; ``railmr launch --json`` turns
that into the run's result JSON.

Reliability (issue 7): damper forces that are not decodable, NaN / Inf, beyond
``reliability.max_abs_force_n`` or (real time) duplicated / out of order are rejected and
counted; the plant holds the last good force instead. Above the critical (hunting) speed
the vehicle diverges: :class:`railmr_plant.discrete.PlantDivergedError` stops the run with
one clear error line (and ERROR on ``/diagnostics``), exit status
:data:`railmr_msgs_py.node_runtime.EXIT_DIVERGED` (3), never a NaN on a topic.
"""
from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass

import numpy as np
from rclpy.qos import HistoryPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from railmr_msgs_py import faults as F
from railmr_msgs_py import reliability as R
from railmr_msgs_py import topics as T
from railmr_msgs_py.cdr import ImuEncoder, JointStateDecoder, JointStateEncoder, SpeedEncoder, joint_field
from railmr_msgs_py.convert import StateWriter, period_ns, set_stamp
from railmr_msgs_py.node_runtime import EXIT_DIVERGED, GraphNode, SubscriberCount

from .discrete import PlantDivergedError
from .plant import Plant
from .vehicle import DOF_NAMES, N_DOF


@dataclass(frozen=True)
class PlantSetup:
    """What the plant node is handed: the plant of this run and its settings."""

    plant: Plant                        # vehicle + track of the run (seeded)
    chain_name: str                     # for the result file and the log
    reliability: R.ReliabilityParams
    #: the roles that take ``/railmr/vehicle/speed`` as an input of every sample (a speed-scheduled chain)
    speed_consumers: tuple[str, ...] = ()


class PlantNode(GraphNode):
    role = T.PLANT
    ends_run = True

    def __init__(self, configure, **kw):
        super().__init__(configure=configure, **kw)
        self.plant: Plant = self.setup.plant
        self.chain_name = self.setup.chain_name
        self.semi_active = self.plant.semi_active
        lock = self.lockstep
        self.dt_ns = period_ns(self.plant.dt)
        qos = T.qos(T.DATA)
        roles = self.settings.roles or (self.role,)
        if T.RECORDER in roles:
            # recording: keep every sample until the readers have acknowledged it (reliable
            # KEEP_ALL writers block instead of overwriting), so a recorder that lags behind a
            # free-running passive plant loses nothing; history is not part of QoS matching
            qos.history = HistoryPolicy.KEEP_ALL
        self.wait_roles = set(roles) - {self.role}
        self.seen_roles: set[str] = set()
        # With a recorder in the graph, the plant outlives its last period until the recorder
        # reports it has caught up: samples not yet delivered would die with this process.
        self._recorder_caught_up = T.RECORDER not in roles
        if not self._recorder_caught_up:
            self.max_linger_s = 15.0
            self.create_subscription(T.DIAGNOSTICS.msg, T.DIAGNOSTICS.name, self._on_diagnostics,
                                     T.qos(T.DIAG))
        self.create_subscription(String, T.READY.name, self._on_ready_msg, T.ready_sub_qos())
        # the closed loop needs its consumers matched; a passive run has no loop to wait for, only
        # the recorder (if it runs) must have matched every writer before time starts
        if self.semi_active:
            need = self.require_output
        elif T.RECORDER in roles:
            def need(pub, _topic):
                self._outputs.append((pub, 1))
                return pub
        else:
            def need(pub, _topic):
                return pub
        self.imu_pubs = [need(self.create_publisher(t.msg, t.name, qos), t) for t in T.ACCEL_TOPICS]
        self.imu_w = [ImuEncoder(t.frame_id) for t in T.ACCEL_TOPICS]
        self.piston_pub = need(self.create_publisher(T.PISTON.msg, T.PISTON.name, qos), T.PISTON)
        self.piston_w = JointStateEncoder(T.PISTON.frame_id, ("position", "velocity"))
        # the vehicle speed of every sample (issue 14): an input of the speed-scheduled controllers
        self.speed_pub = self.create_publisher(T.VEHICLE_SPEED.msg, T.VEHICLE_SPEED.name, qos)
        if self.semi_active:
            consumers = tuple(r for r in self.setup.speed_consumers if r in roles)
            self.require_output(self.speed_pub, T.VEHICLE_SPEED, consumers)
        else:
            need(self.speed_pub, T.VEHICLE_SPEED)
        self.speed_w = SpeedEncoder(T.VEHICLE_SPEED.frame_id)
        # issue 16: the fault script's speed-signal faults, on the speed as published
        self.speed_faults = F.SpeedFaultInjector(F.load_fault_script(self.settings.fault_script), self.plant.dt)
        if self.speed_faults:
            self.get_logger().warning("fault script: " + "; ".join(f.describe() for f in self.speed_faults.faults))
        self.publish_state = self.settings.publish_state
        if self.publish_state:
            self.state_pub = self.create_publisher(T.PLANT_STATE.msg, T.PLANT_STATE.name, qos)
            if T.RECORDER in roles:
                self.require_output(self.state_pub, T.PLANT_STATE)
            self.state_w = StateWriter(DOF_NAMES, T.PLANT_STATE.frame_id)
            self.state_readers = SubscriberCount(self.state_pub)
        clock_qos = T.qos(T.CLOCK)
        if T.RECORDER in roles:
            clock_qos.depth = 10_000   # a lagging recorder must not lose /clock either (keep-last, deep)
        self.clock_pub = self.create_publisher(Clock, T.CLOCK_TOPIC.name, clock_qos) if lock else None
        if self.clock_pub is not None and T.RECORDER in roles:
            self.require_output(self.clock_pub, T.CLOCK_TOPIC)   # time starts once the recorder has /clock
        self.clock_msg = Clock()
        self.clock_every_n = int(self.settings.clock_every_n)
        self.force_guard = self.stamp_guard()
        self.force_dec = JointStateDecoder(T.DAMPER_FORCE.frame_id, ("effort",))
        self.force_limit = self.reliability.max_abs_force_n
        if self.semi_active:
            self.require_input(self.create_subscription(T.DAMPER_FORCE.msg, T.DAMPER_FORCE.name,
                                                        self.guarded(self._on_force), qos, raw=True))
        # the run's record for the result file (27 float64 per period, filled as the run goes); none when
        # no result file is asked for, so a long real-time run's memory stays flat
        n = self.plant.n_steps
        self.rec = {"accelerations": np.zeros((n, N_DOF)), "accelerometers": np.zeros((n, 4)),
                    "piston_displacement_m": np.zeros((n, 2)), "piston_velocity_m_s": np.zeros((n, 2)),
                    "damper_force_n": np.zeros((n, 2))} if self.settings.result_file else None
        self.started = False
        self.t0_ros_ns = 0
        self.expect_ns = None          # stamp of the sample whose forces we wait for
        self.rt_forces: dict[int, np.ndarray] = {}
        self.held = np.zeros(2)
        self.next_tick = None
        self.last_tick = None
        self.wall_start = self.wall_end = None
        self.counters.update(steps=0, forces_missing=0, forces_late=0, ticks_late=0, resyncs=0, inputs_rejected=0)
        self.get_logger().info(
            f"{self.settings.mode} plant, chain {self.chain_name!r}, seed {self.plant.seed}, "
            f"{n} periods of {self.plant.dt * 1e3:g} ms, waiting for {sorted(self.wait_roles) or 'nobody'}"
            + ("" if self.rec is not None else " (no result file: no run record kept)"))

    # ----------------------------------------------------------------- start
    def _on_ready_msg(self, msg: String) -> None:
        self.seen_roles.add(msg.data.split()[0])

    def _maybe_start(self) -> None:
        if self.started or not self.ready or not self.wait_roles <= self.seen_roles:
            return
        self.started = True
        self.wall_start = time.perf_counter()
        self.get_logger().info("graph connected: time starts")
        if self.lockstep:
            self._publish_outputs()
        else:
            self._set_realtime_priority()
            lead = 2 * self.dt_ns
            self.next_tick = time.monotonic_ns() + lead
            self.t0_ros_ns = self.get_clock().now().nanoseconds + lead

    def _set_realtime_priority(self) -> None:
        prio = self.settings.realtime_priority
        if prio > 0:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
                self.get_logger().info(f"SCHED_FIFO priority {prio}")
            except (PermissionError, OSError) as exc:
                self.get_logger().warning(f"cannot set SCHED_FIFO priority {prio}: {exc}")

    # ----------------------------------------------------------------- one sample
    def _stamp_ns(self) -> int:
        return self.t0_ros_ns + (self.plant.k + self.plant.n_warmup) * self.dt_ns

    def _publish_outputs(self) -> None:
        p = self.plant
        ns = self._stamp_ns()
        out = p.outputs()
        if self.clock_pub is not None and (p.k + p.n_warmup) % self.clock_every_n == 0:
            set_stamp(self.clock_msg.clock, ns)
            self.clock_pub.publish(self.clock_msg)
            self.count("clock_published")
        sens = out.accelerometers
        for i in range(4):
            self.imu_pubs[i].publish(self.imu_w[i].encode(ns, float(sens[i])))
        self.piston_pub.publish(self.piston_w.encode(ns, out.piston_displacement_m, out.piston_velocity_m_s))
        speed = p.speed_m_s
        if self.speed_faults:
            speed = self.speed_faults.apply(p.k + p.n_warmup, speed)
        if speed is not None:                    # (None: a speed_silent fault, no message)
            self.speed_pub.publish(self.speed_w.encode(ns, speed))
        if self.publish_state and self.state_readers.any():     # the ground truth only if someone reads it
            nd = N_DOF
            self.state_pub.publish(self.state_w.fill(ns, p.state[:nd], p.state[nd:], out.accelerations))
        k = p.k
        if k >= 0 and self.rec is not None:
            r = self.rec
            r["accelerations"][k], r["accelerometers"][k] = out.accelerations, sens
            r["piston_displacement_m"][k] = out.piston_displacement_m
            r["piston_velocity_m_s"][k] = out.piston_velocity_m_s
        self.expect_ns = ns
        self.count("published")                 # samples per output topic (the recorder checks its counts)

    def _apply(self, force: np.ndarray) -> None:
        p = self.plant
        if p.k >= 0 and self.rec is not None:
            self.rec["damper_force_n"][p.k] = force
        try:
            p.step(force)
        except PlantDivergedError as exc:
            self._diverged(exc)
            return
        self.count("steps")
        if p.finished:
            self._finish_run()

    # ----------------------------------------------------------------- lock-step
    def _on_force(self, data: bytes) -> None:
        decoded = self.force_dec.decode(data)
        ns, force = decoded[0], joint_field(decoded, "effort")
        why = R.check_values(force, self.force_limit)
        if why is not None:
            self.reject(why)                    # the plant holds the last good force
            return
        if self.lockstep:
            if ns != self.expect_ns or self.done:
                self.count("forces_unexpected")
                return
            self._apply(force)
            if not self.done:
                self._publish_outputs()
        else:
            if self.expect_ns is not None and ns < self.expect_ns:
                self.count("forces_late")       # its tick has passed: it was held instead
                return
            if not self.admit(self.force_guard, ns, force, self.force_limit):
                return                          # duplicated / out-of-order / far-future stamp
            self.rt_forces[ns] = force

    # ----------------------------------------------------------------- loop hooks
    def next_wake_ns(self):
        if self.started and not self.done:
            if not self.semi_active and self.lockstep:
                return 0                        # free-running passive lock-step
            return self.next_tick
        return None

    def poll(self) -> None:
        super().poll()
        if self.done:
            return
        if not self.started:
            self._maybe_start()
            return
        if self.lockstep:
            if not self.semi_active:            # nobody to wait for: a batch of steps per poll
                for _ in range(20):
                    self._apply(np.zeros(2))
                    if self.done:
                        return
                    self._publish_outputs()
            return
        now = time.monotonic_ns()
        if now >= self.next_tick:
            self._tick(now)

    def _tick(self, now: int) -> None:
        late = now - self.next_tick
        self.timing("tick_lateness").add(late * 1e-9)
        if self.last_tick is not None:
            self.timing("period_error").add(abs((now - self.last_tick) - self.dt_ns) * 1e-9)
        if late > self.dt_ns:
            self.count("ticks_late")
        self.last_tick = now
        f = self.rt_forces.pop(self.expect_ns, None) if self.semi_active else np.zeros(2)
        if f is None:
            self.count("forces_missing")
            f = self.held
        self.held = f
        self.rt_forces = {s: v for s, v in self.rt_forces.items() if s > self.expect_ns}
        self._apply(f)
        if self.done:
            return
        self._publish_outputs()
        self.next_tick += self.dt_ns
        if now - self.next_tick > 50 * self.dt_ns:   # hopelessly behind (VM stall): resynchronise
            self.count("resyncs")
            skipped = (now - self.next_tick) // self.dt_ns
            self.next_tick += skipped * self.dt_ns

    # ----------------------------------------------------------------- end
    def status(self) -> dict:
        st = super().status()
        steps = self.counters.get("steps", 0)
        if not self.lockstep and steps:
            st["deadline_miss_fraction"] = self.counters["forces_missing"] / steps
        if self.wall_start is not None:
            wall = (self.wall_end or time.perf_counter()) - self.wall_start
            st["wall_s"] = wall
            st["steps_per_s"] = steps / wall if wall > 0 else 0.0
        return st

    def diagnostic_level(self) -> int:
        st = self.status()
        return 1 if st.get("deadline_miss_fraction", 0.0) > 0.005 else 0

    def _diverged(self, exc: PlantDivergedError) -> None:
        """Above the critical speed: stop with one clear message and a non-zero exit, never a NaN."""
        text = str(exc)
        self.counters["diverged"] = 1
        print(f"railmr_plant_node: error: {text}", file=sys.stderr, flush=True)
        self.fault = text
        self.wall_end = time.perf_counter()
        self.finish(EXIT_DIVERGED)

    def _on_diagnostics(self, msg) -> None:
        if not self.done:
            return
        for st in msg.status:
            if st.name == f"railmr/{T.RECORDER}":
                values = {kv.key: kv.value for kv in st.values}
                if values.get("caught_up") == "True":
                    self._recorder_caught_up = True

    def linger_done(self) -> bool:
        return self._recorder_caught_up

    def _finish_run(self) -> None:
        self.wall_end = time.perf_counter()
        st = self.status()
        self.get_logger().info(
            f"run finished: {st['steps']} periods in {st['wall_s']:.3f} s ({st['steps_per_s']:.0f} steps/s)")
        path = self.settings.result_file
        if path:
            p = self.plant
            w0, n = p.n_warmup, p.n_steps
            meta = {"controller": self.chain_name, "seed": p.seed, "dt": p.dt, "mode": self.settings.mode,
                    "status": {k: v for k, v in st.items()}}
            tmp = path + ".tmp.npz"
            np.savez(tmp, **self.rec, alignment_m=p.track.alignment[w0:w0 + n],
                     cross_level_rad=p.track.cross_level[w0:w0 + n], meta=np.array(json.dumps(meta)))
            os.replace(tmp, path)
        self.finish(0)

