"""The railmr interface contract: topic names, message types, QoS, frame ids and units.

This is the one place that says what flows between the nodes of the graph (and between
the graph and a real test bench); docs/ros_graph.md renders it as a table
(:func:`markdown_table`). Only common_interfaces message types are used.

Time: every message carries the time of the *sample* it belongs to (the plant's sample
``t_k`` in lock-step, or the wall-clock sample time in real-time/HIL mode) in its header
stamp; the coil-current command (a ``Float64MultiArray``, which has no header) carries
it in its layout (see :mod:`railmr_msgs_py.convert`). Outputs are stamped with the stamp
of the inputs they were computed from, so one control period is one stamp all the way
round the loop.

Imports of rclpy / message packages happen lazily (:func:`msg_type`, :func:`qos`), so
``import railmr_msgs_py.topics`` costs nothing and is usable without ROS.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass

#: The four accelerometers of Fig. 23, in the order of the cores' (4,) arrays.
ACCELEROMETERS = ("carbody_front", "carbody_rear", "bogie_front", "bogie_rear")
#: The two secondary lateral (MR) dampers, in the order of the cores' (2,) arrays.
DAMPERS = ("damper_front", "damper_rear")

#: Where each accelerometer sits (the contract; "front" = the leading end, +x, bogie 1, wheelsets 1-2).
ACCEL_POSITIONS = {
    "carbody_front": "car body at the front damper connection point x = +l, CG height: yc'' + l phic'', no roll term",
    "carbody_rear": "car body at the rear damper connection point x = -l, CG height: yc'' - l phic'', no roll term",
    "bogie_front": "front bogie frame, lateral at its centre: yt1''",
    "bogie_rear": "rear bogie frame, lateral at its centre: yt2''",
}

#: Node roles of the graph (each its own console entry point and process).
PLANT, SENSOR_DELAY, SYSTEM_CONTROLLER, DAMPER_CONTROLLER, MR_DAMPER = (
    "plant", "sensor_delay", "system_controller", "damper_controller", "mr_damper")
ROLES = (PLANT, SENSOR_DELAY, SYSTEM_CONTROLLER, DAMPER_CONTROLLER, MR_DAMPER)
#: Optional extra nodes the launcher can start: the MCAP recorder (issue 6), the Foxglove live view.
RECORDER, LIVE = "recorder", "live"

#: QoS profile names (see :func:`qos`).
DATA = "data"        # reliable, volatile, keep-last 100: the control loop (lock-step needs reliable)
LATCHED = "latched"  # reliable, transient-local, keep-last 1: the readiness handshake
CLOCK = "clock"      # reliable, volatile, keep-last 100 (/clock must not drop a step in lock-step)
DIAG = "diag"        # reliable, volatile, keep-last 10


@dataclass(frozen=True)
class Topic:
    name: str
    type: str            # "pkg/msg/Type"
    qos: str             # one of DATA, LATCHED, CLOCK, DIAG
    publishers: tuple    # node roles (or "bench" / "any")
    consumers: tuple     # node roles that need it for the control loop
    frame_id: str
    units: str
    doc: str

    @property
    def msg(self):
        return msg_type(self.type)


def _accel(name: str, delayed: bool) -> Topic:
    if delayed:
        return Topic(f"/railmr/accel_delayed/{name}", "sensor_msgs/msg/Imu", DATA, (SENSOR_DELAY,),
                     (SYSTEM_CONTROLLER, DAMPER_CONTROLLER), f"{name}_accel",
                     "linear_acceleration.y: m/s^2",
                     f"{name} accelerometer as the controllers see it (sensing delay applied; "
                     "stamp = the period it is seen in; the damper controller of the observer chains does not "
                     "subscribe)")
    return Topic(f"/railmr/accel/{name}", "sensor_msgs/msg/Imu", DATA, (PLANT, "bench"),
                 (SENSOR_DELAY,), f"{name}_accel", "linear_acceleration.y: m/s^2",
                 f"{name} lateral accelerometer (Fig. 23; {ACCEL_POSITIONS[name]}); sample k taken before "
                 "the command due at step k acts; orientation and angular velocity unknown (covariance[0] = -1)")


ACCEL_TOPICS = tuple(_accel(n, False) for n in ACCELEROMETERS)
ACCEL_DELAYED_TOPICS = tuple(_accel(n, True) for n in ACCELEROMETERS)

PISTON = Topic("/railmr/damper/piston", "sensor_msgs/msg/JointState", DATA, (PLANT, "bench"), (MR_DAMPER,),
               "secondary_suspension", "position: m, velocity: m/s",
               "piston displacement / velocity of each damper (car-body side minus bogie side), "
               "name = damper_front, damper_rear")
ACTIVE_FORCE = Topic("/railmr/control/active_force", "sensor_msgs/msg/JointState", DATA,
                     (SYSTEM_CONTROLLER,), (DAMPER_CONTROLLER,), "secondary_suspension", "effort: N, velocity: m/s",
                     "active control force per damper from the system controller (damper sign convention); "
                     "observer chains: velocity = the piston velocity predicted for when the force acts (the "
                     "damper controller's velocity estimate); position = [1, 1]: the system controller's sensor "
                     "monitor asks for the fail-safe current (empty otherwise)")
DESIRED_FORCE = Topic("/railmr/control/desired_force", "sensor_msgs/msg/JointState", DATA,
                      (DAMPER_CONTROLLER,), (), "secondary_suspension", "effort: N, velocity: m/s",
                      "monitoring: force after the limiter (eq 38) and the piston-velocity estimate")
CURRENT_COMMAND = Topic("/railmr/damper_current_controller/commands", "std_msgs/msg/Float64MultiArray",
                        DATA, (DAMPER_CONTROLLER,), (MR_DAMPER, "bench"), "", "A",
                        "coil-current command per damper (ros2_control forward-command style: "
                        "data = [I_front, I_rear]); sample stamp in layout.dim[1].label")
DAMPER_FORCE = Topic("/railmr/damper/force", "sensor_msgs/msg/JointState", DATA, (MR_DAMPER,), (PLANT,),
                     "secondary_suspension", "effort: N",
                     "damper force per damper, positive when resisting a positive piston velocity")
COIL_CURRENT = Topic("/railmr/damper/coil_current", "std_msgs/msg/Float64MultiArray", DATA, (MR_DAMPER, "bench"),
                     (DAMPER_CONTROLLER, SYSTEM_CONTROLLER), "", "A",
                     "coil current each damper's driver reports it carries at the sample (after clipping, the "
                     "driver's lag and any damper fault; data = [I_front, I_rear], stamped with the sample of "
                     "the period that current acts in, not with the command's stamp); the damper controller "
                     "compares it with what its commands should give, the monitored system controller's "
                     "observers model the damper force with it (reliability.coil_feedback; issue 16; "
                     "optional: a bench without current feedback leaves it out)")
PLANT_STATE = Topic("/railmr/plant/state", "trajectory_msgs/msg/JointTrajectory", DATA, (PLANT,), (),
                    "vehicle", "positions: m | rad, velocities: m/s | rad/s, accelerations: m/s^2 | rad/s^2",
                    "ground truth of the 17 DOF (one point, joint_names = the paper's q)")
VEHICLE_SPEED = Topic("/railmr/vehicle/speed", "geometry_msgs/msg/TwistStamped", DATA, (PLANT, "bench"),
                      (SYSTEM_CONTROLLER, DAMPER_CONTROLLER), "vehicle", "twist.linear.x: m/s",
                      "vehicle speed along the track at the sample (issue 14), one message per sample, stamped "
                      "like it; the speed-scheduled controllers (hinf) take it as an input of the sample, "
                      "undelayed; the other chains do not subscribe. Missing (NaN), out of [0, "
                      "reliability.max_speed_m_s] or jumping: the last plausible speed for up to "
                      "reliability.speed_hold_s, then the fail-safe current; outside the design grid the "
                      "schedule is clamped (counted)")
CLOCK_TOPIC = Topic("/clock", "rosgraph_msgs/msg/Clock", CLOCK, (PLANT,), (), "", "s",
                    "sim time (lock-step only): t = (k + warm-up periods) dt, exact integer nanoseconds")
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", DIAG, ("any",), (), "", "",
                    "per-node status: counts of late / missing / held inputs, loop-timing statistics")
READY = Topic("/railmr/ready", "std_msgs/msg/String", LATCHED, ("any",), (), "", "",
              "readiness handshake: each node publishes its role once all its topics are matched")

#: Every topic of the contract, in table order. (:data:`COIL_CURRENT`, optional, is not listed yet: the recorder,
#: ``railmr topic list`` and the live view do not take it; docs/ros_graph.md)
ALL_TOPICS = (*ACCEL_TOPICS, *ACCEL_DELAYED_TOPICS, PISTON, ACTIVE_FORCE, DESIRED_FORCE, CURRENT_COMMAND,
              DAMPER_FORCE, VEHICLE_SPEED, PLANT_STATE, CLOCK_TOPIC, DIAGNOSTICS, READY)

#: topic name -> Topic, the optional :data:`COIL_CURRENT` too (a composed process serves it on its
#: :class:`railmr_msgs_py.node_runtime.LocalBus` like the other data topics: over DDS, behind the bus's
#: deliveries, its reports reached the system controller 0.2-0.8 s late in recorded real-time runs)
TOPICS_BY_NAME = {t.name: t for t in (*ALL_TOPICS, COIL_CURRENT)}

#: Stamp layout of the current command: dim[0] = the dampers, dim[1] (size 1) labels the stamp.
CURRENT_DIM_LABEL = "damper"
STAMP_LABEL_PREFIX = "stamp_ns="


def msg_type(type_name: str):
    """``"sensor_msgs/msg/Imu"`` -> the message class."""
    pkg, _, cls = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), cls)


def qos(profile: str):
    """The rclpy QoSProfile of a profile name."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    depth = {DATA: 100, LATCHED: 1, CLOCK: 100, DIAG: 10}[profile]
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if profile == LATCHED else DurabilityPolicy.VOLATILE)


