"""The recorder node: every railmr topic, ``/clock`` and ``/diagnostics`` into a rosbag2 MCAP bag.

Entry point ``railmr_recorder`` (``railmr launch --record DIR`` starts it with the graph;
``railmr record DIR`` runs it alone against a running graph)::

    railmr_recorder [-o DIR] [--topics T ...] [--ros-args --params-file FILE -p graph.roles:=[...] ...]

* Subscriptions are *raw* (the CDR bytes as they came off the wire, never deserialised), reliable,
  with the contract's durability and a deep reader queue (``record.depth``, 10000), so in
  lock-step nothing is lost: the plant waits for every role of ``graph.roles`` to be ready, and
  the recorder announces ``recorder`` on ``/railmr/ready`` only once every topic a running role
  publishes has a matched publisher (plus ``record.settle_s`` for the writers' side to match).
* ``caught_up`` on ``/diagnostics`` (the plant outlives its run until it reads it): nothing received
  for ``record.drain_idle_s`` (with a plant in the graph: on the plant's own topics; the damper
  controller's fail-safe stream after the last period does not count) and, in lock-step with the
  plant in the graph, every data topic of a running role holds as many messages as the plant's final
  diagnostics say it published (``published``); after ``record.drain_max_s`` the recorder gives up
  and logs what is missing.
* Each channel is registered at its first message with the publishers' offered QoS
  (``get_publishers_info_by_topic``); the schema is the full ``ros2msg`` text (:mod:`.bag`).
* Run parameters: controller, seed, mode, roles, git revision, params file path go into the
  ``railmr_run`` metadata record, the params file itself into the ``params.yaml`` attachment, at
  the start of the file (they survive a crash).
* SIGINT / SIGTERM: the messages still queued are drained (until ``record.drain_idle_s`` without
  one), then the MCAP is finished (summary, footer) and ``metadata.yaml`` written. After SIGKILL
  the file holds everything up to the last complete chunk (chunks close every
  ``record.flush_period_s``): ``railmr bag recover DIR``.

Parameters (``record.``): ``dir``, ``topics`` ([] = every contract topic), ``depth``,
``chunk_size``, ``flush_period_s``, ``settle_s``, ``drain_idle_s``, ``overwrite``.
"""
from __future__ import annotations

import argparse
import os
import signal
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.experimental import EventsExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from railmr_loop.chains import DEFAULT_CHAIN
from railmr_loop.params import RailmrParams
from railmr_msgs_py import topics as T
from railmr_msgs_py.errors import RailmrUserError, is_user_error
from railmr_msgs_py.node_runtime import (
    GraphNode,
    early_realtime_priority,
    prefixed_parameters,
    register_stack_dump,
    set_ros_defaults,
)
from railmr_msgs_py.params import bounded, dataclass_from_section
from railmr_msgs_py.process import fix_malloc_mmap_threshold

from . import bag as B


@dataclass(frozen=True)
class RecordSettings:
    """The ``record.*`` ROS parameters of the recorder (see the module docstring)."""

    dir: str = ""
    topics: tuple[str, ...] = ()
    depth: int = bounded(min=1, default=10000)
    #: the MCAP writer keeps an index of every chunk for the file's summary until the bag is closed:
    #: 5.3 KB of memory per chunk of the 18 channels (measured with tracemalloc, mcap 1.x). At 512 KiB a
    #: 1 kHz recorded graph closed ~2.5 chunks/s and the recorder grew 7.6-9.2 MB in a 10-minute soak;
    #: at 4 MiB the 1 s flush period closes them (1 chunk/s). Crash safety is the flush period either way.
    chunk_size: int = bounded(min=1024, default=4 * 1024 * 1024)
    flush_period_s: float = bounded(gt=0.0, unit="s", default=1.0)
    settle_s: float = bounded(min=0.0, unit="s", default=0.5)
    drain_idle_s: float = bounded(gt=0.0, unit="s", default=0.3)
    drain_max_s: float = bounded(gt=0.0, unit="s", default=5.0)
    overwrite: bool = False


def default_topics() -> list[T.Topic]:
    """Every topic of the contract (they include /clock and /diagnostics)."""
    return list(T.ALL_TOPICS)


