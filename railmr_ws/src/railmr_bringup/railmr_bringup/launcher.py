"""The graph launcher: every node its own process, readiness, supervision, clean stop.

``railmr launch`` (:mod:`railmr_bringup.commands_graph`) is a thin front end over
:class:`Launcher`:

1. :func:`validate` loads the params file, applies the command-line overrides and builds
   the plant parameters and the chain in-process, so a bad file or an unknown controller
   is one clear error before any process starts;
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
   current and the plant and recorder keep running. The plant diverging (above the
   critical speed, exit status 3) is reported with the plant's own message.

Also the entry point ``railmr_graph_composed`` (:func:`composed_main`).
"""
from __future__ import annotations

import copy
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from railmr_msgs_py import topics as T
from railmr_msgs_py.errors import RailmrUserError
from railmr_msgs_py.reliability import EXIT_DIVERGED
from railmr_msgs_py.params import ParameterError, load_params_file

#: role -> (console script, "module:Class")
NODES = {
    T.PLANT: ("railmr_plant_node", "railmr_plant.plant_node:PlantNode"),
    T.SENSOR_DELAY: ("railmr_sensor_delay", "railmr_plant.delay_node:SensorDelayNode"),
    T.SYSTEM_CONTROLLER: ("railmr_system_controller", "railmr_controller.controller_node:SystemControllerNode"),
    T.DAMPER_CONTROLLER: ("railmr_damper_controller", "railmr_damper.damper_controller_node:DamperControllerNode"),
    T.MR_DAMPER: ("railmr_mr_damper", "railmr_damper.mr_damper_node:MRDamperNode"),
}
#: Optional extra nodes (started on request; they should announce themselves on /railmr/ready).
EXTRA_NODES = {
    T.RECORDER: ("railmr_recorder", None),     # issue 6: MCAP recorder, `--record DIR` -> -p graph.record_dir:=DIR
}
COMPOSED_SCRIPT = "railmr_graph_composed"


@dataclass
class LaunchConfig:
    params_file: str | None = None
    controller: str | None = None
    mode: str = "lockstep"
    duration_s: float | None = None
    seed: int | None = None
    nodes: list[str] | None = None        # None: what the chain needs
    compose: bool = False
    record_dir: str | None = None
    ready_timeout_s: float = 30.0
    realtime_priority: int = 0
    extra_params: list[str] = field(default_factory=list)   # "name:=value" for every node
    quiet_nodes: bool = False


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


# ------------------------------------------------------------------ validation

def effective_mapping(cfg: LaunchConfig) -> dict:
    m = copy.deepcopy(load_params_file(cfg.params_file))
    sim = m.setdefault("simulation", {})
    if cfg.seed is not None:
        sim["seed"] = int(cfg.seed)
    if cfg.duration_s is not None:
        sim["duration_s"] = float(cfg.duration_s)
    return m


def validate(cfg: LaunchConfig):
    """Check everything the nodes will check, in-process: returns (mapping, chain)."""
    from railmr_msgs_py.convert import period_ns
    from railmr_plant.parameters import plant_params_from_mapping

    from .chains import DEFAULT_CHAIN, build_chain
    if cfg.mode not in ("lockstep", "realtime"):
        raise ParameterError(f"--mode must be lockstep or realtime, got {cfg.mode!r}")
    mapping = effective_mapping(cfg)
    plant_params = plant_params_from_mapping(mapping)
    period_ns(plant_params.simulation.control_period_s)
    chain = build_chain(cfg.controller or DEFAULT_CHAIN, mapping, plant_params.simulation.seed)
    from railmr_msgs_py.reliability import damper_current_limits, reliability_params_from_mapping
    reliability_params_from_mapping(mapping, current_limits=damper_current_limits(mapping))
    # the nodes read the file through rcl's parser: it must accept it too
    from rclpy.parameter import parameter_dict_from_yaml_file
    path = cfg.params_file or str(_default_params_file())
    try:
        parameter_dict_from_yaml_file(path, use_wildcard=True)
    except Exception as exc:  # noqa: BLE001 - rcl's parser raises RuntimeError / yaml errors
        raise ParameterError(f"{path}: ROS cannot read this params file: {exc}") from exc
    return mapping, chain


