"""Isolation of the ROS test subprocesses, shared by tests/graph and tests/reliability.

Every ROS process runs in a fresh network namespace (loopback only) with a private /dev/shm
where ``unshare`` works; otherwise on this host's loopback (LOCALHOST discovery) with a
per-module ROS domain and a clean-up of the Fast DDS shared-memory files killed nodes leave.
The pytest process itself never creates a ROS participant.
"""
from __future__ import annotations

import functools
import os
import subprocess
import sys
import zlib
from pathlib import Path

VENV_BIN = Path(sys.executable).parent
RAILMR = str(VENV_BIN / "railmr")
DEFAULT_PARAMS = Path(__file__).resolve().parents[1] / "railmr_ws/src/railmr_msgs_py/railmr_msgs_py/config/railmr.yaml"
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


def ns(cmd) -> list[str]:
    return namespace_prefix() + [str(c) for c in cmd]


def shm_files() -> set[str]:
    try:
        return {f for f in os.listdir("/dev/shm") if "fastrtps" in f or "fast_datasharing" in f}
    except OSError:
        return set()


def in_use(path: str) -> bool:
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


def module_ros_env(module_name: str, domain_base: int):
    """Generator for a module-scoped fixture: the env of one module's ROS subprocesses (own
    domain in ``domain_base .. domain_base + 9``, LOCALHOST), cleaning /dev/shm afterwards
    when there is no private /dev/shm."""
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["ROS_DOMAIN_ID"] = str(domain_base + zlib.crc32(module_name.encode()) % 10)
    env.setdefault("AMENT_PREFIX_PATH", str(Path(sys.prefix)))
    env["PYTHONUNBUFFERED"] = "1"
    before = shm_files()
    yield env
    if not namespace_prefix():            # fallback: remove what our (killed) nodes left behind
        for f in shm_files() - before:
            path = f"/dev/shm/{f}"
            if not in_use(path):
                try:
                    os.unlink(path)
                except OSError:
                    pass
