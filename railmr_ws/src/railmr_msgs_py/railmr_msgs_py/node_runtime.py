"""The rclpy shell every railmr node shares (the ROS-free stream logic is in :mod:`.streams`).

* :class:`GraphNode`: an rclpy ``Node`` whose parameters come from the params file
  (``--ros-args --params-file FILE``, auto-declared), with the readiness handshake
  (:meth:`GraphNode.require_input` / :meth:`GraphNode.require_output`; once every input has a
  publisher and every output its expected subscribers, the node publishes its role on the
  latched ``/railmr/ready``), periodic ``/diagnostics`` and a ``done`` flag.
* Components are *handed* to a node, never fetched (as ros2_control hands a hardware component
  its configuration): a node class takes ``configure(mapping, settings) -> setup``, a callable
  the node's entry point provides (``railmr_bringup.nodes``). The node calls it once with its
  physics parameters (the params file's sections, nested like the YAML) and its typed
  :class:`GraphSettings`, and keeps the returned setup object (its component and the typed
  sections it needs) in :attr:`GraphNode.setup`. A node shell never imports composition code.
* :func:`spin`: drives one or several nodes with ``rclpy.experimental.EventsExecutor``
  through ``spin_once(timeout)`` loops (its ``spin()`` burns a core and ignores signals
  here, docs/ros_graph.md), calling each node's :meth:`GraphNode.poll` between events and
  waking up for the earliest :meth:`GraphNode.next_wake_ns` (real-time ticks).
* :func:`main`: the body of every node's console entry point: LOCALHOST discovery unless
  set, rclpy init without rclpy's signal handlers, SIGINT/SIGTERM -> clean exit 0, a bad
  parameter -> one-line error and exit 2.

* :class:`LocalBus`: composition without DDS in between. Nodes composed in one process
  (``railmr_graph_composed``, ``railmr launch --compose``) hand each other the samples of the
  control-loop topics whose publisher role runs in the same process directly (the serialized
  bytes, in publication order, delivered from the spin loop: no re-entrant callbacks), as rclcpp's
  intra-process communication does; every sample is still published on DDS for everyone outside
  the process (recorder, live view, a bench). Node code does not change: :meth:`GraphNode.create_publisher`
  and :meth:`GraphNode.create_subscription` route by the contract (:mod:`.topics`).

Graph settings (not physics) are ROS parameters under ``graph.`` (:class:`GraphSettings`); the
recorder's and the live view's under ``record.`` and ``live.`` (:data:`SETTINGS_PREFIXES`).
Everything else is the physics mapping handed to ``configure``.
"""
from __future__ import annotations

import faulthandler
import math
import os
import signal
import struct
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy._rclpy_pybind11 import RCLError
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from . import reliability as R
from . import topics as T
from .cdr import decode_speed
from .errors import is_user_error
from .params import bounded, dataclass_from_section, nest
from .process import fix_malloc_mmap_threshold, limit_blas_threads, set_ros_defaults
from .streams import STATUS_WINDOW, StampCollector, Stats

LOCKSTEP, REALTIME = "lockstep", "realtime"
EXIT_DIVERGED = R.EXIT_DIVERGED
#: errors a malformed (but delivered) message can raise while being decoded / checked
DECODE_ERRORS = (ValueError, IndexError, KeyError, TypeError, OverflowError, UnicodeDecodeError, struct.error)
#: ROS parameters that are neither physics nor graph settings
_NOT_PHYSICS = ("use_sim_time", "start_type_description_service")
#: prefixes of the node settings that are ROS parameters of their own (graph, recorder, live view)
SETTINGS_PREFIXES = ("graph", "record", "live")


