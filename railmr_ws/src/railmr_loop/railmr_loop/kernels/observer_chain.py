"""Compiled per-period kernels of the observer chains (``hinf``, ``hinf-ideal-inverse``, ``observer-skyhook``).

Each function is the arithmetic of a readable reference, in the same order, on arrays:

==============================  ===================================================================
kernel                          reference
==============================  ===================================================================
:func:`observe`                 ``_BaseDamperController.observe`` (Kalman update of
                                ``PlantObserver.update``, the observer-timeline damper model, the 50 ms
                                prediction ``PlantObserver.predict``)
:func:`damper_step`             ``_BaseDamperController.step`` with ``velocity_source: observer``
                                (limiter eq 38, ANFIS or exact inverse, current rate limit)
:func:`shaping_step`            ``CurrentShapingController.step`` with an observer replica (current
                                shaping S1 of the H∞ force, or skyhook on the predicted velocity)
:func:`dampers_step`            ``MRDamperPair.step`` (the virtual MR dampers, eqs 19-23)
:func:`plant_outputs`,          ``Plant.outputs`` / ``Plant.step`` (exact ZOH discretisation)
:func:`plant_step`
:func:`run`                     ``railmr_loop.engine.run``: one run, warm-up included
==============================  ===================================================================

Matrix-vector products are ``np.dot`` (the same BLAS routine numpy's ``@`` calls), scalar code the
same operations in the same order, so the kernels return the reference's floats (tests check it
on random states and on whole runs). The state of a component is a float64 array whose layout is
given by the offsets below; :mod:`.components` builds the arrays from a reference component and
wraps them behind the same interfaces (``SystemController``, ``DamperController``, ``Actuator``).

"One observer per estimate": the system controller's replica of the damper side computes the
predicted piston velocity; :func:`damper_step` takes it (``v_given``) instead of running a
second, identical observer (its own observer runs only when no velocity is given, e.g. when a
bench replaces the system controller).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .anfis import evaluate as anfis_evaluate
from .bouc_wen import advance_mm, current_for_force_mm, force_mm

MM = 1000.0
#: damper-controller state offsets (2 values each, front / rear, unless noted)
MZ, MY, MV, MI = 0, 2, 4, 6          # its damper model: z (mm), y (mm), x' (mm/s), coil current (A)
MSTART = 8                           # model started (1.0)
VH = 9                               # ANFIS velocity history: VH + 2 j = v_{k-1}, VH + 2 j + 1 = v_{k-2} (m/s)
FPREV = 13                           # ANFIS F_d,k-1, one damper's share (N)
CURF = 15                            # current sent last period (rate limit, low-pass memory)
BND = 17                             # eq 38 bounds: BND + 2 j = F_min, BND + 2 j + 1 = F_max (N)
MF = 21                              # model force per bogie with the chosen current (N)
OZ, OY, OV, OI = 23, 25, 27, 29      # the observer-timeline damper model
OSTART = 31
FOBS = 32                            # its force over the period after the last update (N)
BAD = 34                             # periods with non-finite inputs
OREP = 35                            # the coil current reported for the period the observer models next (A;
#                                      NaN: none): consumed by the next observe (issue 16, coil feedback)
OREPUSED = 37                        # 1.0 once a report has replaced the modelled current (cleared by the caller)
N_DAMPER_STATE = 38
#: damper-controller configuration
C_DT, C_NPAR, C_ILO, C_IHI, C_VLIM, C_LIMITER, C_RATE, C_CURLP, C_EXACT, C_LAG, C_COILTOL = range(11)
N_DAMPER_CFG = 11
#: shaping-controller state
SZ, SY, SVPREV, SIPREV = 0, 2, 4, 6  # its damper model (z, y in m), previous velocity (m/s), current (A)
SSTART = 8
SCUR = 9                             # shaped current (A)
SVRF = 11                            # low-passed predicted piston velocity (m/s)
SDEM = 13                            # demand force (N)
N_SHAPING_STATE = 15
#: shaping-controller configuration; H_W: yaw weight of the force allocation (1 = each damper clipped
#: alone); H_NG: H-infinity designs stacked in the demand (speed scheduling: > 1), H_I, H_J, H_A: its blend;
#: H_MONO: 1.0 when the shaping table is non-decreasing at every speed (:func:`table_current` applies)
H_DT, H_NPAR, H_TAU, H_CLIP, H_LP, H_DI, H_ILO, H_IHI, H_HINF, H_CSKY, H_GAIN, H_CLP, H_W, H_NG, H_I, H_J, H_A, \
    H_MONO = range(18)
N_SHAPING_CFG = 18
#: MR damper pair state
AZ, AY, AV, AI = 0, 2, 4, 6
ASTART = 8
N_DAMPERS_STATE = 9
#: run status codes of :func:`run`
OK, DIVERGED, BAD_DAMPER_INPUT = 0, 1, 2


@njit(cache=True)
def _all_finite(a):
    for v in a:
        if not math.isfinite(v):
            return False
    return True


@njit(cache=True)
def _clip(v, lo, hi):
    return min(max(v, lo), hi)


# ------------------------------------------------------------------ speed scheduling (issue 14)

@njit(cache=True)
def schedule_weights(grid, v):
    """``railmr_plant.speed.SpeedSchedule.weights``: (i, j, a), clamped at the ends."""
    n = grid.size
    if not v > grid[0]:
        return 0, 0, 0.0
    if v >= grid[n - 1]:
        return n - 1, n - 1, 0.0
    j = 0
    while j < n and grid[j] <= v:        # searchsorted(side="right")
        j += 1
    i = j - 1
    return i, j, (v - grid[i]) / (grid[j] - grid[i])


@njit(cache=True)
def blend_observer(ob, ob_grid, i, j, a):
    """``ScheduledObserver.set_speed``: the observer's matrices ``(1 - a) X_i + a X_j`` in place."""
    b = 1.0 - a
    ob[0][:] = b * ob_grid[0][i] + a * ob_grid[0][j]       # Phi
    ob[1][:] = b * ob_grid[1][i] + a * ob_grid[1][j]       # G_F
    ob[2][:] = b * ob_grid[2][i] + a * ob_grid[2][j]       # C_y
    ob[3][:] = b * ob_grid[3][i] + a * ob_grid[3][j]       # D_F
    ob[4][:] = b * ob_grid[4][i] + a * ob_grid[4][j]       # L
    ob[6][:] = b * ob_grid[5][i] + a * ob_grid[5][j]       # Phi^n (prediction)
    ob[7][:] = b * ob_grid[6][i] + a * ob_grid[6][j]       # its force columns


