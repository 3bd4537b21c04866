"""``envelope_study bands`` (issue 14, docs/controller.md "200 km/h"): the car-body accelerations' power per frequency
band, checked against known signals and against the runs' own RMS (Parseval)."""
from __future__ import annotations

import numpy as np

from railmr_bringup.envelope_study import BANDS, band_powers, bands_study
from railmr_loop.batch import Job, run_batch
from railmr_loop.params import load_params
from railmr_loop.results import CARBODY, metrics

DT = 1e-3


def test_a_sinusoid_puts_its_power_into_its_band():
    t = np.arange(20_000) * DT
    amps, freqs = (0.3, 0.05, 0.01), (1.5, 4.0, 12.0)           # bands 1-2, 3-5, > 10 Hz
    sig = np.column_stack([a * np.sin(2 * np.pi * f * t + 0.3) for a, f in zip(amps, freqs)])
    pw = band_powers(sig, DT)
    assert pw.shape == (len(BANDS), 3)
    for col, (a, f) in enumerate(zip(amps, freqs)):
        k = next(i for i, (lo, hi) in enumerate(BANDS) if lo <= f < hi)
        assert abs(pw[k, col] - a * a / 2) < 0.01 * a * a / 2      # the sinusoid's mean square, within 1 %
        assert np.delete(pw[:, col], k).sum() < 0.01 * pw[k, col]   # leakage into the other bands


def test_white_noise_band_powers_sum_to_its_variance():
    x = np.random.default_rng(7).normal(0.0, 0.2, size=(600_000, 2))
    pw = band_powers(x, DT)
    assert np.allclose(pw.sum(axis=0), x.var(axis=0), rtol=0.03)
    widths = np.array([min(hi, 500.0) - lo for lo, hi in BANDS])   # flat PSD: power in proportion to the width
    assert np.allclose(pw[:, 0] / pw[:, 0].sum(), widths / widths.sum(), rtol=0.15)


def test_bands_of_a_run_sum_to_its_rms_squared():
    """The study's passive, 0 A and ``hinf`` runs (60 s, so that Welch's estimate has settled): the band powers of each car-body axis add up to the
    square of that run's RMS from ``railmr_loop.results.metrics`` (an independent time-domain computation)."""
    p = load_params(overrides={"simulation.duration_s": 60.0})
    res = bands_study(p, 250.0, [3], ["hinf"])
    assert set(res) == {"passive", "constant-0A", "hinf"}
    q = p.with_overrides({"simulation.speed_kmh": 250.0})
    for chain in res:
        rms = run_batch([Job(chain, q, 3)], workers=1, reduce=_rms)[0]
        for k, axis in enumerate(CARBODY):
            assert abs(res[chain][:, k].sum() - rms[axis] ** 2) < 0.05 * rms[axis] ** 2, (chain, axis)


def _rms(job, result):
    return metrics(result.accelerations)["rms"]
