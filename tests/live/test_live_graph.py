"""``railmr launch --live`` and ``railmr replay BAG --live``: a real Foxglove WebSocket viewer
(``websockets``, subprotocol foxglove.sdk.v1) against a lock-step graph recorded in the same run;
what it receives is the recording, byte for byte."""
from __future__ import annotations

import socket
import subprocess

import pytest
from live_support import drive
from rclpy.serialization import deserialize_message
from ros_isolation import RAILMR, ns

from railmr_bringup import bag as B
from railmr_bringup.stamps import stamp_of
from railmr_msgs_py import topics as T

pytestmark = pytest.mark.ros

#: the per-sample topics of the closed loop (one message per period each)
#: the loop topics the test-linear chain publishes (its ideal actuator has no coil: no coil-current feedback)
LOOP = [t.name for t in T.ALL_TOPICS if t.qos in (T.DATA, T.CLOCK) and t is not T.COIL_CURRENT]


@pytest.fixture(scope="module")
def live_run(ros_env, params_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("live_view")
    return drive("view", out, ros_env, "--params", params_file, "--duration", "2"), out / "bag"


def _bag(bag):
    """(topic, stamp) -> CDR bytes of every stamped message of the bag, and the per-topic counts."""
    by_key, counts = {}, {}
    for topic, typ, _t, data in B.iter_messages(bag):
        counts[topic] = counts.get(topic, 0) + 1
        s = stamp_of(typ, data)
        if s is not None and topic != T.DIAGNOSTICS.name:
            by_key[(topic, s)] = data
    return by_key, counts


def _check_received(messages, recorded, types):
    """Every received message decodes, was logged at its sample stamp and is the recorded message."""
    seen = {}
    for topic, log_time, payload in messages:
        msg = deserialize_message(payload, T.msg_type(types[topic]))
        assert msg is not None
        if topic in LOOP:
            s = stamp_of(types[topic], payload)
            assert log_time == s, (topic, log_time, s)
            assert recorded.get((topic, s)) == payload, f"{topic} @ {s}: not the recorded message"
            seen[topic] = seen.get(topic, 0) + 1
    return seen


def test_channels_are_the_contract_with_its_ros2_schemas(live_run):
    res, _bag_dir = live_run
    assert res["launch_rc"] == 0, res["launch_stderr"][-3000:]
    s = res["session"]
    assert s.server_info["op"] == "serverInfo" and s.server_info["name"] == "railmr test-linear (lockstep)"
    channels = {c["topic"]: c for c in s.channels.values()}
    assert set(channels) == {t.name for t in T.ALL_TOPICS}
    for t in T.ALL_TOPICS:
        c = channels[t.name]
        assert (c["encoding"], c["schemaName"], c["schemaEncoding"]) == ("cdr", t.type, "ros2msg"), c
        assert c["schema"] == B.message_definition(t.type)          # the full concatenated .msg text
    assert f"live view on ws://127.0.0.1:{res['port']}" in res["launch_stderr"]    # loopback by default


def test_live_view_is_the_recording(live_run):
    """Subscribed before time started (the graph takes seconds to connect), the viewer gets the run:
    every message it decodes equals the bag's message of the same topic and stamp, and (best effort
    can lose a few under load) most of every loop topic. A second viewer that subscribed to
    everything and never read hurt neither it nor the recording, and did not keep the graph from
    stopping cleanly (the timing is the benchmark's: BENCHMARKS.md)."""
    res, bag = live_run
    assert res["stalled"] and res["launch_rc"] == 0, res["launch_stderr"][-3000:]
    s = res["session"]
    types = {c["topic"]: c["schemaName"] for c in s.channels.values()}
    recorded, counts = _bag(bag)
    n = counts["/railmr/plant/state"]
    per_topic = {t: n // 10 if t == T.CLOCK_TOPIC.name else n for t in LOOP}   # /clock with every 10th sample
    assert n == 2010 and all(counts[t] == per_topic[t] for t in LOOP), counts           # the bag is complete
    seen = _check_received(s.messages, recorded, types)
    short = {t: seen.get(t, 0) for t in LOOP if seen.get(t, 0) < 0.5 * per_topic[t]}
    assert not short, f"received only {short} of {n} (subscribed {res['subscribed_s']:.1f} s after the start)"
    diag = [m for m in s.messages if m[0] == T.DIAGNOSTICS.name]
    assert diag, "no /diagnostics"


def test_live_node_reports_its_counts_on_diagnostics(live_run):
    res, bag = live_run
    seen = []
    for topic, typ, _t, data in B.iter_messages(bag):
        if topic == T.DIAGNOSTICS.name:
            for st in B.decode(typ, data).status:
                if st.name == "railmr/live":
                    seen.append({kv.key: kv.value for kv in st.values})
    assert seen, "the live node published no diagnostics"
    last = seen[-1]
    assert {"received", "logged", "unwatched", "lost", "viewer_queue_full", "viewers", "subscribed"} <= set(last)
    assert int(last["logged"]) > 0 and int(last["viewers"]) == 2
    # it followed the viewers to every topic (twice in suite runs it said 17 of the 18: the driver's viewers
    # waited for 17 channels, a count from before the contract grew, and one that connected while the live
    # node was creating its channels subscribed to the first 17)
    assert int(last["subscribed"]) == len(T.ALL_TOPICS), [d["subscribed"] for d in seen]


def test_replay_live_serves_the_bag(live_run, ros_env, tmp_path):
    """``railmr replay BAG --live``: the replayer waits for the viewer, then serves what it publishes."""
    _res, bag = live_run
    res = drive("replay", tmp_path, ros_env, "--bag", bag)
    assert res["replay_rc"] == 0, res["replay_stderr"][-3000:]
    s = res["session"]
    recorded, counts = _bag(bag)
    types = {c["topic"]: c["schemaName"] for c in s.channels.values()}
    assert set(types) == set(counts) - {T.READY.name, T.CLOCK_TOPIC.name}
    seen = _check_received(s.messages, recorded, types)
    replayed = [t for t in LOOP if t != T.CLOCK_TOPIC.name]
    short = {t: seen.get(t, 0) for t in replayed if seen.get(t, 0) < 0.5 * counts[t]}
    assert not short, f"received only {short} of {counts['/railmr/plant/state']}"
    assert "live view: " in res["replay_stderr"] and "sent to viewers" in res["replay_stderr"]


@pytest.mark.parametrize("layout", [["--compose"], ["--mode", "realtime"]])
def test_live_role_in_the_other_layouts(ros_env, params_file, layout):
    """The live role is an extra process beside a composed graph, and in real time; the plant starts
    time once it is ready, the run ends as usual."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    p = subprocess.run(ns([RAILMR, "launch", "--params", params_file, "--controller", "test-linear", "--duration", 0.3,
                           "--quiet-nodes", "--ready-timeout", 240, "--live", "--live-port", port, *layout]),
                       env=ros_env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "started live" in p.stderr and f"live view on ws://127.0.0.1:{port}" in p.stderr, p.stderr[-3000:]
    waiting = next(line for line in p.stderr.splitlines() if "[plant]:" in line and "waiting for" in line)
    assert "'live'" in waiting and "[plant]: graph connected: time starts" in p.stderr, p.stderr[-3000:]
    assert "railmr launch: run finished" in p.stderr
