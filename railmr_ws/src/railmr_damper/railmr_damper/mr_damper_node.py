"""The virtual MR damper node: coil-current command + piston motion -> damper force.

It is handed its component in an :class:`MRDamperSetup` (the chain's actuator: modified
Bouc-Wen, eqs 19-23, with the optional first-order current-driver lag) by its entry point
(``railmr_bringup.nodes``); no physics here.

The actuation delay (``setup.actuation_delay_steps``) is applied in the stamps, like the
sensing relay: the force of the sample stamped ``t`` uses the current command stamped
``t - delay`` (zeros before the first one exists, as the engine's zero-primed FIFO). The
node computes sample ``t`` as soon as it has both the piston motion of ``t`` and that
command, and publishes the force stamped ``t`` and the coil currents the dampers carried
(``/railmr/damper/coil_current``, the driver's feedback: after clipping, the driver lag and any damper
fault of the fault script). In real time, a sample still waiting when
a newer piston sample arrives is abandoned (the plant holds the last force) and counted.

Reliability (issue 7, ``reliability`` section):

* **Garbage in**: piston samples and current commands that are not decodable, have the
  wrong shape / names / no stamp label, are NaN / Inf or absurd (``max_abs_piston_m``,
  ``max_abs_piston_velocity_m_s``, ``max_abs_current_a``), or have a duplicated, out-of-order
  or far-future stamp are rejected and counted. The actuator clips the coil current to
  ``[I_min, I_max]``, so the coil current is always finite and in range.
* **Command watchdog**: for the sample stamped ``t`` the node needs the command stamped
  ``t - delay``; a command that is missing while a newer one has arrived is replaced by the
  last one used (counted ``commands_missing``); when the newest command it has (or, before
  any, the first piston sample) is more than ``command_timeout_s`` older than the command
  the newest piston sample needs, the waiting samples are computed at once with
  ``failsafe_current_a`` and ERROR goes to ``/diagnostics``; normal commands take over
  again as soon as they are fresh. Measured in stamps (the piston samples' time base),
  so in lock-step it is sim time; the timeout there is at least ``actuation delay + 2``
  periods and a healthy lock-step graph never trips it.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from railmr_msgs_py import faults as F
from railmr_msgs_py import reliability as R
from railmr_msgs_py import topics as T
from railmr_msgs_py.cdr import JointStateDecoder, JointStateEncoder, decode_current, encode_current, joint_field
from railmr_msgs_py.convert import period_ns
from railmr_msgs_py.node_runtime import GraphNode


@dataclass(frozen=True)
class MRDamperSetup:
    """What the virtual MR damper node is handed."""

    actuator: object                    # a railmr_plant.interfaces.Actuator (the chain's MR dampers)
    control_period_s: float
    actuation_delay_steps: int
    reliability: R.ReliabilityParams


class MRDamperNode(GraphNode):
    role = T.MR_DAMPER

    def __init__(self, configure, **kw):
        super().__init__(configure=configure, **kw)
        setup = self.setup
        self.actuator = setup.actuator
        self.actuator.reset()
        dt_ns = period_ns(setup.control_period_s)
        self.delay_ns, self.tol_ns = int(setup.actuation_delay_steps) * dt_ns, dt_ns // 2
        qos = T.qos(T.DATA)
        pub = self.create_publisher(T.DAMPER_FORCE.msg, T.DAMPER_FORCE.name, self.data_writer_qos())
        self.pub = self.require_output(pub,
                                       T.DAMPER_FORCE)
        self.writer = JointStateEncoder(T.DAMPER_FORCE.frame_id, ("effort",))
        # the current driver's feedback (issue 16): the coil current each damper carries (MR dampers; an ideal
        # force actuator has no coil); not waited for (its reader, the damper controller, may not take it)
        self.has_coil = hasattr(self.actuator, "coil_current_a")
        if self.has_coil:
            self.coil_pub = self.create_publisher(T.COIL_CURRENT.msg, T.COIL_CURRENT.name, self.data_writer_qos())
        self.piston_dec = JointStateDecoder(T.PISTON.frame_id, ("position", "velocity"))
        rel = self.reliability
        self.failsafe = np.full(2, float(rel.failsafe_current_a))
        timeout_ns = int(round(rel.command_timeout_s * 1e9))
        if self.lockstep:
            timeout_ns = max(timeout_ns, (int(setup.actuation_delay_steps) + 2) * dt_ns)
        self.timeout_ns = timeout_ns
        self.piston_guard, self.current_guard = self.stamp_guard(), self.stamp_guard()
        self.require_input(self.create_subscription(T.PISTON.msg, T.PISTON.name, self.guarded(self._on_piston),
                                                    qos, raw=True))
        self.require_input(self.create_subscription(T.CURRENT_COMMAND.msg, T.CURRENT_COMMAND.name,
                                                    self.guarded(self._on_current), qos, raw=True))
        self.pistons: deque = deque()          # (ns, x, v) waiting for their current
        self.currents: deque = deque()         # (ns, I) received, oldest first
        self.origin_ns = None
        self.newest_cmd_ns = None
        self.held = np.zeros(2)                # last command used (a lost one is replaced by it)
        self.in_failsafe = False
        self.counters.update(steps=0, samples_abandoned=0, inputs_rejected=0, watchdog_trips=0,
                             failsafe_samples=0)
        # issue 16: the fault script's damper faults (coil open, driver lag), on the current the coils carry
        self.dt_ns = dt_ns
        self.injector = F.ActuatorFaultInjector(F.load_fault_script(self.settings.fault_script),
                                                setup.control_period_s)
        if self.injector:
            self.get_logger().warning(f"fault script {self.settings.fault_script}: " + "; ".join(
                f.describe() for _j, f in self.injector.faults))

    def _on_piston(self, data: bytes) -> None:
        decoded = self.piston_dec.decode(data)
        ns = decoded[0]
        x, v = joint_field(decoded, "position"), joint_field(decoded, "velocity")
        rel = self.reliability
        why = self.piston_guard.check(ns, self.guard_clock_ns())
        why = why or R.check_values(x, rel.max_abs_piston_m) or R.check_values(v, rel.max_abs_piston_velocity_m_s)
        if why is not None:
            self.reject(why)
            return
        self.piston_guard.accept(ns)
        if self.origin_ns is None:
            self.origin_ns = ns
        if self.pistons and not self.lockstep:
            self.count("samples_abandoned", len(self.pistons))
            self.pistons.clear()
        self.pistons.append((ns, x, v))
        self._process()

    def _on_current(self, data: bytes) -> None:
        ns, cur = decode_current(data)
        if not self.admit(self.current_guard, ns, cur, self.reliability.max_abs_current_a):
            return
        self.currents.append((ns, cur))
        self.newest_cmd_ns = ns
        self._process()

    def _stale(self) -> bool:
        """The newest command (or, before any, the first piston sample) is more than the timeout
        older than the command the newest piston sample needs: commands have stopped."""
        ref = self.newest_cmd_ns if self.newest_cmd_ns is not None else self.origin_ns
        return (self.pistons[-1][0] - self.delay_ns) - ref > self.timeout_ns

    def _current_for(self, target: int):
        """The command stamped ``target`` (within tol), zeros before the run's first sample, else None."""
        if target < self.origin_ns - self.tol_ns:
            return np.zeros(2)
        cur = self.currents
        while cur and cur[0][0] < target - self.tol_ns:
            cur.popleft()
        if cur and cur[0][0] <= target + self.tol_ns:
            return cur[0][1]
        if cur:                              # a newer command exists: this one was lost, hold the last
            self.count("commands_missing")
            return self.held
        return None

    def _process(self) -> None:
        while self.pistons:
            ns, x, v = self.pistons[0]
            target = ns - self.delay_ns
            current = self._current_for(target)
            if current is None:
                if not self._stale():
                    return                      # wait for it
                current = self.failsafe
                self.count("failsafe_samples")
                if not self.in_failsafe:
                    self.in_failsafe = True
                    self.count("watchdog_trips")
                    self.set_fault(f"current commands stale (> {self.timeout_ns * 1e-9:g} s): "
                                   f"fail-safe current {self.failsafe[0]:g} A")
            elif self.in_failsafe:
                self.in_failsafe = False
                self.set_fault("")
            self.pistons.popleft()
            self.held = current
            if self.injector:
                current = self.injector.apply(F.row_of(ns, self.origin_ns, self.dt_ns), current)
            force = self.actuator.step(x, v, current)
            self.pub.publish(self.writer.encode(ns, force))
            if self.has_coil:
                self.coil_pub.publish(encode_current(ns, self.actuator.coil_current_a))
            self.count("steps")

    def status(self) -> dict:
        return {**super().status(), "failsafe": self.in_failsafe}

