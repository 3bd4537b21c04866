"""``railmr damper loops`` and ``train-anfis`` (short) through the real CLI."""
import json
import subprocess
import sys


def railmr(*args):
    return subprocess.run([sys.executable, "-m", "railmr_bringup.cli", *args], capture_output=True, text=True)


def test_loops_command(tmp_path):
    js = tmp_path / "loops.json"
    r = railmr("damper", "loops", "--out", str(tmp_path / "figs"), "--json", str(js))
    assert r.returncode == 0, r.stderr[-2000:]
    peaks = json.loads(js.read_text())["peak_force_n"]
    assert set(peaks) == {"1hz_20mm", "2hz_15mm"}
    for test in peaks.values():
        assert list(test) == ["0.0", "0.2", "0.4", "0.6", "0.8", "1.0", "1.2"]
        vals = list(test.values())
        assert all(b > a for a, b in zip(vals, vals[1:]))       # more current, more force
    assert 5e3 < peaks["1hz_20mm"]["1.2"] < 1e4
    assert (tmp_path / "figs" / "damper_loops.png").stat().st_size > 10000
    assert "| 1.2 |" in (tmp_path / "figs" / "damper_peak_forces.md").read_text()


def test_train_anfis_command_short(tmp_path):
    js = tmp_path / "m.json"
    r = railmr("damper", "train-anfis", "--out", str(tmp_path / "m.npz"), "--json", str(js), "--epochs", "2")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "train ANFIS" in r.stderr
    m = json.loads(js.read_text())
    for k in ("check_force_nrmse", "check_current_rmse_a", "train_force_nrmse", "train_current_rmse_a"):
        assert 0 < m[k] < 1
    from railmr_damper.anfis import load_anfis
    assert load_anfis(tmp_path / "m.npz").n_rules == 32


def test_damper_help_lists_the_subcommands():
    r = railmr("damper", "--help")
    assert r.returncode == 0
    for sub in ("loops", "identify", "train-anfis"):
        assert sub in r.stdout