def _sub_qos(topic: T.Topic, depth: int):
    if topic.qos == T.LATCHED:
        return T.ready_sub_qos()
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def _contract_qos(topic: T.Topic) -> list[dict]:
    q = T.qos(topic.qos)
    return [B.qos_from_rclpy(q)]


class RecorderNode(GraphNode):
    role = T.RECORDER

    def __init__(self, out_dir: str | None = None, topics: list[str] | None = None,
                 params_file: str | None = None, **kw):
        super().__init__(**kw)
        self.record = rec = dataclass_from_section(RecordSettings, prefixed_parameters(self, "record"), "record")
        self.rec_out = out_dir or rec.dir or self.settings.record_dir
        if not self.rec_out:
            raise RailmrUserError("no output directory: give -o DIR, -p record.dir:=DIR or -p graph.record_dir:=DIR")
        names = list(topics or rec.topics)
        by_name = {t.name: t for t in default_topics()}
        if names:
            unknown = [n for n in names if n not in by_name]
            if unknown:
                raise RailmrUserError(f"not railmr topics: {', '.join(unknown)} (known: {', '.join(by_name)})")
            selected = [by_name[n] for n in names]
        else:
            selected = default_topics()
        # the run's parameters as the graph's nodes see them (over the shipped defaults); a recorder
        # started alone against a graph is given none, and then stores none rather than guessing
        mapping = self.params_mapping()
        params = RailmrParams.from_mapping(mapping) if mapping else None
        sim = params.simulation if params else None
        roles = self.settings.roles
        self.run = {
            "controller": self.settings.controller or DEFAULT_CHAIN,
            "seed": sim.seed if sim else "",
            "mode": self.settings.mode,
            "roles": ",".join(roles),
            "git_revision": B.git_revision(),
            "params_file": os.path.abspath(params_file) if params_file else "",
            "control_period_s": sim.control_period_s if sim else "",
            "duration_s": sim.duration_s if sim else "",
            "warmup_s": sim.warmup_s if sim else "",
            "speed_kmh": sim.speed_kmh if sim else "",
            "started_utc": B.utc_now(),
            "host": socket.gethostname(),
            "recorder": "railmr_recorder",
        }
        params_text = None
        if params_file:
            try:
                params_text = Path(params_file).read_text()
            except OSError as exc:
                self.get_logger().warning(f"cannot read params file {params_file}: {exc}")
        effective = {B.EFFECTIVE_PARAMS_ATTACHMENT: B.effective_params_yaml(params.as_mapping())} if params else {}
        self.writer = B.BagWriter(self.rec_out, chunk_size=rec.chunk_size, flush_period_s=rec.flush_period_s,
                                  run_info=self.run, params_text=params_text, overwrite=rec.overwrite,
                                  attachments=effective)
        depth = rec.depth
        running = set(roles)
        publish_state = self.settings.publish_state
        self.subs = []
        self.received = 0
        self.topic_counts: dict[str, int] = {}
        # lock-step with the plant in the graph: every data topic carries one message per sample, so
        # "caught up" means every expected topic holds as many messages as the plant published
        # samples (a reliable reader holds back everything after a lost sample until the writer's
        # next heartbeat repairs it: being idle alone is not enough, seen under CI load)
        self.per_sample_topics: list[str] = []
        self._wait_for_plant = self.lockstep and T.PLANT in running
        # with a plant in the graph, "idle" is judged on the plant's own topics: the samples the plant
        # outlives its last period for are its own, while after that period the damper controller holds
        # the fail-safe current (its watchdog sees the sensors stop) and streams it at the control rate:
        # counted as traffic, that stream kept a real-time run's plant waiting its full 15 s linger
        # (measured: a 3 s recorded run took 26.6 s wall)
        self._plant_runs = T.PLANT in running
        for t in selected:
            sub = self.create_subscription(t.msg, t.name, self._make_cb(t), _sub_qos(t, depth), raw=True)
            self.subs.append(sub)
            if self._expect_publisher(t, running, publish_state):
                self.require_input(sub)
                if t.qos == T.DATA:
                    self.per_sample_topics.append(t.name)
        self.plant_samples: int | None = None     # from the plant's final diagnostics (done=True)
        self.plant_clocks: int | None = None      # /clock messages it published (every clock_every_n-th sample)
        self._clock_expected = T.CLOCK_TOPIC in selected and self._expect_publisher(T.CLOCK_TOPIC, running,
                                                                                     publish_state)
        self._plant_done_at: float | None = None
        if self._wait_for_plant:
            self.create_subscription(DiagnosticArray, T.DIAGNOSTICS.name, self._on_diagnostics, T.qos(T.DIAG))
        self.settle_s = rec.settle_s
        self._last_rx = time.monotonic()
        self._idle_announced = True
        self._matched_since: float | None = None
        self.get_logger().info(f"recording {len(selected)} topics to {self.writer.mcap_path}")

    def _expect_publisher(self, t: T.Topic, running: set, publish_state: bool) -> bool:
        """Wait for a publisher of ``t`` before announcing ready: some running role publishes it."""
        if t in (T.DIAGNOSTICS, T.READY):
            return False
        if t is T.PLANT_STATE and not publish_state:
            return False
        if t is T.COIL_CURRENT:          # optional (only MR dampers have a coil): recorded when there, not awaited
            return False
        if t is T.CLOCK_TOPIC and not self.lockstep:
            return False
        return bool(running & set(t.publishers) - {self.role})

    def connected(self) -> bool:
        if not super().connected():
            self._matched_since = None
            return False
        now = time.monotonic()
        if self._matched_since is None:
            self._matched_since = now
        return now - self._matched_since >= self.settle_s

    # --- messages
    def _make_cb(self, t: T.Topic):
        writer = self.writer
        state = {"cid": None}
        # its own diagnostics do not count as traffic, nor (with a plant running) other nodes' topics
        data_topic = t not in (T.DIAGNOSTICS, T.READY) and (not self._plant_runs or T.PLANT in t.publishers)
        counts, name = self.topic_counts, t.name

        def cb(data: bytes) -> None:
            now = time.time_ns()
            cid = state["cid"]
            if cid is None:
                cid = state["cid"] = writer.add_topic(t.name, t.type, self._offered_qos(t))
            writer.write(cid, data, now)
            self.received += 1
            counts[name] = counts.get(name, 0) + 1
            if data_topic:
                self._last_rx = time.monotonic()
                self._idle_announced = False
        return cb

    def _offered_qos(self, t: T.Topic) -> list[dict]:
        try:
            infos = self.get_publishers_info_by_topic(t.name)
            profiles = [B.qos_from_rclpy(i.qos_profile) for i in infos]
        except Exception:  # graph query failed: the contract says what is offered
            profiles = []
        return profiles or _contract_qos(t)

    def _on_diagnostics(self, msg) -> None:
        for st in msg.status:
            if st.name != f"railmr/{T.PLANT}":
                continue
            values = {kv.key: kv.value for kv in st.values}
            if values.get("done") == "True" and self._plant_done_at is None:
                self._plant_done_at = time.monotonic()
                diverged = values.get("diverged", "0") not in ("0", "")
                # a diverged run stops mid-sample: its counts need not match, being idle is enough
                self.plant_samples = None if diverged else int(values.get("published", "0"))
                self.plant_clocks = None if diverged else int(values.get("clock_published", "0"))
                self._idle_announced = False            # re-evaluate (and announce) at once
                if self.missing_samples():
                    self.get_logger().info(f"plant finished ({self.plant_samples} samples); still to arrive: "
                                           f"{self._missing_text()}")

    def missing_samples(self) -> dict[str, int]:
        """Per expected topic, how many of the plant's samples have not arrived (lock-step, plant done)."""
        if self.plant_samples is None:
            return {}
        out = {n: self.plant_samples - self.topic_counts.get(n, 0) for n in self.per_sample_topics
               if self.topic_counts.get(n, 0) < self.plant_samples}
        name = T.CLOCK_TOPIC.name
        if self._clock_expected and self.plant_clocks and self.topic_counts.get(name, 0) < self.plant_clocks:
            out[name] = self.plant_clocks - self.topic_counts.get(name, 0)
        return out

    def _missing_text(self) -> str:
        return ", ".join(f"{n} {k}" for n, k in self.missing_samples().items())

    def caught_up(self) -> bool:
        """Nothing received for ``drain_idle_s`` and, in lock-step, the plant done and every expected
        topic complete (or ``drain_max_s`` gone by since the plant finished: what is missing stays so)."""
        now = time.monotonic()
        if now - self._last_rx < self.record.drain_idle_s:
            return False
        if not self._wait_for_plant:
            return True
        if self._plant_done_at is None:
            return False
        return not self.missing_samples() or now - self._plant_done_at >= self.record.drain_max_s

    def poll(self) -> None:
        super().poll()
        self.writer.maybe_flush()
        # caught up: say so at once on /diagnostics, so a launcher can wait for it before it stops
        # the publishers (their unacknowledged samples die with them)
        if not self._idle_announced and self.caught_up():
            self._idle_announced = True
            if self.plant_samples is not None:
                waited = time.monotonic() - self._plant_done_at
                if self.missing_samples():
                    self.get_logger().warning(
                        f"gave up after {waited:.2f} s (record.drain_max_s); missing: {self._missing_text()}")
                else:
                    self.get_logger().info(f"every sample of {len(self.per_sample_topics)} topics recorded "
                                           f"({waited:.2f} s after the plant finished)")
            self.publish_diagnostics()

    def status(self) -> dict:
        idle = time.monotonic() - self._last_rx
        st = {**super().status(), "messages": self.writer.message_count, "topics": len(self.writer.topics),
              "idle_s": round(idle, 3), "caught_up": self.caught_up()}
        missing = self.missing_samples()
        if missing:
            st["missing_samples"] = sum(missing.values())
        return st

    def close(self) -> Path:
        return self.writer.close()

    def destroy_node(self):
        try:
            self.close()
        finally:
            super().destroy_node()


