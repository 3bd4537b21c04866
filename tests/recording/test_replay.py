"""``railmr replay``: open-loop replay into the controller nodes reproduces the recorded current
commands exactly (lock-step); a timed replay republishes the recorded bytes in order."""
from __future__ import annotations

import json
import signal
import subprocess

import pytest
from recording_support import N_SHORT, exe, ros_env, start_recorder, stop

DOMAIN = 54
pytestmark = pytest.mark.ros


def test_open_loop_replay_reproduces_current_commands(graph_bags, tmp_path, shm_guard):
    bag, _js, _err = graph_bags["semi"]
    env = ros_env(DOMAIN)
    nodes = subprocess.Popen([exe("railmr"), "launch", "--quiet-nodes", "--nodes", "system_controller,damper_controller",
                              "--controller", "test-linear", "--set", "simulation.warmup_s:=0.1"],
                             env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)   # (an unread pipe would fill)
    try:
        out = tmp_path / "replay.json"
        r = subprocess.run([exe("railmr"), "replay", str(bag), "--open-loop", "--json", str(out)], env=env,
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
    finally:
        stop(nodes, signal.SIGINT, 30)
    st = json.loads(out.read_text())
    assert st["samples"] == N_SHORT and st["timeouts"] == 0
    assert st["identical"] == N_SHORT and st["different"] == 0 and st["missing"] == 0
    assert st["published"] == {t: N_SHORT for t in ("/railmr/accel_delayed/carbody_front",
                                                    "/railmr/accel_delayed/carbody_rear",
                                                    "/railmr/accel_delayed/bogie_front",
                                                    "/railmr/accel_delayed/bogie_rear")}


def test_timed_replay_republishes_recorded_bytes(graph_bags, tmp_path, shm_guard):
    """Replay a few topics at --rate 4 into a second recorder: same bytes, same order; the replay
    cannot run ahead of the scaled recorded timing (lower bound on its duration)."""
    from railmr_bringup import bag as B
    bag, _js, _err = graph_bags["semi"]
    topics = ["/railmr/damper/force", "/railmr/control/active_force"]
    rec = start_recorder(tmp_path / "again", DOMAIN, roles=())
    try:
        out = tmp_path / "timed.json"
        r = subprocess.run([exe("railmr"), "replay", str(bag), "--rate", "4", "--topics", *topics, "--json", str(out)],
                           env=ros_env(DOMAIN), capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
    finally:
        assert stop(rec) == 0
    st = json.loads(out.read_text())
    orig = [(t, d) for t, _ty, _l, d in B.iter_messages(bag, topics)]
    again = [(t, d) for t, _ty, _l, d in B.iter_messages(tmp_path / "again", topics)]
    for t in topics:
        assert [d for x, d in again if x == t] == [d for x, d in orig if x == t], t
    logs = [l for _t, _ty, l, _d in B.iter_messages(bag, topics)]
    assert st["wall_s"] >= 0.99 * (max(logs) - min(logs)) * 1e-9 / 4
