"""The graph launcher: every node its own process, readiness, supervision, clean stop.

``railmr launch`` (:mod:`railmr_bringup.commands_graph`) is a thin front end over
:class:`Launcher`:

1. :func:`railmr_bringup.launch_config.validate` loads the params file, applies the
   command-line overrides (``--seed``, ``--duration``, ``--set``) and builds the typed parameters
   and the chain in-process, so a bad file, a bad value or an unknown controller is one clear
   error (naming the key) before any process starts;
2. each node is started as its own process (its console entry point with
   ``--ros-args --params-file FILE -p graph.*:=...``), with ``PR_SET_PDEATHSIG`` so nothing
   outlives the launcher; ``--compose`` runs them all in one process instead (ROS
   composition, same node code, ~several times faster);
3. a small monitor node listens on the latched ``/railmr/ready``: the graph is connected when
   every started node has announced itself (the plant, which owns time, waits for the same
   set before sample 0);
4. the launcher supervises: the plant exiting 0 ends the run; any other exit is a death,
   reported by node name (exit status 1); Ctrl-C / SIGTERM or the end of ``--duration``
   (graphs without a plant) stop everything: SIGINT, then SIGTERM, then SIGKILL.
   A role listed in ``reliability.restart_nodes`` of the params file is restarted instead
   (same command line, after ``reliability.restart_delay_s``, at most
   ``reliability.max_restarts`` times); meanwhile the dampers' watchdogs hold the fail-safe
   current and the plant and recorder keep running. Each such node has a *warm standby* beside
   it (:func:`railmr_msgs_py.node_runtime.await_activation`): a second process that has loaded the
   node's code at start-up and waits, before DDS, to be told to become the node, so a restart does not
   import at normal priority under a busy real-time graph (measured: ready 12.6-13.7 s after a cold
   restart on 2 cores; see docs/reliability.md). The plant diverging (above the
   critical speed, exit status 3) is reported with the plant's own message.

The node processes are the entry points of :mod:`railmr_bringup.nodes`.
"""
from __future__ import annotations

import contextlib
import ctypes
import faulthandler
import math
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.experimental import EventsExecutor
from std_msgs.msg import String

from railmr_msgs_py import topics as T
from railmr_msgs_py.errors import RailmrUserError
from railmr_msgs_py.faults import REALTIME_ONLY_KINDS, load_fault_script
from railmr_msgs_py.node_runtime import (
    ACTIVATE_LINE,
    STANDBY_ENV,
    TEARDOWN_CUT_SHORT_SIGNAL,
    TEARDOWN_LIMIT_S,
    register_stack_dump,
    set_ros_defaults,
)
from railmr_msgs_py.reliability import EXIT_DIVERGED

from .launch_config import LaunchConfig, default_roles, validate
from .nodes import NODES

#: Optional extra nodes (started on request; they announce themselves on /railmr/ready).
EXTRA_NODES = {
    T.RECORDER: "railmr_recorder",     # MCAP recorder: `--record DIR` -> -p graph.record_dir:=DIR
    T.LIVE: "railmr_live",             # Foxglove live view: `--live` -> -p live.host:=H -p live.port:=P
}
COMPOSED_SCRIPT = "railmr_graph_composed"
#: the launcher's own loop not coming round for this long (seen once in CI: not a line for 120 s after the
#: plant's "run finished", where it was stuck not captured) prints its stacks and exits 1 (its nodes die
#: with it: ``PR_SET_PDEATHSIG``) instead of hanging
LAUNCHER_STUCK_S = 60.0
#: the watchdog is re-armed at most this often: each re-arm stops and starts faulthandler's thread (52 us
#: measured), which the loop's 20 iterations a second need not pay; so it fires after 59-60 s stuck
_REARM_EVERY_S = 1.0
_armed = {"at": -math.inf, "extra_s": 0.0}


def _still_alive(extra_s: float = 0.0) -> None:
    """Re-arm the watchdog of :data:`LAUNCHER_STUCK_S` (``faulthandler``: a C thread, so it fires while
    the main thread is stuck in C); ``extra_s`` (a stall, a restart delay) lengthens it this once."""
    now = time.monotonic()
    if extra_s == 0.0 and _armed["extra_s"] == 0.0 and now - _armed["at"] < _REARM_EVERY_S:
        return
    faulthandler.dump_traceback_later(LAUNCHER_STUCK_S + extra_s, exit=True)
    _armed.update(at=now, extra_s=extra_s)


