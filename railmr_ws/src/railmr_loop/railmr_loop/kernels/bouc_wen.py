"""Compiled modified Bouc-Wen damper, eqs (19)-(23): the kernels of :mod:`railmr_damper.bouc_wen`.

The readable reference is ``railmr_damper.bouc_wen`` (``_force_mm``, ``_n_substeps``, ``_advance_mm``,
``_current_for_force_mm``): these functions are the same arithmetic in the same order on the same
paper units (mm, mm/s, N, A), so they return the same floats (tests/loop/test_kernels.py). The
current-independent constants of eq (21) travel as one float64 array (:func:`coefs`, the
reference's ``_Coefs``).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from railmr_damper.bouc_wen import LAMBDA_H_MAX, MAX_SUBSTEPS, BoucWenParams, _Coefs

#: offsets of :func:`coefs`
C1, BETA, GAMMA, A_BW, N_BW, N_IS_2, ZB, C0A, C0B, AA, AB, AC, ZBN = range(13)


def coefs(p: BoucWenParams) -> np.ndarray:
    """The constants of eqs (19)-(23) in paper units: the reference's ``_Coefs`` as one array (``ZBN``: z_b^n, a
    constant of the sub-step bound, computed once instead of one ``pow`` per step)."""
    k = _Coefs(p)
    return np.array([k.c1, k.beta, k.gamma, k.A, k.n, 1.0 if k.n_is_2 else 0.0, k.zb, k.c0a, k.c0b, k.aa, k.ab, k.ac,
                     k.zbn])


@njit(cache=True)
def force_mm(k, z, v, current):
    """Eqs (19)-(20), (22)-(23): F (N) from z (mm), x' (mm/s), I (A)."""
    c0 = k[C0A] + k[C0B] * current
    alpha = k[AA] + current * (k[AB] + current * k[AC])
    return k[C1] * (alpha * z + c0 * v) / (c0 + k[C1])


@njit(cache=True)
def n_substeps(k, v0, v1, alpha, c0, h):
    """RK4 sub-steps so that a bound on |d z'/d z| times the sub-step is <= LAMBDA_H_MAX."""
    s = 1.0 / (c0 + k[C1])
    zb = k[ZB]
    bg = abs(k[BETA]) + abs(k[GAMMA])
    zbn = k[ZBN]
    u_max = (k[C1] * max(abs(v0), abs(v1)) + abs(alpha) * zb) * s
    lam = k[N_BW] * bg * u_max * (zbn / zb if zb > 0 else 0.0) + (k[A_BW] + bg * zbn) * abs(alpha) * s
    m = lam * h / LAMBDA_H_MAX
    if m <= 1.0:
        return 1
    return int(min(math.ceil(m), MAX_SUBSTEPS))


@njit(cache=True)
def _zdot(k, z, xd, alpha, c0, s):
    yd = (alpha * z + c0 * xd) * s
    u = xd - yd
    if k[N_IS_2] != 0.0:
        return -k[GAMMA] * abs(u) * z * abs(z) - k[BETA] * u * z * z + k[A_BW] * u, yd
    az = abs(z)
    zn1 = az ** (k[N_BW] - 1.0)
    return -k[GAMMA] * abs(u) * z * zn1 - k[BETA] * u * az * zn1 + k[A_BW] * u, yd


@njit(cache=True)
def advance_mm(k, z, y, v0, v1, current, h):
    """RK4 of eqs (20)-(21) over ``h`` s: current held, x' linear from v0 to v1 (mm/s); z clamped to +-zb."""
    c0 = k[C0A] + k[C0B] * current
    alpha = k[AA] + current * (k[AB] + current * k[AC])
    s = 1.0 / (c0 + k[C1])
    m = n_substeps(k, v0, v1, alpha, c0, h)
    hs = h / m
    dv = (v1 - v0) / m
    zb = k[ZB]
    va = v0
    for _ in range(m):
        vm = va + 0.5 * dv
        vb = va + dv
        k1, l1 = _zdot(k, z, va, alpha, c0, s)
        k2, l2 = _zdot(k, z + 0.5 * hs * k1, vm, alpha, c0, s)
        k3, l3 = _zdot(k, z + 0.5 * hs * k2, vm, alpha, c0, s)
        k4, l4 = _zdot(k, z + hs * k3, vb, alpha, c0, s)
        z = z + hs / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        y = y + hs / 6.0 * (l1 + 2.0 * l2 + 2.0 * l3 + l4)
        if z > zb:
            z = zb
        elif z < -zb:
            z = -zb
        va = vb
    return z, y


@njit(cache=True)
def current_for_force_mm(k, i_lo, i_hi, z, v, fd):
    """Exact inverse of eqs (19)-(23) at the present state (the reference's ``_current_for_force_mm``)."""
    if not (math.isfinite(z) and math.isfinite(v) and math.isfinite(fd)):
        return i_lo
    c1 = k[C1]
    a = c1 * k[AC] * z
    b = c1 * k[AB] * z + c1 * k[C0B] * v - fd * k[C0B]
    c = c1 * k[AA] * z + c1 * k[C0A] * v - fd * (k[C0A] + c1)
    n_roots = 0
    r0 = r1 = 0.0
    scale = abs(b) + abs(c) + 1e-300
    if abs(a) <= 1e-12 * scale:
        if b != 0.0:
            r0 = -c / b
            n_roots = 1
    else:
        disc = b * b - 4.0 * a * c
        if disc >= 0.0:
            sq = math.sqrt(disc)
            q = -0.5 * (b + math.copysign(sq, b))
            r0 = q / a
            n_roots = 1
            if q != 0.0:
                r1 = c / q
                n_roots = 2
    tol = 1e-9 * (i_hi - i_lo)
    best = math.inf
    found = False
    for idx in range(n_roots):
        r = r0 if idx == 0 else r1
        if i_lo - tol <= r <= i_hi + tol and r < best:
            best = r
            found = True
    if found:
        return min(max(best, i_lo), i_hi)
    f_lo, f_hi = force_mm(k, z, v, i_lo), force_mm(k, z, v, i_hi)
    return i_lo if abs(f_lo - fd) <= abs(f_hi - fd) else i_hi
