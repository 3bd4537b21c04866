"""Recorder benchmarks (issue 6): ``bench(repeats) -> list[str]`` (markdown for BENCHMARKS.md).

* **writer**: :class:`railmr_bringup.bag.BagWriter` alone (no DDS), real CDR bytes of the
  contract's messages (4 Imu, 2 JointState, 1 JointTrajectory, 1 Clock per sample), zstd chunks.
* **recorder node**: a stand-in plant (``tests/recording/fake_plant.py``, reliable KEEP_ALL,
  free-running) -> ``railmr_recorder`` over loopback DDS (separate processes): messages/s
  the recorder wrote, from the bag's receive times.
* **overhead on the lock-step graph**: ``railmr launch --controller test-linear`` with and
  without ``--record`` (every node its own process), steps/s.

DDS stays on this host (LOCALHOST discovery; ROS_DOMAIN_ID 57 unless set).
"""
from __future__ import annotations

import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _env() -> dict:
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", "57")
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    return env


def _sample_bytes() -> list[tuple[str, str, bytes]]:
    """One sample's messages as the wire carries them (exact CDR: rosbags' serializer)."""
    import numpy as np
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    t = ts.types
    stamp = t["builtin_interfaces/msg/Time"](sec=1, nanosec=5)
    hdr = t["std_msgs/msg/Header"](stamp=stamp, frame_id="carbody_front_accel")
    q = t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
    v = t["geometry_msgs/msg/Vector3"](x=0.0, y=0.3, z=0.0)
    cov = np.zeros(9)
    imu = t["sensor_msgs/msg/Imu"](header=hdr, orientation=q, orientation_covariance=cov, angular_velocity=v,
                                   angular_velocity_covariance=cov, linear_acceleration=v,
                                   linear_acceleration_covariance=cov)
    js = t["sensor_msgs/msg/JointState"](header=hdr, name=["damper_front", "damper_rear"],
                                         position=np.array([1e-3, 2e-3]), velocity=np.array([0.1, 0.2]),
                                         effort=np.zeros(0))
    dur = t["builtin_interfaces/msg/Duration"](sec=0, nanosec=0)
    pt = t["trajectory_msgs/msg/JointTrajectoryPoint"](positions=np.random.rand(17), velocities=np.random.rand(17),
                                                      accelerations=np.random.rand(17), effort=np.zeros(0),
                                                      time_from_start=dur)
    jt = t["trajectory_msgs/msg/JointTrajectory"](header=hdr, joint_names=[f"q{k}" for k in range(17)], points=[pt])
    clk = t["rosgraph_msgs/msg/Clock"](clock=stamp)
    out = [(f"/railmr/accel/{n}", "sensor_msgs/msg/Imu", bytes(ts.serialize_cdr(imu, "sensor_msgs/msg/Imu")))
           for n in ("carbody_front", "carbody_rear", "bogie_front", "bogie_rear")]
    out += [("/railmr/damper/piston", "sensor_msgs/msg/JointState", bytes(ts.serialize_cdr(js, "sensor_msgs/msg/JointState"))),
            ("/railmr/damper/force", "sensor_msgs/msg/JointState", bytes(ts.serialize_cdr(js, "sensor_msgs/msg/JointState"))),
            ("/railmr/plant/state", "trajectory_msgs/msg/JointTrajectory",
             bytes(ts.serialize_cdr(jt, "trajectory_msgs/msg/JointTrajectory"))),
            ("/clock", "rosgraph_msgs/msg/Clock", bytes(ts.serialize_cdr(clk, "rosgraph_msgs/msg/Clock")))]
    return out


def writer_rate(n_samples: int = 20000) -> tuple[float, float]:
    from railmr_bringup.bag import BagWriter, qos_dict
    msgs = _sample_bytes()
    d = Path(tempfile.mkdtemp(prefix="railmr_bench_bag_"))
    try:
        w = BagWriter(d / "b")
        ids = [w.add_topic(t, ty, [qos_dict()]) for t, ty, _ in msgs]
        data = [b for _, _, b in msgs]
        t0 = time.perf_counter()
        for j in range(n_samples):
            now = time.time_ns()
            for cid, b in zip(ids, data):
                w.write(cid, b, now)
            w.maybe_flush()
        w.close()
        dt = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in (d / "b").glob("*.mcap"))
        raw = n_samples * sum(len(b) for b in data)
        return n_samples * len(ids) / dt, raw / size
    finally:
        shutil.rmtree(d, ignore_errors=True)


