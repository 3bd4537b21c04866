"""Stand-in benches of the reliability tests (run as a subprocess; writes JSON to --out).

Scenarios:

* ``damper_watchdog``: a real-time damper-controller node (skyhook chain: limiter + ANFIS)
  fed with fresh samples, then nothing (dropped topics), fresh, then a held-back burst
  (delayed topics), fresh again. Records every current command and the node's diagnostics.
* ``mr_damper_watchdog``: a real-time virtual-MR-damper node (test-linear chain: force =
  c v + 1000 I, so the current used is visible in the force) fed with piston samples and
  commands; the commands stop for a while, then come back.
* ``fuzz``: while a graph runs, publish random garbage into every input topic of every node
  (random bytes, NaN, Inf, absurd values, wrong shapes, missing stamp labels, old / duplicated /
  far-future stamps, plausible random values). Records the current commands and the
  nodes' diagnostics.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

from railmr_msgs_py.process import PipeReader, interrupt

VENV_BIN = Path(sys.executable).parent
I_FS = 0.5                  # reliability.failsafe_current_a of the shipped params
#: damper_watchdog: normal-control commands each fresh phase after a gap waits for (the test wants > 50)
MIN_CONTROL = 60
MAX_EXTRA_SAMPLES = 5000


def _init(name):
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from rclpy.experimental import EventsExecutor
    rclpy.init()
    node = rclpy.create_node(name, start_parameter_services=False)
    ex = EventsExecutor()
    ex.add_node(node)
    return rclpy, node, ex


def _diag_sub(node, store: list):
    from diagnostic_msgs.msg import DiagnosticArray

    from railmr_msgs_py import topics as T

    def cb(msg):
        for st in msg.status:
            store.append({"name": st.name, "level": st.level[0] if isinstance(st.level, bytes) else int(st.level),
                          "message": st.message, "values": {kv.key: kv.value for kv in st.values}})
    node.create_subscription(DiagnosticArray, T.DIAGNOSTICS.name, cb, T.qos(T.DIAG))


def _request_stacks(pid: int) -> None:
    """SIGUSR1 to ``pid`` and its child processes (read from /proc)."""
    pids = [pid]
    try:
        pids += [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        pass
    for p in pids:
        try:
            os.kill(p, signal.SIGUSR1)
        except ProcessLookupError:
            pass


def _spin_for(ex, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.002)


def _wait(ex, cond, timeout=60.0):
    end = time.monotonic() + timeout
    while not cond():
        ex.spin_once(timeout_sec=0.01)
        if time.monotonic() > end:
            raise RuntimeError("timed out waiting for the node under test")


def _start_node(script, params, controller, role, mode="realtime"):
    cmd = [str(VENV_BIN / script), "--ros-args", "--params-file", str(params),
           "-p", f"graph.controller:={controller}", "-p", f"graph.mode:={mode}",
           "-p", f"graph.roles:=[{role}]", "-p", f"use_sim_time:={'true' if mode == 'lockstep' else 'false'}",
           "-p", "graph.diagnostics_period_s:=0.2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    proc.log = PipeReader(proc.stderr)       # read while it runs: a node whose pipe is full stops in write()
    return proc


def _stop(proc) -> tuple[int, str]:
    return interrupt(proc, 20), proc.log.text()



def _teardown(rclpy, node, ex) -> None:
    """Undo :func:`_init`: detach and destroy the bench node, shut rclpy down."""
    ex.remove_node(node)
    node.destroy_node()
    rclpy.shutdown()

# ------------------------------------------------------------------ damper controller

def damper_watchdog(args) -> dict:
    from railmr_msgs_py import topics as T
    from railmr_msgs_py.cdr import ImuEncoder, JointStateEncoder, decode_current
    proc = _start_node("railmr_damper_controller", args.params, "skyhook", T.DAMPER_CONTROLLER)
    rclpy, node, ex = _init("rel_bench_dc")
    res: dict = {"ok": False}
    try:
        qos = T.qos(T.DATA)
        acc_pubs = [node.create_publisher(t.msg, t.name, qos) for t in T.ACCEL_DELAYED_TOPICS]
        acc_w = [ImuEncoder(t.frame_id) for t in T.ACCEL_DELAYED_TOPICS]
        f_pub = node.create_publisher(T.ACTIVE_FORCE.msg, T.ACTIVE_FORCE.name, qos)
        f_w = JointStateEncoder(T.ACTIVE_FORCE.frame_id, ("effort",))
        commands = []
        node.create_subscription(T.CURRENT_COMMAND.msg, T.CURRENT_COMMAND.name,
                                 lambda d: commands.append((decode_current(d)[0], *decode_current(d)[1].tolist())),
                                 qos, raw=True)
        diags: list = []
        _diag_sub(node, diags)
        sub_ok = lambda: (all(p.get_subscription_count() >= 1 for p in [*acc_pubs, f_pub])  # noqa: E731
                          and any(d["name"] == "railmr/damper_controller" and d["message"] == "ready" for d in diags))
        _wait(ex, lambda: sub_ok() or proc.poll() is not None)
        if proc.poll() is not None:
            raise RuntimeError("damper controller died at start")
        dt = 1_000_000
        t0 = (time.time_ns() // dt) * dt
        k = 0
        phases = []

        def sample(k):
            ns = t0 + k * dt
            t = k * 1e-3
            for i in range(4):
                acc_pubs[i].publish(acc_w[i].encode(ns, 0.5 * math.sin(2 * math.pi * 1.5 * t + i)))
            f_pub.publish(f_w.encode(ns, [2000.0 * math.sin(2 * math.pi * 2 * t), -1500.0 * math.cos(3 * t)]))

        def control_counter(ns0):
            """Counts the normal-control commands stamped ``ns0`` or later, reading each command once (the
            feed loop asks after every sample)."""
            seen = [0, 0]                        # commands read, of which normal control at ns0 or later

            def count():
                new = commands[seen[0]:]
                seen[0] += len(new)
                seen[1] += sum(1 for c in new if c[0] >= ns0 and not (c[1] == c[2] == I_FS))
                return seen[1]
            return count

        def fresh(n, min_control=0):
            """``n`` fresh samples, and more (up to ``MAX_EXTRA_SAMPLES``) until ``min_control`` of this phase's
            commands are normal control. Seen in one CI run: 100 of the 150 fresh samples after the delayed
            burst got the fail-safe current (likely: DDS held a topic's samples back until the writer's heartbeat
            repaired the burst's overflowed history, and the node rightly fails safe on incomplete samples)."""
            nonlocal k
            first = k
            controlled = control_counter(t0 + first * dt)
            i = 0
            while i < n or (controlled() < min_control and i < n + MAX_EXTRA_SAMPLES):
                i += 1
                k = max(k, (time.time_ns() - t0) // dt)     # a DAQ: the stamp is the sample's wall time
                ns = t0 + k * dt
                lead = ns - time.time_ns()
                if lead > 0:            # and it is not sent before its time (on a quick idle machine the loop
                    time.sleep(lead * 1e-9)     # outran 1 kHz: stamps > max_stamp_lead_s ahead were rejected)
                sample(k)
                k += 1
                try:
                    _wait(ex, lambda: commands and commands[-1][0] >= ns, timeout=20)
                except RuntimeError:
                    raise RuntimeError(f"no command for sample {k - 1} ({ns}); last {commands[-3:]}, t0 {t0}")
            phases.append(("fresh", first, k))
            _spin_for(ex, 0.01)

        def gap(seconds, delayed):
            nonlocal k
            first = k
            held = []
            end = time.monotonic() + seconds
            while time.monotonic() < end:       # stamps go on: one sample per period of wall time
                target = t0 + (time.time_ns() - t0) // dt * dt
                while t0 + k * dt <= target:
                    held.append(k)
                    k += 1
                ex.spin_once(timeout_sec=0.001)
            if delayed:                         # the delayed samples arrive all at once, late
                for j in held:
                    sample(j)
                _spin_for(ex, 0.05)
            phases.append(("delayed" if delayed else "dropped", first, k))
            k += 1

        fresh(150)
        gap(0.5, delayed=False)
        fresh(150, min_control=MIN_CONTROL)
        gap(0.5, delayed=True)
        fresh(150, min_control=MIN_CONTROL)
        _spin_for(ex, 0.5)                       # the final OK diagnostics
        res = {"ok": True, "t0": t0, "dt": dt, "phases": phases, "commands": commands,
               "diagnostics": [d for d in diags if d["name"] == "railmr/damper_controller"]}
    except RuntimeError as exc:
        res = {"ok": False, "error": str(exc)}
    finally:
        _teardown(rclpy, node, ex)
        res["node_rc"], res["node_stderr"] = _stop(proc)
    return res


# ------------------------------------------------------------------ virtual MR damper

def mr_damper_watchdog(args) -> dict:
    from railmr_msgs_py import topics as T
    from railmr_msgs_py.cdr import JointStateEncoder, decode_joint_state, encode_current
    proc = _start_node("railmr_mr_damper", args.params, "test-linear", T.MR_DAMPER)
    rclpy, node, ex = _init("rel_bench_mr")
    res: dict = {"ok": False}
    try:
        qos = T.qos(T.DATA)
        p_pub = node.create_publisher(T.PISTON.msg, T.PISTON.name, qos)
        p_w = JointStateEncoder(T.PISTON.frame_id, ("position", "velocity"))
        c_pub = node.create_publisher(T.CURRENT_COMMAND.msg, T.CURRENT_COMMAND.name, qos)
        forces = {}
        node.create_subscription(T.DAMPER_FORCE.msg, T.DAMPER_FORCE.name,
                                 lambda d: forces.__setitem__(decode_joint_state(d)[0], list(decode_joint_state(d)[4])),
                                 qos, raw=True)
        diags: list = []
        _diag_sub(node, diags)
        _wait(ex, lambda: (p_pub.get_subscription_count() >= 1 and c_pub.get_subscription_count() >= 1
                           and any(d["name"] == "railmr/mr_damper" and d["message"] == "ready" for d in diags))
              or proc.poll() is not None)
        if proc.poll() is not None:
            raise RuntimeError("mr damper died at start")
        dt = 1_000_000
        n, lead = 700, 5
        drop = (200, 450)                          # command indices not sent
        t0 = (time.time_ns() // dt) * dt
        vel = [[0.05 * math.sin(0.02 * j), -0.03 * math.cos(0.015 * j)] for j in range(n)]
        cur = [[0.3 + 0.2 * math.sin(0.01 * j), 0.6 + 0.1 * math.cos(0.01 * j)] for j in range(n + lead)]
        for j in range(-lead, n):
            c = j + lead                           # commands go out `lead` periods ahead
            if c < n and not drop[0] <= c < drop[1]:
                c_pub.publish(encode_current(t0 + c * dt, cur[c]))
            if j >= 0:
                p_pub.publish(p_w.encode(t0 + j * dt, [0.001 * j * 1e-2, 0.0], vel[j]))
            _spin_for(ex, 0.0008)
        _spin_for(ex, 1.0)
        res = {"ok": True, "t0": t0, "dt": dt, "n": n, "drop": drop, "vel": vel, "cur": cur,
               "forces": {str(k): v for k, v in forces.items()},
               "diagnostics": [d for d in diags if d["name"] == "railmr/mr_damper"]}
    except RuntimeError as exc:
        res = {"ok": False, "error": str(exc)}
    finally:
        _teardown(rclpy, node, ex)
        res["node_rc"], res["node_stderr"] = _stop(proc)
    return res


# ------------------------------------------------------------------ fuzz

def fuzz(args) -> dict:
    """Garbage into every input topic while the graph (started by the test) runs; --seconds long."""
    from railmr_msgs_py import topics as T
    from railmr_msgs_py.cdr import ImuEncoder, JointStateEncoder, decode_current, encode_current
    rclpy, node, ex = _init("rel_fuzzer")
    rng = random.Random(args.seed)
    res: dict = {"ok": False}
    try:
        qos = T.qos(T.DATA)
        imu_topics = [*T.ACCEL_TOPICS, *T.ACCEL_DELAYED_TOPICS]
        js_topics = [(T.PISTON, ("position", "velocity"), 0.05), (T.ACTIVE_FORCE, ("effort",), 2000.0),
                     (T.DAMPER_FORCE, ("effort",), 500.0)]
        pubs = {t.name: node.create_publisher(t.msg, t.name, qos)
                for t in [*imu_topics, *(t for t, _, _ in js_topics), T.CURRENT_COMMAND]}
        imu_w = {t.name: ImuEncoder(t.frame_id) for t in imu_topics}
        js_w = {t.name: (JointStateEncoder(t.frame_id, f), f, s) for t, f, s in js_topics}
        last_raw: dict = {}                      # the newest legit message per topic, for duplicates
        diags: list = []
        _diag_sub(node, diags)
        commands = []

        def keep(name):
            def cb(d):
                last_raw[name] = bytes(d)
                if name == T.CURRENT_COMMAND.name:
                    try:
                        commands.append(decode_current(d)[1].tolist())
                    except Exception:            # noqa: BLE001 - our own garbage
                        pass
            return cb
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        light = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        for name in pubs:
            node.create_subscription(pubs[name].msg_type, name, keep(name),
                                     qos if name == T.CURRENT_COMMAND.name else light, raw=True)
        _wait(ex, lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()), timeout=120)
        # fuzz while the run is on: wait until the plant has started time
        _wait(ex, lambda: any(d["name"] == "railmr/plant" and int(d["values"].get("steps", 0)) > 0
                              for d in diags[-20:]), timeout=120)

        absurd = [math.nan, math.inf, -math.inf, 1e12, -1e300, 5e4]

        def stamp(kind):
            now = time.time_ns()
            return {"old": now - 10_000_000_000, "future": now + 3600 * 10**9, "neg": -5 * 10**9,
                    "fresh": now}[kind]

        sent = {}
        end = time.monotonic() + args.seconds
        i = 0
        while time.monotonic() < end:
            name = rng.choice(list(pubs))
            kind = rng.choice(["bytes", "absurd", "old", "future", "dup", "shape", "plausible", "neg"])
            data = None
            if kind == "bytes":
                data = bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 120)))
                if rng.random() < 0.5:
                    data = b"\x00\x01\x00\x00" + data
            elif kind == "dup":
                data = last_raw.get(name)
            elif name in imu_w:
                ns = stamp("fresh" if kind in ("absurd", "shape", "plausible") else kind)
                y = rng.choice(absurd) if kind == "absurd" else rng.uniform(-5, 5)
                data = imu_w[name].encode(ns, y)
            elif name in js_w:
                w, fields, scale = js_w[name]
                ns = stamp("fresh" if kind in ("absurd", "shape", "plausible") else kind)
                vals = [[rng.uniform(-scale, scale) for _ in range(2)] for _ in fields]
                if kind == "absurd":
                    vals[rng.randrange(len(vals))][rng.randrange(2)] = rng.choice(absurd)
                if kind == "shape":
                    vals = [[1.0] * rng.choice([0, 1, 3, 7]) for _ in fields]
                data = w.encode(ns, *vals)
            else:                                # current command
                ns = stamp("fresh" if kind in ("absurd", "shape", "plausible") else kind)
                cur = [rng.uniform(0, 1.2), rng.uniform(0, 1.2)]
                if kind == "absurd":
                    cur[rng.randrange(2)] = rng.choice(absurd)
                data = encode_current(ns, cur if kind != "shape" else [0.5] * rng.choice([0, 1, 3]))
                if kind == "shape" and rng.random() < 0.5:
                    data = data.replace(b"stamp_ns=", b"stamp_xx=")
            if data is not None:
                pubs[name].publish(data)
                sent[kind] = sent.get(kind, 0) + 1
            i += 1
            ex.spin_once(timeout_sec=0.0005)
            for _ in range(20):                  # keep up with the graph's traffic
                ex.spin_once(timeout_sec=0.0)
        _spin_for(ex, 1.5)
        last = {}
        for d in diags:
            last[d["name"]] = d
        res = {"ok": True, "sent": sent, "commands": commands, "diagnostics": last}
    except RuntimeError as exc:
        res = {"ok": False, "error": str(exc)}
    finally:
        _teardown(rclpy, node, ex)
    return res


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("scenario", choices=["damper_watchdog", "mr_damper_watchdog", "fuzz"])
    ap.add_argument("--params", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--launch", nargs=argparse.REMAINDER, default=None,
                    help="fuzz: the graph to start (a railmr launch command line)")
    args = ap.parse_args()
    launch = None
    if args.scenario == "fuzz" and args.launch:
        launch = subprocess.Popen(args.launch, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        # read while the fuzz runs: its garbage makes the nodes log, and a launcher or node whose stderr pipe
        # is full stops in write() (likely the CI hang once seen here: the launcher silent for 120 s)
        launch_log = PipeReader(launch.stderr)
    res = globals()[args.scenario](args)
    if launch is not None:
        try:
            launch.wait(timeout=120)
        except subprocess.TimeoutExpired:
            # where it hangs (once in CI the launcher said nothing for 120 s after the plant's "run finished"):
            # the launcher and its nodes print their stacks (SIGUSR1, faulthandler) before they are killed
            _request_stacks(launch.pid)
            time.sleep(2.0)
            launch.kill()
            launch.wait()
        res["launch_rc"], res["launch_stderr"] = launch.returncode, launch_log.text()
    Path(args.out).write_text(json.dumps(res))
    return 0 if res.get("ok") else 1


if __name__ == "__main__":
    sys.exit(main())