@dataclass(frozen=True)
class GraphSettings:
    """The ``graph.*`` ROS parameters of a node (set by ``railmr launch``; defaults below).

    ``controller``: the chain name ('' = the default chain); ``mode``: lockstep | realtime;
    ``roles``: the roles started together (expected match counts; () = this node alone, whose
    consumers are then one outside node, a bench); ``result_file``: where the plant writes what it
    published; ``diagnostics_period_s``; ``realtime_priority``: SCHED_FIFO priority of the plant's
    real-time loop (0 = off); ``ready_period_s``: how often readiness is checked;
    ``publish_state``: the plant publishes the 17-DOF ground truth; ``record_dir``: the recorder's bag;
    ``clock_every_n``: in lock-step the plant publishes ``/clock`` every n-th period (sim time advances
    in steps of n periods, as rosbag2's ``--clock`` publishes at a rate of its own: every node's
    ``/clock`` subscription is a delivery per message; the samples carry their exact stamps);
    ``intra_process``: nodes composed in one process hand each other the loop's samples directly
    (:class:`LocalBus`).
    """

    controller: str = ""
    mode: Literal["lockstep", "realtime"] = LOCKSTEP
    roles: tuple[str, ...] = ()
    result_file: str = ""
    diagnostics_period_s: float = bounded(gt=0.0, unit="s", default=1.0)
    realtime_priority: int = bounded(min=0, max=99, default=0)
    ready_period_s: float = bounded(gt=0.0, unit="s", default=0.05)
    publish_state: bool = True
    record_dir: str = ""
    clock_every_n: int = bounded(min=1, max=1000, default=10)
    intra_process: bool = True
    #: a fault script (YAML, :mod:`railmr_msgs_py.faults`): the sensing relay and the MR damper inject its
    #: faults (issue 16; '' = none)
    fault_script: str = ""

    @property
    def lockstep(self) -> bool:
        return self.mode == LOCKSTEP


def prefixed_parameters(node: Node, prefix: str) -> dict[str, Any]:
    """The node's ROS parameters ``prefix.*`` as a section mapping (``{"key": value}``)."""
    flat = {n: p.value for n, p in node._parameters.items() if n.startswith(prefix + ".")}
    return nest(flat).get(prefix, {})


# ------------------------------------------------------------------ composition without DDS

class SubscriberCount:
    """``pub.get_subscription_count() > 0``, asked again every ``every`` calls (the count is a graph
    query; a reader that joins late, e.g. a live viewer, gets the samples from its next refresh on)."""

    def __init__(self, pub, every: int = 200):
        self.pub, self.every, self._n, self._any = pub, every, 0, False

    def any(self) -> bool:
        self._n -= 1
        if self._n <= 0:
            self._n = self.every
            self._any = self.pub.get_subscription_count() > 0
        return self._any


class _GuardedPublisher:
    """A data publisher whose failure to write (rmw: "cannot publish data", seen in a real-time
    recorded run when a starved reader held the writer's history) is counted, not raised: a node
    must not die because one reader is slow. ``node.counters["publish_failed"]`` counts them."""

    def __init__(self, pub, counters: dict):
        self._pub, self._counters = pub, counters

    def publish(self, msg) -> None:
        try:
            self._pub.publish(msg)
        except RCLError:
            self._counters["publish_failed"] = self._counters.get("publish_failed", 0) + 1

    def __getattr__(self, name):
        return getattr(self._pub, name)


class _LocalSubscription:
    """A subscription served by the :class:`LocalBus` (the rclpy ``Subscription`` methods railmr uses)."""

    def __init__(self, bus: LocalBus, topic: str, callback, raw: bool, msg_type):
        self.bus, self.topic_name, self.callback, self.raw, self.msg_type = bus, topic, callback, raw, msg_type

    def get_publisher_count(self) -> int:
        return self.bus.publisher_count(self.topic_name)

    def destroy(self) -> None:
        self.bus.unsubscribe(self)


