"""The launcher: clean start/stop, a node dying, a bad params file."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import threading

import pytest
import yaml
from graph_support import RAILMR, ns

pytestmark = pytest.mark.ros


class LaunchProcess:
    """``railmr launch`` in the background, its stderr collected line by line. Every instance
    is stopped at the end of its test (:func:`_stop_leftovers`), also when an assertion failed
    first: a failed test once left a 3600 s graph running, loading the rest of the suite."""

    running: list = []

    def __init__(self, cmd, env):
        LaunchProcess.running.append(self)
        self.proc = subprocess.Popen(ns(cmd), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                     text=True)
        self.lines: list[str] = []
        self.connected = threading.Event()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self):
        for line in self.proc.stderr:
            self.lines.append(line)
            if line.startswith("railmr launch: graph connected"):   # the launcher's line, not the plant's log
                self.connected.set()
        self.connected.set()             # EOF: wake up the waiter either way

    @property
    def text(self) -> str:
        return "".join(self.lines)

    def pids(self) -> dict[str, int]:
        return {m.group(1): int(m.group(2)) for m in re.finditer(r"started (\S+) \(pid (\d+)\)", self.text)}

    def wait(self, timeout=60) -> int:
        rc = self.proc.wait(timeout=timeout)
        self.thread.join(timeout=5)
        return rc


@pytest.fixture(autouse=True)
def _stop_leftovers():
    yield
    while LaunchProcess.running:
        lp = LaunchProcess.running.pop()
        if lp.proc.poll() is None:
            pids = lp.pids()
            lp.proc.send_signal(signal.SIGINT)          # the launcher stops its nodes
            try:
                lp.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                lp.proc.kill()
            for pid in pids.values():
                if _alive(pid):
                    os.kill(pid, signal.SIGKILL)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:                                   # a zombie is not alive
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def _long_run(params_file):
    return [RAILMR, "launch", "--params", params_file, "--controller", "test-linear", "--duration", 3600,
            "--quiet-nodes", "--ready-timeout", 120]


def test_clean_start_and_stop(ros_env, params_file):
    lp = LaunchProcess(_long_run(params_file), ros_env)
    assert lp.connected.wait(150), lp.text
    assert "graph connected: 5 node(s)" in lp.text, lp.text
    pids = lp.pids()
    assert set(pids) == {"plant", "sensor_delay", "system_controller", "damper_controller", "mr_damper"}
    lp.proc.send_signal(signal.SIGINT)            # Ctrl-C
    assert lp.wait() == 0, lp.text
    assert "stopped on request" in lp.text
    assert "died" not in lp.text and "did not stop" not in lp.text, lp.text
    assert not [r for r, pid in pids.items() if _alive(pid)]


def test_node_death_is_reported_by_name(ros_env, params_file):
    lp = LaunchProcess(_long_run(params_file), ros_env)
    assert lp.connected.wait(150), lp.text
    pids = lp.pids()
    os.kill(pids["system_controller"], signal.SIGKILL)
    rc = lp.wait()
    assert rc == 1, lp.text
    assert "node 'system_controller'" in lp.text and "died" in lp.text and "SIGKILL" in lp.text, lp.text
    assert not [r for r, pid in pids.items() if _alive(pid)]


def test_run_to_the_end_exits_zero(ros_env, params_file):
    p = subprocess.run(ns([RAILMR, "launch", "--params", params_file, "--controller", "test-linear",
                           "--duration", 0.05, "--quiet-nodes", "--ready-timeout", 120]),
                       env=ros_env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "run finished" in p.stderr
    # nobody reads this run's result: the plant keeps no in-memory run record (a long real-time run's
    # memory stays flat); with --json it does (every --json launch test reads the result it kept)
    assert "(no result file: no run record kept)" in p.stderr, p.stderr


def _bad_file(tmp_path, params_file, edit):
    doc = yaml.safe_load(params_file.read_text())
    edit(doc["/**"]["ros__parameters"])
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_a_partial_params_file_overlays_the_shipped_one(ros_env, tmp_path):
    """A params file with only the keys it changes runs (launcher and every node overlay the defaults)."""
    partial = tmp_path / "partial.yaml"
    partial.write_text("/**:\n  ros__parameters:\n    simulation:\n      warmup_s: 0.01\n      seed: 3\n")
    out = tmp_path / "r.json"
    p = subprocess.run(ns([RAILMR, "launch", "--params", partial, "--controller", "test-linear", "--duration", 0.05,
                           "--json", out, "--quiet-nodes", "--ready-timeout", 120]),
                       env=ros_env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    import json
    doc = json.loads(out.read_text())
    assert doc["seed"] == 3 and doc["n_samples"] == 50 and doc["speed_kmh"] == 300.0


@pytest.mark.parametrize("case", ["negative_mass", "unknown_key", "not_yaml", "missing_file", "unknown_chain",
                                  "bad_set_value", "bad_set_section"])
def test_bad_params_fail_before_anything_runs(ros_env, params_file, tmp_path, case):
    extra = []
    if case == "negative_mass":
        path, expect = _bad_file(tmp_path, params_file, lambda p: p["vehicle"].update(m_w=-5.0)), "vehicle.m_w"
    elif case == "unknown_key":
        path, expect = _bad_file(tmp_path, params_file, lambda p: p["vehicle"].update(m_ww=1.0)), "vehicle.m_ww"
    elif case == "not_yaml":
        path = tmp_path / "bad.yaml"
        path.write_text("/**:\n  ros__parameters: [unclosed\n")
        expect = "not valid YAML"
    elif case == "missing_file":
        path, expect = tmp_path / "nope.yaml", "not found"
    elif case == "unknown_chain":
        path, expect, extra = params_file, "unknown controller chain 'no-such'", ["--controller", "no-such"]
    elif case == "bad_set_value":       # the node's own message, from the launcher, before any node starts
        path, expect = params_file, "reliability.sensor_timeout_s: must be <= 10.0, got 30.0"
        extra = ["--set", "reliability.sensor_timeout_s:=30.0"]
    else:
        path, expect, extra = params_file, "unknown parameter section 'vehicel'", ["--set", "vehicel.m_c:=1.0"]
    p = subprocess.run(ns([RAILMR, "launch", "--params", path, *extra]), env=ros_env, capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    assert expect in p.stderr, p.stderr
    assert "started" not in p.stderr                 # no node was started
    assert p.stderr.startswith("railmr launch: error:") and "Traceback" not in p.stderr, p.stderr


def test_stalls_run_above_the_nodes_realtime_priority():
    """The launcher's stall (SIGSTOP ... SIGCONT) runs at SCHED_FIFO above the nodes' priority where this user may
    (root, or RLIMIT_RTPRIO above it) and restores its scheduling after; priority 0 (lock-step, or no SCHED_FIFO)
    changes nothing."""
    import os
    import resource

    from railmr_bringup.launcher import _fifo_above
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    with _fifo_above(0):
        assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
    limit = resource.getrlimit(resource.RLIMIT_RTPRIO)[0]
    try:                                      # may this process take SCHED_FIFO 51 at all (a container may not)?
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(51))
        os.sched_setscheduler(0, before[0], os.sched_param(before[1]))
        allowed = os.geteuid() == 0 or limit == resource.RLIM_INFINITY or limit >= 51
    except (PermissionError, OSError):
        allowed = False
    with _fifo_above(50):
        inside = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
    assert inside == ((os.SCHED_FIFO, 51) if allowed else before)


def test_a_stuck_launcher_prints_its_stacks_and_exits():
    """The launcher's watchdog (:func:`railmr_bringup.launcher._still_alive`): a loop that does not come round
    within ``LAUNCHER_STUCK_S`` prints where every thread is and exits 1 instead of hanging (its nodes die
    with it). Here the watchdog is armed with a short limit and the process then sleeps in a known frame."""
    import sys
    code = ("import time\n"
            "import railmr_bringup.launcher as L\n"
            "L.LAUNCHER_STUCK_S = 0.3\n"
            "def stuck_in_here():\n"
            "    time.sleep(30)\n"
            "L._still_alive()\n"
            "stuck_in_here()\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 1, (p.returncode, p.stderr)
    assert "Timeout" in p.stderr and "stuck_in_here" in p.stderr, p.stderr


_HANGING_TEARDOWN = """
import sys, time
import rclpy.node
import railmr_msgs_py.node_runtime as R
R.TEARDOWN_LIMIT_S = 0.5