@contextlib.contextmanager
def _fifo_above(priority: int):
    """The calling thread at SCHED_FIFO above ``priority`` inside the block (``priority + 1``, capped by the
    system's maximum and this user's ``RLIMIT_RTPRIO``), its scheduling restored after; nothing if ``priority`` is 0.
    Where it cannot get above ``priority`` it says so (once per block) and runs the block as it is."""
    if priority <= 0:
        yield
        return
    want = min(int(priority) + 1, os.sched_get_priority_max(os.SCHED_FIFO))
    limit = resource.getrlimit(resource.RLIMIT_RTPRIO)[0]
    if os.geteuid() != 0 and limit != resource.RLIM_INFINITY:
        want = min(want, int(limit))
    try:
        before = (os.sched_getscheduler(0), os.sched_getparam(0))
        if want <= priority:
            raise PermissionError(f"SCHED_FIFO {want} is not above the nodes' {priority}")
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(want))
    except (PermissionError, OSError) as exc:
        _log(f"fault script: stalling at normal priority ({exc}): the stall may last longer than asked")
        yield
        return
    try:
        yield
    finally:
        try:
            os.sched_setscheduler(0, before[0], before[1])
        except (PermissionError, OSError):
            pass


@dataclass
class LaunchOutcome:
    code: int
    finished: bool                    # the plant completed its run
    message: str
    result_file: str | None = None
    diagnostics: dict = field(default_factory=dict)   # role -> last status key/values
    connect_s: float | None = None
    wall_s: float | None = None
    restarts: list = field(default_factory=list)      # (role, old pid, how it died, new pid)


def _log(msg: str) -> None:
    print(f"railmr launch: {msg}", file=sys.stderr, flush=True)


# ------------------------------------------------------------------ processes

def _script(name: str) -> str | None:
    here = Path(sys.executable).parent / name
    if here.exists():
        return str(here)
    return shutil.which(name)