@njit(cache=True)
def allocate(d0, d1, l1, h1, l2, h2, w):
    """``railmr_controller.semi_active.allocate_forces``: the forces in the boxes closest to the demand in
    ``(F1 + F2 - s)^2 + w (F1 - F2 - y)^2`` (the unconstrained optimum, else the first best edge optimum)."""
    s, y = d0 + d1, d0 - d1
    q11, q12 = 1.0 + w, 1.0 - w
    b1, b2 = s + w * y, s - w * y
    det = q11 * q11 - q12 * q12
    f1, f2 = (q11 * b1 - q12 * b2) / det, (q11 * b2 - q12 * b1) / det
    if l1 <= f1 <= h1 and l2 <= f2 <= h2:
        return f1, f2
    best0, best1, best = 0.0, 0.0, math.inf
    for k in range(4):
        if k < 2:
            e1 = l1 if k == 0 else h1
            e2 = min(max((b2 - q12 * e1) / q11, l2), h2)
        else:
            e2 = l2 if k == 2 else h2
            e1 = min(max((b1 - q12 * e2) / q11, l1), h1)
        cost = (e1 + e2 - s) ** 2 + w * (e1 - e2 - y) ** 2
        if cost < best:
            best0, best1, best = e1, e2, cost
    return best0, best1


# ------------------------------------------------------------------ damper side

