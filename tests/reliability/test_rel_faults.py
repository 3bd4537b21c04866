"""A node killed mid-run (restart, fail-safe, bounded plant, recorder keeps recording), garbage in
(fuzz), divergence above the critical speed, bad configuration, determinism of lock-step bags."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import threading
import time

import numpy as np
import pytest
from reliability_support import BENCH, RAILMR, ns, params_file, ros_env, run_bench, write_params  # noqa: F401

I_FS, I_MAX = 0.5, 1.2


class LaunchProcess:
    def __init__(self, cmd, env):
        self.proc = subprocess.Popen(ns(cmd), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self.t0 = time.monotonic()
        # the launcher's own lines (a node's log also says "graph connected: time starts": the plant sees
        # the others ready before the launcher may have, and a node stopped or killed before the launcher
        # heard it can no longer hand it its latched ready message)
        self.events = {k: threading.Event() for k in ("railmr launch: graph connected", "restarting",
                                                      "warm standby loaded")}
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self):
        for line in self.proc.stderr:
            # each line with the seconds since the launch began: a failure's output shows where time went
            self.lines.append(f"[{time.monotonic() - self.t0:7.2f} s] {line}")
            for k, e in self.events.items():
                if k in line:
                    e.set()
        for e in self.events.values():
            e.set()

    @property
    def text(self):
        return "".join(self.lines)

    def pids(self):
        return {m.group(1): int(m.group(2)) for m in re.finditer(r"started (\S+) \(pid (\d+)\)", self.text)}

    def wait(self, timeout=180):
        try:
            rc = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            # stop it as Ctrl-C would (the launcher stops the nodes, stuck ones print their stacks)
            # and fail with what it printed: a hang must leave its evidence in the CI log
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=40)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
            self.thread.join(timeout=5)
            pytest.fail(f"the launch did not end within {timeout} s; its output:\n" + "".join(self.lines[-300:]))
        self.thread.join(timeout=5)
        return rc


def _is_zombie(pid: int) -> bool:
    try:
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


def _bag_messages(bag_dir, topic):
    from railmr_bringup import bag as B
    return [(t, data) for top, _typ, t, data in B.iter_messages(bag_dir, [topic])]


@pytest.mark.ros
def test_node_killed_mid_run_restarted_failsafe_recorded(ros_env, tmp_path):
    # (a generous overrun allowance: a slow host may not hold 1 kHz in this layout after the kill)
    params = write_params(tmp_path / "p.yaml", reliability={"restart_nodes": "system_controller",
                                                            "overrun_slack_s": 300.0})
    bag, npz = tmp_path / "bag", tmp_path / "run.npz"
    lp = LaunchProcess([RAILMR, "launch", "--params", params, "--controller", "skyhook", "--mode", "realtime",
                        "--duration", 16, "--record", bag, "--npz", npz, "--quiet-nodes", "--ready-timeout", 120],
                       ros_env)
    assert lp.events["railmr launch: graph connected"].wait(150), lp.text
    # the standby has loaded at start-up (on idle cores) before the node dies: the restart takes it over
    assert lp.events["warm standby loaded"].wait(120), lp.text
    threading.Event().wait(1.5)                      # let the run get going (not an assertion on time)
    victim = lp.pids()["system_controller"]
    os.kill(victim, signal.SIGKILL)
    assert lp.events["restarting"].wait(60), lp.text
    rc = lp.wait()
    text = lp.text
    assert rc == 0, text
    assert f"node 'system_controller' (pid {victim}) died (killed by SIGKILL); restarting it (1/3)" in text, text
    assert "run finished" in text and "1 node restart(s)" in text, text
    started = [m for m in re.finditer(r"started system_controller \(pid (\d+)\)", text)]
    assert len(started) == 2                         # the original and the restarted one
    # the restart was the warm standby loaded at start-up (a cold start imports at normal priority
    # under the SCHED_FIFO graph: ready 12.6-13.7 s after the kill on 2 cores), and a new standby
    # was loaded for a further restart; none outlives the launch
    standbys = [int(m.group(1)) for m in re.finditer(r"warm standby for system_controller loading \(pid (\d+)\)", text)]
    assert len(standbys) == 2, text
    assert f"started system_controller (pid {standbys[0]}) from its warm standby" in text, text
    for pid in standbys:
        assert not os.path.exists(f"/proc/{pid}") or _is_zombie(pid), f"standby {pid} outlived the launch"

    from railmr_msgs_py.cdr import decode_current
    cmds = [decode_current(d) for _, d in _bag_messages(bag, "/railmr/damper_current_controller/commands")]
    cur = np.array([c[1] for c in cmds])
    assert np.all(np.isfinite(cur)) and cur.min() >= 0.0 and cur.max() <= I_MAX
    fs = (cur == I_FS).all(axis=1)
    assert fs.sum() > 10                             # the dampers held the fail-safe current meanwhile
    first_fs = int(np.nonzero(fs)[0].min())
    back = first_fs + int(np.argmax(~fs[first_fs:]))  # the first normal command after the fail-safe
    # normal control came back after the restart (16 s leave room for a restart under load: a suite run
    # with a second suite beside it once saw none in the 8 s a 10 s run left; on a 2-core AMD EPYC VM, where
    # this layout misses 18-61 % of its deadlines without a kill, the graph after the kill ran at 124-261
    # steps/s with 85-100 % misses and 8-43 normal commands came back: docs/reliability.md, Limits)
    assert back > first_fs and (~fs[back:]).sum() > 0, text
    # (the fail-safe at the very end is the plant's end of run: the sensors stop)
    # ERROR from the damper controller's watchdog, recorded; the plant kept running throughout
    from railmr_bringup import bag as B
    diag = [B.decode("diagnostic_msgs/msg/DiagnosticArray", d) for _, d in _bag_messages(bag, "/diagnostics")]
    dc = [(st.level[0], st.message) for m in diag for st in m.status if st.name == "railmr/damper_controller"]
    assert any(lvl == 2 and "stale" in msg for lvl, msg in dc), dc[-5:]
    state = [B.cdr_stamp_ns(d) for _, d in _bag_messages(bag, "/railmr/plant/state")]
    n = 10000 + 10
    assert len(state) >= 0.95 * n and len(set(state)) == len(state)     # recorder kept recording
    steps = np.diff(np.array(sorted(state)))
    # recorded from start to end, across the kill and the restart. (Known limitation, see
    # docs/reliability.md: under this load the reliable keep-last-100 writers can overwrite
    # samples the recorder has not yet acknowledged, so a hole of up to a few hundred ms shows.)
    assert max(state) - min(state) >= 0.9 * n * 1_000_000
    assert steps.max() <= 500 * 1_000_000
    with np.load(npz) as z:
        acc, x = z["accelerations"], z["piston_displacement_m"]
        assert np.all(np.isfinite(acc)) and np.abs(x).max() < 0.3        # bounded (divergence limit: 1 m)


@pytest.mark.ros
def test_realtime_run_that_overruns_is_ended_with_the_reason(ros_env, tmp_path):
    # a plant that stops advancing (SIGSTOP: a hung process) must not hang `railmr launch`: past
    # 2 x (duration + warm-up) + overrun_slack_s it ends the run, says why, and exits non-zero
    params = write_params(tmp_path / "p.yaml", reliability={"overrun_slack_s": 2.0})
    lp = LaunchProcess([RAILMR, "launch", "--params", params, "--controller", "passive", "--mode", "realtime",
                        "--duration", 1, "--quiet-nodes", "--ready-timeout", 120], ros_env)
    assert lp.events["railmr launch: graph connected"].wait(150), lp.text
    os.kill(lp.pids()["plant"], signal.SIGSTOP)
    rc = lp.wait(timeout=120)
    text = lp.text
    assert rc == 1, text
    assert "real-time run overran: the plant had not finished" in text, text
    assert "did not stop on SIGINT" in text, text     # the stopped plant was killed, not waited for


@pytest.mark.ros
def test_fuzz_every_input_topic(ros_env, params_file, tmp_path):
    # composed, with the loop topics on DDS between the nodes (graph.intra_process false): composed
    # nodes otherwise hand each other those topics directly and do not hear an outside publisher on them
    launch = [RAILMR, "launch", "--params", params_file, "--controller", "skyhook", "--mode", "realtime",
              "--compose", "--duration", 5, "--quiet-nodes", "--npz", tmp_path / "run.npz", "--ready-timeout", 120,
              "--set", "graph.intra_process:=false"]
    res, p = run_bench(ros_env, "fuzz", params_file, tmp_path / "fuzz.json", "--seconds", 3.5, "--launch",
                       *launch)
    assert res["ok"], (res.get("error"), res.get("launch_stderr"), p.stderr)
    assert res["launch_rc"] == 0 and "run finished" in res["launch_stderr"], res["launch_stderr"]
    assert "Traceback" not in res["launch_stderr"]
    assert sum(res["sent"].values()) > 500 and len(res["sent"]) == 8
    cur = np.array(res["commands"])
    ok = np.isfinite(cur).all(axis=1) & (cur.min(axis=1) >= 0) & (cur.max(axis=1) <= I_MAX)
    assert len(cur) > 100                               # (the fuzzer is a Python loop on the same cores: fewer on a slow host)
    # every command but the fuzzer's own "plausible" ones came from the node and is in range;
    # the fuzzer's own out-of-range ones are the only others (they were rejected by the damper)
    diags = res["diagnostics"]
    for role in ("plant", "sensor_delay", "system_controller", "damper_controller", "mr_damper"):
        assert f"railmr/{role}" in diags, sorted(diags)
        vals = diags[f"railmr/{role}"]["values"]
        assert int(vals.get("inputs_rejected", 0)) > 0, (role, vals)
        assert int(vals.get("rejected_malformed", 0)) > 0 or role == "plant", (role, vals)
    dc = diags["railmr/damper_controller"]["values"]
    for key in ("rejected_nonfinite", "rejected_stamp_order", "rejected_stamp_future", "rejected_out_of_range"):
        assert int(dc.get(key, 0)) > 0, (key, dc)
    with np.load(tmp_path / "run.npz") as z:
        assert np.all(np.isfinite(z["accelerations"])) and np.all(np.isfinite(z["damper_force_n"]))
        assert np.abs(z["piston_displacement_m"]).max() < 0.1
    assert ok.sum() > 0.9 * len(cur)


@pytest.mark.ros
def test_above_critical_speed_stops_clearly(ros_env, tmp_path):
    params = write_params(tmp_path / "fast.yaml", simulation={"speed_kmh": 500.0})
    p = subprocess.run(ns([RAILMR, "launch", "--params", params, "--quiet-nodes", "--ready-timeout", 120]),
                       env=ros_env, capture_output=True, text=True, timeout=240)
    assert p.returncode == 1, p.stderr
    assert "plant diverged at t = " in p.stderr and "500 km/h" in p.stderr and "critical" in p.stderr, p.stderr
    assert "node 'plant'" in p.stderr and "Traceback" not in p.stderr, p.stderr
    # the in-process engine: one line, non-zero exit
    q = subprocess.run([RAILMR, "sim", "--params", params], capture_output=True, text=True, timeout=120)
    assert q.returncode == 2, q.stderr
    assert q.stderr.startswith("railmr sim: error: plant diverged at t = ") and q.stderr.count("\n") == 1, q.stderr


@pytest.mark.parametrize("case", ["missing_model", "failsafe_above_imax", "restart_plant", "unknown_key",
                                  "unknown_controller", "malformed"])
def test_bad_configuration_fails_before_any_node(tmp_path, case):
    extra, sections = ["--controller", "skyhook"], {}
    if case == "missing_model":
        sections, expect = {"anfis": {"model_file": str(tmp_path / "nope.npz")}}, "nope.npz"
    elif case == "failsafe_above_imax":
        sections, expect = {"reliability": {"failsafe_current_a": 5.0}}, "reliability.failsafe_current_a"
    elif case == "restart_plant":
        sections, expect = {"reliability": {"restart_nodes": "plant"}}, "reliability.restart_nodes"
    elif case == "unknown_key":
        sections, expect = {"reliability": {"sensor_timeout": 1.0}}, "reliability.sensor_timeout"
    elif case == "unknown_controller":
        extra, expect = ["--controller", "no-such"], "unknown controller chain 'no-such'"
    path = write_params(tmp_path / "bad.yaml", **sections)
    if case == "malformed":
        path.write_text(path.read_text().replace("reliability:", "reliability: [", 1))
        expect = "not valid YAML"
    env = dict(os.environ, ROS_DOMAIN_ID="69", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    p = subprocess.run(ns([RAILMR, "launch", "--params", path, *extra]), env=env, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2, p.stderr
    assert expect in p.stderr, p.stderr
    assert "started" not in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert p.stderr.startswith("railmr launch: error:"), p.stderr
    if case != "malformed":                 # (PyYAML's message shows the offending line below)
        assert p.stderr.count("\n") == 1, p.stderr


@pytest.mark.ros
def test_lockstep_bags_bit_identical(ros_env, params_file, tmp_path):
    bags, logs = [], []
    for i in range(2):
        bag = tmp_path / f"bag{i}"
        p = subprocess.run(ns([RAILMR, "launch", "--params", params_file, "--controller", "skyhook", "--duration", 0.3,
                               "--seed", 11, "--record", bag, "--quiet-nodes", "--ready-timeout", 120]),
                           env=ros_env, capture_output=True, text=True, timeout=240)
        assert p.returncode == 0 and "run finished" in p.stderr, p.stderr
        bags.append(bag)
        logs.append("\n".join(ln for ln in p.stderr.splitlines() if "recorder" in ln))
    from railmr_bringup import bag as B
    wall_clock = {"/diagnostics", "/railmr/ready"}           # timing statistics, pids
    runs = []
    for bag in bags:
        per_topic: dict = {}
        for topic, _typ, _t, data in B.iter_messages(bag):
            if topic not in wall_clock:
                per_topic.setdefault(topic, []).append(bytes(data))
        runs.append(per_topic)
    assert set(runs[0]) == set(runs[1])
    assert {"/clock", "/railmr/damper/force", "/railmr/damper_current_controller/commands",
            "/railmr/plant/state", "/railmr/accel/carbody_front"} <= set(runs[0])
    for topic in runs[0]:
        least = 31 if topic == "/clock" else 310                       # /clock with every 10th sample
        assert len(runs[0][topic]) == len(runs[1][topic]) >= least, (topic, logs)   # the recorder says what it missed
        assert runs[0][topic] == runs[1][topic], topic                  # bit-identical payloads
    from railmr_msgs_py.cdr import decode_current
    cur = np.array([decode_current(d)[1] for d in runs[0]["/railmr/damper_current_controller/commands"]])
    assert cur.max() > 0                                                # a real, non-trivial control run
