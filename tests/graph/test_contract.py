"""The interface contract and the stream logic, without DDS (fast)."""
from __future__ import annotations

import numpy as np
import pytest

from railmr_loop.engine import _Delay
from railmr_msgs_py import topics as T
from railmr_msgs_py.convert import (
    current_command,
    current_values,
    imu,
    imu_value,
    index_from_ns,
    ns_of,
    period_ns,
    stamp,
)
from railmr_msgs_py.params import ParameterError, nest
from railmr_msgs_py.streams import StampCollector, StampDelay, Stats


@pytest.mark.parametrize("d", [0, 1, 3, 50])
def test_stamp_delay_is_the_engines_zero_primed_fifo(d):
    dt_ns = 1_000_000
    relay, fifo = StampDelay(d * dt_ns, dt_ns // 2), _Delay(d, 4)
    rng = np.random.default_rng(d)
    for j in range(200):
        x = rng.normal(size=4)
        got = relay.push(j * dt_ns, x)
        want = fifo.push(x)
        np.testing.assert_array_equal(np.zeros(4) if got is None else got, want)


def test_stamp_delay_in_wall_time_with_jitter():
    dt = 1_000_000
    relay = StampDelay(2 * dt, dt // 2)
    t0 = 1_700_000_000_000_000_000
    jitter = [0, 120_000, -80_000, 300_000, 0, 10_000]
    outs = [relay.push(t0 + k * dt + jitter[k], k) for k in range(6)]
    assert outs == [None, None, 0, 1, 2, 3]


def test_collector_completes_and_drops_stale():
    c = StampCollector(2)
    assert c.put(10, 0, "a") is None
    assert c.put(20, 0, "b") is None
    assert c.put(20, 1, "c") == ["b", "c"]       # 20 complete first: 10 is abandoned
    assert c.dropped == 1 and not c.pending


def test_collector_gives_up_an_overdue_or_skipped_optional_input():
    """Real time (issue 16): the speed slot of a sample is given up when its stream skipped it or is more
    than release_ns behind; lock-step (no release_ns) waits."""
    c = StampCollector(3, optional_slot=2, release_ns=5)
    assert c.put(10, 2, 83.0) is None and c.put(10, 0, "a") is None
    assert c.put(10, 1, "b") == ["a", "b", 83.0]                   # all there
    assert c.put(12, 2, 83.0) is None
    assert c.put(11, 0, "a") is None and c.put(11, 1, "b") == ["a", "b", None]    # skipped (12 came)
    for k in (13, 17):                                             # within 5 of the newest speed (12): wait
        assert c.put(k, 0, "a") is None and c.put(k, 1, "b") is None
    assert c.put(18, 0, "a") is None and c.put(18, 1, "b") == ["a", "b", None]    # 6 behind: overdue
    assert c.released == 2 and c.dropped == 3                      # 12 (speed only), 13, 17 abandoned by 18
    assert c.put(18 + 1, 2, 84.0) is None and c.put(19, 0, "a") is None and c.put(19, 1, "b") == ["a", "b", 84.0]
    never = StampCollector(2, optional_slot=1, release_ns=5)        # a speed stream that never started
    assert never.put(1, 0, "a") == ["a", None]
    lockstep = StampCollector(2, optional_slot=1)
    assert lockstep.put(100, 0, "a") is None and lockstep.released == 0


def test_collector_bounds_its_pending_sets():
    c = StampCollector(2)
    for k in range(StampCollector.MAX_PENDING + 10):
        c.put(k, 1, "speed only")                                  # an input that never completes a set
    assert len(c.pending) == StampCollector.MAX_PENDING and c.dropped == 10 and min(c.pending) == 10


def test_stats_summary_over_the_ring_or_its_newest_window():
    """Timing statistics: the final status summarises every kept value, the periodic one the newest window
    (a full-ring summary took 8 ms: the composed real-time graph stalled once a second)."""
    st = Stats(keep=1000)
    vals = np.arange(2500, dtype=float)              # wraps the ring twice and a half
    for v in vals:
        st.add(v)
    kept = vals[-1000:]
    assert np.array_equal(st.values, kept)
    for n in (1, 499, 500, 501, 1000, 5000):          # across the ring's wrap point (count % keep = 500)
        assert np.array_equal(st.recent(n), kept[-min(n, 1000):]), n
    full, win = st.summary(scale=1.0), st.summary(scale=1.0, window=100)
    assert full["n"] == win["n"] == 2500 and full["max"] == win["max"] == 2499.0
    assert full["p50"] == np.percentile(kept, 50) and full["p99"] == np.percentile(kept, 99)
    assert win["mean"] == kept[-100:].mean() and win["p99"] == np.percentile(kept[-100:], 99)
    short = Stats(keep=1000)
    for v in (3.0, 1.0, 2.0):
        short.add(v)
    assert np.array_equal(short.recent(2), [1.0, 2.0]) and short.summary(scale=1.0, window=10)["p50"] == 2.0
    assert Stats().summary() == {"n": 0}


def test_stamps_are_exact_integer_nanoseconds():
    dt_ns = period_ns(0.001)
    assert dt_ns == 1_000_000
    for j in (0, 1, 12345, 10**7):
        assert index_from_ns(ns_of(stamp(j * dt_ns)), dt_ns) == j
    big = 1_797_163_889_877_655_249
    assert ns_of(stamp(big)) == big
    with pytest.raises(ValueError):
        index_from_ns(1_500_000, dt_ns)
    with pytest.raises(ParameterError):
        period_ns(1e-10 / 3)


def test_message_round_trips():
    m = imu(5_000_000, -0.125, "carbody_front_accel")
    assert imu_value(m) == -0.125 and m.orientation_covariance[0] == -1.0
    c = current_command(123_456_789_000, [0.5, 1.25])
    assert list(c.data) == [0.5, 1.25]                               # what a forward-command driver reads
    assert [d.size for d in c.layout.dim] == [2, 1]                  # data length stays 2
    assert current_values(c) == (123_456_789_000, pytest.approx(np.array([0.5, 1.25])))


def test_topic_table_is_complete():
    names = [t.name for t in T.ALL_TOPICS]
    assert len(names) == len(set(names))
    assert len(T.ACCEL_TOPICS) == 4 and all(t.type == "sensor_msgs/msg/Imu" for t in T.ACCEL_TOPICS)
    for t in T.ALL_TOPICS:
        assert t.msg is not None                                     # the type exists
    assert "/railmr/accel/carbody_front" in T.markdown_table()
    assert T.expected_subscribers(T.ACCEL_DELAYED_TOPICS[0], T.ROLES) == 2
    assert T.expected_subscribers(T.CURRENT_COMMAND, ["damper_controller"]) == 1   # HIL: the bench
    assert T.expected_subscribers(T.PLANT_STATE, T.ROLES) == 0


def test_nest_parameters():
    assert nest({"a.b": 1, "a.c.d": [1, 2], "e": "x"}) == {"a": {"b": 1, "c": {"d": [1, 2]}}, "e": "x"}