# ------------------------------------------------------------------ driving

class _Signals:
    count = 0


def _on_signal(signum, _frame) -> None:
    _Signals.count += 1


def install_signal_handlers() -> None:
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)


def run_recorder(node: RecorderNode, *, max_idle_s: float = 0.05, stop=None) -> None:
    """spin_once loop until SIGINT/SIGTERM (or ``node.done``), then drain the queued messages
    (until ``record.drain_idle_s`` without one, at most ``record.drain_max_s``, or a second signal)."""
    stop = stop or (lambda: _Signals.count)
    drain_max_s = node.record.drain_max_s
    ex = EventsExecutor()
    ex.add_node(node)
    try:
        while not stop() and not node.done:
            ex.spin_once(timeout_sec=max_idle_s)
            node.poll()
        idle = node.record.drain_idle_s
        end = time.monotonic() + drain_max_s
        last_n, last_t = node.received, time.monotonic()
        while time.monotonic() < end and stop() < 2:
            ex.spin_once(timeout_sec=0.02)
            if node.received != last_n:
                last_n, last_t = node.received, time.monotonic()
            elif time.monotonic() - last_t >= idle:
                break
    finally:
        ex.remove_node(node)
        ex.shutdown() if hasattr(ex, "shutdown") else None


def _params_file_from(argv: list[str]) -> str | None:
    if "--ros-args" not in argv:
        return None
    ros = argv[argv.index("--ros-args"):]
    for i, a in enumerate(ros[:-1]):
        if a == "--params-file":
            return ros[i + 1]
    return None


