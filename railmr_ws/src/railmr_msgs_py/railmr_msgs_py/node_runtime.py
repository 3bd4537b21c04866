"""The small runtime every railmr node shares.

* :class:`GraphNode`: an rclpy ``Node`` whose parameters come from the params file
  (``--ros-args --params-file FILE``, auto-declared), with the readiness handshake
  (:meth:`GraphNode.require_input` / :meth:`GraphNode.require_output`; once every input has a
  publisher and every output its expected subscribers, the node publishes its role on the
  latched ``/railmr/ready``), periodic ``/diagnostics`` and a ``done`` flag.
* :func:`spin`: drives one or several nodes with ``rclpy.experimental.EventsExecutor``
  through ``spin_once(timeout)`` loops (its ``spin()`` burns a core and ignores signals
  here, see ROS-NOTES), calling each node's :meth:`GraphNode.poll` between events and
  waking up for the earliest :meth:`GraphNode.next_wake_ns` (real-time ticks).
* :func:`main`: the body of every node's console entry point: LOCALHOST discovery unless
  set, rclpy init without rclpy's signal handlers, SIGINT/SIGTERM -> clean exit 0, a bad
  parameter -> one-line error and exit 2.
* ROS-free stream logic shared by the nodes: :class:`StampDelay` (the sensing/actuation
  delay, identical to the engine's zero-primed FIFO in lock-step) and :class:`StampCollector`.

Graph settings (not physics) are ROS parameters under ``graph.``: ``graph.controller``
(chain name), ``graph.mode`` (lockstep | realtime), ``graph.roles`` (the roles started
together, for expected match counts), ``graph.result_file``, ``graph.diagnostics_period_s``,
``graph.realtime_priority``. Everything else is the physics mapping handed to the cores.
"""
from __future__ import annotations

import os
import signal
import sys
import time
from collections import deque
from typing import Any, Callable, Iterable, Sequence

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from std_msgs.msg import String

from . import topics as T
from .errors import is_user_error
from .params import ParameterError
from . import reliability as R

LOCKSTEP, REALTIME = "lockstep", "realtime"
EXIT_DIVERGED = R.EXIT_DIVERGED
#: errors a malformed (but delivered) message can raise while being decoded / checked
DECODE_ERRORS = (ValueError, IndexError, KeyError, TypeError, OverflowError, UnicodeDecodeError,
                 __import__("struct").error)
GRAPH_DEFAULTS = {
    "graph.controller": "",          # '' = railmr_bringup.chains.DEFAULT_CHAIN
    "graph.mode": LOCKSTEP,
    "graph.roles": [],               # [] = this node alone (expected consumers unknown -> 1 outside)
    "graph.result_file": "",
    "graph.diagnostics_period_s": 1.0,
    "graph.realtime_priority": 0,
    "graph.ready_period_s": 0.05,
    "graph.publish_state": True,     # plant: publish the 17-DOF ground truth
}


