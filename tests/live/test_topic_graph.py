"""``railmr topic list | echo | hz`` against a running lock-step graph (recorded, so the values
echoed can be checked against the bag), and their errors."""
from __future__ import annotations

import re

import pytest
import yaml
from live_support import drive
from rclpy.serialization import deserialize_message

from railmr_bringup import bag as B
from railmr_bringup.stamps import stamp_of
from railmr_msgs_py import topics as T

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def topic_run(ros_env, params_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("topic")
    return drive("topic", out, ros_env, "--params", params_file), out / "bag"


def _recorded(bag, topic):
    """stamp -> (message, receive time ns) of one topic of the bag."""
    out = {}
    for t, typ, log_ns, data in B.iter_messages(bag):
        if t == topic:
            out[stamp_of(typ, data)] = (deserialize_message(data, T.msg_type(typ)), log_ns)
    return out


def _documents(stdout: str) -> list[str]:
    assert stdout.endswith("---\n"), stdout[-200:]
    return [d for d in stdout.split("---\n") if d.strip()]


def test_the_graph_ran_and_stopped_cleanly(topic_run):
    res, _bag = topic_run
    assert res["launch_rc"] == 0, res["launch_stderr"][-3000:]


def test_list_shows_who_publishes(topic_run):
    res, _bag = topic_run
    r = res["list"]
    assert r["rc"] == 0, r["stderr"]
    published = r["stdout"].split("Subscribed topics:")[0]
    for t in T.ALL_TOPICS:
        if t.qos in (T.DATA, T.CLOCK) and t is not T.COIL_CURRENT:     # (test-linear: an ideal actuator, no coil)
            assert f" * {t.name} [{t.type}] 1 publisher\n" in published, (t.name, r["stdout"])


def test_echo_prints_the_message_the_graph_published(topic_run):
    res, bag = topic_run
    r = res["echo_imu"]
    assert r["rc"] == 0, r["stderr"]
    [doc] = _documents(r["stdout"])                                   # --once: one message
    m = yaml.safe_load(doc)
    assert m["header"]["frame_id"] == "carbody_front_accel" and m["orientation_covariance"][0] == -1.0
    stamp = m["header"]["stamp"]["sec"] * 10**9 + m["header"]["stamp"]["nanosec"]
    want, _ = _recorded(bag, "/railmr/accel/carbody_front")[stamp]
    assert m["linear_acceleration"]["y"] == want.linear_acceleration.y
    assert m["orientation_covariance"] == list(want.orientation_covariance)


def test_echo_field(topic_run):
    res, bag = topic_run
    acc = {m.linear_acceleration.y for m, _ in _recorded(bag, "/railmr/accel/carbody_front").values()}
    r = res["echo_field"]
    assert r["rc"] == 0, r["stderr"]
    [doc] = _documents(r["stdout"])
    assert float(doc) in acc
    truth = {m.points[0].accelerations[0] for m, _ in _recorded(bag, "/railmr/plant/state").values()}
    r = res["echo_state"]
    assert r["rc"] == 0, r["stderr"]
    [doc] = _documents(r["stdout"])
    assert float(doc) in truth
    r = res["echo_current"]
    assert r["rc"] == 0, r["stderr"]
    [doc] = _documents(r["stdout"])
    m = yaml.safe_load(doc)
    assert m["layout"]["dim"][1]["label"].startswith("stamp_ns=") and len(m["data"]) == 2


def test_hz_reports_the_rate_it_received(topic_run):
    """ros2 topic hz's lines, once a second; the rate agrees with the recorder's receive times of the
    same seconds (loosely: two best-effort / reliable readers on a loaded machine)."""
    res, bag = topic_run
    r = res["hz"]
    assert r["rc"] == 0, r["stderr"]
    rates = [float(x) for x in re.findall(r"^average rate: ([0-9.]+)$", r["stdout"], re.M)]
    stats = re.findall(r"^\tmin: [0-9.]+s max: [0-9.]+s std dev: [0-9.]+s window: (\d+)$", r["stdout"], re.M)
    assert len(rates) >= 2 and len(stats) == len(rates), r["stdout"]
    assert [int(w) for w in stats] == sorted(int(w) for w in stats)             # the window fills up
    received = [t for _, t in _recorded(bag, "/railmr/accel/carbody_front").values() if r["t0_ns"] <= t <= r["t1_ns"]]
    bag_rate = (len(received) - 1) / ((max(received) - min(received)) * 1e-9)
    assert 0.5 * bag_rate < rates[-1] < 2.0 * bag_rate, (rates, bag_rate)


@pytest.mark.parametrize("name", ["echo_ctrl_c", "hz_ctrl_c"])
def test_ctrl_c_exits_cleanly(topic_run, name):
    r = topic_run[0][name]
    assert r["rc"] == 0 and "Traceback" not in r["stderr"], r["stderr"]
    assert r["stdout"].strip(), "printed nothing before Ctrl-C"


@pytest.mark.parametrize("name", ["no_graph", "no_graph_hz"])
def test_no_publisher_within_the_timeout(topic_run, name):
    r = topic_run[0][name]
    assert r["rc"] == 1, r
    assert r["stderr"].strip() == ("railmr topic: no publisher on /railmr/damper/force within 2 s "
                                   "(is the graph running? `railmr topic list -v`)"), r["stderr"]