@njit(cache=True)
def observer_damper_model(st, v_m0, v_m1, c_hist, bw, cfg, n_delay):
    """The observer-timeline damper model of :func:`observe` (its force over the next period, ``FOBS``),
    driven by the observer's piston velocities ``v_m0``, ``v_m1`` (m/s) and the currents sent.

    Coil feedback (issue 16): a current reported for that period (``st[OREP + j]``, the driver's measurement
    of the coil current the force of that period acts with) replaces the modelled one when the two differ by
    more than ``cfg[C_COILTOL]`` (A): the model then follows an open coil or a lagging driver instead of the
    command. Within the tolerance the modelled current stays, the same float as without feedback. The report
    is consumed (NaN after)."""
    dt, n_par, vl, lag, tol = cfg[C_DT], cfg[C_NPAR], cfg[C_VLIM], cfg[C_LAG], cfg[C_COILTOL]
    for j in range(2):
        i_now = c_hist[0, j] if n_delay > 0 else st[MI + j]
        v_mm = min(max(v_m0 if j == 0 else v_m1, -vl), vl) * MM
        if st[OSTART] != 0.0:
            st[OZ + j], st[OY + j] = advance_mm(bw, st[OZ + j], st[OY + j], st[OV + j], v_mm, st[OI + j], dt)
        st[OV + j] = v_mm
        i_model = lag * st[OI + j] + (1.0 - lag) * i_now if lag != 0.0 else i_now
        reported = st[OREP + j]
        if reported == reported:
            if abs(reported - i_model) > tol:
                i_model = reported
                st[OREPUSED] = 1.0
            st[OREP + j] = np.nan
        st[OI + j] = i_model
        st[FOBS + j] = n_par * force_mm(bw, st[OZ + j], v_mm, st[OI + j])
    st[OSTART] = 1.0


@njit(cache=True)
def observe(st, x, pred, f_hist, c_hist, bw, cfg, ob, n_delay, acc):
    """Observer update with this period's accelerometers and the 50 ms prediction (``pred``)."""
    Phi, GF, Cy, DF, L, drows, Pk, Gs = ob
    f = st[FOBS:FOBS + 2]
    if _all_finite(acc):
        xp = np.dot(Phi, x) + np.dot(GF, f)
        innov = acc - np.dot(Cy, xp) - np.dot(DF, f)
        x[:] = xp + np.dot(L, innov)
    else:                                                  # bad sample: propagate the model only
        x[:] = np.dot(Phi, x) + np.dot(GF, f)
    v_m = np.dot(drows, x)
    observer_damper_model(st, v_m[0], v_m[1], c_hist, bw, cfg, n_delay)
    if n_delay > 0:
        forces = np.empty(2 * n_delay)
        forces[0], forces[1] = st[FOBS], st[FOBS + 1]
        for r in range(1, n_delay):
            forces[2 * r], forces[2 * r + 1] = f_hist[r, 0], f_hist[r, 1]
        pred[:] = np.dot(Pk, x) + np.dot(Gs, forces)
    else:
        pred[:] = np.dot(Pk, x) + 0.0


@njit(cache=True)
def damper_step(st, x, pred, f_hist, c_hist, bw, cfg, ob, n_delay, anfis, acc, fa, v_given, observed,
                current, desired, v_est):
    """One period of the damper controller (limiter eq 38 + inverse + rate limit); fills ``current``,
    ``desired`` and ``v_est``. ``v_given``: the predicted piston velocity from the system controller's
    replica (NaN: run this controller's own observer)."""
    bad = not (_all_finite(acc) and _all_finite(fa))
    if math.isnan(v_given[0]):
        if not observed:
            observe(st, x, pred, f_hist, c_hist, bw, cfg, ob, n_delay, acc)
        v = np.dot(ob[5], pred)
        v_est[0], v_est[1] = v[0], v[1]
    else:
        v_est[0], v_est[1] = v_given[0], v_given[1]
    damper_core(st, f_hist, c_hist, bw, cfg, anfis, bad, fa, v_est, current, desired, np.empty(5))


