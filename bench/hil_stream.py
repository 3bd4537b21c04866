"""A streaming HIL bench: a virtual vehicle and dampers on a 1 kHz wall clock against the controller side.

Like a test bench with a DAQ, it does not wait for the controller: every 1 ms tick it takes sample k
of its own vehicle (railmr's plant model and Bouc-Wen dampers, in this process: the "hardware"),
publishes the four accelerometers stamped with the tick's ROS time, and applies to the dampers the
current command the contract says acts at step k (README "Connecting real hardware", timing diagram):
the command stamped ``k - d_a`` (``loop.actuation_delay_s``; the bench plays the virtual damper's
driver and its delay), or, with ``--delay-at damper_controller``, the command stamped ``k`` (the
controller side then held it for the actuation delay). A command that has not arrived by its step
is replaced by the one held (counted ``late``). The controller side (``railmr launch --mode
realtime --nodes sensor_delay,system_controller,damper_controller``) is started as a child process.

Writes JSON: samples sent, commands received, answered in time (before the step they act at),
sample-to-command latency percentiles (the command's arrival minus the sample's publication, wall
clock), tick lateness, the car-body RMS of the run and of a passive run of the same vehicle and
track (and so the reductions), the controller side's last ``/diagnostics`` before the stream stops (the sensor
monitor's events, the damper controller's watchdog trips), and the launch's log.

    python bench/hil_stream.py --controller hinf --seconds 10 --out out/hil.json [--compose]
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


def _percentiles(x) -> dict:
    a = np.asarray(x, dtype=float)
    if a.size == 0:
        return {}
    return {"n": int(a.size), "p50_ms": float(np.percentile(a, 50) * 1e3), "p99_ms": float(np.percentile(a, 99) * 1e3),
            "max_ms": float(a.max() * 1e3), "mean_ms": float(a.mean() * 1e3)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default=None)
    ap.add_argument("--controller", default="hinf")
    ap.add_argument("--seconds", type=float, default=10.0, help="streamed time (after a 2 s run-in)")
    ap.add_argument("--run-in", type=float, default=2.0, help="seconds streamed before the measurement")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--compose", action="store_true", help="the controller side in one process")
    ap.add_argument("--delay-at", choices=("mr_damper", "damper_controller"), default="mr_damper")
    ap.add_argument("--fifo", type=int, default=None,
                    help="SCHED_FIFO priority of the bench's loop (0: off; default 60 where allowed: above the "
                         "controller side's 49, as a DAQ loop would run)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--railmr", default=os.path.join(os.path.dirname(sys.executable), "railmr"))
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    from railmr_loop.chains import build_chain
    from railmr_loop.engine import run
    from railmr_loop.kernels.components import warm_up
    from railmr_loop.params import load_params
    from railmr_msgs_py.process import PipeReader, interrupt, limit_blas_threads
    from railmr_plant.plant import Plant
    limit_blas_threads()
    overrides = {"simulation.seed": args.seed, "loop.actuation_delay_at": args.delay_at,
                 "simulation.warmup_s": 0.0, "simulation.duration_s": args.run_in + args.seconds}
    params = load_params(args.params, overrides)
    chain = build_chain(args.controller, params)
    dampers = chain.actuator                              # the bench's "hardware" dampers
    # compiled kernels load on their first call (the dampers' 209 ms measured): now, as a node does before it is
    # ready, not in the stream's first tick (it made every streaming run start with a 0.3 s gap: the controller
    # side's fail-safe, 4 monitor events)
    if chain.info.get("kernels"):
        warm_up(chain)
    plant = Plant(params.plant, semi_active=True, seed=args.seed)
    dt_ns = int(round(params.control_period_s * 1e9))
    _, d_a = params.delay_steps()
    act_lag = d_a if args.delay_at == "mr_damper" else 0   # steps between a command's stamp and its step

    cmd = [args.railmr, "launch", "--controller", args.controller, "--mode", "realtime", "--nodes", CONTROLLER_SIDE,
           "--quiet-nodes", "--ready-timeout", "120", "--set", f"loop.actuation_delay_at:={args.delay_at}",
           "--set", "simulation.warmup_s:=0.0"]
    if args.params:
        cmd += ["--params", args.params]
    if args.compose:
        cmd.append("--compose")
    launch = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    launch_log = PipeReader(launch.stderr)                # read while it runs: a full pipe would stop the nodes

    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import String

    from railmr_msgs_py import topics as T
    from railmr_msgs_py.cdr import ImuEncoder, SpeedEncoder, decode_current

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("hil_stream_bench", start_parameter_services=False)
    ready: set[str] = set()
    node.create_subscription(String, T.READY.name, lambda m: ready.add(m.data.split()[0]), T.ready_sub_qos())
    qos = T.qos(T.DATA)
    pubs = [node.create_publisher(t.msg, t.name, qos) for t in T.ACCEL_TOPICS]
    encoders = [ImuEncoder(t.frame_id) for t in T.ACCEL_TOPICS]
    # the vehicle speed of every sample (a speed-scheduled chain takes it as an input, issue 14)
    speed_pub = node.create_publisher(T.VEHICLE_SPEED.msg, T.VEHICLE_SPEED.name, qos)
    speed_enc = SpeedEncoder(T.VEHICLE_SPEED.frame_id)
    # the commands by step, preallocated: a DAQ loop must not allocate as it goes. (They were dicts keyed by stamp:
    # each dict's resize at 2/3 of its table, 349,525 entries, stalled the bench 37 ms at the same step of every
    # 600 s run; the commands of the catch-up burst after it came late, the bench held its current 21 steps,
    # and the controller side's monitor took the force it had not expected for a jump on one accelerometer.)
    n_steps = plant.n_steps
    command_current = np.zeros((n_steps, 2))
    arrival = np.zeros(n_steps, dtype=np.int64)          # monotonic ns of the command stamped at that step; 0: none
    stream_t0 = [None]                                   # the stamp of step 0, set when the stream starts

    def on_current(data: bytes) -> None:
        ns, cur = decode_current(data)
        if stream_t0[0] is None:
            return
        k, off = divmod(ns - stream_t0[0], dt_ns)
        if off == 0 and 0 <= k < n_steps:
            command_current[k] = cur
            arrival[k] = time.monotonic_ns()
    sub = node.create_subscription(T.CURRENT_COMMAND.msg, T.CURRENT_COMMAND.name, on_current, qos, raw=True)
    # the controller side's own view (its /diagnostics): the sensor monitor's events and the watchdogs' trips
    from diagnostic_msgs.msg import DiagnosticArray
    diagnostics: dict[str, dict] = {}

    def on_diag(msg) -> None:
        for st in msg.status:
            diagnostics[st.name] = {kv.key: kv.value for kv in st.values} | {"_level": int(st.level[0]),
                                                                              "_message": st.message}
    node.create_subscription(DiagnosticArray, T.DIAGNOSTICS.name, on_diag, T.qos(T.DIAG))
    ex = EventsExecutor()
    ex.add_node(node)
    result: dict = {"ok": False, "controller": args.controller, "compose": args.compose, "delay_at": args.delay_at}
    try:
        deadline = time.monotonic() + 150
        want = set(CONTROLLER_SIDE.split(","))
        while not (want <= ready and all(p.get_subscription_count() >= 1 for p in pubs)
                   and sub.get_publisher_count() >= 1):
            ex.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline or launch.poll() is not None:
                raise RuntimeError(f"controller side not ready: {sorted(want - ready)}")
        fifo = args.fifo if args.fifo is not None else (60 if os.geteuid() == 0 else 0)
        if fifo:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo))
        result["bench_fifo"] = fifo
        n = n_steps
        n_in = int(round(args.run_in / params.control_period_s))
        sent_mono = np.zeros(n, dtype=np.int64)
        late = 0
        lateness = np.zeros(n)
        current = np.full(2, params.damper.current_min_a)
        acc_rec = np.zeros((n, 17))
        t0_ros = (node.get_clock().now().nanoseconds // dt_ns + 5) * dt_ns
        t0_mono = time.monotonic_ns() + 5 * dt_ns
        stream_t0[0] = t0_ros
        late_steps: list = []                             # steps whose command had not come (held instead)
        slow_ticks: list = []                             # the bench's own ticks more than 2 ms late
        for k in range(n):
            tick = t0_mono + k * dt_ns
            while True:                                   # wait for the tick, serving DDS meanwhile
                now = time.monotonic_ns()
                if now >= tick:
                    break
                ex.spin_once(timeout_sec=max(tick - now - 200_000, 0) * 1e-9)
            lateness[k] = (time.monotonic_ns() - tick) * 1e-9
            if lateness[k] > 2e-3:
                slow_ticks.append((k, round(lateness[k] * 1e3, 2)))
            out = plant.outputs()
            ns = t0_ros + k * dt_ns
            for i in range(4):
                pubs[i].publish(encoders[i].encode(ns, float(out.accelerometers[i])))
            speed_pub.publish(speed_enc.encode(ns, plant.speed_m_s))
            sent_mono[k] = time.monotonic_ns()
            acc_rec[k] = out.accelerations
            if k >= act_lag:                             # the command that acts at this step
                if not arrival[k - act_lag]:
                    late += 1 if k >= n_in else 0
                    late_steps.append(k)
                else:
                    current = command_current[k - act_lag]
            force = dampers.step(out.piston_displacement_m, out.piston_velocity_m_s, current)
            plant.step(force)
        # where the stream was not clean (the first 2,000 / 500): to set beside the monitor's events' times
        result["late_command_steps"] = late_steps[:2000]
        result["bench_slow_ticks"] = slow_ticks[:500]
        end = time.monotonic() + 0.5
        at_end = {k: dict(v) for k, v in diagnostics.items()}     # before the watchdogs see the stream stop
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        sc, dc = at_end.get("railmr/system_controller", {}), at_end.get("railmr/damper_controller", {})
        result["monitor"] = {"event_count": int(sc.get("monitor_event_count", 0) or 0),
                             "events": sc.get("monitor_events", ""), "failsafe": sc.get("monitor_failsafe"),
                             "late_samples": sc.get("late_samples"),
                             "damper_controller_watchdog_trips": int(dc.get("watchdog_trips", 0) or 0),
                             "failsafe_commands": int(dc.get("failsafe_commands", 0) or 0)}
        result["controller_side_diagnostics"] = at_end
        meas = slice(n_in, n)
        got = arrival > 0
        lat = (arrival[n_in:][got[n_in:]] - sent_mono[n_in:][got[n_in:]]) * 1e-9
        ks = np.arange(n_in, n - act_lag)
        answered_in_time = int(np.sum(got[ks] & (arrival[ks] <= t0_mono + (ks + act_lag) * dt_ns)))
        passive = run(params.plant, build_chain("passive", params), seed=args.seed).accelerations[meas]
        engine = run(params.plant, build_chain(args.controller, params), seed=args.seed).accelerations[meas]
        rms = np.sqrt(np.mean(acc_rec[meas] ** 2, axis=0))
        rms_p = np.sqrt(np.mean(passive ** 2, axis=0))
        rms_e = np.sqrt(np.mean(engine ** 2, axis=0))
        result["engine_reduction_pct"] = (100 * (rms_p[:3] - rms_e[:3]) / rms_p[:3]).tolist()
        result.update(ok=True, samples=int(n - n_in), commands=int(got[meas].sum()),
                      answered_in_time_fraction=answered_in_time / max(n - n_in - act_lag, 1),
                      commands_late=int(late), latency=_percentiles(lat), tick_lateness=_percentiles(lateness[n_in:]),
                      run_in_tick_lateness=_percentiles(lateness[:n_in]),
                      first_ticks_lateness_ms=[round(float(x) * 1e3, 3) for x in lateness[:10]],
                      carbody_rms=rms[:3].tolist(), passive_carbody_rms=rms_p[:3].tolist(),
                      reduction_pct=(100 * (rms_p[:3] - rms[:3]) / rms_p[:3]).tolist())
    except RuntimeError as exc:
        result["error"] = str(exc)
    finally:
        ex.remove_node(node)
        node.destroy_node()
        rclpy.shutdown()
        result["launch_rc"], result["launch_stderr"] = interrupt(launch, 30), launch_log.text()[-4000:]
        with open(args.out, "w") as fh:
            json.dump(result, fh, indent=1)
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
