"""Helpers for the recording tests: processes on loopback DDS, /dev/shm clean-up, shared bags."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
VENV_BIN = Path(sys.executable).parent
PY = sys.executable


def ros_env(domain: int) -> dict:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("AMENT_PREFIX_PATH", str(Path(sys.prefix)))
    env["PYTHONUNBUFFERED"] = "1"
    return env


def exe(name: str) -> str:
    p = VENV_BIN / name
    return str(p) if p.exists() else name


def _shm_entries() -> set[str]:
    try:
        return set(os.listdir("/dev/shm"))
    except OSError:
        return set()


def _mapped_shm() -> set[str]:
    used = set()
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/maps") as fh:
                for line in fh:
                    if "/dev/shm/" in line:
                        used.add(line.rsplit("/dev/shm/", 1)[1].strip())
        except OSError:
            continue
    return used


def cleanup_shm(before: set[str]) -> int:
    """Remove Fast DDS shared-memory files that appeared since ``before`` and no process maps
    (what a SIGKILLed participant leaves behind). Port files are left alone."""
    used = _mapped_shm()
    n = 0
    for name in _shm_entries() - before:
        if "fastrtps" not in name or "port" in name or name in used:
            continue
        try:
            os.unlink(f"/dev/shm/{name}")
            n += 1
        except OSError:
            pass
    return n


@pytest.fixture
def shm_guard():
    before = _shm_entries()
    yield
    cleanup_shm(before)


def start_recorder(out: Path, domain: int, *extra_ros: str, roles=("plant", "recorder"), params_file=None):
    cmd = [exe("railmr_recorder"), "-o", str(out), "--ros-args", "-p", "record.flush_period_s:=0.2", *extra_ros]
    if roles:
        cmd += ["-p", f"graph.roles:=[{','.join(roles)}]"]
    if params_file:
        cmd[4:4] = ["--params-file", str(params_file)]
    return subprocess.Popen(cmd, env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def start_fake_plant(n: int, domain: int, *args: str):
    return subprocess.Popen([PY, str(HERE / "fake_plant.py"), str(n), "--wait-role", "recorder", *args],
                            env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stop(proc: subprocess.Popen, sig=signal.SIGINT, wait_s: float = 20.0) -> int:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.wait(wait_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise


def wait_until(cond, timeout_s: float, what: str, poll_s: float = 0.05) -> None:
    """Wait for a condition (a guard against hangs, not a timing assertion)."""
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"gave up waiting for {what} after {timeout_s:g} s")
        time.sleep(poll_s)


def launch(domain: int, *args: str, timeout_s: float = 150.0) -> subprocess.CompletedProcess:
    cmd = [exe("railmr"), "launch", "--quiet-nodes", *args]
    r = subprocess.run(cmd, env=ros_env(domain), capture_output=True, text=True, timeout=timeout_s)
    assert r.returncode == 0, f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr[-3000:]}"
    return r


# ------------------------------------------------------------------ graph runs shared by modules

GRAPH_DOMAIN = 53
#: short lock-step runs: 0.1 s warm-up + 0.5 s at 1 kHz = 600 samples
SHORT = ["--duration", "0.5", "--set", "simulation.warmup_s:=0.1"]
N_SHORT = 600


@pytest.fixture(scope="session")
def graph_bags(tmp_path_factory):
    """A semi-active (test-linear chain) and a passive lock-step run, each recorded by
    ``railmr launch --record``; also the launcher's own result JSON of each run."""
    d = tmp_path_factory.mktemp("graph_bags")
    out = {}
    before = _shm_entries()
    for name, ctrl in (("semi", "test-linear"), ("passive", "passive")):
        bag = d / name
        js = d / f"{name}.json"
        npz = d / f"{name}.npz"
        r = launch(GRAPH_DOMAIN, "--controller", ctrl, *SHORT, "--record", str(bag), "--json", str(js),
                   "--npz", str(npz))
        out[name] = (bag, js, r.stderr)
        out[name + "_npz"] = npz
    cleanup_shm(before)
    return out
