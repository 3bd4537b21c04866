"""A stand-in test bench (not the plant node): scripted accelerometers in, current commands out.

It starts the controller side of the graph with ``railmr launch --mode realtime --nodes
sensor_delay,system_controller,damper_controller`` as a child process (so both share this
process's network namespace), waits until those nodes have announced themselves on
``/railmr/ready`` and matched its topics, then for each sample publishes the four
accelerometers (one DAQ sample: one wall-clock stamp) and waits for the current command
carrying that stamp. It writes what it sent and received as JSON.

    python standin_bench.py --params FILE --samples 200 --out bench.json
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

CONTROLLER_SIDE = "sensor_delay,system_controller,damper_controller"


def scripted_accelerations(n: int, dt: float) -> np.ndarray:
    """(n, 4) m/s^2: a few sines per channel, different per sensor (car-body small, bogies large)."""
    t = dt * np.arange(n)
    amp = np.array([0.3, 0.25, 2.0, 1.8])
    f1, f2 = np.array([1.1, 1.3, 7.0, 7.5]), np.array([5.0, 4.0, 31.0, 27.0])
    return amp * (np.sin(2 * np.pi * f1 * t[:, None]) + 0.3 * np.sin(2 * np.pi * f2 * t[:, None] + 0.5))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--params", required=True)
    ap.add_argument("--controller", default="test-linear")
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--out", required=True)
    ap.add_argument("--railmr", default=os.path.join(os.path.dirname(sys.executable), "railmr"))
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    launch = subprocess.Popen([args.railmr, "launch", "--params", args.params, "--controller", args.controller,
                               "--mode", "realtime", "--nodes", CONTROLLER_SIDE, "--quiet-nodes", "--ready-timeout", "120"],
                              stderr=subprocess.PIPE, text=True)
    from railmr_msgs_py.process import PipeReader, interrupt
    launch_log = PipeReader(launch.stderr)          # read while it runs: a full pipe would stop the nodes
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import String

    from railmr_msgs_py import topics as T
    from railmr_msgs_py.convert import ImuWriter, current_values

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("standin_bench", start_parameter_services=False)
    ready: set[str] = set()
    node.create_subscription(String, T.READY.name, lambda m: ready.add(m.data.split()[0]), T.ready_sub_qos())
    qos = T.qos(T.DATA)
    pubs = [node.create_publisher(t.msg, t.name, qos) for t in T.ACCEL_TOPICS]
    writers = [ImuWriter(t.frame_id) for t in T.ACCEL_TOPICS]
    got: dict[int, list[float]] = {}
    recv_ns: dict[int, int] = {}

    def on_current(msg):
        ns, cur = current_values(msg)
        got[ns] = cur.tolist()
        recv_ns[ns] = time.time_ns()
    sub = node.create_subscription(T.CURRENT_COMMAND.msg, T.CURRENT_COMMAND.name, on_current, qos)
    ex = EventsExecutor()
    ex.add_node(node)
    result = {"ok": False}
    try:
        deadline = time.monotonic() + 150
        want = set(CONTROLLER_SIDE.split(","))
        while not (want <= ready and all(p.get_subscription_count() >= 1 for p in pubs)
                   and sub.get_publisher_count() >= 1):
            ex.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline or launch.poll() is not None:
                raise RuntimeError(f"graph not ready: {sorted(want - ready)}")
        dt_ns = 1_000_000
        acc = scripted_accelerations(args.samples, dt_ns * 1e-9)
        t0 = (time.time_ns() // dt_ns) * dt_ns
        stamps, latency = [], []
        for k in range(args.samples):
            ns = t0 + k * dt_ns
            sent = time.time_ns()
            for i in range(4):
                pubs[i].publish(writers[i].fill(ns, acc[k, i]))
            end = time.monotonic() + 10
            while ns not in got:
                ex.spin_once(timeout_sec=0.01)
                if time.monotonic() > end:
                    raise RuntimeError(f"no current command for sample {k}")
            stamps.append(ns)
            latency.append((recv_ns[ns] - sent) * 1e-9)
        result = {"ok": True, "stamps": stamps, "accelerations": acc.tolist(),
                  "currents": [got[s] for s in stamps], "latency_s": latency}
    except RuntimeError as exc:
        result = {"ok": False, "error": str(exc)}
    finally:
        ex.remove_node(node)
        node.destroy_node()
        rclpy.shutdown()
        result["launch_rc"], result["launch_stderr"] = interrupt(launch, 30), launch_log.text()
        with open(args.out, "w") as fh:
            json.dump(result, fh)
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
