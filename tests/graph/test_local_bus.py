"""Composition without DDS in between (railmr_msgs_py.node_runtime.LocalBus): which topics it serves,
delivery order, raw / message conversion, no re-entrant callbacks."""
from __future__ import annotations

from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from railmr_msgs_py import topics as T
from railmr_msgs_py.node_runtime import LocalBus


class _FakePub:
    def __init__(self, readers=0):
        self.sent, self.readers = [], readers

    def publish(self, msg):
        self.sent.append(msg)

    def get_subscription_count(self):
        return self.readers


def test_serves_the_loop_topics_of_the_roles_in_this_process_only():
    bus = LocalBus([T.SENSOR_DELAY, T.SYSTEM_CONTROLLER, T.DAMPER_CONTROLLER])
    assert bus.serves(T.ACCEL_DELAYED_TOPICS[0].name) and bus.serves(T.ACTIVE_FORCE.name)
    assert bus.serves(T.CURRENT_COMMAND.name)
    assert not bus.serves(T.ACCEL_TOPICS[0].name)          # the plant (or a bench) is outside: DDS
    assert not bus.serves(T.DAMPER_FORCE.name)
    assert not bus.serves(T.COIL_CURRENT.name)             # no MR damper here (a bench's driver): DDS
    # the optional coil-current feedback too, where the MR damper is in the process (over DDS, behind the bus's
    # deliveries, its reports came 0.2-0.8 s late in recorded real-time runs)
    assert LocalBus([T.MR_DAMPER, T.SYSTEM_CONTROLLER]).serves(T.COIL_CURRENT.name)
    for name in (T.CLOCK_TOPIC.name, T.DIAGNOSTICS.name, T.READY.name, "/not/a/topic"):
        assert not bus.serves(name)


def test_order_raw_and_message_subscribers_and_no_reentrancy():
    bus = LocalBus([T.PLANT, T.MR_DAMPER])
    got, depth = [], [0]
    msg = JointState(name=["damper_front", "damper_rear"], effort=[1.0, 2.0])
    raw = serialize_message(msg)

    def on_raw(data):
        depth[0] += 1
        assert depth[0] == 1                                   # never called from inside another callback
        got.append(("raw", data))
        if len(got) == 1:
            later.publish(raw)                                 # published from a callback: queued
        depth[0] -= 1

    def on_msg(m):
        got.append(("msg", list(m.effort)))

    bus.subscribe(T.DAMPER_FORCE.name, on_raw, True, JointState)
    bus.subscribe(T.DAMPER_FORCE.name, on_msg, False, JointState)
    outside = _FakePub(readers=0)
    pub = bus.publisher(outside, T.DAMPER_FORCE.name)
    later = pub
    pub.publish(msg)                                           # a message object
    assert got == [] and bus.pending                           # nothing runs inside publish()
    assert bus.drain() == 4
    assert got == [("raw", raw), ("msg", [1.0, 2.0]), ("raw", raw), ("msg", [1.0, 2.0])]
    assert outside.sent == []                                  # nobody outside: not put on DDS
    assert pub.get_subscription_count() == 2 and bus.publisher_count(T.DAMPER_FORCE.name) == 1


def test_outside_readers_still_get_every_sample_on_dds():
    bus = LocalBus([T.PLANT, T.MR_DAMPER])
    outside = _FakePub(readers=1)                              # e.g. the recorder
    pub = bus.publisher(outside, T.DAMPER_FORCE.name)
    for k in range(5):
        pub.publish(bytes([0, 1, 0, 0, k]))
    assert len(outside.sent) == 5 and bus.drain() == 0         # no local subscriber