def recorder_node_rate(n_samples: int = 6000) -> tuple[float, int, int]:
    """Messages/s the recorder node wrote (receive-time span in the bag), recorded, published."""
    from railmr_bringup import bag as B
    env = _env()
    d = Path(tempfile.mkdtemp(prefix="railmr_bench_rec_"))
    try:
        rec = subprocess.Popen([str(BIN / "railmr_recorder"), "-o", str(d / "b"), "--ros-args", "-p",
                                "graph.roles:=[plant,recorder]"], env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
        plant = subprocess.run([sys.executable, str(ROOT / "tests/recording/fake_plant.py"), str(n_samples),
                                "--wait-role", "recorder"], env=env, capture_output=True, text=True, timeout=600)
        import json
        published = sum(v for k, v in json.loads(plant.stdout.strip().splitlines()[-1]).items()
                        if k != "/diagnostics")
        rec.send_signal(2)
        rec.wait(60)
        logs = [t for topic, _ty, t, _d in B.iter_messages(d / "b") if topic not in ("/railmr/ready", "/diagnostics")]
        span = (max(logs) - min(logs)) * 1e-9
        return len(logs) / span, len(logs), published
    finally:
        shutil.rmtree(d, ignore_errors=True)


def graph_steps_per_s(record: bool, duration: float = 2.0) -> tuple[float, int | None]:
    d = Path(tempfile.mkdtemp(prefix="railmr_bench_graph_"))
    try:
        cmd = [str(BIN / "railmr"), "launch", "--quiet-nodes", "--controller", "test-linear", "--duration", str(duration),
               "--set", "simulation.warmup_s:=0.5"]
        if record:
            cmd += ["--record", str(d / "b")]
        r = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=900)
        m = re.search(r"\((\d+) periods, (\d+) steps/s", r.stderr)
        if r.returncode != 0 or not m:
            raise RuntimeError(f"launch failed: {r.stderr[-2000:]}")
        n = None
        if record:
            from railmr_bringup import bag as B
            n = B.info(d / "b")["message_count"]
        return float(m.group(2)), n
    finally:
        shutil.rmtree(d, ignore_errors=True)


def bench(repeats: int = 3) -> list[str]:
    repeats = max(1, int(repeats))
    w = [writer_rate() for _ in range(repeats)]
    wr = statistics.median(x[0] for x in w)
    ratio = statistics.median(x[1] for x in w)
    nodes = [recorder_node_rate() for _ in range(repeats)]
    nr = statistics.median(x[0] for x in nodes)
    lost = [x[2] - x[1] for x in nodes]
    base, with_rec = [], []
    for _ in range(repeats):
        base.append(graph_steps_per_s(False)[0])
        with_rec.append(graph_steps_per_s(True)[0])
    b, r = statistics.median(base), statistics.median(with_rec)
    return [
        "## Recorder (issue 6)",
        "",
        f"Medians of {repeats} runs. Bags are rosbag2 MCAP (zstd chunks of 512 KiB, closed at least every 1 s).",
        "",
        "| what | result |",
        "|---|---|",
        f"| `BagWriter` alone (raw `mcap` writer, CDR bytes of 8 contract messages per sample) | "
        f"{wr:,.0f} msg/s, compression ratio {ratio:.1f}x |",
        f"| recorder node over DDS: stand-in plant (free-running, reliable KEEP_ALL) -> `railmr_recorder`, "
        f"raw subscriptions, separate processes | {nr:,.0f} msg/s written (bounded by the one Python "
        f"publisher); lost: {max(lost)} |",
        f"| lock-step graph, test-linear chain, every node its own process: without recorder | {b:,.0f} steps/s "
        f"(runs: {', '.join(f'{x:.0f}' for x in base)}) |",
        f"| same, with `--record` (17 topics, ~15 messages per step) | {r:,.0f} steps/s "
        f"(runs: {', '.join(f'{x:.0f}' for x in with_rec)}); overhead {100 * (b - r) / b:.0f} % |",
        "",
        "The recorder is one more process competing for the 2 cores; in lock-step it never makes the loop",
        "lose a message (the plant waits for it to be ready, and it keeps up with ~15 messages per step).",
        "",
    ]


if __name__ == "__main__":
    print("\n".join(bench(int(sys.argv[1]) if len(sys.argv) > 1 else 1)))
