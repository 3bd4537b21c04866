"""Modal analysis, critical (hunting) speed and frequency-domain response of the plant.

* :func:`modes`: eigen-analysis of the first-order form of eq (11): natural frequency,
  damping ratio and dominant DOF of each mode.
* :func:`critical_speed`: the lowest speed at which a mode loses stability (hunting).
* :func:`frequency_response_rms`: the expected RMS of every acceleration from the track
  PSDs (eqs 15-18) and the plant's frequency response ``H(j omega)``, the exact wheelset
  delays and rate inputs included; an independent check of the time-domain runs.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .parameters import TrackParams, VehicleParams
from .track import alignment_psd, cross_level_psd, generated_band_omega, temporal_psd, track_input_spectra
from .vehicle import DOF_NAMES, N_DOF, build_matrices, state_space


@dataclass(frozen=True)
class Mode:
    freq_hz: float
    zeta: float
    dominant: str
    eigenvalue: complex


def modes(vehicle: VehicleParams, speed_m_s: float, c2y: float | None = None) -> list[Mode]:
    """All modes (one per complex-conjugate pair, or per real eigenvalue), sorted by frequency.

    The dominant DOF is the one with the largest share of kinetic energy
    ``M_ii |lambda v_i|^2`` in the mode shape.
    """
    mats = build_matrices(vehicle, speed_m_s, c2y=c2y)
    ss = state_space(mats)
    lam, vec = np.linalg.eig(ss.A)
    mdiag = np.diag(mats.M)
    out = []
    for i, ev in enumerate(lam):
        if ev.imag < -1e-9:
            continue  # keep one of each conjugate pair
        q = vec[:N_DOF, i]
        energy = mdiag * np.abs(ev * q) ** 2
        if not np.any(energy > 0):
            energy = mdiag * np.abs(q) ** 2
        wn = abs(ev)
        zeta = -ev.real / wn if wn > 0 else 1.0
        # real eigenvalues (overdamped, zeta = 1) report their corner frequency |lambda| / 2 pi
        out.append(Mode(freq_hz=float(wn / (2 * np.pi)),
                        zeta=float(zeta), dominant=DOF_NAMES[int(np.argmax(energy))], eigenvalue=complex(ev)))
    out.sort(key=lambda m: (m.freq_hz, -m.zeta))
    return out


def max_real_part(vehicle: VehicleParams, speed_m_s: float, c2y: float | None = None) -> float:
    ss = state_space(build_matrices(vehicle, speed_m_s, c2y=c2y))
    return float(np.max(np.linalg.eigvals(ss.A).real))


def critical_speed(vehicle: VehicleParams, v_min_kmh: float = 50.0, v_max_kmh: float = 1500.0,
                   step_kmh: float = 10.0, c2y: float | None = None, tol_kmh: float = 0.1):
    """Sweep V upwards until a mode becomes unstable; refine by bisection.

    Returns ``(critical_speed_kmh, unstable_mode)`` or ``(None, None)`` if the vehicle is
    stable over the whole range.
    """
    lo = v_min_kmh
    if max_real_part(vehicle, lo / 3.6, c2y) > 0:
        raise ValueError(f"the vehicle is already unstable at {lo} km/h")
    hi = None
    v = lo
    while v <= v_max_kmh:
        v += step_kmh
        if max_real_part(vehicle, v / 3.6, c2y) > 0:
            hi = v
            break
        lo = v
    if hi is None:
        return None, None
    while hi - lo > tol_kmh:
        mid = 0.5 * (lo + hi)
        if max_real_part(vehicle, mid / 3.6, c2y) > 0:
            hi = mid
        else:
            lo = mid
    unstable = max(modes(vehicle, hi / 3.6, c2y), key=lambda m: m.eigenvalue.real)
    return hi, unstable


def acceleration_frequency_response(vehicle: VehicleParams, speed_m_s: float, omega: np.ndarray,
                                    c2y: float | None = None):
    """``(H_a, H_c)``: accelerations (17) per unit alignment / cross-level at each omega.

    Uses the eigen-decomposition of A (``(j w - A)^-1 = V diag(1/(j w - lambda)) V^-1``),
    so a dense grid costs little.
    """
    ss = state_space(build_matrices(vehicle, speed_m_s, c2y=c2y))
    lam, V = np.linalg.eig(ss.A)
    Vinv_B = np.linalg.solve(V, ss.B_w)          # (34, 16)
    CV = ss.C_acc @ V                            # (17, 34)
    B_a, B_c = track_input_spectra(vehicle, speed_m_s, omega)   # (n, 16)
    res = 1.0 / (1j * omega[:, None] - lam[None, :])             # (n, 34)
    Ua = res * (B_a @ Vinv_B.T)                  # (n, 34)
    Uc = res * (B_c @ Vinv_B.T)
    H_a = Ua @ CV.T + B_a @ ss.D_acc_w.T         # (n, 17)
    H_c = Uc @ CV.T + B_c @ ss.D_acc_w.T
    return H_a, H_c


def acceleration_psd(vehicle: VehicleParams, track: TrackParams, speed_m_s: float, omega: np.ndarray,
                     c2y: float | None = None) -> np.ndarray:
    """Two-sided-equivalent one-sided PSD (per rad/s) of the 17 accelerations at ``omega``.

    Scaled so that ``integral over the generated band`` = the variance of the generated
    time series (the track's ``psd_convention`` included).
    """
    H_a, H_c = acceleration_frequency_response(vehicle, speed_m_s, omega, c2y)
    scale = 2.0 * track.psd_scale
    S_a = scale * temporal_psd(lambda om: alignment_psd(track, om), speed_m_s, omega)
    S_c = scale * temporal_psd(lambda om: cross_level_psd(track, om, vehicle.b), speed_m_s, omega)
    if not track.include_cross_level:
        S_c = np.zeros_like(S_c)
    return np.abs(H_a) ** 2 * S_a[:, None] + np.abs(H_c) ** 2 * S_c[:, None]


def frequency_response_rms(vehicle: VehicleParams, track: TrackParams, speed_m_s: float,
                           c2y: float | None = None, dt: float | None = None,
                           n_points: int = 60_000) -> dict[str, float]:
    """Expected RMS of the 17 accelerations over the band the generator fills.

    ``dt`` (the sample period of the time-domain run) caps the band at Nyquist.
    """
    lo, hi = generated_band_omega(track, speed_m_s)
    if dt is not None:
        hi = min(hi, np.pi / dt)
    omega = np.geomspace(lo, hi, n_points)
    psd = np.concatenate([acceleration_psd(vehicle, track, speed_m_s, chunk, c2y)
                          for chunk in np.array_split(omega, 6)])
    var = np.trapezoid(psd, omega, axis=0)
    return dict(zip(DOF_NAMES, np.sqrt(var).tolist()))