@njit(cache=True)
def damper_core(st, f_hist, c_hist, bw, cfg, anfis, bad, fa, v_est, current, desired, xin):
    """The scalar part of :func:`damper_step` once the piston velocity ``v_est`` is known: the damper
    model, limiter eq 38, inverse (ANFIS or exact), current low-pass and rate limit, the histories.
    ``bad``: this period's inputs were not finite; ``xin``: scratch of 5."""
    dt, n_par, i_lo, i_hi, vl = cfg[C_DT], cfg[C_NPAR], cfg[C_ILO], cfg[C_IHI], cfg[C_VLIM]
    if bad:
        st[BAD] += 1.0
    lag = cfg[C_LAG]
    for j in range(2):
        v = min(max(v_est[j], -vl), vl)
        v_mm = v * MM
        if st[MSTART] != 0.0:
            st[MZ + j], st[MY + j] = advance_mm(bw, st[MZ + j], st[MY + j], st[MV + j], v_mm, st[MI + j], dt)
        st[MV + j] = v_mm
        z = st[MZ + j]
        f_lo, f_hi = n_par * force_mm(bw, z, v_mm, i_lo), n_par * force_mm(bw, z, v_mm, i_hi)
        lo, hi = (f_lo, f_hi) if f_lo <= f_hi else (f_hi, f_lo)
        st[BND + 2 * j], st[BND + 2 * j + 1] = lo, hi
        if bad:
            fd, cur = f_lo, i_lo
        else:
            a = fa[j]
            fd = (hi if a >= hi else (lo if a <= lo else a)) if cfg[C_LIMITER] != 0.0 else a
            if cfg[C_EXACT] != 0.0:
                cur = current_for_force_mm(bw, i_lo, i_hi, z, v * MM, fd / n_par)
            else:
                xin[0], xin[1], xin[2] = v, st[VH + 2 * j], st[VH + 2 * j + 1]
                xin[3], xin[4] = fd / n_par, st[FPREV + j]
                cur = anfis_evaluate(anfis, xin)
            cur = i_lo if not cur == cur else (i_lo if cur < i_lo else (i_hi if cur > i_hi else cur))
        if cfg[C_CURLP] != 0.0 and not bad:
            cur = cfg[C_CURLP] * st[CURF + j] + (1.0 - cfg[C_CURLP]) * cur
        if cfg[C_RATE] > 0 and not bad:
            di = cfg[C_RATE] * dt
            cur = min(max(cur, st[CURF + j] - di), st[CURF + j] + di)
        st[CURF + j] = cur
        current[j], desired[j] = cur, fd
        i_eff = lag * st[MI + j] + (1.0 - lag) * cur if lag != 0.0 else cur
        st[MI + j] = i_eff
        st[MF + j] = n_par * force_mm(bw, z, v_mm, i_eff)
        st[VH + 2 * j + 1] = st[VH + 2 * j]
        st[VH + 2 * j] = v
        st[FPREV + j] = fd / n_par
    st[MSTART] = 1.0
    nh = f_hist.shape[0]
    for r in range(nh - 1):
        f_hist[r, 0], f_hist[r, 1] = f_hist[r + 1, 0], f_hist[r + 1, 1]
        c_hist[r, 0], c_hist[r, 1] = c_hist[r + 1, 0], c_hist[r + 1, 1]
    f_hist[nh - 1, 0], f_hist[nh - 1, 1] = st[MF], st[MF + 1]
    c_hist[nh - 1, 0], c_hist[nh - 1, 1] = current[0], current[1]


# ------------------------------------------------------------------ system controller

@njit(cache=True)
def shaping_step(sh, hcfg, table_i, table_fz, table_cv, hx, hM, hN, bw,
                 st, x, pred, f_hist, c_hist, dcfg, ob, n_delay, anfis, crows, acc, out, v_pred, r_cur, r_des):
    """One period of the current-shaping system controller with its observer replica (the damper
    side, same kernels): the active force ``out``; from the replica, the predicted piston velocity
    ``v_pred`` and the current / desired force the damper side computes from ``out`` (``r_cur``, ``r_des``)."""
    observe(st, x, pred, f_hist, c_hist, bw, dcfg, ob, n_delay, acc)
    Cy, drows = ob[2], ob[5]
    tau = hcfg[H_TAU]
    vr = np.dot(drows, pred)
    vb_hat = np.dot(crows, pred) + tau * np.dot(Cy, pred)[:2]
    cy = np.dot(Cy, pred)
    vr_hat = vr + tau * (cy[:2] - cy[2:4])
    if hcfg[H_HINF] != 0.0:
        y = np.dot(crows, pred)
        for j in range(2):
            if not math.isfinite(y[j]):
                y[j] = 0.0
        r = np.dot(hM, hx) + np.dot(hN, y)
        ng = int(hcfg[H_NG])
        hx[:] = r[2 * ng:]
        dem0, dem1 = hinf_demand(hcfg, r)
    else:
        dem0, dem1 = hcfg[H_CSKY] * vb_hat[0], hcfg[H_CSKY] * vb_hat[1]
    shaping_core(sh, hcfg, table_i, table_fz, table_cv, bw, vr[0], vr[1], vr_hat[0], vr_hat[1], dem0, dem1, out,
                 np.empty(4))
    nan2 = np.full(2, np.nan)
    damper_step(st, x, pred, f_hist, c_hist, bw, dcfg, ob, n_delay, anfis, acc, out, nan2, True, r_cur, r_des, v_pred)


