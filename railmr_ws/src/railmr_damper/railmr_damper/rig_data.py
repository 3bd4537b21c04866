"""Damper test-rig data: the CSV format, reading, and synthetic rig tests (section 3.1).

The paper's test programme (MTS809 rig): sine displacement at 1 Hz with 15, 20, 25 mm
amplitude and at 2 Hz with 10, 15, 20 mm, each at constant currents 0 to 1.2 A in
0.2 A steps (42 tests); force and displacement are recorded, "the velocity is obtained
by differentiating the displacement".

CSV format (one test at constant current per file; a folder of such files is a data
set). A header row names the columns; the unit is the name's suffix:

=================  ==================================  ==========================
column             accepted names                      unit
=================  ==================================  ==========================
time               ``time_s`` (or ``time``)             s
displacement       ``displacement_m`` (or              m (``_mm``: mm)
                   ``displacement``), ``displacement_mm``
force              ``force_n`` (or ``force``),         N (``_kn``: kN)
                   ``force_kn``
current            ``current_a`` (or ``current``)      A
=================  ==================================  ==========================

Extra columns are ignored; lines starting with ``#`` are comments. Samples must be
uniformly spaced in time and the displacement must contain at least one complete
cycle (two upward crossings of its mean). numpy only.
"""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from railmr_msgs_py.errors import RailmrUserError

from .bouc_wen import BoucWenParams, simulate

#: (frequency Hz, amplitude m) of the paper's sine tests.
PAPER_SINE_TESTS = ((1.0, 0.015), (1.0, 0.020), (1.0, 0.025), (2.0, 0.010), (2.0, 0.015), (2.0, 0.020))
#: The paper's currents, A.
PAPER_CURRENTS = tuple(round(0.2 * k, 1) for k in range(7))

_COLUMNS = {
    "time": {"time_s": 1.0, "time": 1.0},
    "displacement": {"displacement_m": 1.0, "displacement": 1.0, "displacement_mm": 1e-3},
    "force": {"force_n": 1.0, "force": 1.0, "force_kn": 1e3},
    "current": {"current_a": 1.0, "current": 1.0},
}


@dataclass(frozen=True)
class RigRecord:
    """One constant-current rig test, SI."""

    name: str
    time_s: np.ndarray
    displacement_m: np.ndarray
    force_n: np.ndarray
    current_a: float

    @property
    def dt(self) -> float:
        return float(np.median(np.diff(self.time_s)))


def test_name(frequency_hz: float, amplitude_m: float, current_a: float) -> str:
    return f"{frequency_hz:g}hz_{amplitude_m * 1e3:g}mm_{current_a:.1f}a"


def synthetic_rig_tests(params: BoucWenParams, tests=PAPER_SINE_TESTS, currents=PAPER_CURRENTS, *,
                        rate_hz: float = 1000.0, cycles: float = 3.0, force_noise: float = 0.02,
                        displacement_noise_m: float = 1e-5, seed: int = 0) -> list[RigRecord]:
    """Rig tests made with the forward model (eqs 19-23) plus measurement noise.

    Force noise: Gaussian, standard deviation ``force_noise`` x the test's force RMS;
    displacement noise: Gaussian, ``displacement_noise_m``. The forward model is
    simulated at 4x the sampling rate and decimated.
    """
    rng = np.random.default_rng(seed)
    out = []
    for f_hz, amp in tests:
        n = int(round(cycles * rate_hz / f_hz)) + 1
        t = np.arange(n) / rate_hz
        tf = np.arange(4 * (n - 1) + 1) / (4 * rate_hz)
        w = 2 * np.pi * f_hz
        for cur in currents:
            force = simulate(params, tf[1] - tf[0], amp * w * np.cos(w * tf), cur)[::4]
            x = amp * np.sin(w * t)
            rms = np.sqrt(np.mean(force ** 2))
            out.append(RigRecord(name=test_name(f_hz, amp, cur), time_s=t,
                                 displacement_m=x + displacement_noise_m * rng.standard_normal(n),
                                 force_n=force + force_noise * rms * rng.standard_normal(n),
                                 current_a=float(cur)))
    return out


def write_rig_csv(record: RigRecord, path) -> None:
    path = Path(path)
    n = record.time_s.size
    with path.open("w", newline="") as fh:
        fh.write(f"# railmr rig test {record.name}\n")
        w = csv.writer(fh)
        w.writerow(["time_s", "displacement_m", "force_n", "current_a"])
        for k in range(n):
            w.writerow([f"{record.time_s[k]:.6f}", f"{record.displacement_m[k]:.9e}",
                        f"{record.force_n[k]:.6e}", f"{record.current_a:.4f}"])


def read_rig_csv(path) -> RigRecord:
    """Read one rig CSV file (format in the module docstring)."""
    path = Path(path)
    text = "\n".join(line for line in path.read_text().splitlines() if not line.lstrip().startswith("#"))
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        raise RailmrUserError(f"{path}: empty rig data file")
    header = [h.strip().lower() for h in rows[0]]
    cols, scale = {}, {}
    for key, names in _COLUMNS.items():
        found = [h for h in header if h in names]
        if not found:
            raise RailmrUserError(f"{path}: no {key} column (one of {', '.join(names)}); header {header}")
        cols[key], scale[key] = header.index(found[0]), names[found[0]]
    try:
        data = np.array([[float(r[cols[k]]) for k in _COLUMNS] for r in rows[1:] if r], dtype=float)
    except (ValueError, IndexError) as exc:
        raise RailmrUserError(f"{path}: bad number in rig data ({exc})") from exc
    if data.shape[0] < 10 or not np.all(np.isfinite(data)):
        raise RailmrUserError(f"{path}: need at least 10 finite samples")
    t, x, f, cur = (data[:, i] * s for i, s in enumerate(scale.values()))
    dts = np.diff(t)
    if np.any(dts <= 0) or np.ptp(dts) > 1e-3 * np.median(dts) + 1e-9:
        raise RailmrUserError(f"{path}: time must increase with a uniform step")
    if np.ptp(cur) > 0.02:
        raise RailmrUserError(f"{path}: current must be constant within a test (range {np.ptp(cur):.3f} A)")
    return RigRecord(name=path.stem, time_s=t, displacement_m=x, force_n=f, current_a=float(np.mean(cur)))


def load_rig_data(path) -> list[RigRecord]:
    """One CSV file, or every ``*.csv`` in a folder (sorted by name)."""
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("*.csv"))
        if not files:
            raise RailmrUserError(f"{path}: no .csv rig data files")
        return [read_rig_csv(f) for f in files]
    if not path.is_file():
        raise RailmrUserError(f"rig data not found: {path}")
    return [read_rig_csv(path)]


def write_rig_folder(records, folder) -> list[Path]:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for r in records:
        p = folder / f"{r.name}.csv"
        write_rig_csv(r, p)
        paths.append(p)
    return paths
