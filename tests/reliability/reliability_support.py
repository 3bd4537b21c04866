"""Shared helpers of the reliability tests (uniquely named: not a ``conftest`` other folders import).

Every ROS process runs in a fresh network namespace (loopback only) with a private /dev/shm
where ``unshare`` works; otherwise on this host's loopback (LOCALHOST discovery) with a
per-module ROS domain in 61-70 and a clean-up of the Fast DDS shared-memory files that
killed nodes leave. The pytest process itself never creates a ROS participant.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from ros_isolation import DEFAULT_PARAMS, RAILMR, VENV_BIN, module_ros_env, namespace_prefix, ns  # noqa: F401

HERE = Path(__file__).resolve().parent
BENCH = HERE / "reliability_bench.py"


@pytest.fixture(scope="module")
def ros_env(request):
    """Environment for the ROS subprocesses of one test module (own domain in 61-70)."""
    yield from module_ros_env(request.module.__name__, 61)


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


def launch_lockstep_with_faults(env, tmp_path: Path, params: Path, controller: str, duration_s: float,
                                seed: int, script_text: str) -> tuple[Path, Path, Path]:
    """``railmr launch`` (lock-step, every node its own process) of ``controller`` with the fault script
    ``script_text``, recorded: returns (script file, bag, npz); fails with the launch's stderr."""
    script = tmp_path / "faults.yaml"
    script.write_text(script_text)
    bag, npz = tmp_path / "bag", tmp_path / "run.npz"
    p = subprocess.run(ns([RAILMR, "launch", "--params", params, "--controller", controller, "--duration",
                           duration_s, "--seed", seed, "--faults", script, "--npz", npz, "--record", bag,
                           "--quiet-nodes", "--ready-timeout", 120]),
                       env=env, capture_output=True, text=True, timeout=400)
    assert p.returncode == 0, p.stderr[-3000:]
    return script, bag, npz


def bag_diagnostics(bag: Path) -> tuple[dict[str, set], dict[str, dict]]:
    """Per ``/diagnostics`` status name: every (level, message) it reported, and its last key/values."""
    from railmr_bringup import bag as B
    seen: dict[str, set] = {}
    last: dict[str, dict] = {}
    for _topic, typ, _t, data in B.iter_messages(bag, ["/diagnostics"]):
        for s in B.decode(typ, data).status:
            seen.setdefault(s.name, set()).add((int(s.level[0]), s.message))
            last[s.name] = {kv.key: kv.value for kv in s.values}
    return seen, last


def bag_status_sequence(bag: Path) -> dict[str, list[tuple[float, int, str]]]:
    """Per ``/diagnostics`` status name: its ``(log time s, level, message)`` in the bag's order."""
    from railmr_bringup import bag as B
    out: dict[str, list] = {}
    for _topic, typ, t, data in B.iter_messages(bag, ["/diagnostics"]):
        for s in B.decode(typ, data).status:
            out.setdefault(s.name, []).append((t * 1e-9, int(s.level[0]), s.message))
    return out