def set_ros_defaults() -> None:
    """DDS stays on this host unless the user chose otherwise (networking rule)."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


# ------------------------------------------------------------------ ROS-free stream logic

class StampDelay:
    """Delay a stream by ``delay_ns`` in its own stamps' time base.

    :meth:`push` takes the sample stamped ``t`` and returns the newest sample stamped
    ``<= t - delay + tol`` (``tol`` = half a period absorbs stamp jitter), or ``None`` when
    nothing is that old yet (the caller emits zeros). On a lock-step grid (stamps ``j dt``)
    with ``delay = d dt`` this is exactly the engine's FIFO primed with ``d`` zeros: at step
    ``j`` it returns the sample of ``j - d``, or ``None`` for ``j < d``.
    """

    def __init__(self, delay_ns: int, tol_ns: int):
        if delay_ns < 0:
            raise ValueError("delay must be >= 0")
        self.delay_ns, self.tol_ns = int(delay_ns), int(tol_ns)
        self.buf: deque = deque()

    def push(self, ns: int, value):
        self.buf.append((ns, value))
        target = ns - self.delay_ns + self.tol_ns
        buf = self.buf
        while len(buf) > 1 and buf[1][0] <= target:
            buf.popleft()
        return buf[0][1] if buf[0][0] <= target else None


class StampCollector:
    """Collect ``n`` inputs that belong to the same stamp; hand out complete sets in stamp order.

    A newer stamp completing before an older one means the older one will not complete in
    time (real-time mode): it is dropped and counted in :attr:`dropped`.
    """

    def __init__(self, n: int):
        self.n = n
        self.pending: dict[int, list] = {}
        self.dropped = 0

    def put(self, ns: int, slot: int, value) -> list | None:
        vals = self.pending.get(ns)
        if vals is None:
            vals = self.pending[ns] = [None] * self.n
        vals[slot] = value
        if any(v is None for v in vals):
            return None
        del self.pending[ns]
        stale = [s for s in self.pending if s < ns]
        for s in stale:
            del self.pending[s]
        self.dropped += len(stale)
        return vals


class Stats:
    """Running sample of a timing quantity (seconds); percentiles over the last ``keep`` values."""

    def __init__(self, keep: int = 200_000):
        self.values: deque = deque(maxlen=keep)
        self.count = 0

    def add(self, v: float) -> None:
        self.values.append(v)
        self.count += 1

    def summary(self, scale: float = 1e3) -> dict:
        if not self.values:
            return {"n": 0}
        a = np.fromiter(self.values, float) * scale
        return {"n": self.count, "mean": float(a.mean()), "p50": float(np.percentile(a, 50)),
                "p99": float(np.percentile(a, 99)), "max": float(a.max())}


# ------------------------------------------------------------------ parameters

def nest(flat: dict[str, Any]) -> dict[str, Any]:
    """``{"a.b": 1}`` -> ``{"a": {"b": 1}}`` (ROS parameter names back to the YAML sections)."""
    out: dict[str, Any] = {}
    for name, value in flat.items():
        parts = name.split(".")
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ValueError(f"parameter {name!r} clashes with a scalar parent")
        if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
            value = value.tolist()          # array.array / numpy -> list
        node[parts[-1]] = value
    return out


# ------------------------------------------------------------------ the node base

class GraphNode(Node):
    """Base of every railmr node (see the module docstring)."""

    role = "node"
    #: when this node is done, its process ends (the plant: the run is over)
    ends_run = False

    def __init__(self, role: str | None = None, *, context=None, cli_args=None, **kw):
        self.role = role or self.role
        super().__init__(self.role, context=context, cli_args=cli_args, start_parameter_services=False,
                         automatically_declare_parameters_from_overrides=True, **kw)
        self.done = False
        self.exit_code = 0
        self._inputs: list = []
        self._outputs: list = []
        self._ready_sent = False
        self._next_ready_check = 0.0
        self._next_diag = time.monotonic() + self.graph("diagnostics_period_s")
        self._ready_pub = self.create_publisher(String, T.READY.name, T.qos(T.LATCHED))
        self._diag_pub = self.create_publisher(DiagnosticArray, T.DIAGNOSTICS.name, T.qos(T.DIAG))
        self.counters: dict[str, int] = {}
        self.timings: dict[str, Stats] = {}
        self.t_created = time.monotonic()
        self.fault: str = ""                 # non-empty: reported as ERROR on /diagnostics
        self._reliability = None

    # --- parameters
    def prefixed_param(self, prefix: str, key: str, defaults: dict):
        """ROS parameter ``prefix.key`` (arrays as lists), else ``defaults["prefix.key"]``."""
        name = f"{prefix}.{key}"
        if self.has_parameter(name):
            v = self.get_parameter(name).value
            return list(v) if isinstance(v, (list, tuple)) or hasattr(v, "tolist") else v
        return defaults[name]

    def graph(self, key: str):
        return self.prefixed_param("graph", key, GRAPH_DEFAULTS)

    def params_mapping(self) -> dict:
        """The physics parameters (the params file's sections), nested like the YAML."""
        flat = {n: p.value for n, p in self._parameters.items()
                if not n.startswith("graph.") and n not in ("use_sim_time", "start_type_description_service")}
        return nest(flat)

    def build_chain(self):
        """The control chain this graph runs (nodes hold no physics: they take their component)."""
        from railmr_bringup.chains import DEFAULT_CHAIN, build_chain
        mapping = self.params_mapping()
        name = self.graph("controller") or DEFAULT_CHAIN
        seed = mapping.get("simulation", {}).get("seed")
        self.chain_name = name
        return build_chain(name, mapping, seed)

    @property
    def reliability(self) -> "R.ReliabilityParams":
        """The ``reliability`` section (watchdogs, fail-safe current, input limits)."""
        if self._reliability is None:
            m = self.params_mapping()
            self._reliability = R.reliability_params_from_mapping(m, current_limits=R.damper_current_limits(m))
        return self._reliability

    # --- input validation (issue 7): garbage in is rejected and counted, never raised
    def reject(self, key: str) -> None:
        self.count(key)
        self.count("inputs_rejected")

    def guarded(self, cb):
        """Wrap a raw-subscription callback: a message that cannot be decoded is counted, not raised."""
        def wrapper(data):
            try:
                cb(data)
            except DECODE_ERRORS:
                self.reject(R.REJECT_MALFORMED)
        return wrapper

    def now_ns(self) -> int:
        """This node's clock (sim time in lock-step, system time in real time), ns."""
        return self.get_clock().now().nanoseconds

    def guard_clock_ns(self) -> int | None:
        """The clock the stamp-lead check compares with; None (no check) in lock-step while no
        ``/clock`` has been received (e.g. an open-loop replay that publishes stamps only)."""
        now = self.now_ns()
        return None if now == 0 and self.lockstep else now

    def data_writer_qos(self):
        """QoS of this node's data writers: the contract's, but KEEP_ALL in a recorded lock-step graph.

        A reliable keep-last-100 writer overwrites samples a lagging recorder has not acknowledged
        yet, and the lock-step loop is paced by the plant, not by the recorder (seen under load: one
        ``/railmr/control/active_force`` sample of 600 lost). KEEP_ALL keeps each sample until every
        reader has it (the writer blocks instead), so recording can slow the loop but not lose data.
        In real time the contract's keep-last stays: a recorder must not hold up the control loop."""
        qos = T.qos(T.DATA)
        if self.lockstep and T.RECORDER in (self.graph("roles") or []):
            from rclpy.qos import HistoryPolicy
            qos.history = HistoryPolicy.KEEP_ALL
        return qos

    def stamp_guard(self) -> "R.StampGuard":
        return R.StampGuard(int(self.reliability.max_stamp_lead_s * 1e9))

    def admit(self, guard: "R.StampGuard", ns: int, values, limit: float) -> bool:
        """Stamp order / lead and value checks of one input sample; counts and returns False on reject."""
        why = guard.check(ns, self.guard_clock_ns())
        if why is None:
            why = R.check_values(values, limit)
        if why is not None:
            self.reject(why)
            return False
        guard.accept(ns)
        return True

    def set_fault(self, text: str) -> None:
        """Enter (text) or leave ('') the fault state; the change goes to /diagnostics at once."""
        if text != self.fault:
            if text:
                self.get_logger().error(text)
            else:
                self.get_logger().info(f"recovered from: {self.fault}")
            self.fault = text
            self.publish_diagnostics()

    @property
    def lockstep(self) -> bool:
        mode = self.graph("mode")
        if mode not in (LOCKSTEP, REALTIME):
            from .params import ParameterError
            raise ParameterError(f"graph.mode must be '{LOCKSTEP}' or '{REALTIME}', got {mode!r}")
        return mode == LOCKSTEP

    # --- readiness
    def require_input(self, sub):
        self._inputs.append(sub)
        return sub

    def require_output(self, pub, topic: T.Topic):
        roles = self.graph("roles") or [self.role]
        self._outputs.append((pub, T.expected_subscribers(topic, roles)))
        return pub

    def connected(self) -> bool:
        return (all(s.get_publisher_count() >= 1 for s in self._inputs)
                and all(p.get_subscription_count() >= n for p, n in self._outputs))

    def on_ready(self) -> None:
        """Called once, when every input and output is matched (override to start work)."""

    @property
    def ready(self) -> bool:
        return self._ready_sent

    # --- loop hooks
    def next_wake_ns(self) -> int | None:
        """Monotonic ns at which :meth:`poll` must run next (None: no deadline)."""
        return None

    def poll(self) -> None:
        now = time.monotonic()
        if not self._ready_sent and now >= self._next_ready_check:
            self._next_ready_check = now + self.graph("ready_period_s")
            if self.connected():
                self._ready_sent = True
                self._ready_pub.publish(String(data=f"{self.role} {os.getpid()}"))
                self.get_logger().info(f"ready ({now - self.t_created:.2f} s after start)")
                self.on_ready()
        if now >= self._next_diag:
            self._next_diag = now + self.graph("diagnostics_period_s")
            self.publish_diagnostics()

    # --- diagnostics
    def count(self, key: str, n: int = 1) -> None:
        self.counters[key] = self.counters.get(key, 0) + n

    def timing(self, key: str) -> Stats:
        st = self.timings.get(key)
        if st is None:
            st = self.timings[key] = Stats()
        return st

    def status(self) -> dict:
        out: dict[str, Any] = {"ready": self._ready_sent, "done": self.done, **self.counters}
        for k, st in self.timings.items():
            for sk, v in st.summary().items():
                out[f"{k}.{sk}" if sk == "n" else f"{k}_ms.{sk}"] = v
        return out

    def diagnostic_level(self) -> int:
        return 0

    def publish_diagnostics(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        level = 2 if self.fault else self.diagnostic_level()
        text = self.fault or ("ready" if self._ready_sent else "waiting for connections")
        st = DiagnosticStatus(level=bytes([level]), name=f"railmr/{self.role}", message=text,
                              hardware_id=self.get_fully_qualified_name())
        st.values = [KeyValue(key=k, value=str(v)) for k, v in self.status().items()]
        msg.status = [st]
        self._diag_pub.publish(msg)

    def finish(self, code: int = 0) -> None:
        self.exit_code = code
        self.done = True
        self.publish_diagnostics()          # the last status says done=True (the recorder waits for it)

    #: after ``done``, :func:`spin` keeps delivering until :meth:`linger_done` (at most this long)
    max_linger_s = 0.0

    def linger_done(self) -> bool:
        """True once this node's last messages no longer need the process alive."""
        return True



# ------------------------------------------------------------------ driving

class _Stop:
    requested = False
    signum = 0


def install_signal_handlers() -> None:
    def handler(signum, _frame):
        _Stop.requested, _Stop.signum = True, signum
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def stop_requested() -> bool:
    return _Stop.requested


def spin(nodes: Sequence, *, executor=None, max_idle_s: float = 0.05, linger_s: float = 0.2) -> None:
    """Drive ``nodes`` until each is ``done`` or a stop signal arrives."""
    from rclpy.experimental import EventsExecutor
    ex = executor or EventsExecutor()
    for n in nodes:
        ex.add_node(n)
    max_idle_ns = int(max_idle_s * 1e9)
    poll_every_ns = 2_000_000               # housekeeping (readiness, diagnostics) at most every 2 ms
    next_poll = 0
    try:
        while not _Stop.requested:
            now = time.monotonic_ns()
            wake = now + max_idle_ns
            for n in nodes:
                w = n.next_wake_ns()
                if w is not None and w < wake:
                    wake = w
            ex.spin_once(timeout_sec=max(wake - now, 0) * 1e-9)
            now = time.monotonic_ns()
            if now >= next_poll or now >= wake:
                next_poll = now + poll_every_ns
                for n in nodes:
                    if not n.done:
                        n.poll()
                if all(n.done for n in nodes) or any(n.done and n.ends_run for n in nodes):
                    break
        # let the last messages (final diagnostics, results) go out to the subscribers; a node
        # whose readers may still lag (the recorder) holds the process until they have them
        start = time.monotonic()
        end, hold_end = start + linger_s, start + max([linger_s] + [n.max_linger_s for n in nodes])
        while not _Stop.requested:
            now = time.monotonic()
            if now >= end and (now >= hold_end or all(n.linger_done() for n in nodes)):
                break
            ex.spin_once(timeout_sec=0.02)
    finally:
        for n in nodes:
            ex.remove_node(n)
        ex.shutdown() if hasattr(ex, "shutdown") else None


def register_stack_dump() -> None:
    """SIGUSR1 prints every thread's stack to stderr (``faulthandler``, works while the main thread
    is stuck in C): the launcher sends it to a node that did not stop before it escalates."""
    import faulthandler
    faulthandler.register(signal.SIGUSR1, all_threads=True)


def main(factories: Iterable[Callable], argv: list[str] | None = None, name: str = "railmr") -> int:
    """Run the node(s) made by ``factories`` (each ``f() -> GraphNode``) in this process."""
    set_ros_defaults()
    from rclpy.signals import SignalHandlerOptions
    argv = list(sys.argv if argv is None else argv)
    install_signal_handlers()
    import faulthandler
    register_stack_dump()
    # a teardown that hangs longer than TEARDOWN_LIMIT_S prints the stacks and exits (seen once: a
    # node not stopping within 11 s of SIGINT at the end of a run; where it was stuck was not captured)
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    nodes = []
    code = 0
    try:
        try:
            for f in factories:
                nodes.append(f())
        except Exception as exc:
            if is_user_error(exc):
                print(f"{name}: error: {exc}", file=sys.stderr, flush=True)
                return 2
            raise
        spin(nodes)
        code = max((n.exit_code for n in nodes), default=0)
    finally:
        faulthandler.dump_traceback_later(TEARDOWN_LIMIT_S, exit=True)
        for n in nodes:
            n.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        faulthandler.cancel_dump_traceback_later()
    return code


#: longest a node's teardown (destroy the nodes, rclpy shutdown) may take before it is cut short
TEARDOWN_LIMIT_S = 5.0