class _LocalPublisher:
    """An rclpy publisher whose samples also go straight to the same process's subscribers."""

    def __init__(self, bus: LocalBus, pub, topic: str):
        self._bus, self._pub, self.topic_name = bus, pub, topic
        self._local = bus.subscribers(topic)        # a live list: subscribers made later appear in it
        self._outside = SubscriberCount(pub)

    def publish(self, msg) -> None:
        if self._outside.any():
            self._pub.publish(msg)                  # DDS: for everyone outside this process
        if self._local:
            self._bus.post(self._local, msg)

    def get_subscription_count(self) -> int:
        return self._pub.get_subscription_count() + len(self._local)

    def __getattr__(self, name):
        return getattr(self._pub, name)


class _ClockPublisher:
    """The plant's ``/clock`` publisher in a composed process: the bus keeps the newest sim time, so
    the nodes of the process share it at once (their own ``/clock`` subscriptions lag behind samples
    that the bus hands over immediately)."""

    def __init__(self, bus: LocalBus, pub):
        self._bus, self._pub = bus, pub

    def publish(self, msg) -> None:
        self._bus.clock_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
        self._pub.publish(msg)

    def __getattr__(self, name):
        return getattr(self._pub, name)


class LocalBus:
    """Deliveries between the nodes of one process (see the module docstring).

    A topic is served locally when one of its publisher roles (:mod:`.topics`) is among the roles of
    this process and it is a control-loop (``DATA``) topic; such a topic is then not subscribed on
    DDS by the nodes of this process (they would get each sample twice). Samples are queued and
    delivered by :meth:`drain`, which :func:`spin` calls between executor events.
    """

    def __init__(self, roles: Iterable[str]):
        self.roles = frozenset(roles)
        self._subs: dict[str, list[_LocalSubscription]] = {}
        self._pubs: dict[str, int] = {}
        self._queue: deque = deque()
        self.delivered = 0
        #: the newest ``/clock`` a node of this process published (sim time), ns
        self.clock_ns: int | None = None

    def serves(self, topic: str) -> bool:
        t = T.TOPICS_BY_NAME.get(topic)
        return t is not None and t.qos == T.DATA and bool(self.roles & set(t.publishers))

    def subscribers(self, topic: str) -> list:
        return self._subs.setdefault(topic, [])

    def publisher_count(self, topic: str) -> int:
        return self._pubs.get(topic, 0)

    def subscribe(self, topic: str, callback, raw: bool, msg_type) -> _LocalSubscription:
        sub = _LocalSubscription(self, topic, callback, raw, msg_type)
        self.subscribers(topic).append(sub)
        return sub

    def unsubscribe(self, sub: _LocalSubscription) -> None:
        subs = self._subs.get(sub.topic_name, [])
        if sub in subs:
            subs.remove(sub)

    def publisher(self, pub, topic: str) -> _LocalPublisher:
        self._pubs[topic] = self._pubs.get(topic, 0) + 1
        return _LocalPublisher(self, pub, topic)

    def post(self, subs: list, msg) -> None:
        for sub in subs:
            self._queue.append((sub, msg))

    @property
    def pending(self) -> bool:
        return bool(self._queue)

    def drain(self, limit: int = 100_000) -> int:
        """Deliver queued samples (and those their callbacks publish) in order; returns how many."""
        q, n = self._queue, 0
        while q and n < limit:
            sub, msg = q.popleft()
            if isinstance(msg, (bytes, bytearray, memoryview)):
                data = msg if sub.raw else deserialize_message(bytes(msg), sub.msg_type)
            else:
                data = serialize_message(msg) if sub.raw else msg
            sub.callback(data)
            n += 1
        self.delivered += n
        return n


#: the bus of this process, when several nodes are composed in it (set by :func:`main`)
_BUS: LocalBus | None = None


def set_local_bus(bus: LocalBus | None) -> None:
    global _BUS
    _BUS = bus


def local_bus() -> LocalBus | None:
    return _BUS


# ------------------------------------------------------------------ the node base

