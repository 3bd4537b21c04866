"""The damper-controller node: accelerometers + active force -> coil-current commands.

Takes ``chain.damper_controller`` (force limiter, eq 38, with the piston-velocity
estimate from the accelerometers, + ANFIS inverse model) from
:func:`railmr_bringup.chains.build_chain`; no physics here. For one sample (one stamp) it
needs the four delayed accelerometers and the active force, steps the core once and
publishes the current command (``Float64MultiArray``, forward-command style, stamp in the
layout) and, for monitoring, the desired force and velocity estimate.

In real time it also measures sensor-to-command latency (ROS now - sample stamp) into
``/diagnostics``.
"""
from __future__ import annotations

import sys

import numpy as np

from railmr_msgs_py import topics as T
from railmr_msgs_py.convert import JointStateEncoder, decode_imu, decode_joint_state, encode_current, joint_field
from railmr_msgs_py.node_runtime import GraphNode, StampCollector, main as run_main


class DamperControllerNode(GraphNode):
    role = T.DAMPER_CONTROLLER

    def __init__(self, **kw):
        super().__init__(**kw)
        self.controller = self.build_chain().damper_controller
        if self.controller is not None:
            self.controller.reset()
        self.measure_latency = not self.lockstep
        qos = T.qos(T.DATA)
        self.cur_pub = self.require_output(self.create_publisher(T.CURRENT_COMMAND.msg, T.CURRENT_COMMAND.name, qos),
                                           T.CURRENT_COMMAND)
        self.des_pub = self.create_publisher(T.DESIRED_FORCE.msg, T.DESIRED_FORCE.name, qos)
        self.des_w = JointStateEncoder(T.DESIRED_FORCE.frame_id, ("effort", "velocity"))
        self.collector = StampCollector(5)
        for i, t in enumerate(T.ACCEL_DELAYED_TOPICS):
            self.require_input(self.create_subscription(t.msg, t.name, self._make_cb(i), qos, raw=True))
        self.require_input(self.create_subscription(T.ACTIVE_FORCE.msg, T.ACTIVE_FORCE.name, self._on_force, qos, raw=True))
        self.counters.update(steps=0)

    def _make_cb(self, i: int):
        def cb(data: bytes):
            ns, y = decode_imu(data)
            self._put(ns, i, y)
        return cb

    def _on_force(self, data: bytes) -> None:
        decoded = decode_joint_state(data)
        self._put(decoded[0], 4, joint_field(decoded, "effort"))

    def _put(self, ns: int, slot: int, value) -> None:
        vals = self.collector.put(ns, slot, value)
        if vals is None:
            return
        acc, fa = np.array(vals[:4]), vals[4]
        if self.controller is not None:
            cmd = self.controller.step(acc, fa)
            cur, fd, ve = cmd.current_a, cmd.desired_force_n, cmd.velocity_estimate_m_s
        else:                       # the engine's convention: the actuator gets the force itself
            cur, fd, ve = fa, fa, np.zeros(2)
        self.cur_pub.publish(encode_current(ns, cur))
        self.des_pub.publish(self.des_w.encode(ns, fd, ve))
        self.count("steps")
        if self.measure_latency:
            self.timing("sensor_to_command").add((self.get_clock().now().nanoseconds - ns) * 1e-9)

    def status(self) -> dict:
        return {**super().status(), "incomplete_samples_dropped": self.collector.dropped}


def main(argv=None) -> int:
    return run_main([DamperControllerNode], argv, name="railmr_damper_controller")


if __name__ == "__main__":
    sys.exit(main())
