"""Graph tests: every ROS process runs in a fresh network namespace (loopback only) with a
private /dev/shm where ``unshare`` works; otherwise on this host's loopback with a per-module
ROS domain (41-50) and a clean-up of the Fast DDS shared-memory files the killed nodes leave.

The pytest process itself never creates a ROS participant: everything ROS is a subprocess.
"""
from __future__ import annotations

import functools
import os
import subprocess
import sys
import zlib
from pathlib import Path

import pytest
import yaml

VENV_BIN = Path(sys.executable).parent
RAILMR = str(VENV_BIN / "railmr")
HERE = Path(__file__).parent
DEFAULT_PARAMS = Path(__file__).resolve().parents[2] / "railmr_ws/src/railmr_msgs_py/railmr_msgs_py/config/railmr.yaml"

NS_SCRIPT = 'ip link set lo up && mount -t tmpfs tmpfs /dev/shm && exec "$@"'


@functools.lru_cache(maxsize=1)
def namespace_prefix() -> list[str]:
    """``unshare -n -m`` (new network namespace + private /dev/shm) if it works here, else []."""
    cmd = ["unshare", "-n", "-m", "sh", "-c", NS_SCRIPT, "sh", "true"]
    try:
        ok = subprocess.run(cmd, capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        ok = False
    return ["unshare", "-n", "-m", "sh", "-c", NS_SCRIPT, "sh"] if ok else []


def _shm_files() -> set[str]:
    try:
        return {f for f in os.listdir("/dev/shm") if "fastrtps" in f or "fast_datasharing" in f}
    except OSError:
        return set()


def _in_use(path: str) -> bool:
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/maps") as fh:
                if path in fh.read():
                    return True
            for fd in os.listdir(f"/proc/{pid}/fd"):
                if os.readlink(f"/proc/{pid}/fd/{fd}") == path:
                    return True
        except OSError:
            continue
    return False


@pytest.fixture(scope="module")
def ros_env(request):
    """Environment for the ROS subprocesses of one test module (own domain in 41-50)."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = env.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["ROS_DOMAIN_ID"] = str(41 + zlib.crc32(request.module.__name__.encode()) % 10)
    env["PYTHONUNBUFFERED"] = "1"
    before = _shm_files()
    yield env
    if not namespace_prefix():          # fallback: remove what our (dead) nodes left behind
        for f in _shm_files() - before:
            path = f"/dev/shm/{f}"
            if not _in_use(path):
                try:
                    os.unlink(path)
                except OSError:
                    pass


@pytest.fixture(scope="module")
def params_file(tmp_path_factory):
    """The shipped parameters with a short warm-up (10 periods: exercises the stamp offset)."""
    doc = yaml.safe_load(DEFAULT_PARAMS.read_text())
    doc["/**"]["ros__parameters"]["simulation"]["warmup_s"] = 0.01
    path = tmp_path_factory.mktemp("params") / "railmr_test.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def ns(cmd: list[str]) -> list[str]:
    return namespace_prefix() + [str(c) for c in cmd]