class GraphNode(Node):
    """Base of every railmr node (see the module docstring)."""

    role = "node"
    #: when this node is done, its process ends (the plant: the run is over)
    ends_run = False

    def __init__(self, role: str | None = None, *, configure: Callable[[dict, GraphSettings], Any] | None = None,
                 context=None, cli_args=None, **kw):
        self.role = role or self.role
        super().__init__(self.role, context=context, cli_args=cli_args, start_parameter_services=False,
                         automatically_declare_parameters_from_overrides=True, **kw)
        self.settings: GraphSettings = dataclass_from_section(GraphSettings, prefixed_parameters(self, "graph"),
                                                              "graph")
        self.done = False
        self.exit_code = 0
        self.counters: dict[str, int] = {}
        self._state_logged: dict[tuple[str, str], float] = {}   # (severity, line) -> when last logged
        self._inputs: list = []
        self._outputs: list = []
        self._ready_sent = False
        self._next_ready_check = 0.0
        self._next_diag = time.monotonic() + self.settings.diagnostics_period_s
        self._ready_pub = self.create_publisher(String, T.READY.name, T.qos(T.LATCHED))
        self._diag_pub = self.create_publisher(DiagnosticArray, T.DIAGNOSTICS.name, T.qos(T.DIAG))
        self.timings: dict[str, Stats] = {}
        self.t_created = time.monotonic()
        self.fault: str = ""                 # non-empty: reported as ERROR on /diagnostics
        self.warning: str = ""               # non-empty (and no fault): WARN on /diagnostics
        # the fault / warning of each source (set_fault / set_warning): ``fault`` and ``warning`` join them, so
        # one source leaving its state does not clear another's (seen: the sensor monitor's periodic OK
        # cleared the speed signal's ERROR 2 ms after it was set, so /diagnostics showed it once)
        self._faults: dict[str, str] = {}
        self._warnings: dict[str, str] = {}
        self._speed_signal: R.SpeedSignal | None = None    # the vehicle speed's plausibility (admit_speed)
        #: what ``configure`` handed this node (its component and typed parameter sections)
        self.setup = configure(self.params_mapping(), self.settings) if configure is not None else None
        #: watchdogs, fail-safe current, input limits (the setup's, else the defaults)
        self.reliability: R.ReliabilityParams = getattr(self.setup, "reliability", None) or R.ReliabilityParams()

    # --- publishers and subscriptions (routed through the process's LocalBus where it serves the topic)
    def _bus_for(self, topic: str) -> LocalBus | None:
        bus = _BUS
        if bus is not None and self.settings.intra_process and bus.serves(topic):
            return bus
        return None

    def create_publisher(self, msg_type, topic, qos_profile, **kw):
        pub = super().create_publisher(msg_type, topic, qos_profile, **kw)
        if not hasattr(self, "settings"):
            return pub
        if topic not in (T.READY.name, T.DIAGNOSTICS.name):
            pub = _GuardedPublisher(pub, self.counters)
        if topic == T.CLOCK_TOPIC.name and _BUS is not None and self.settings.intra_process:
            return _ClockPublisher(_BUS, pub)
        bus = self._bus_for(topic)
        return bus.publisher(pub, topic) if bus is not None else pub

    def create_subscription(self, msg_type, topic, callback, qos_profile, **kw):
        bus = self._bus_for(topic) if hasattr(self, "settings") else None
        if bus is not None:
            return bus.subscribe(topic, callback, kw.get("raw", False), msg_type)
        return super().create_subscription(msg_type, topic, callback, qos_profile, **kw)

    # --- parameters
    def params_mapping(self) -> dict:
        """The physics parameters (the params file's sections), nested like the YAML."""
        flat = {n: p.value for n, p in self._parameters.items()
                if n.split(".", 1)[0] not in SETTINGS_PREFIXES and n not in _NOT_PHYSICS}
        return nest(flat)

    @property
    def lockstep(self) -> bool:
        return self.settings.lockstep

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
        """This node's clock (sim time in lock-step, system time in real time), ns (read from the
        clock's handle: rclpy's ``Clock.now()`` builds a ``Time`` object, ~5 µs). Composed in one
        process with the plant, in lock-step: the plant's newest ``/clock`` (:class:`LocalBus`)."""
        bus = _BUS
        if bus is not None and bus.clock_ns is not None and self.settings.lockstep:
            return bus.clock_ns
        clock = self._clock
        with clock.handle:
            return clock.handle.get_now().nanoseconds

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
        if self.lockstep and T.RECORDER in self.settings.roles:
            qos.history = HistoryPolicy.KEEP_ALL
        return qos

    def stamp_guard(self) -> R.StampGuard:
        return R.StampGuard(int(self.reliability.max_stamp_lead_s * 1e9))

    def admit(self, guard: R.StampGuard, ns: int, values=(), limit: float = math.inf) -> bool:
        """Stamp order / lead and value checks of one input sample; counts and returns False on reject
        (no ``values``: the stamp only)."""
        why = guard.check(ns, self.guard_clock_ns())
        if why is None:
            why = R.check_values(values, limit)
        if why is not None:
            self.reject(why)
            return False
        guard.accept(ns)
        return True

    #: what a node does without a usable speed (ends the ERROR text; the damper controller: fail-safe)
    speed_lost_reaction = "the controller stays scheduled at the last plausible speed"

    def admit_speed(self, guard: R.StampGuard, data: bytes) -> tuple[int, float | None] | None:
        """A ``/railmr/vehicle/speed`` message (issues 14, 16): ``(ns, speed to use)``, or None if its stamp
        is rejected (duplicate, out of order, far future). The speed is judged by
        :class:`railmr_msgs_py.reliability.SpeedSignal`: a missing (NaN), out-of-range or jumping speed is
        replaced by the last plausible one for up to ``reliability.speed_hold_s`` (WARN on /diagnostics),
        then is None (ERROR; the node's :attr:`speed_lost_reaction`) until a plausible speed is back."""
        ns, v = decode_speed(data)
        if not self.admit(guard, ns):            # its stamp; the value is the speed signal's to judge
            return None
        return ns, self.judge_speed(ns, v)

    def judge_speed(self, ns: int, v: float) -> float | None:
        """The speed to use for the sample stamped ``ns`` whose speed reads ``v`` (NaN: none came, e.g. a
        message that did not arrive in real time): :class:`railmr_msgs_py.reliability.SpeedSignal`, its state
        changes on /diagnostics (see :meth:`admit_speed`)."""
        sig = self._speed_signal
        if sig is None:
            rel = self.reliability
            sig = self._speed_signal = R.SpeedSignal(rel.max_speed_m_s, rel.max_speed_rate_m_s2, rel.speed_hold_s)
        before = sig.state
        use, state, reason = sig.judge(ns * 1e-9, v)
        if state != before:
            hold = self.reliability.speed_hold_s
            if state == R.SPEED_HELD:
                self.set_warning(f"vehicle speed {reason}: holding the last plausible speed "
                                 f"{sig.v_good * 3.6:.1f} km/h for up to {hold:g} s", source="speed")
            elif state == R.SPEED_LOST:              # (the fault first: no OK status in between)
                self.set_fault(f"vehicle speed {reason}, no plausible speed for more than {hold:g} s: "
                               f"{self.speed_lost_reaction}", source="speed")
                self.set_warning("", source="speed")
            else:
                self.set_warning("", source="speed")
                self.set_fault("", source="speed")
        return use

    def speed_collector(self, n: int, slot: int, dt_ns: int):
        """The stamp collector of a speed-scheduled node: ``n`` inputs per sample, the speed in ``slot``, a
        control period of ``dt_ns``; in
        real time a speed message ``reliability.speed_gap_samples`` periods overdue is given up (the sample is
        handed out with ``None`` there: :meth:`judge_speed` of NaN), in lock-step every sample waits for it."""
        if self.lockstep:
            return StampCollector(n)
        return StampCollector(n, optional_slot=slot, release_ns=self.reliability.speed_gap_samples * dt_ns)

    def _log_state(self, level: str, text: str) -> None:
        """Log a state change (``level``: the logger method), unless the same line was logged less than
        :data:`STATE_LOG_REPEAT_S` ago (counted ``log_lines_suppressed``; /diagnostics has every change). A
        state that flaps with every sample (a speed message late now and then at the stream's start: WARN,
        cleared, WARN, ...) would otherwise write two lines per sample to stderr, and a node whose stderr is a
        pipe nobody reads stops in ``write()`` once its 64 KiB are full (seen: railmr_msgs_py.process.PipeReader)."""
        logged = self._state_logged
        now = time.monotonic()
        key = (level, text)
        last = logged.get(key)
        if last is not None and now - last < STATE_LOG_REPEAT_S:
            self.count("log_lines_suppressed")
            return
        if len(logged) > 256:
            logged.clear()
        logged[key] = now
        # one call per severity, each from its own line: rclpy keys a log call's context by its call site and
        # raises ValueError when one site logs at two severities ("Logger severity cannot be changed between
        # calls"), which a raw subscription's guard would then count as a malformed message
        if level == "error":
            self.get_logger().error(text)
        elif level == "warning":
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)

    def set_fault(self, text: str, source: str = "node") -> None:
        """Enter (text) or leave ('') ``source``'s fault state. The node's :attr:`fault` joins the faults of
        all sources ('; '), so one source leaving does not clear another's. A change goes to /diagnostics at
        once (and to the log, the same line at most once per :data:`STATE_LOG_REPEAT_S`)."""
        old = self._faults.get(source, "")
        if text == old:
            return
        if text:
            self._faults[source] = text
            self._log_state("error", text)
        else:
            del self._faults[source]
            self._log_state("info", f"recovered from: {old}")
        self.fault = "; ".join(self._faults.values())
        self.publish_diagnostics()

    def set_warning(self, text: str, source: str = "node") -> None:
        """Enter (text) or leave ('') ``source``'s WARN state (:attr:`warning` joins the sources', as
        :meth:`set_fault`); a change of the node's WARN state (none / some) goes to /diagnostics at once, a
        changed text with the next periodic status."""
        old = self._warnings.get(source, "")
        if text == old:
            return
        was = bool(self.warning)
        if text:
            self._warnings[source] = text
            if not old:
                self._log_state("warning", text)
        else:
            del self._warnings[source]
            self._log_state("info", f"cleared: {old}")
        self.warning = "; ".join(self._warnings.values())
        if bool(self.warning) != was:
            self.publish_diagnostics()

    # --- readiness
    def require_input(self, sub):
        self._inputs.append(sub)
        return sub

    def require_output(self, pub, topic: T.Topic, consumers: tuple[str, ...] | None = None):
        """Ready only once ``pub`` has its expected subscribers (``consumers``: who consumes ``topic`` in
        this graph, if not the contract's list)."""
        roles = self.settings.roles or (self.role,)
        self._outputs.append((pub, T.expected_subscribers(topic, roles, consumers)))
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
            self._next_ready_check = now + self.settings.ready_period_s
            if self.connected():
                self._ready_sent = True
                self._ready_pub.publish(String(data=f"{self.role} {os.getpid()}"))
                self.get_logger().info(f"ready ({now - self.t_created:.2f} s after start)")
                self.on_ready()
        if now >= self._next_diag:
            self._next_diag = now + self.settings.diagnostics_period_s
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
        sig = self._speed_signal
        if sig is not None:           # the speed signal's own counts (admit_speed)
            out.update(speed_implausible=sig.implausible, speed_held=sig.held, speed_lost=sig.lost)
        window = None if self.done else STATUS_WINDOW       # the final status: every kept value
        for k, st in self.timings.items():
            for sk, v in st.summary(window=window).items():
                out[f"{k}.{sk}" if sk == "n" else f"{k}_ms.{sk}"] = v
        return out

    def diagnostic_level(self) -> int:
        return 0

    def publish_diagnostics(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        level = 2 if self.fault else max(self.diagnostic_level(), 1 if self.warning else 0)
        text = self.fault or self.warning or ("ready" if self._ready_sent else "waiting for connections")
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
    ex = executor or EventsExecutor()
    for n in nodes:
        ex.add_node(n)
    bus = _BUS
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
            if bus is not None and bus.pending:
                ex.spin_once(timeout_sec=0.0)
                bus.drain()
            else:
                ex.spin_once(timeout_sec=max(wake - now, 0) * 1e-9)
                if bus is not None:
                    bus.drain()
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
            ex.spin_once(timeout_sec=0.0 if bus is not None and bus.pending else 0.02)
            if bus is not None:
                bus.drain()
    finally:
        for n in nodes:
            ex.remove_node(n)
        ex.shutdown() if hasattr(ex, "shutdown") else None


def register_stack_dump() -> None:
    """SIGUSR1 prints every thread's stack to stderr (``faulthandler``, works while the main thread
    is stuck in C): the launcher sends it to a node that did not stop before it escalates."""
    faulthandler.register(signal.SIGUSR1, all_threads=True)


#: the roles on the real-time critical path (sample k out, damper force k back within the period)
CRITICAL_ROLES = (T.PLANT, T.MR_DAMPER)
#: the recorder: SCHED_FIFO at the controller side's priority (above the machine's normal load, so a busy
#: machine does not starve it into losing samples, and not below the loop it acknowledges); the live view
#: stays at normal priority (nice 19, its own)
OBSERVER_ROLES = (T.RECORDER,)
UNPRIORITISED_ROLES = ("live",)


def _ros_arg(argv: Sequence[str], name: str) -> str | None:
    """The value of ``-p name:=value`` in ``argv`` (the last one), before rclpy has parsed it."""
    value = None
    for a, b in zip(argv, argv[1:]):
        if a in ("-p", "--param") and b.startswith(name + ":="):
            value = b[len(name) + 2:]
    return value


def early_realtime_priority(argv: Sequence[str], roles: Sequence[str]) -> int:
    """Real time with ``graph.realtime_priority`` P > 0: SCHED_FIFO for this process *before* rclpy
    starts its DDS threads (they inherit it; set later, only the calling thread would have it and a
    sample could wait in a normal-priority receive thread). The critical path (plant, MR damper)
    gets P, the controller side (25 ms of slack in the loop's delays) P - 1. Returns the priority set
    (0: none)."""
    if _ros_arg(argv, "graph.mode") != REALTIME:
        return 0
    try:
        prio = int(_ros_arg(argv, "graph.realtime_priority") or 0)
    except ValueError:
        return 0
    if prio <= 0:
        return 0
    if roles and all(r in UNPRIORITISED_ROLES for r in roles):
        return 0
    if any(r in CRITICAL_ROLES for r in roles):
        pass
    elif roles and all(r in OBSERVER_ROLES for r in roles):
        # the recorder at the controller side's priority, not below it: its acknowledgements hold up the
        # loop's reliable writers (a plant write waits up to 100 ms for them), so a recorder starved by the
        # controller side (e.g. a restarted node loading at P - 1) stalled the plant (seen: 95 steps/s,
        # 783 failed writes in the restart test; a soak's plant blocked inside a write)
        prio = max(prio - 1, 1)
    else:
        prio = max(prio - 1, 1)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except (PermissionError, OSError) as exc:
        print(f"railmr: cannot set SCHED_FIFO priority {prio}: {exc}", file=sys.stderr, flush=True)
        return 0
    return prio


#: environment variable the launcher sets on a node's warm standby (see :func:`await_activation`)
STANDBY_ENV = "RAILMR_STANDBY"
#: the line on a standby's stdin that makes it the node
ACTIVATE_LINE = "activate"


def await_activation(stream=None) -> bool:
    """A warm standby: a process the launcher starts beside a node listed in
    ``reliability.restart_nodes``, with everything imported (the entry point's imports are most of a
    node's start-up: ~1.1 s of CPU for the system controller) but before rclpy, DDS and SCHED_FIFO. It
    waits here for :data:`ACTIVATE_LINE` on stdin (the launcher writes it when the node has died) and
    returns True to become the node; end of file (the run is over, the launcher is gone) returns False.

    Why: a node restarted in a loaded real-time graph imports at normal priority while the SCHED_FIFO
    nodes hold the cores; measured on 2 cores, a cold restart of the system controller took 12.6-13.7 s
    to be ready (its import got ~11 % of a core), leaving a 16 s run 2-3 s of normal control."""
    stream = sys.stdin if stream is None else stream
    print(f"railmr: warm standby loaded (pid {os.getpid()})", file=sys.stderr, flush=True)
    while True:
        line = stream.readline()
        if not line:
            return False
        if line.strip() == ACTIVATE_LINE:
            return True


#: a node's state-change log line (WARN / ERROR entered or left) repeated within this long is not logged again
STATE_LOG_REPEAT_S = 1.0

#: longest a node's teardown (destroy the nodes, rclpy shutdown) may take before it is cut short
TEARDOWN_LIMIT_S = 5.0
#: how a process whose run ended cleanly (exit code 0) ends when its teardown is cut short: killed by this
#: signal (its default action), so that the launcher can tell "results complete, the middleware hung on the
#: way out" from a failure. Seen in CI: the DDS participant deletion in rclpy's ``destroy_node``
#: (``destroy_when_not_in_use``) not returning within 5 s after a finished run.
TEARDOWN_CUT_SHORT_SIGNAL = signal.SIGALRM


def _arm_teardown_limit(run_code: int) -> None:
    """Bound the teardown that follows a run by :data:`TEARDOWN_LIMIT_S`: at the limit ``faulthandler``
    prints every thread's stack (it works while the main thread is stuck in C, holding the GIL). After a
    run that ended with a failure code the process then exits 1 (that failure is reported anyway); after
    a clean run it is killed by :data:`TEARDOWN_CUT_SHORT_SIGNAL` a moment later, which the launcher reports
    as a warning, not as a failed run."""
    if run_code != 0:
        faulthandler.dump_traceback_later(TEARDOWN_LIMIT_S, exit=True)
        return
    faulthandler.dump_traceback_later(TEARDOWN_LIMIT_S, exit=False)
    signal.signal(TEARDOWN_CUT_SHORT_SIGNAL, signal.SIG_DFL)
    signal.setitimer(signal.ITIMER_REAL, TEARDOWN_LIMIT_S + 0.2)


def _disarm_teardown_limit() -> None:
    faulthandler.cancel_dump_traceback_later()
    signal.setitimer(signal.ITIMER_REAL, 0.0)


def main(factories: Iterable[Callable], argv: list[str] | None = None, name: str = "railmr",
         local_roles: Sequence[str] = ()) -> int:
    """Run the node(s) made by ``factories`` (each ``f() -> GraphNode``) in this process; with two or
    more ``local_roles`` (composition) their loop topics go through a :class:`LocalBus`."""
    set_ros_defaults()
    limit_blas_threads()
    fix_malloc_mmap_threshold()
    argv = list(sys.argv if argv is None else argv)
    install_signal_handlers()
    register_stack_dump()
    if os.environ.get(STANDBY_ENV) == "1":
        os.environ.pop(STANDBY_ENV)
        if not await_activation():
            return 0
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    nodes = []
    code = 1                                 # until the run has ended with its own code
    set_local_bus(LocalBus(local_roles) if len(local_roles) > 1 else None)
    early_realtime_priority(argv, local_roles)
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
        _arm_teardown_limit(code)
        for n in nodes:
            n.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        set_local_bus(None)
        _disarm_teardown_limit()
    return code