@njit(cache=True)
def hinf_demand(hcfg, r):
    """The H-infinity demand force per bogie from the stacked designs' outputs ``r`` (their blend at the
    scheduled speed, ``H_I``, ``H_J``, ``H_A``; one design: its output) times the demand gain."""
    gi, gj, ga = int(hcfg[H_I]), int(hcfg[H_J]), hcfg[H_A]
    dem0 = hcfg[H_GAIN] * ((1.0 - ga) * r[2 * gi] + ga * r[2 * gj])
    dem1 = hcfg[H_GAIN] * ((1.0 - ga) * r[2 * gi + 1] + ga * r[2 * gj + 1])
    return dem0, dem1


@njit(cache=True)
def table_current(force, fz, cv, speed, currents):
    """``np.interp(force, fz + cv * speed, currents)`` (``CurrentShapingController.current_for``) without
    building the table: the edge checks and a binary search evaluate ~11 entries ``fz[q] + cv[q] * speed``
    (the same floats as the table's), then numpy's interpolation formula and edge rules (``np.interp``'s C
    code, as numba copies it).
    Only for a table of at least 2 entries that is non-decreasing in ``q`` (``fz`` and ``cv`` both
    non-decreasing: ``H_MONO``): for such a table numpy's search and this one find the same interval, the last
    ``q`` with ``table[q] <= force``. (The identified damper's zero-speed force peaks near 1.7 A, so a
    ``current_max_a`` beyond it makes the table non-monotone; :func:`shaping_core` then calls ``np.interp``.)"""
    n = fz.size
    if force != force:
        return force
    if force >= fz[n - 1] + cv[n - 1] * speed:
        return currents[n - 1]
    if force < fz[0] + cv[0] * speed:
        return currents[0]
    lo, hi = 0, n - 1                          # table[lo] <= force < table[hi]
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if force < fz[mid] + cv[mid] * speed:
            hi = mid
        else:
            lo = mid
    x_lo = fz[lo] + cv[lo] * speed
    if x_lo == force:
        return currents[lo]
    x_hi = fz[lo + 1] + cv[lo + 1] * speed
    slope = (currents[lo + 1] - currents[lo]) / (x_hi - x_lo)
    out = slope * (force - x_lo) + currents[lo]
    if out != out:
        out = slope * (force - x_hi) + currents[lo + 1]
        if out != out and currents[lo] == currents[lo + 1]:
            out = currents[lo]
    return out


