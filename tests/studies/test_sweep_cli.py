"""``railmr sweep`` on the command line: clear one-line errors before anything runs, resume after an interrupt."""
from __future__ import annotations

import json
import signal
import subprocess

import pandas as pd
import pytest
from sweep_support import BIN, Procs, assert_exactly_once, descendants, mini_plan, wait_for

from railmr_bringup.cli import main
from railmr_bringup.sweep import executor as X

RAILMR = str(BIN / "railmr")


def _errors(capsys, argv) -> tuple[int, list[str]]:
    rc = main(argv)
    err = capsys.readouterr().err
    return rc, [ln for ln in err.splitlines() if "error" in ln]


@pytest.mark.parametrize("vary, message", [
    ("damper.forc_scale=0.85,1", "railmr sweep: error: --vary: unknown key 'damper.forc_scale' ('forc_scale' is not "
                                 "in damper; known there: "),
    ("damper.force_scale=0.85,big", "railmr sweep: error: --vary damper.force_scale: needs a number, got 'big'"),
    ("vehicle.lambda_e=0.05,-1", "railmr sweep: error: --vary vehicle.lambda_e=-1: vehicle.lambda_e"),
    ("damper.force_scale", "railmr sweep: error: --vary 'damper.force_scale': expected KEY=V1,V2,..."),
])
def test_a_bad_vary_is_one_clear_line(tmp_path, capsys, vary, message):
    rc, lines = _errors(capsys, ["sweep", "--vary", vary, "--out", str(tmp_path / "o")])
    assert rc == 2 and len(lines) == 1 and lines[0].startswith(message), lines
    assert not (tmp_path / "o").exists()


def test_a_malformed_measured_track_is_found_before_any_task(tmp_path, capsys):
    bad = tmp_path / "track.csv"
    bad.write_text("# a measured track\ndistance_m,alignment_mm,cross_level_mrad\n0,1.0,0.1\n0.25,nan,0.2\n0.5,1,1\n")
    rc, lines = _errors(capsys, ["sweep", "--set", "track.spectrum:=measured", "--set", f"track.measured_file:={bad}",
                                 "--out", str(tmp_path / "o")])
    assert rc == 2 and lines == [f"railmr sweep: error: {bad}, line 4: non-finite value (NaN / inf)"]
    assert not (tmp_path / "o").exists()


def test_an_unreachable_scheduler_is_one_clear_line(tmp_path):
    r = subprocess.run([RAILMR, "sweep", "--scheduler", "tcp://127.0.0.1:1", "--connect-timeout", "2", "--seeds", "1",
                        "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    lines = [ln for ln in r.stderr.splitlines() if "error" in ln]
    assert r.returncode == 2, r.stderr
    assert lines == ["railmr sweep: error: cannot reach the Dask scheduler at tcp://127.0.0.1:1 within 2 s "
                     "(OSError: Timed out trying to connect to tcp://127.0.0.1:1 after 2 s)"], r.stderr
    assert not (tmp_path / "o").exists()                 # nothing written before the scheduler answered


def test_another_sweep_in_out_is_refused(tmp_path, capsys):
    out = tmp_path / "o"
    argv = ["sweep", "--controllers", "passive", "--speeds", "300", "--seeds", "1", "--duration", "1",
            "--set", "simulation.warmup_s:=0.2", "--serial", "--no-report", "--out", str(out)]
    assert main(argv) == 0
    rc, lines = _errors(capsys, [*argv[:6], "2", *argv[7:]])
    assert rc == 2 and lines == [f"railmr sweep: error: {out} holds another sweep (it differs in grid.seeds): rerun "
                                 "with --fresh to discard it, or choose another --out"]
    assert main([*argv[:6], "2", *argv[7:], "--fresh"]) == 0
    assert len(pd.read_parquet(out / "runs.parquet")) == 2


@pytest.mark.slow
def test_resume_after_an_interrupt(tmp_path):
    out = tmp_path / "out"
    logs = tmp_path / "logs"
    logs.mkdir()
    args = ["--controllers", "passive,hinf", "--speeds", "250,300", "--seeds", "6", "--seeds-per-task", "1", "--duration", "5",
            "--set", "simulation.warmup_s:=1", "--workers", "2", "--no-report", "--out", str(out)]
    procs = Procs(logs)
    try:
        first = procs.start("first", [RAILMR, "sweep", *args])
        wait_for(lambda: len(X.part_files(out)) >= 3 or first.poll() is not None, 240, "the first parts")
        procs.track()
        children = descendants(first.pid)
        first.send_signal(signal.SIGINT)
        assert first.wait(timeout=60) == 130, procs.log("first")
        # the embedded cluster was shut down with the client: no worker left behind
        wait_for(lambda: not [c for c in children if c.is_running() and c.status() != "zombie"], 60,
                 "the workers to exit")
        assert "rerun the same command to resume" in procs.log("first")
        before = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in X.part_files(out)}
        plan = mini_plan(controllers=("passive", "hinf"), speeds=(250.0, 300.0), seeds=tuple(range(1, 7)),
                         seeds_per_task=1, duration=5.0)
        assert 3 <= len(before) < len(plan.tasks), "the interrupt came too late to be mid-sweep"
        second = procs.start("second", [RAILMR, "sweep", *args])
        assert second.wait(timeout=300) == 0, procs.log("second")
    finally:
        left = procs.stop()
    assert not left, left
    manifest = json.loads((out / "sweep.json").read_text())
    inv = manifest["invocations"]
    assert len(inv) == 1 and manifest["status"] == "complete"       # the interrupted one did not finish
    assert (inv[0]["tasks_skipped"], inv[0]["tasks_written"]) == (len(before), len(plan.tasks) - len(before))
    after = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in X.part_files(out)}
    assert {k: after[k] for k in before} == before                  # the parts of the first run were reused as they are
    runs = pd.read_parquet(out / "runs.parquet")
    assert_exactly_once(runs, plan)
    assert set(runs["task_key"]) == {X.task_key(t) for t in plan.tasks}