class HangsOnTheWayOut(rclpy.node.Node):
    done, ends_run, max_linger_s, exit_code = True, True, 0.0, int(sys.argv[1])
    def __init__(self):
        super().__init__("hangs_on_the_way_out")
    def next_wake_ns(self):
        return None
    def poll(self):
        pass
    def linger_done(self):
        return True
    def destroy_node(self):
        stuck_in_the_teardown()

def stuck_in_the_teardown():
    time.sleep(30)

sys.exit(R.main([HangsOnTheWayOut], argv=[sys.argv[0]]))
"""


@pytest.mark.parametrize("run_code", [0, 1])
def test_a_teardown_that_hangs_is_cut_short_and_says_how_the_run_ended(ros_env, run_code):
    """``node_runtime.main`` bounds the teardown after a run (``TEARDOWN_LIMIT_S``; seen in CI: Fast DDS's
    participant deletion in ``destroy_node`` not returning after a finished run). It prints the stacks; a run
    that ended cleanly is then killed by ``TEARDOWN_CUT_SHORT_SIGNAL`` (the launcher's warning, not a
    failure), a run that had failed still exits 1."""
    import sys

    from railmr_msgs_py.node_runtime import TEARDOWN_CUT_SHORT_SIGNAL
    p = subprocess.run(ns([sys.executable, "-c", _HANGING_TEARDOWN, str(run_code)]), env=ros_env,
                       capture_output=True, text=True, timeout=60)
    expected = -TEARDOWN_CUT_SHORT_SIGNAL if run_code == 0 else 1       # (unshare and sh exec the process)
    assert p.returncode == expected, (p.returncode, p.stderr[-3000:])
    assert "Timeout" in p.stderr and "stuck_in_the_teardown" in p.stderr, p.stderr[-3000:]


def test_the_launcher_counts_a_cut_short_teardown_as_a_clean_exit_and_warns(capsys):
    """A node killed by ``TEARDOWN_CUT_SHORT_SIGNAL`` (its run ended cleanly, then its teardown hung) counts
    as exit code 0 for the launcher, with one warning naming it; every other code is passed on unchanged."""
    from railmr_bringup.launcher import Launcher
    from railmr_msgs_py.node_runtime import TEARDOWN_CUT_SHORT_SIGNAL

    class Proc:
        pid = 4242
    launcher = Launcher(cfg=None)
    assert launcher._clean_exit("mr_damper", Proc, -TEARDOWN_CUT_SHORT_SIGNAL) == 0
    assert launcher._clean_exit("mr_damper", Proc, -TEARDOWN_CUT_SHORT_SIGNAL) == 0
    for rc in (0, 1, 2, -signal.SIGKILL, -signal.SIGSEGV):
        assert launcher._clean_exit("plant", Proc, rc) == rc
    assert launcher.teardown_cut_short == ["mr_damper"]
    err = capsys.readouterr().err
    assert err.count("teardown (DDS) did not finish") == 1 and "'mr_damper' (pid 4242)" in err, err
