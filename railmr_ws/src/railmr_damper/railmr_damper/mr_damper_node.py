"""The virtual MR damper node: coil-current command + piston motion -> damper force.

Takes ``chain.actuator`` (modified Bouc-Wen, eqs 19-23, with the optional first-order
current-driver lag) from :func:`railmr_bringup.chains.build_chain`; no physics here.

The actuation delay (``chain.actuation_delay_steps``) is applied in the stamps, like the
sensing relay: the force of the sample stamped ``t`` uses the current command stamped
``t - delay`` (zeros before the first one exists, as the engine's zero-primed FIFO). The
node computes sample ``t`` as soon as it has both the piston motion of ``t`` and that
command, and publishes the force stamped ``t``. In real time, a sample still waiting when
a newer piston sample arrives is abandoned (the plant holds the last force) and counted.
"""
from __future__ import annotations

import sys
from collections import deque

import numpy as np

from railmr_msgs_py import topics as T
from railmr_msgs_py.convert import JointStateEncoder, decode_current, decode_joint_state, joint_field, period_ns
from railmr_msgs_py.node_runtime import GraphNode, main as run_main
from railmr_msgs_py.params import section


class MRDamperNode(GraphNode):
    role = T.MR_DAMPER

    def __init__(self, **kw):
        super().__init__(**kw)
        chain = self.build_chain()
        self.actuator = chain.actuator
        if self.actuator is None:
            from railmr_msgs_py.errors import RailmrUserError
            raise RailmrUserError(f"chain {chain.name!r} has no actuator: no MR damper node needed")
        self.actuator.reset()
        dt_ns = period_ns(float(section(self.params_mapping(), "simulation")["control_period_s"]))
        self.delay_ns, self.tol_ns = int(chain.actuation_delay_steps) * dt_ns, dt_ns // 2
        qos = T.qos(T.DATA)
        self.pub = self.require_output(self.create_publisher(T.DAMPER_FORCE.msg, T.DAMPER_FORCE.name, qos),
                                       T.DAMPER_FORCE)
        self.writer = JointStateEncoder(T.DAMPER_FORCE.frame_id, ("effort",))
        self.require_input(self.create_subscription(T.PISTON.msg, T.PISTON.name, self._on_piston, qos, raw=True))
        self.require_input(self.create_subscription(T.CURRENT_COMMAND.msg, T.CURRENT_COMMAND.name,
                                                    self._on_current, qos, raw=True))
        self.pistons: deque = deque()          # (ns, x, v) waiting for their current
        self.currents: deque = deque()         # (ns, I) received, oldest first
        self.origin_ns = None
        self.counters.update(steps=0, samples_abandoned=0)

    def _on_piston(self, data: bytes) -> None:
        decoded = decode_joint_state(data)
        ns = decoded[0]
        if self.origin_ns is None:
            self.origin_ns = ns
        if self.pistons and not self.lockstep:
            self.count("samples_abandoned", len(self.pistons))
            self.pistons.clear()
        self.pistons.append((ns, joint_field(decoded, "position"), joint_field(decoded, "velocity")))
        self._process()

    def _on_current(self, data: bytes) -> None:
        self.currents.append(decode_current(data))
        self._process()

    def _current_for(self, target: int):
        """The command stamped ``target`` (within tol), zeros before the run's first sample, else None."""
        if target < self.origin_ns - self.tol_ns:
            return np.zeros(2)
        cur = self.currents
        while cur and cur[0][0] < target - self.tol_ns:
            cur.popleft()
        if cur and cur[0][0] <= target + self.tol_ns:
            return cur[0][1]
        return None

    def _process(self) -> None:
        while self.pistons:
            ns, x, v = self.pistons[0]
            current = self._current_for(ns - self.delay_ns)
            if current is None:
                return
            self.pistons.popleft()
            force = self.actuator.step(x, v, current)
            self.pub.publish(self.writer.encode(ns, force))
            self.count("steps")


def main(argv=None) -> int:
    return run_main([MRDamperNode], argv, name="railmr_mr_damper")


if __name__ == "__main__":
    sys.exit(main())