def main(argv: list[str] | None = None) -> int:
    set_ros_defaults()
    fix_malloc_mmap_threshold()
    argv = list(sys.argv if argv is None else argv)
    own = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    p = argparse.ArgumentParser(prog="railmr_recorder", description="Record railmr topics to a rosbag2 MCAP bag.")
    p.add_argument("-o", "--out", help="bag directory (default: parameter record.dir)")
    p.add_argument("--topics", nargs="+", help="topics to record (default: every railmr topic)")
    p.add_argument("--params-file", help="params file to store in the bag (also read from --ros-args)")
    args = p.parse_args(own)
    params_file = args.params_file or _params_file_from(argv)
    ros_argv = [argv[0]] + (argv[argv.index("--ros-args"):] if "--ros-args" in argv else [])
    install_signal_handlers()
    register_stack_dump()
    early_realtime_priority(ros_argv, (T.RECORDER,))
    rclpy.init(args=ros_argv, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        try:
            node = RecorderNode(out_dir=args.out, topics=args.topics, params_file=params_file)
        except Exception as exc:
            if is_user_error(exc):
                print(f"railmr_recorder: error: {exc}", file=sys.stderr, flush=True)
                return 2
            raise
        run_recorder(node)
        n, path = node.writer.message_count, node.writer.dir
        node.destroy_node()
        node = None
        print(f"railmr_recorder: {n} messages -> {path}", file=sys.stderr, flush=True)
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