@njit(cache=True)
def shaping_core(sh, hcfg, table_i, table_fz, table_cv, bw, vr0, vr1, vrh0, vrh1, dem0, dem1, out, box):
    """The scalar part of :func:`shaping_step` once the predicted relative velocities (``vr``, and
    ``vr_hat`` a lag ``tau`` ahead) and the demand are known: the low-passed velocity, the joint
    allocation, the current shaping S1 and the replica's damper force ``out``. ``box``: scratch of 4."""
    n_par, dt = hcfg[H_NPAR], hcfg[H_DT]
    clp = hcfg[H_CLP]
    sh[SVRF] = clp * sh[SVRF] + (1.0 - clp) * vrh0
    sh[SVRF + 1] = clp * sh[SVRF + 1] + (1.0 - clp) * vrh1
    sh[SDEM], sh[SDEM + 1] = dem0, dem1
    if hcfg[H_W] != 1.0:                      # the joint allocation inside both dampers' bounds
        nt = table_fz.size
        for j in range(2):
            vj = sh[SVRF + j]
            flo = n_par * (table_fz[0] + table_cv[0] * abs(vj))
            fhi = n_par * (table_fz[nt - 1] + table_cv[nt - 1] * abs(vj))
            if vj >= 0:
                box[2 * j], box[2 * j + 1] = flo, fhi
            else:
                box[2 * j], box[2 * j + 1] = -fhi, -flo
        dem0, dem1 = allocate(dem0, dem1, box[0], box[1], box[2], box[3], hcfg[H_W])
    lp, di, i_lo, i_hi = hcfg[H_LP], hcfg[H_DI], hcfg[H_ILO], hcfg[H_IHI]
    for j in range(2):
        target = dem0 if j == 0 else dem1
        if hcfg[H_CLIP] != 0.0 and target * sh[SVRF + j] <= 0.0:
            target = 0.0
        force, speed = abs(target / n_par), abs(vrh0 if j == 0 else vrh1)
        if hcfg[H_MONO] != 0.0:
            i_star = table_current(force, table_fz, table_cv, speed, table_i)
        else:                                  # a non-monotone table: numpy's search, as the reference
            i_star = np.interp(force, table_fz + table_cv * speed, table_i)
        cur = sh[SCUR + j]
        i_f = lp * cur + (1.0 - lp) * i_star
        i_new = min(max(i_f, cur - di), cur + di)
        i_new = min(max(i_new, i_lo), i_hi)
        sh[SCUR + j] = i_new
        v = min(max(vr0 if j == 0 else vr1, -5.0), 5.0)
        if sh[SSTART] != 0.0:
            z, yy = advance_mm(bw, sh[SZ + j] * MM, sh[SY + j] * MM, sh[SVPREV + j] * MM, v * MM, sh[SIPREV + j], dt)
            sh[SZ + j], sh[SY + j] = z / MM, yy / MM
        sh[SVPREV + j] = v
        out[j] = n_par * force_mm(bw, sh[SZ + j] * MM, v * MM, i_new)
        sh[SIPREV + j] = i_new
    sh[SSTART] = 1.0


# ------------------------------------------------------------------ actuator and plant

@njit(cache=True)
def dampers_step(sa, bw, i_lo, i_hi, dt, lag, mult, xs, vs, cs, out):
    """The virtual MR dampers (``MRDamperPair.step``); returns False on a non-finite or absurd input."""
    for j in range(2):
        if not (math.isfinite(xs[j]) and abs(xs[j]) <= 10.0 and math.isfinite(vs[j]) and abs(vs[j]) <= 50.0):
            return False
        ic = cs[j]
        if ic != ic:
            return False
        v = vs[j] * MM
        ic = i_lo if ic < i_lo else (i_hi if ic > i_hi else ic)
        if sa[ASTART] != 0.0:
            sa[AZ + j], sa[AY + j] = advance_mm(bw, sa[AZ + j], sa[AY + j], sa[AV + j], v, sa[AI + j], dt)
        if lag != 0.0:
            ic = lag * sa[AI + j] + (1.0 - lag) * ic
        sa[AI + j] = ic
        sa[AV + j] = v
        out[j] = mult * force_mm(bw, sa[AZ + j], v, ic)
    sa[ASTART] = 1.0
    return True


@njit(cache=True)
def plant_outputs(x, u, w, C_acc, D_acc_u, D_acc_w, S, dv, n_dof, sens_err, acc, sens, px, pv):
    """``Plant.outputs``: the 17 accelerations, the 4 accelerometers (+ their errors ``sens_err``:
    bias and noise, ``Plant.sensor_errors``; zeros for ideal sensors), the piston motion."""
    acc[:] = np.dot(x, C_acc.T) + np.dot(u, D_acc_u.T) + np.dot(w, D_acc_w.T)
    sens[:] = np.dot(S, acc) + sens_err
    px[:] = np.dot(dv, x[:n_dof])
    pv[:] = np.dot(dv, x[n_dof:])