def _pdeathsig():
    """preexec_fn: the child gets SIGTERM if the launcher dies (Linux)."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - best effort off Linux
        pass


class Launcher:
    def __init__(self, cfg: LaunchConfig):
        self.cfg = cfg
        self.procs: dict[str, subprocess.Popen] = {}
        self.pid_role: dict[int, str] = {}
        self.ready: set[str] = set()
        self.diagnostics: dict[str, dict] = {}
        self.diag_messages: dict[str, tuple[int, str]] = {}   # role -> (level, message)
        self.restarts: list = []
        self.teardown_cut_short: list[str] = []   # nodes whose teardown was cut short after a clean run
        self.standbys: dict[str, subprocess.Popen] = {}   # role -> its warm standby (restart_nodes)
        self.tmpdir = None
        self.result_file = None
        self._stop = False

    # --- command lines
    def ros_args(self, roles: list[str]) -> list[str]:
        cfg = self.cfg
        args = ["--ros-args", "--params-file", cfg.params_path]

        def p(name, value):
            args.extend(["-p", f"{name}:={value}"])
        p("graph.controller", self.chain.name)
        p("graph.mode", cfg.mode)
        p("graph.roles", "[" + ",".join(roles) + "]")
        p("use_sim_time", "true" if cfg.mode == "lockstep" else "false")
        p("simulation.seed", int(self.params.simulation.seed))
        if cfg.duration_s is not None:
            p("simulation.duration_s", repr(float(cfg.duration_s)))
        if self.result_file:
            p("graph.result_file", self.result_file)
        if cfg.realtime_priority:
            p("graph.realtime_priority", int(cfg.realtime_priority))
        if cfg.record_dir:
            p("graph.record_dir", cfg.record_dir)
        if cfg.fault_script:
            p("graph.fault_script", os.path.abspath(cfg.fault_script))
        if cfg.live:
            p("live.host", cfg.live_host)
            p("live.port", int(cfg.live_port))
        for extra in cfg.extra_params:
            args.extend(["-p", extra])
        return args

    def commands(self, roles: list[str]) -> dict[str, list[str]]:
        ros = self.ros_args(roles)
        if self.cfg.compose:
            in_proc = [r for r in roles if r in NODES]
            cmds = {"composed": self._composed(in_proc) + ros}
            for r in roles:
                if r not in NODES:
                    cmds[r] = self._exe(EXTRA_NODES[r]) + ros
            return cmds
        out = {}
        for r in roles:
            if r in NODES:
                cmd = [path] if (path := _script(NODES[r][2])) else self._composed([r])
            else:
                cmd = self._exe(EXTRA_NODES[r])
            out[r] = cmd + ros + ["-r", f"__node:={r}"]
        return out

    @staticmethod
    def _composed(roles: list[str]) -> list[str]:
        """The composed entry point with these roles (``python -m`` if the script is not on PATH)."""
        exe = [path] if (path := _script(COMPOSED_SCRIPT)) else [sys.executable, "-m", "railmr_bringup.nodes"]
        return exe + ["--roles", ",".join(roles)]

    @staticmethod
    def _exe(script: str) -> list[str]:
        path = _script(script)
        if path:
            return [path]
        raise RailmrUserError(f"{script} is not installed (no console script on PATH)")

    # --- the run
    def run(self) -> LaunchOutcome:
        cfg = self.cfg
        set_ros_defaults()
        self.params, self.chain = validate(cfg)
        self.rel = self.params.reliability
        roles = list(cfg.nodes) if cfg.nodes else default_roles(self.chain)
        unknown = [r for r in roles if r not in NODES and r not in EXTRA_NODES]
        if unknown:
            raise RailmrUserError(f"unknown node(s) {', '.join(unknown)} (known: {', '.join([*NODES, *EXTRA_NODES])})")
        if cfg.record_dir and T.RECORDER not in roles:
            roles.append(T.RECORDER)
        if cfg.live and T.LIVE not in roles:
            roles.append(T.LIVE)
        if T.MR_DAMPER in roles and not self.chain.semi_active:
            raise RailmrUserError(f"chain {self.chain.name!r} has no actuator: leave out the mr_damper node")
        has_plant = T.PLANT in roles
        if has_plant and cfg.keep_result:
            self.tmpdir = tempfile.mkdtemp(prefix="railmr_launch_")
            self.result_file = os.path.join(self.tmpdir, "plant_result.npz")
        cmds = self.commands(roles)      # resolves executables before anything starts
        script = load_fault_script(cfg.fault_script)      # a bad script: one error before anything starts
        stalls = sorted(script.stalls, key=lambda f: f.t_s)
        rt_only = sorted({f.kind for f in script.faults if f.kind in REALTIME_ONLY_KINDS})
        if rt_only and cfg.mode != "realtime":
            raise RailmrUserError(f"fault script: {', '.join(rt_only)} needs --mode realtime (in lock-step every "
                                  "sample waits for its speed message: the graph would stop)")
        if stalls and cfg.compose:
            raise RailmrUserError("fault script: node stalls need every node in its own process (not --compose)")
        bad = [f.target for f in stalls if f.target not in roles]
        if bad:
            raise RailmrUserError(f"fault script: cannot stall {', '.join(bad)}: not running")
        self.stalls_done: list[tuple[str, float, float]] = []

        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        register_stack_dump()           # SIGUSR1: the launcher's own stacks on stderr, as the nodes do
        ctx = rclpy.Context()
        # without rcl logging (the launcher prints its own lines, its node logs nothing): its shutdown then has no
        # rclpy_logging_fini, which once hung 60 s in CI after a clean run (the watchdog then exited 1)
        ctx.init(["railmr_launch"], initialize_logging=False)       # (and no rclpy signal handlers)
        node = rclpy.create_node("railmr_launcher", context=ctx, start_parameter_services=False)
        node.create_subscription(String, T.READY.name, self._on_ready, T.ready_sub_qos())
        node.create_subscription(DiagnosticArray, T.DIAGNOSTICS.name, self._on_diag, T.qos(T.DIAG))
        ex = EventsExecutor(context=ctx)
        ex.add_node(node)
        t0 = time.monotonic()
        outcome = None
        try:
            env = dict(os.environ)
            for name, cmd in cmds.items():
                self._start(name, cmd, env)
            restart_roles = set(self.rel.restart_roles) if not cfg.compose else set()
            restart_count: dict[str, int] = {}
            for name in sorted(restart_roles & set(cmds) & set(NODES)):
                if self.rel.max_restarts > 0:
                    self._start_standby(name, cmds[name], env)
            expect = set(roles)
            connected_at = None
            overrun_s = self._overrun_limit_s() if has_plant and cfg.mode == "realtime" else None
            while outcome is None:
                _still_alive()
                ex.spin_once(timeout_sec=0.05)
                now = time.monotonic()
                if connected_at is None and expect <= self.ready:
                    connected_at = now
                    _log(f"graph connected: {len(expect)} node(s) ready after {now - t0:.2f} s")
                if stalls and connected_at is not None and now - connected_at >= stalls[0].t_s:
                    self._stall(stalls.pop(0), connected_at)
                for name, proc in self.procs.items():
                    rc = proc.poll()
                    if rc is None:
                        continue
                    rc = self._clean_exit(name, proc, rc)
                    if has_plant and rc == 0 and self._is_plant(name):
                        outcome = LaunchOutcome(0, True, "run finished")
                    elif self._is_plant(name) and rc == EXIT_DIVERGED:
                        why = self.diag_messages.get(T.PLANT, (0, ""))[1] or "plant diverged"
                        outcome = LaunchOutcome(1, False, f"node '{name}' (pid {proc.pid}) stopped: {why}")
                    elif (name in restart_roles and not self._stop
                          and restart_count.get(name, 0) < self.rel.max_restarts):
                        restart_count[name] = restart_count.get(name, 0) + 1
                        how = _describe_rc(rc)
                        _log(f"node '{name}' (pid {proc.pid}) died ({how}); restarting it "
                             f"({restart_count[name]}/{self.rel.max_restarts})")
                        self.ready.discard(name)
                        _still_alive(self.rel.restart_delay_s)
                        end = time.monotonic() + self.rel.restart_delay_s
                        while time.monotonic() < end:
                            ex.spin_once(timeout_sec=0.02)
                        new = self._activate_standby(name) or self._start(name, cmds[name], env)
                        self.restarts.append((name, proc.pid, how, new.pid))
                        if name in NODES and restart_count[name] < self.rel.max_restarts:
                            self._start_standby(name, cmds[name], env)
                        break
                    else:
                        outcome = LaunchOutcome(1, False, f"node '{name}' (pid {proc.pid}) died "
                                                f"({_describe_rc(rc)})")
                    break
                if outcome is not None:
                    break
                if self._stop:
                    outcome = LaunchOutcome(0, False, "stopped on request")
                elif connected_at is None and now - t0 > cfg.ready_timeout_s:
                    missing = sorted(expect - self.ready)
                    outcome = LaunchOutcome(1, False, f"graph not connected after {cfg.ready_timeout_s:g} s: "
                                            f"waiting for {', '.join(missing)}")
                elif (not has_plant and cfg.duration_s is not None and connected_at is not None
                      and now - connected_at >= cfg.duration_s):
                    outcome = LaunchOutcome(0, False, f"duration {cfg.duration_s:g} s elapsed")
                elif overrun_s is not None and connected_at is not None and now - connected_at > overrun_s:
                    outcome = self._overran(now - connected_at)
            # a little time for the last diagnostics to arrive
            _still_alive()
            end = time.monotonic() + (0.3 if outcome.finished else 0.0)
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.05)
            bad = self._stop_all()
            if bad and outcome.code == 0:
                outcome = LaunchOutcome(1, outcome.finished, "; ".join(bad))
            elif bad:
                outcome.message += "; " + "; ".join(bad)
            outcome.connect_s = None if connected_at is None else connected_at - t0
            outcome.wall_s = time.monotonic() - t0
            outcome.diagnostics = self.diagnostics
            outcome.restarts = list(self.restarts)
            if self.restarts:
                outcome.message += f" ({len(self.restarts)} node restart(s): " + ", ".join(
                    f"{r} {how}" for r, _, how, _ in self.restarts) + ")"
            if self.teardown_cut_short:
                outcome.message += f" (teardown cut short: {', '.join(self.teardown_cut_short)})"
            outcome.result_file = self.result_file if outcome.finished else None
            return outcome
        finally:
            _still_alive()
            if outcome is None:
                self._stop_all()
            ex.remove_node(node)
            node.destroy_node()
            rclpy.shutdown(context=ctx)
            faulthandler.cancel_dump_traceback_later()
            _armed.update(at=-math.inf, extra_s=0.0)
            for s, h in old.items():
                signal.signal(s, h)

    def _stall(self, fault, connected_at: float) -> None:
        """A wall-clock stall of a node (issue 16): SIGSTOP, ``duration_s``, SIGCONT (the launcher waits).

        In real time with SCHED_FIFO nodes the launcher's thread runs the stall at a priority above theirs: at
        normal priority the busy SCHED_FIFO graph delayed its wake-up, and a stall asked for 100 / 200 / 50 ms
        lasted 152 / 391 / 99 ms (every node its own process, 2 cores, measured)."""
        proc = self.procs.get(fault.target)
        if proc is None or proc.poll() is not None:
            return
        _still_alive(fault.duration_s)
        with _fifo_above(self.cfg.realtime_priority if self.cfg.mode == "realtime" else 0):
            start = time.monotonic()
            os.kill(proc.pid, signal.SIGSTOP)
            try:
                time.sleep(fault.duration_s)
            finally:
                os.kill(proc.pid, signal.SIGCONT)
            stopped = time.monotonic() - start
        self.stalls_done.append((fault.target, start - connected_at, stopped))
        _log(f"fault script: stalled '{fault.target}' (pid {proc.pid}) for {stopped * 1e3:.0f} ms "
             f"at {start - connected_at:.2f} s after the graph connected")

    def _overrun_limit_s(self) -> float:
        """Wall seconds after the graph connected by which a real-time run must have ended: twice its
        simulated time (warm-up included) plus ``reliability.overrun_slack_s`` (restarts, a loaded machine)."""
        sim = self.params.simulation
        return 2.0 * (float(sim.duration_s) + float(sim.warmup_s)) + float(self.rel.overrun_slack_s)

    def _overran(self, elapsed_s: float) -> LaunchOutcome:
        """A real-time run that has not ended long after it should have: the nodes print their stacks
        (SIGUSR1, faulthandler) and their last diagnostics are logged before the graph is stopped."""
        _log(f"the plant has not finished {elapsed_s:.0f} s after the graph connected (limit "
             f"{self._overrun_limit_s():.0f} s): stacks of the nodes follow, then their last diagnostics")
        for p in self.procs.values():
            if p.poll() is None:
                try:
                    p.send_signal(signal.SIGUSR1)
                except ProcessLookupError:
                    pass
        time.sleep(0.5)
        for role, (level, text) in sorted(self.diag_messages.items()):
            values = self.diagnostics.get(role, {})
            _log(f"  {role}: level {level} {text!r} " + " ".join(f"{k}={v}" for k, v in values.items()))
        return LaunchOutcome(1, False, f"real-time run overran: the plant had not finished {elapsed_s:.0f} s "
                             f"after the graph connected")

    def _popen(self, cmd: list[str], env: dict, **kw) -> subprocess.Popen:
        """A node process: its own session, SIGTERM when the launcher dies, quiet stdout if asked."""
        stdout = subprocess.DEVNULL if self.cfg.quiet_nodes else None
        return subprocess.Popen(cmd, env=env, preexec_fn=_pdeathsig, stdout=stdout, start_new_session=True, **kw)

    def _start(self, name: str, cmd: list[str], env: dict) -> subprocess.Popen:
        proc = self._popen(cmd, env)
        self.procs[name] = proc
        self.pid_role[proc.pid] = name
        _log(f"started {name} (pid {proc.pid})")
        return proc

    def _start_standby(self, name: str, cmd: list[str], env: dict) -> None:
        """A warm standby of ``name``: its command with ``RAILMR_STANDBY=1``, waiting on stdin."""
        proc = self._popen(cmd, {**env, STANDBY_ENV: "1"}, stdin=subprocess.PIPE, text=True)
        self.standbys[name] = proc
        _log(f"warm standby for {name} loading (pid {proc.pid})")

    def _activate_standby(self, name: str) -> subprocess.Popen | None:
        """Make ``name``'s standby the node (None: no live standby; the caller starts one cold)."""
        proc = self.standbys.pop(name, None)
        if proc is None or proc.poll() is not None:
            return None
        try:
            proc.stdin.write(ACTIVATE_LINE + "\n")
            proc.stdin.close()
        except OSError:                  # it died meanwhile
            return None
        self.procs[name] = proc
        self.pid_role[proc.pid] = name
        _log(f"started {name} (pid {proc.pid}) from its warm standby")
        return proc

    def _stop_standbys(self) -> None:
        """End of file on the standbys' stdin ends them (they hold no DDS state); SIGKILL after 3 s."""
        for proc in self.standbys.values():
            try:
                proc.stdin.close()
            except OSError:
                pass
        end = time.monotonic() + 3.0
        for proc in self.standbys.values():
            try:
                proc.wait(timeout=max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=3.0)
        self.standbys.clear()

    def _is_plant(self, name: str) -> bool:
        return name == T.PLANT or name == "composed"

    def _on_signal(self, signum, _frame):
        if self._stop:              # second Ctrl-C: do not wait politely
            for p in self.procs.values():
                if p.poll() is None:
                    p.kill()
        self._stop = True

    def _on_ready(self, msg) -> None:
        parts = msg.data.split()
        if not parts:
            return
        role = parts[0]
        if len(parts) > 1 and parts[1].isdigit():
            if int(parts[1]) not in self.pid_role:
                return                       # not one of ours (a bench, another graph in the domain)
        self.ready.add(role)

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if st.name.startswith("railmr/"):
                role = st.name[len("railmr/"):]
                self.diagnostics[role] = {kv.key: kv.value for kv in st.values}
                level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
                self.diag_messages[role] = (level, st.message)

    def _stop_all(self) -> list[str]:
        """SIGINT, then SIGTERM, then SIGKILL; returns what did not stop cleanly."""
        self._stop_standbys()
        already = {n for n, p in self.procs.items() if p.poll() is not None}
        bad = []
        for sig, wait in ((signal.SIGINT, 8.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            alive = [(n, p) for n, p in self.procs.items() if p.poll() is None]
            if not alive:
                break
            if sig != signal.SIGINT:
                bad.extend(f"node '{n}' did not stop on SIGINT (sent {signal.Signals(sig).name})" for n, _ in alive)
            if sig == signal.SIGTERM:      # first ask the stuck nodes for their stacks (faulthandler, on stderr)
                for _, p in alive:
                    try:
                        p.send_signal(signal.SIGUSR1)
                    except ProcessLookupError:
                        pass
                time.sleep(0.3)
            for _, p in alive:
                try:
                    p.send_signal(sig)
                except ProcessLookupError:
                    pass
            end = time.monotonic() + wait
            while time.monotonic() < end and any(p.poll() is None for _, p in alive):
                time.sleep(0.02)
        for name, p in self.procs.items():
            rc = p.poll()
            if rc is not None and name not in already:
                rc = self._clean_exit(name, p, rc)
            if name not in already and rc not in (0, None) and not any(f"'{name}'" in b for b in bad):
                bad.append(f"node '{name}' exited with {_describe_rc(rc)} while stopping")
        return bad

    def _clean_exit(self, name: str, proc, rc: int) -> int:
        """``rc``, with a node whose run ended cleanly but whose teardown was cut short (killed by
        :data:`~railmr_msgs_py.node_runtime.TEARDOWN_CUT_SHORT_SIGNAL`, its stacks on stderr) counted as 0
        and reported once as a warning: its results were complete before the middleware hung on the way out."""
        if rc != -TEARDOWN_CUT_SHORT_SIGNAL:
            return rc
        if name not in self.teardown_cut_short:
            self.teardown_cut_short.append(name)
            _log(f"warning: node '{name}' (pid {proc.pid}) ended its run cleanly, then its teardown (DDS) "
                 f"did not finish within {TEARDOWN_LIMIT_S:g} s and was cut short (its stacks are above)")
        return 0

    def cleanup(self) -> None:
        if self.tmpdir:
            shutil.rmtree(self.tmpdir, ignore_errors=True)


def _describe_rc(rc: int) -> str:
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"signal {-rc}"
    return f"exit code {rc}"