def ready_sub_qos():
    """Subscriber side of ``/railmr/ready``: transient-local, deep enough for one sample per node."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=32, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def monitor_qos():
    """Readers that watch the graph and must never hold it up (the live view, ``railmr topic
    echo / hz``): best effort, volatile, keep-last 100. It matches every contract writer, which never
    waits for it, also not the KEEP_ALL writers of a recorded lock-step graph (a slow *reliable*
    reader would block them); what it cannot take in time it loses."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def expected_subscribers(topic: Topic, running_roles, consumers: tuple | None = None) -> int:
    """How many matched subscriptions a publisher of ``topic`` waits for before it is ready.

    The consumers among the running roles; a control-loop topic none of whose consumers
    runs here (hardware in the loop) waits for one outside consumer (the bench). With the
    recorder running, every recorded topic also waits for the recorder's subscription: a
    volatile sample published before the *writer* has matched it is never sent to it (discovery
    is not symmetric: the recorder seeing the publisher is not enough).
    """
    running = set(running_roles)
    recorder = 1 if RECORDER in running and topic.name not in (READY.name, DIAGNOSTICS.name) else 0
    consumers = topic.consumers if consumers is None else consumers
    own = [r for r in consumers if r in running]
    if own:
        return len(own) + recorder
    return (1 if consumers else 0) + recorder


def markdown_table() -> str:
    """The contract as a markdown table (docs/ros_graph.md)."""
    rows = ["| topic | type | QoS | publisher | consumers | frame_id | units | meaning |",
            "|---|---|---|---|---|---|---|---|"]
    for t in ALL_TOPICS:
        rows.append(f"| `{t.name}` | `{t.type.replace('/msg/', '/')}` | {t.qos} | {', '.join(t.publishers)} | "
                    f"{', '.join(t.consumers) or '-'} | {t.frame_id or '-'} | {t.units or '-'} | {t.doc} |")
    return "\n".join(rows)
