"""Shared helpers of the reliability tests (uniquely named: not a ``conftest`` other folders import).

Every ROS process runs in a fresh network namespace (loopback only) with a private /dev/shm
where ``unshare`` works; otherwise on this host's loopback (LOCALHOST discovery) with a
per-module ROS domain in 61-70 and a clean-up of the Fast DDS shared-memory files that
killed nodes leave. The pytest process itself never creates a ROS participant.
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
HERE = Path(__file__).resolve().parent
BENCH = HERE / "reliability_bench.py"
DEFAULT_PARAMS = HERE.parents[1] / "railmr_ws/src/railmr_msgs_py/railmr_msgs_py/config/railmr.yaml"
NS_SCRIPT = 'ip link set lo up && mount -t tmpfs tmpfs /dev/shm && exec "$@"'


@functools.lru_cache(maxsize=1)
def namespace_prefix() -> list[str]:
    cmd = ["unshare", "-n", "-m", "sh", "-c", NS_SCRIPT, "sh", "true"]
    try:
        ok = subprocess.run(cmd, capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        ok = False
    return ["unshare", "-n", "-m", "sh", "-c", NS_SCRIPT, "sh"] if ok else []


def ns(cmd) -> list[str]:
    return namespace_prefix() + [str(c) for c in cmd]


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
    """Environment of one test module's ROS subprocesses (own domain in 61-70, LOCALHOST)."""
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["ROS_DOMAIN_ID"] = str(61 + zlib.crc32(request.module.__name__.encode()) % 10)
    env.setdefault("AMENT_PREFIX_PATH", str(Path(sys.prefix)))
    env["PYTHONUNBUFFERED"] = "1"
    before = _shm_files()
    yield env
    if not namespace_prefix():            # fallback: remove what our (killed) nodes left behind
        for f in _shm_files() - before:
            path = f"/dev/shm/{f}"
            if not _in_use(path):
                try:
                    os.unlink(path)
                except OSError:
                    pass


def write_params(path: Path, **sections) -> Path:
    """The shipped params with a 10-period warm-up and ``sections`` merged in (``{"simulation": {...}}``)."""
    doc = yaml.safe_load(DEFAULT_PARAMS.read_text())
    p = doc["/**"]["ros__parameters"]
    p["simulation"]["warmup_s"] = 0.01
    for name, values in sections.items():
        p.setdefault(name, {}).update(values)
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.fixture(scope="module")
def params_file(tmp_path_factory):
    return write_params(tmp_path_factory.mktemp("params") / "railmr_rel.yaml")


def run_bench(env, scenario: str, params: Path, out: Path, *extra, timeout=240) -> tuple[dict, subprocess.CompletedProcess]:
    import json
    p = subprocess.run(ns([sys.executable, BENCH, scenario, "--params", params, "--out", out, *extra]),
                       env=env, capture_output=True, text=True, timeout=timeout)
    res = json.loads(out.read_text()) if out.exists() else {"ok": False, "error": "no output"}
    return res, p