def _default_params_file():
    from railmr_msgs_py.params import DEFAULT_PARAMS_FILE
    return DEFAULT_PARAMS_FILE


def default_roles(chain) -> list[str]:
    if chain.semi_active:
        return list(T.ROLES)
    return [T.PLANT]


# ------------------------------------------------------------------ processes

def _script(name: str) -> str | None:
    here = Path(sys.executable).parent / name
    if here.exists():
        return str(here)
    return shutil.which(name)


def _pdeathsig():
    """preexec_fn: the child gets SIGTERM if the launcher dies (Linux)."""
    try:
        import ctypes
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
        self.tmpdir = None
        self.result_file = None
        self._stop = False

    # --- command lines
    def ros_args(self, roles: list[str]) -> list[str]:
        cfg = self.cfg
        args = ["--ros-args", "--params-file", str(cfg.params_file or _default_params_file())]

        def p(name, value):
            args.extend(["-p", f"{name}:={value}"])
        p("graph.controller", self.chain.name)
        p("graph.mode", cfg.mode)
        p("graph.roles", "[" + ",".join(roles) + "]")
        p("use_sim_time", "true" if cfg.mode == "lockstep" else "false")
        p("simulation.seed", int(self.mapping["simulation"]["seed"]))
        if cfg.duration_s is not None:
            p("simulation.duration_s", repr(float(cfg.duration_s)))
        if self.result_file:
            p("graph.result_file", self.result_file)
        if cfg.realtime_priority:
            p("graph.realtime_priority", int(cfg.realtime_priority))
        if cfg.record_dir:
            p("graph.record_dir", cfg.record_dir)
        for extra in cfg.extra_params:
            args.extend(["-p", extra])
        return args

    def commands(self, roles: list[str]) -> dict[str, list[str]]:
        ros = self.ros_args(roles)
        if self.cfg.compose:
            in_proc = [r for r in roles if r in NODES]
            cmds = {"composed": self._exe(COMPOSED_SCRIPT, "railmr_bringup.launcher")
                    + ["--roles", ",".join(in_proc)] + ros}
            for r in roles:
                if r not in NODES:
                    cmds[r] = self._exe(EXTRA_NODES[r][0], None) + ros
            return cmds
        out = {}
        for r in roles:
            script, target = NODES.get(r) or EXTRA_NODES[r]
            module = target.split(":")[0] if target else None
            out[r] = self._exe(script, module) + ros + ["-r", f"__node:={r}"]
        return out

    @staticmethod
    def _exe(script: str, module: str | None) -> list[str]:
        path = _script(script)
        if path:
            return [path]
        if module:
            return [sys.executable, "-m", module]
        raise RailmrUserError(f"{script} is not installed (no console script on PATH)")

    # --- the run
    def run(self) -> LaunchOutcome:
        cfg = self.cfg
        from railmr_msgs_py.node_runtime import set_ros_defaults
        set_ros_defaults()
        self.mapping, self.chain = validate(cfg)
        from railmr_msgs_py.reliability import reliability_params_from_mapping
        self.rel = reliability_params_from_mapping(self.mapping)
        roles = list(cfg.nodes) if cfg.nodes else default_roles(self.chain)
        unknown = [r for r in roles if r not in NODES and r not in EXTRA_NODES]
        if unknown:
            raise RailmrUserError(f"unknown node(s) {', '.join(unknown)} (known: {', '.join([*NODES, *EXTRA_NODES])})")
        if cfg.record_dir and T.RECORDER not in roles:
            roles.append(T.RECORDER)
        if T.MR_DAMPER in roles and not self.chain.semi_active:
            raise RailmrUserError(f"chain {self.chain.name!r} has no actuator: leave out the mr_damper node")
        has_plant = T.PLANT in roles
        if has_plant:
            self.tmpdir = tempfile.mkdtemp(prefix="railmr_launch_")
            self.result_file = os.path.join(self.tmpdir, "plant_result.npz")
        cmds = self.commands(roles)      # resolves executables before anything starts

        import rclpy
        from rclpy.experimental import EventsExecutor
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import String
        from diagnostic_msgs.msg import DiagnosticArray

        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        ctx = rclpy.Context()
        rclpy.init(context=ctx, args=["railmr_launch"], signal_handler_options=SignalHandlerOptions.NO)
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
            expect = set(roles)
            connected_at = None
            while outcome is None:
                ex.spin_once(timeout_sec=0.05)
                now = time.monotonic()
                if connected_at is None and expect <= self.ready:
                    connected_at = now
                    _log(f"graph connected: {len(expect)} node(s) ready after {now - t0:.2f} s")
                for name, proc in self.procs.items():
                    rc = proc.poll()
                    if rc is None:
                        continue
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
                        end = time.monotonic() + self.rel.restart_delay_s
                        while time.monotonic() < end:
                            ex.spin_once(timeout_sec=0.02)
                        new = self._start(name, cmds[name], env)
                        self.restarts.append((name, proc.pid, how, new.pid))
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
            # a little time for the last diagnostics to arrive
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
            outcome.result_file = self.result_file if outcome.finished else None
            return outcome
        finally:
            if outcome is None:
                self._stop_all()
            ex.remove_node(node)
            node.destroy_node()
            rclpy.shutdown(context=ctx)
            for s, h in old.items():
                signal.signal(s, h)

    def _start(self, name: str, cmd: list[str], env: dict) -> subprocess.Popen:
        stdout = subprocess.DEVNULL if self.cfg.quiet_nodes else None
        proc = subprocess.Popen(cmd, env=env, preexec_fn=_pdeathsig, stdout=stdout, start_new_session=True)
        self.procs[name] = proc
        self.pid_role[proc.pid] = name
        _log(f"started {name} (pid {proc.pid})")
        return proc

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
            if name not in already and rc not in (0, None) and not any(f"'{name}'" in b for b in bad):
                bad.append(f"node '{name}' exited with {_describe_rc(rc)} while stopping")
        return bad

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


