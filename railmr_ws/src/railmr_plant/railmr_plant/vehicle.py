"""The 17-DOF lateral model of a full railway vehicle, eqs (1)-(13) of the paper.

``M q'' + C q' + K q = F_u u + F_w w``  (eq 11)

with ``q`` ordered as in the paper (:data:`DOF_NAMES`), ``u = [u1, u2]`` the two
secondary lateral (MR) damper forces and ``w = [w1, w2]`` the 16 track inputs of
eqs (12)-(13).

The suspension parts of ``M``, ``C`` and ``K`` are assembled from elementary
springs and dampers (``k a a^T`` per element, ``a`` the element's kinematic vector),
so they are symmetric by construction; only the wheel-rail creep and gravitational
terms (eqs 7-10) are added as the paper writes them. Where the printed equations
disagree with the element assembly (errata E1-E3 in docs/errata.md) a named parameter
selects the reading. SI units throughout.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .parameters import VehicleParams

#: Generalised coordinates, in the order of the paper's q (eq 11 / Table 1).
DOF_NAMES = ("yc", "phic", "thc",
             "yt1", "phit1", "tht1", "yt2", "phit2", "tht2",
             "yw1", "phiw1", "yw2", "phiw2", "yw3", "phiw3", "yw4", "phiw4")
#: Units of each coordinate's acceleration.
DOF_ACCEL_UNITS = tuple("m/s^2" if n.startswith("y") else "rad/s^2" for n in DOF_NAMES)
#: Long names for tables and plots.
DOF_LABELS = {
    "yc": "car-body lateral", "phic": "car-body yaw", "thc": "car-body roll",
    "yt1": "front bogie lateral", "phit1": "front bogie yaw", "tht1": "front bogie roll",
    "yt2": "rear bogie lateral", "phit2": "rear bogie yaw", "tht2": "rear bogie roll",
    **{f"yw{k}": f"wheelset {k} lateral" for k in range(1, 5)},
    **{f"phiw{k}": f"wheelset {k} yaw" for k in range(1, 5)},
}
N_DOF = len(DOF_NAMES)
IDX = {name: i for i, name in enumerate(DOF_NAMES)}

#: Track inputs w = [w1, w2] (eqs 12-13): y_a1..4, theta_cl1..4, then their rates.
TRACK_INPUT_NAMES = (tuple(f"ya{k}" for k in range(1, 5)) + tuple(f"thcl{k}" for k in range(1, 5))
                     + tuple(f"ya{k}_dot" for k in range(1, 5)) + tuple(f"thcl{k}_dot" for k in range(1, 5)))
N_TRACK = len(TRACK_INPUT_NAMES)
N_DAMPERS = 2


@dataclass(frozen=True)
class VehicleMatrices:
    """The coefficient matrices of eq (11) at one speed."""

    M: np.ndarray    # (17, 17) mass
    C: np.ndarray    # (17, 17) damping (suspension + creep)
    K: np.ndarray    # (17, 17) stiffness (suspension + creep + gravitational)
    F_u: np.ndarray  # (17, 2)  damper-force input
    F_w: np.ndarray  # (17, 16) track input
    C_suspension: np.ndarray  # (17, 17) symmetric suspension part of C
    K_suspension: np.ndarray  # (17, 17) symmetric suspension part of K
    damper_vectors: np.ndarray  # (2, 17): piston displacement x_i = damper_vectors[i] @ q
    speed_m_s: float


def _vec(**entries: float) -> np.ndarray:
    a = np.zeros(N_DOF)
    for name, value in entries.items():
        a[IDX[name]] = value
    return a


def secondary_damper_vector(p: VehicleParams, bogie: int) -> np.ndarray:
    """Kinematic vector of the secondary lateral damper of bogie 1 (front) or 2 (rear).

    ``x = a @ q`` is the damper's elongation measured car body minus bogie at the
    damper's height (h2 below the car-body centre of gravity, h5 above the bogie's),
    eqs (1)-(6). A damper force ``u_i`` enters eq (11) as ``F_u[:, i] = a`` (it pushes
    the car body +y and the bogie -y); a viscous damper is ``u_i = -c * (a @ q')``.
    """
    s = 1.0 if bogie == 1 else -1.0
    return _vec(**{"yc": 1.0, "phic": s * p.l, "thc": -p.h2, f"yt{bogie}": -1.0, f"tht{bogie}": -p.h5})


def suspension_elements(p: VehicleParams, c2y: float):
    """Yield ``(stiffness, damping, a)`` for every elementary suspension element.

    Eqs (1)-(8), one element per physical spring/damper group; ``c2y`` is the secondary
    lateral viscous damping per bogie (Table A1 C2y for the passive vehicle, 0 when MR
    dampers replace the passive dampers).
    """
    for bogie in (1, 2):
        s = 1.0 if bogie == 1 else -1.0
        yt, phit, tht = f"yt{bogie}", f"phit{bogie}", f"tht{bogie}"
        # secondary lateral spring: car body at h1, bogie at h3 (eqs 1, 3, 4, 6)
        yield p.k2y, 0.0, _vec(**{"yc": 1.0, "phic": s * p.l, "thc": -p.h1, yt: -1.0, tht: -p.h3})
        # secondary lateral damper at h2 / h5
        yield 0.0, c2y, secondary_damper_vector(p, bogie)
        # secondary longitudinal (yaw) springs/dampers (eqs 2, 5)
        a_yaw = _vec(**{"phic": 1.0, phit: -1.0})
        yield p.k2x * p.b2 ** 2, p.c2x * p.b3 ** 2, a_yaw
        # secondary vertical springs/dampers acting in roll (eqs 3, 6)
        a_roll = _vec(**{"thc": 1.0, tht: -1.0})
        yield p.k2z * p.b2 ** 2, p.c2z * p.b3 ** 2, a_roll
        # primary vertical suspension: bogie roll against the (non-rolling) wheelsets (eq 6)
        yield 2 * p.k1z * p.b1 ** 2, 2 * p.c1z * p.b1 ** 2, _vec(**{tht: 1.0})
        for lead, ws in ((True, 2 * bogie - 1), (False, 2 * bogie)):
            s1 = 1.0 if lead else -1.0
            yw, phiw = f"yw{ws}", f"phiw{ws}"
            # primary lateral (eqs 4-7), at h4 on the bogie
            yield p.k1y, p.c1y, _vec(**{yt: 1.0, phit: s1 * p.l1, tht: -p.h4, yw: -1.0})
            # primary longitudinal (yaw) (eqs 5, 8)
            yield p.k1x * p.b1 ** 2, p.c1x * p.b1 ** 2, _vec(**{phit: 1.0, phiw: -1.0})


def mass_matrix(p: VehicleParams) -> np.ndarray:
    """Diagonal M of eq (11); car-body yaw uses J_cz (erratum E1: eq 2 prints J_cx)."""
    diag = [p.m_c, p.j_cz, p.j_cx] + [p.m_t, p.j_tz, p.j_tx] * 2 + [p.m_w, p.j_wz] * 4
    return np.diag(np.asarray(diag, dtype=float))


def build_matrices(p: VehicleParams, speed_m_s: float, c2y: float | None = None) -> VehicleMatrices:
    """Assemble M, C, K, F_u, F_w of eq (11) at forward speed ``speed_m_s``.

    ``c2y`` overrides Table A1's secondary lateral damping (``0`` when MR dampers replace
    the passive dampers, section 5).
    """
    if not speed_m_s > 0:
        raise ValueError(f"speed must be > 0 m/s, got {speed_m_s!r}")
    c2y = p.c2y if c2y is None else float(c2y)
    V = float(speed_m_s)
    M = mass_matrix(p)
    Ks = np.zeros((N_DOF, N_DOF))
    Cs = np.zeros((N_DOF, N_DOF))
    for k, c, a in suspension_elements(p, c2y):
        Ks += k * np.outer(a, a)
        Cs += c * np.outer(a, a)
    if p.bogie_roll_c1y_sign == "as_printed":
        # eq (6) prints -l1 in the leading wheelset's C1y*h4 term: adds +2*C1y*h4*l1 on
        # (theta_t, phi_t) only, breaking the symmetry of C (no effect while C1y = 0).
        for bogie in (1, 2):
            Cs[IDX[f"tht{bogie}"], IDX[f"phit{bogie}"]] += 2 * p.c1y * p.h4 * p.l1
    K = Ks.copy()
    C = Cs.copy()
    F_w = np.zeros((N_DOF, N_TRACK))
    k_gy = p.wheel_load_w * p.lambda_e / p.b                    # eq (9)
    k_gphi = -p.wheel_load_w * p.b * p.lambda_e                 # eq (10)
    # eq (8) prints "- K_gphi phi_w" (stabilising); the coned wheelset's gravitational
    # yaw stiffness is destabilising: "+ K_gphi phi_w" (erratum E3).
    yaw_grav = k_gphi if p.yaw_gravity_sign == "destabilising" else -k_gphi
    for ws in range(1, 5):
        iy, iphi = IDX[f"yw{ws}"], IDX[f"phiw{ws}"]
        j = ws - 1
        # eq (7): lateral creep, gravitational stiffness, track excitation
        C[iy, iy] += 2 * p.f22 / V * (1 + p.sigma * p.r0 / p.b)
        K[iy, iphi] += -2 * p.f22
        K[iy, iy] += k_gy
        F_w[iy, j] = k_gy                                        # y_a
        F_w[iy, 4 + j] = k_gy * p.r0                             # theta_cl
        F_w[iy, 8 + j] = 2 * p.f22 * p.sigma * p.r0 / (V * p.b)  # y_a'
        F_w[iy, 12 + j] = 2 * p.f22 * p.sigma * p.r0 ** 2 / (V * p.b)  # theta_cl'
        # eq (8): longitudinal creep (yaw), gravitational yaw stiffness, track excitation
        K[iphi, iy] += 2 * p.f11 * p.b * p.lambda_e / p.r0
        C[iphi, iphi] += 2 * p.f11 * p.b ** 2 / V
        K[iphi, iphi] += yaw_grav
        F_w[iphi, j] = 2 * p.f11 * p.b * p.lambda_e / p.r0
        F_w[iphi, 4 + j] = 2 * p.f11 * p.b * p.lambda_e
    dv = np.stack([secondary_damper_vector(p, 1), secondary_damper_vector(p, 2)])
    F_u = dv.T.copy()
    return VehicleMatrices(M=M, C=C, K=K, F_u=F_u, F_w=F_w, C_suspension=Cs, K_suspension=Ks,
                           damper_vectors=dv, speed_m_s=V)


@dataclass(frozen=True)
class StateSpace:
    """First-order form ``x' = A x + B_u u + B_w w``, ``x = [q, q']`` (34 states)."""

    A: np.ndarray
    B_u: np.ndarray
    B_w: np.ndarray
    #: accelerations of all 17 DOF: ``q'' = C_acc x + D_acc_u u + D_acc_w w``
    C_acc: np.ndarray
    D_acc_u: np.ndarray
    D_acc_w: np.ndarray
    matrices: VehicleMatrices


def state_space(mats: VehicleMatrices) -> StateSpace:
    """First-order form of eq (11) with the 17 accelerations as outputs."""
    Minv = np.diag(1.0 / np.diag(mats.M))
    Z, I = np.zeros((N_DOF, N_DOF)), np.eye(N_DOF)
    A = np.block([[Z, I], [-Minv @ mats.K, -Minv @ mats.C]])
    B_u = np.vstack([np.zeros((N_DOF, N_DAMPERS)), Minv @ mats.F_u])
    B_w = np.vstack([np.zeros((N_DOF, N_TRACK)), Minv @ mats.F_w])
    return StateSpace(A=A, B_u=B_u, B_w=B_w, C_acc=A[N_DOF:], D_acc_u=B_u[N_DOF:], D_acc_w=B_w[N_DOF:],
                      matrices=mats)


#: The four accelerometers of Figs 12 and 23, in this order (m/s^2, lateral).
ACCELEROMETER_NAMES = ("carbody_front", "carbody_rear", "bogie_front", "bogie_rear")


def accelerometer_matrix(p: VehicleParams) -> np.ndarray:
    """(4, 17) map from q'' to the four lateral accelerometers of section 4.

    Car-body sensors sit at the damper connection points, front (+l) and rear (-l);
    as in eq (30), ``y_1 = y_c + l phi_c`` and ``y_2 = y_c - l phi_c`` (lateral at the
    centre-of-gravity height, no roll term). Bogie sensors measure ``y_t1``, ``y_t2``.
    """
    S = np.zeros((4, N_DOF))
    S[0, IDX["yc"]], S[0, IDX["phic"]] = 1.0, p.l
    S[1, IDX["yc"]], S[1, IDX["phic"]] = 1.0, -p.l
    S[2, IDX["yt1"]] = 1.0
    S[3, IDX["yt2"]] = 1.0
    return S
