"""The routine period of :class:`railmr_controller.sensor_monitor.SensorMonitor`, compiled (issue 16).

In the real-time loop the monitor runs every period; its Python reference costs ~60-100 µs a period on
the 2-core machines here (measured: a 6 s real-time ``hinf`` run had 30 % deadline misses with the
monitor against 12 % without, same machine, same minute). :func:`routine_step` does the common case,
every sensor present and plausible, no sensor faulty, armed, nothing settling, in one compiled call:
the same arithmetic as the reference in the same order. It returns False *without changing anything*
when the sample is not routine (a missing or flat sample, an innovation candidate); the reference then
handles it.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def routine_step(v, yp, last, flat, miss_run, var, mean, hits, clean, hold, z_out, jump_run, cfg, icfg):
    """``cfg`` = (z, z_jump, mean_z, alpha, beta, sigma_floor, isolated_others_z), ``icfg`` = (hits,
    flat_samples, n_probation + n_recover, z_jump_samples). Returns True if the sample was routine (state
    updated)."""
    z_th, z_jump, mean_z, alpha, beta, floor = cfg[0], cfg[1], cfg[2], cfg[3], cfg[4], cfg[5]
    iso_z = cfg[6]
    n_hits_needed, flat_samples, n_hold_reset, jump_needed = icfg[0], icfg[1], icfg[2], icfg[3]
    n = v.shape[0]
    zs = np.empty(n)
    r = np.empty(n)
    new_mean = np.empty(n)
    new_flat = np.empty(n, dtype=np.int64)
    new_jump = np.empty(n, dtype=np.int64)
    any_hit = False
    for i in range(n):
        if not math.isfinite(v[i]):
            return False
        new_flat[i] = flat[i] + 1 if v[i] == last[i] else 1
        if new_flat[i] >= flat_samples:
            return False
        r[i] = v[i] - yp[i]
        sd = math.sqrt(max(var[i], floor * floor))
        zs[i] = r[i] / sd
    finite = True
    for i in range(n):
        if not math.isfinite(zs[i]):
            finite = False
    for i in range(n):
        new_mean[i] = beta * mean[i] + (1.0 - beta) * zs[i] if finite else mean[i]
        z = abs(zs[i])
        hit = z > z_th
        if hit:
            any_hit = True
        c = 1 if hit else 0
        for j in range(1, hits.shape[1]):
            c += hits[i, j]
        new_jump[i] = jump_run[i] + 1 if z > z_jump else 0
        if c >= n_hits_needed or abs(new_mean[i]) > mean_z or new_jump[i] >= jump_needed:
            return False
        if hit and iso_z > 0.0:                  # alone beyond z while the others stay low: a candidate
            alone = True
            for j in range(n):
                if j != i and abs(zs[j]) >= iso_z:
                    alone = False
            if alone:
                return False
    # routine: commit
    for i in range(n):
        flat[i] = new_flat[i]
        last[i] = v[i]
        miss_run[i] = 0
        mean[i] = new_mean[i]
        z_out[i] = abs(zs[i])
        for j in range(hits.shape[1] - 1):
            hits[i, j] = hits[i, j + 1]
        hits[i, hits.shape[1] - 1] = abs(zs[i]) > z_th
        jump_run[i] = new_jump[i]
        clean[i] += 1
        if clean[i] > n_hold_reset:
            hold[i] = 1
    if not any_hit:
        for i in range(n):
            var[i] = alpha * var[i] + (1.0 - alpha) * r[i] * r[i]
    return True


@njit(cache=True)
def predict_accelerometers(ob, x, st, fobs, out):
    """The observer's prediction of this period's accelerometers, before their update:
    ``Cy (Phi x + GF f) + DF f`` with ``f`` its damper-model force (``st[fobs:fobs + 2]``)."""
    Phi, GF, Cy, DF = ob[0], ob[1], ob[2], ob[3]
    f = st[fobs:fobs + 2].copy()
    out[:] = np.dot(Cy, np.dot(Phi, x) + np.dot(GF, f)) + np.dot(DF, f)


@njit(cache=True)
def detection_predict(ob, x, f, xp, yp):
    """The monitor's detection observer (a filter beside the control observer, see
    :class:`railmr_loop.fault_tolerance.MonitoredShapingController`), its prior: ``xp = Phi x + GF f``,
    ``yp = Cy xp + DF f``; ``ob`` = (Phi, GF, Cy, DF)."""
    Phi, GF, Cy, DF = ob[0], ob[1], ob[2], ob[3]
    xp[:] = np.dot(Phi, x) + np.dot(GF, f)
    yp[:] = np.dot(Cy, xp) + np.dot(DF, f)


@njit(cache=True)
def detection_update(L, xp, y, yp, excluded, x):
    """Its correction: ``x = xp + L (y - yp)``, the excluded sensors' innovations zero (their columns of the
    reduced gain ``L`` are zero as well)."""
    r = np.zeros(y.shape[0])
    for i in range(y.shape[0]):
        if not excluded[i]:
            r[i] = y[i] - yp[i]
    x[:] = xp + np.dot(L, r)