# ------------------------------------------------------------------ results

def load_graph_result(path: str):
    """The plant's result file -> :class:`railmr_bringup.engine.RunResult` (what the plant published).

    Quantities the plant does not see (active / desired force, current, velocity
    estimate) are NaN.
    """
    from .engine import RunResult
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        n = z["accelerations"].shape[0]
        nan2 = np.full((n, 2), np.nan)
        res = RunResult(controller=meta["controller"], seed=meta["seed"], dt=meta["dt"],
                        t=meta["dt"] * np.arange(n), accelerations=z["accelerations"],
                        accelerometers=z["accelerometers"], piston_displacement_m=z["piston_displacement_m"],
                        piston_velocity_m_s=z["piston_velocity_m_s"], active_force_n=nan2,
                        desired_force_n=nan2.copy(), damper_force_n=z["damper_force_n"], current_a=nan2.copy(),
                        velocity_estimate_m_s=nan2.copy(), alignment_m=z["alignment_m"],
                        cross_level_rad=z["cross_level_rad"])
    return res, meta


# ------------------------------------------------------------------ composed process

def composed_main(argv: list[str] | None = None) -> int:
    """``railmr_graph_composed --roles a,b,c --ros-args ...``: several nodes, one process, one executor."""
    import importlib

    from railmr_msgs_py.node_runtime import main as run_main
    argv = list(sys.argv if argv is None else argv)
    roles = []
    if "--roles" in argv:
        i = argv.index("--roles")
        roles = [r for r in argv[i + 1].split(",") if r]
        del argv[i:i + 2]
    factories = []
    for r in roles:
        module, cls = NODES[r][1].split(":")
        klass = getattr(importlib.import_module(module), cls)
        factories.append(lambda klass=klass, r=r: klass(role=r))
    return run_main(factories, argv, name="railmr_graph_composed")


if __name__ == "__main__":
    sys.exit(composed_main())