@njit(cache=True)
def plant_step(x, u, forcing_row, Phi, Gu, n_dof, limit):
    """``Plant.step`` (state update and divergence check); returns False if the plant diverged."""
    x[:] = np.dot(Phi, x) + np.dot(Gu, u) + forcing_row
    if not _all_finite(x):
        return False
    return np.max(np.abs(x[:n_dof])) <= limit


# ------------------------------------------------------------------ one run

@njit(cache=True)
def run(n_warmup, n_steps, d_sense, d_act, limit,
        xp, forcing, w, Phi_s, Gu_s, C_acc_s, D_acc_u_s, D_acc_w_s, disc, S, dv, sens_err,
        speed, sgrid, ob_grid, w_grid, rate_grid,
        sh, hcfg, table_i, table_fz, table_cv, hx, hM, hN, bw, crows,
        st, ox, opred, f_hist, c_hist, dcfg, ob, n_delay, anfis,
        sa, a_bw, a_lo, a_hi, a_lag, a_mult,
        r_acc, r_sens, r_x, r_v, r_fa, r_fd, r_f, r_i, r_ve):
    """``engine.run`` of an observer chain: the plant from rest over warm-up + recorded periods, the
    delays as zero-primed FIFOs, the system controller (its replica gives the predicted velocity
    to the damper side), the MR dampers; the recorded samples (k >= 0) go to ``r_*``.
    The plant's matrices are stacks, one per discretisation (``Phi_s[disc[row]]`` advances the period
    starting at sample ``row``: a speed profile re-discretises the vehicle per block; one for a constant
    speed). Speed scheduling: before each period the controllers are scheduled at ``speed[row]`` (the
    speed the controller side reads at that sample, undelayed) on the grid ``sgrid`` (one point:
    unscheduled): the observer's matrices from ``ob_grid``, the yaw weight from ``w_grid``, the current rate
    limit from ``rate_grid``, the stacked H-infinity designs' blend (as the reference components'
    ``set_speed``). Returns ``(status, period)``: :data:`OK`, or :data:`DIVERGED` / :data:`BAD_DAMPER_INPUT`
    at that period."""
    n_dof = dv.shape[1]
    u = np.zeros(2)
    acc, sens, px, pv = np.empty(n_dof), np.empty(4), np.empty(2), np.empty(2)
    sense_buf = np.zeros((max(d_sense, 1), 4))
    act_buf = np.zeros((max(d_act, 1), 2))
    fa, fd, cur, ve, force = np.empty(2), np.empty(2), np.empty(2), np.empty(2), np.empty(2)
    seen, applied = np.empty(4), np.empty(2)
    total = n_warmup + n_steps
    ng = sgrid.size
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
        d = disc[row]
        plant_outputs(xp, u, w[row], C_acc_s[d], D_acc_u_s[d], D_acc_w_s[d], S, dv, n_dof, sens_err[row], acc, sens,
                      px, pv)
        if d_sense > 0:                                    # FIFO of d_sense periods, zeros first
            slot = row % d_sense
            seen[:] = sense_buf[slot]
            sense_buf[slot] = sens
        else:
            seen[:] = sens
        # the system controller's replica of the damper side *is* the damper controller here (same
        # class, same inputs: the same currents), so one state serves both
        shaping_step(sh, hcfg, table_i, table_fz, table_cv, hx, hM, hN, bw, st, ox, opred, f_hist, c_hist,
                     dcfg, ob, n_delay, anfis, crows, seen, fa, ve, cur, fd)
        if d_act > 0:
            slot = row % d_act
            applied[:] = act_buf[slot]
            act_buf[slot] = cur
        else:
            applied[:] = cur
        if not dampers_step(sa, a_bw, a_lo, a_hi, dcfg[C_DT], a_lag, a_mult, px, pv, applied, force):
            return BAD_DAMPER_INPUT, row - n_warmup
        k = row - n_warmup
        if k >= 0:
            r_acc[k], r_sens[k], r_x[k], r_v[k] = acc, sens, px, pv
            r_fa[k], r_fd[k], r_f[k], r_i[k], r_ve[k] = fa, fd, force, cur, ve
        u[0], u[1] = -force[0], -force[1]
        if not plant_step(xp, u, forcing[row], Phi_s[d], Gu_s[d], n_dof, limit):
            return DIVERGED, row - n_warmup + 1
    return OK, n_steps
