"""Many seeds of one observer chain in one compiled loop: :func:`run` of :mod:`.observer_chain` batched.

Studies run the same chain and parameters over many seeds (``railmr compare``, ``sim --seeds N``,
sweeps). Run one seed at a time, every period is a string of matrix-vector products on 34- to
58-state vectors (~17,000 multiply-adds, memory bound, ~10-20 µs on the kernels); run ``S`` seeds
together, each product becomes one matrix-matrix product over the seeds (seeds first: the state of
seed ``s`` is row ``s``), which BLAS runs compute bound. Per period and seed the scalar parts (the
Bouc-Wen models, limiter eq 38, ANFIS, current shaping S1) are the per-seed kernels' own functions
(:func:`.observer_chain.observer_damper_model`, :func:`~.observer_chain.damper_core`,
:func:`~.observer_chain.shaping_core`, :func:`~.observer_chain.dampers_step`), so the arithmetic of
each seed is the per-seed run's except for the order of the sums inside the products.

Two products are folded, which the per-seed kernels do not do: the 50 ms prediction ``pred = Pk x +
Gs f`` (58 + 100 inputs to 58 states) is only ever read through the damper rows, the car-body rows and
``Cy`` (8 rows, ``R``), so the batch computes ``(R Pk) x + (R Gs) f`` directly (8 outputs instead of
58); and the plant's accelerations and piston motion are one product (``[C_acc; D_v]``).

Rounding: a sum in a different order differs in the last bits; the batch equals the per-seed runs to
~1e-11 of a signal's scale on whole runs (8e-12 measured: 4 seeds, 10 s; tests/loop/test_batch.py checks 1e-9
on every recorded series and the RMS metrics of many seeds). A seed that diverges or feeds the dampers an
absurd input stops the batch (status, seed, period): the caller runs that batch seed by seed for the per-seed
error.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .observer_chain import (
    BAD_DAMPER_INPUT,
    C_DT,
    C_RATE,
    DIVERGED,
    FOBS,
    H_A,
    H_CSKY,
    H_HINF,
    H_I,
    H_J,
    H_NG,
    H_TAU,
    H_W,
    OK,
    _all_finite,
    blend_observer,
    damper_core,
    dampers_step,
    hinf_demand,
    observer_damper_model,
    schedule_weights,
    shaping_core,
)


@njit(cache=True)
def _t(a):
    return np.ascontiguousarray(a.T)


@njit(cache=True)
def derived(ob, crows):
    """The observer's matrices transposed for row-vector products, and the folded prediction: ``(R Pk)^T``
    and ``(R Gs)^T`` with ``R = [damper rows; car-body rows; Cy]`` (8 x n)."""
    Phi, GF, Cy, DF, L, drows, Pk, Gs = ob
    n = Phi.shape[0]
    R = np.empty((8, n))
    R[0:2] = drows
    R[2:4] = crows
    R[4:8] = Cy
    return _t(Phi), _t(GF), _t(Cy), _t(DF), _t(L), _t(drows), _t(np.dot(R, Pk)), _t(np.dot(R, Gs))


@njit(cache=True)
def _add(a, b):
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            a[i, j] += b[i, j]


@njit(cache=True)
def run(n_warmup, n_steps, d_sense, d_act, limit,
        XP, W, G0T_s, G1T_s, PhiT_s, GuT_s, Cout_s, Du_s, Dw_s, disc, Smat, sens_err,
        speed, sgrid, ob_grid, w_grid, rate_grid,
        SH, hcfg, table_i, table_fz, table_cv, HX, hM, hN, bw, crows,
        ST, X, FH, CH, dcfg, ob, n_delay, anfis,
        SA, a_bw, a_lo, a_hi, a_lag, a_mult,
        r_acc, r_sens, r_x, r_v, r_fa, r_fd, r_f, r_i, r_ve):
    """:func:`.observer_chain.run` for ``S`` seeds at once (first axis of every per-seed array): the
    plant states ``XP`` (S, 2 n_dof), track inputs ``W`` (S, rows + 1, 16) and sensor errors (S, rows, 4);
    the controllers' states ``SH``, ``HX``, ``ST``, ``X``, ``FH``, ``CH``, the dampers' ``SA``; records
    (S, n_steps, width). The plant's matrices come stacked per discretisation, transposed: the track
    forcing's ``G0T_s[d]`` = ``Gamma_w0^T`` and ``G1T_s[d]`` = ``Gamma_w1^T`` (the forcing of period k,
    ``Gamma_w0 w_k + Gamma_w1 (w_{k+1} - w_k)``, is formed here, one product over the seeds, instead of a
    (S, rows, 2 n_dof) array made beforehand: 87 MB for 32 seeds x 10 s), ``Cout_s[d]`` = ``[C_acc^T | D_v]``
    (17 accelerations, 2 piston displacements, 2 piston velocities), ``Du_s``, ``Dw_s`` the same columns.
    Returns ``(status, seed, period)``: :data:`OK`, or the first seed that diverged / gave the dampers an
    absurd input and where."""
    S = XP.shape[0]
    nx = XP.shape[1]
    n_dof = nx // 2
    n_out = Cout_s.shape[2]
    nobs = X.shape[1]
    ng = sgrid.size
    total = n_warmup + n_steps
    U = np.zeros((S, 2))
    OUT = np.empty((S, n_out))
    T_out = np.empty((S, n_out))
    Wrow = np.empty((S, W.shape[2]))
    dW = np.empty((S, W.shape[2]))
    T_f0 = np.empty((S, nx))
    T_f1 = np.empty((S, nx))
    sens = np.empty((S, 4))
    seen = np.empty((S, 4))
    sense_buf = np.zeros((S, max(d_sense, 1), 4))
    act_buf = np.zeros((S, max(d_act, 1), 2))
    F = np.empty((S, 2))
    XPR = np.empty((S, nobs))
    T_obs = np.empty((S, nobs))
    T4 = np.empty((S, 4))
    T4b = np.empty((S, 4))
    INN = np.empty((S, 4))
    VM = np.empty((S, 2))
    n_f = max(2 * n_delay, 1)
    FO = np.zeros((S, n_f))
    RP = np.empty((S, 8))
    T8 = np.empty((S, 8))
    Y = np.zeros((S, 2))
    n_hr = hM.shape[0]
    HR = np.empty((S, n_hr))
    T_hr = np.empty((S, n_hr))
    hMT, hNT = _t(hM), _t(hN)
    FA = np.empty((S, 2))
    FD = np.empty((S, 2))
    CUR = np.empty((S, 2))
    VE = np.empty((S, 2))
    applied = np.empty(2)
    force = np.empty(2)
    XN = np.empty((S, nx))
    T_x = np.empty((S, nx))
    finite = np.empty(S, dtype=np.bool_)
    box = np.empty(4)
    xin = np.empty(5)
    PhiT, GFT, CyT, DFT, LT, drowsT, RPkT, RGsT = derived(ob, crows)
    v_last = np.nan
    for row in range(total):
        v = speed[row]
        if v != v_last:
            v_last = v
            if ng > 1:
                i, j, a = schedule_weights(sgrid, v)
                blend_observer(ob, ob_grid, i, j, a)
                hcfg[H_W] = (1.0 - a) * w_grid[i] + a * w_grid[j]
                dcfg[C_RATE] = (1.0 - a) * rate_grid[i] + a * rate_grid[j]
                if hcfg[H_NG] > 1.0:
                    hcfg[H_I], hcfg[H_J], hcfg[H_A] = i, j, a
                PhiT, GFT, CyT, DFT, LT, drowsT, RPkT, RGsT = derived(ob, crows)
        d = disc[row]
        # ---- plant outputs (Plant.outputs): accelerations, accelerometers, piston motion
        for s in range(S):
            Wrow[s] = W[s, row]
        np.dot(XP, Cout_s[d], OUT)
        np.dot(U, Du_s[d], T_out)
        _add(OUT, T_out)
        np.dot(Wrow, Dw_s[d], T_out)
        _add(OUT, T_out)
        for s in range(S):
            for q in range(4):
                acc_q = 0.0
                for p in range(17):
                    acc_q += Smat[q, p] * OUT[s, p]
                sens[s, q] = acc_q + sens_err[s, row, q]
        if d_sense > 0:
            slot = row % d_sense
            for s in range(S):
                seen[s] = sense_buf[s, slot]
                sense_buf[s, slot] = sens[s]
        else:
            seen[:] = sens
        # ---- the observer (observe): Kalman update, its damper model, the folded 50 ms prediction
        for s in range(S):
            F[s, 0], F[s, 1] = ST[s, FOBS], ST[s, FOBS + 1]
            finite[s] = _all_finite(seen[s])
        np.dot(X, PhiT, XPR)
        np.dot(F, GFT, T_obs)
        _add(XPR, T_obs)
        np.dot(XPR, CyT, T4)
        np.dot(F, DFT, T4b)
        for s in range(S):
            for q in range(4):
                INN[s, q] = (seen[s, q] - T4[s, q]) - T4b[s, q] if finite[s] else 0.0
        np.dot(INN, LT, T_obs)
        for s in range(S):
            if finite[s]:
                for q in range(nobs):
                    X[s, q] = XPR[s, q] + T_obs[s, q]
            else:
                X[s] = XPR[s]
        np.dot(X, drowsT, VM)
        for s in range(S):
            observer_damper_model(ST[s], VM[s, 0], VM[s, 1], CH[s], bw, dcfg, n_delay)
        if n_delay > 0:
            for s in range(S):
                FO[s, 0], FO[s, 1] = ST[s, FOBS], ST[s, FOBS + 1]
                for r in range(1, n_delay):
                    FO[s, 2 * r], FO[s, 2 * r + 1] = FH[s, r, 0], FH[s, r, 1]
            np.dot(X, RPkT, RP)
            np.dot(FO, RGsT, T8)
            _add(RP, T8)
        else:
            np.dot(X, RPkT, RP)
        # ---- the system controller (shaping_step) and the damper side (damper_step)
        tau = hcfg[H_TAU]
        hinf = hcfg[H_HINF] != 0.0
        if hinf:
            for s in range(S):
                for j in range(2):
                    y = RP[s, 2 + j]
                    Y[s, j] = y if math.isfinite(y) else 0.0
            np.dot(HX, hMT, HR)
            np.dot(Y, hNT, T_hr)
            _add(HR, T_hr)
        n2g = 2 * int(hcfg[H_NG])
        for s in range(S):
            vr0, vr1 = RP[s, 0], RP[s, 1]
            cy0, cy1, cy2, cy3 = RP[s, 4], RP[s, 5], RP[s, 6], RP[s, 7]
            vrh0, vrh1 = vr0 + tau * (cy0 - cy2), vr1 + tau * (cy1 - cy3)
            if hinf:
                for q in range(HX.shape[1]):
                    HX[s, q] = HR[s, n2g + q]
                dem0, dem1 = hinf_demand(hcfg, HR[s])
            else:
                dem0, dem1 = hcfg[H_CSKY] * (RP[s, 2] + tau * cy0), hcfg[H_CSKY] * (RP[s, 3] + tau * cy1)
            shaping_core(SH[s], hcfg, table_i, table_fz, table_cv, bw, vr0, vr1, vrh0, vrh1, dem0, dem1, FA[s], box)
            VE[s, 0], VE[s, 1] = vr0, vr1
            bad = not (finite[s] and _all_finite(FA[s]))
            damper_core(ST[s], FH[s], CH[s], bw, dcfg, anfis, bad, FA[s], VE[s], CUR[s], FD[s], xin)
        # ---- actuation delay, the MR dampers, records
        k = row - n_warmup
        for s in range(S):
            if d_act > 0:
                slot = row % d_act
                applied[:] = act_buf[s, slot]
                act_buf[s, slot] = CUR[s]
            else:
                applied[:] = CUR[s]
            if not dampers_step(SA[s], a_bw, a_lo, a_hi, dcfg[C_DT], a_lag, a_mult, OUT[s, 17:19], OUT[s, 19:21],
                                applied, force):
                return BAD_DAMPER_INPUT, s, k
            if k >= 0:
                r_acc[s, k] = OUT[s, :17]
                r_sens[s, k] = sens[s]
                r_x[s, k] = OUT[s, 17:19]
                r_v[s, k] = OUT[s, 19:21]
                r_fa[s, k], r_fd[s, k], r_f[s, k], r_i[s, k], r_ve[s, k] = FA[s], FD[s], force, CUR[s], VE[s]
            U[s, 0], U[s, 1] = -force[0], -force[1]
        # ---- plant step (Plant.step) with the track forcing (DiscretePlant.track_forcing)
        np.dot(XP, PhiT_s[d], XN)
        np.dot(U, GuT_s[d], T_x)
        for s in range(S):
            for q in range(W.shape[2]):
                dW[s, q] = W[s, row + 1, q] - W[s, row, q]
        np.dot(Wrow, G0T_s[d], T_f0)
        np.dot(dW, G1T_s[d], T_f1)
        for s in range(S):
            worst = 0.0
            ok = True
            for q in range(nx):
                xq = (XN[s, q] + T_x[s, q]) + (T_f0[s, q] + T_f1[s, q])
                XP[s, q] = xq
                if not math.isfinite(xq):
                    ok = False
                elif q < n_dof and abs(xq) > worst:
                    worst = abs(xq)
            if not ok or worst > limit:
                return DIVERGED, s, k + 1
    return OK, -1, n_steps
