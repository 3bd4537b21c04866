"""Exact discretisation of the linear 17-DOF plant at the control period.

``x[k+1] = Phi x[k] + Gamma_u u[k] + Gamma_w0 w[k] + Gamma_w1 (w[k+1] - w[k])``

* damper forces ``u`` are held constant over a period (zero-order hold: what a
  1 kHz controller applies);
* track inputs ``w`` are linear between samples (first-order hold, causal
  triangle form), exact for the piecewise-linear interpolation of the generated
  track.

All three matrices come from one matrix exponential of an augmented matrix
(Van Loan), so the discrete model is exact for these holds at any period; there is
no integration step size to choose (the paper integrates with RK23 at 1e-5 s).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm
from scipy.signal import lfilter

from railmr_msgs_py.errors import register_user_error

from .vehicle import N_DOF, StateSpace


@register_user_error      # a diverged run is the user's to fix (speed above critical): the CLIs print one line
class PlantDivergedError(RuntimeError):
    """The plant's state left its plausible range (above the critical speed, or a bad input)."""


#: rows of one track-forcing product (:meth:`DiscretePlant.track_forcing`)
FORCING_CHUNK = 256

@dataclass(frozen=True)
class DiscretePlant:
    """The discretised plant; ``step`` is pure (explicit state in, state out)."""

    Phi: np.ndarray       # (34, 34)
    Gamma_u: np.ndarray   # (34, 2)
    Gamma_w0: np.ndarray  # (34, 16)
    Gamma_w1: np.ndarray  # (34, 16)
    dt: float
    ss: StateSpace

    @property
    def n_states(self) -> int:
        return self.Phi.shape[0]

    def initial_state(self) -> np.ndarray:
        """The vehicle at rest on the ideal track."""
        return np.zeros(self.n_states)

    def step(self, state: np.ndarray, u: np.ndarray, w: np.ndarray, w_next: np.ndarray | None = None
             ) -> np.ndarray:
        """Advance one control period.

        ``u``: the two damper forces (N) held over the period, sign as in eq (11);
        ``w``: the 16 track inputs at the start of the period, ``w_next`` at its end
        (``None``: held constant).
        """
        x = self.Phi @ state + self.Gamma_u @ u + self.Gamma_w0 @ w
        if w_next is not None:
            x = x + self.Gamma_w1 @ (w_next - w)
        return x

    def track_forcing(self, w: np.ndarray) -> np.ndarray:
        """Per-period track contribution ``Gamma_w0 w[k] + Gamma_w1 (w[k+1] - w[k])`` for a whole run.

        ``w`` is ``(n + 1, 16)``; returns ``(n, 34)``. Precomputing it keeps the
        closed-loop step to one 34x34 product. The products run on :data:`FORCING_CHUNK` rows at a time
        from ``w``'s first row: a BLAS may round a row differently with the number of rows of the
        product (seen on an AMD EPYC: OpenBLAS, last bit), so a caller that starts at a multiple of the
        chunk and ends at one (or at the track's end) gets exactly the rows of the whole-run call
        (:meth:`railmr_plant.plant.Plant.forcing` does).
        """
        n = w.shape[0] - 1
        out = np.empty((n, self.Gamma_w0.shape[0]))
        g0, g1 = self.Gamma_w0.T, self.Gamma_w1.T
        for a in range(0, n, FORCING_CHUNK):
            b = min(a + FORCING_CHUNK, n)
            out[a:b] = w[a:b] @ g0 + (w[a + 1:b + 1] - w[a:b]) @ g1
        return out

    def free_response(self, state0: np.ndarray, w: np.ndarray) -> np.ndarray:
        """States ``x[0..n-1]`` under track input alone (``u = 0``), for ``w`` of shape (n, 16).

        The same linear recursion as :meth:`step` with ``u = 0`` and FOH track, run in the
        modal coordinates of Phi: one first-order recursion per eigenvalue, in C via
        ``scipy.signal.lfilter``. Equal to stepping to rounding (~1e-12 relative) and
        several times faster for the passive vehicle.
        """
        lam, W, Winv, weight = self._modal()
        G0, G1 = Winv @ self.Gamma_w0, Winv @ self.Gamma_w1
        A0, A1 = (G0 - G1).T, G1.T
        # modal forcing, one row per kept eigenvalue (real products: w is real)
        g = (w[:-1] @ A0.real + w[1:] @ A1.real + 1j * (w[:-1] @ A0.imag + w[1:] @ A1.imag)).T
        z0 = Winv @ state0
        n = w.shape[0]
        z = np.empty((lam.size, n), dtype=complex)
        z[:, 0] = z0
        for i, li in enumerate(lam):
            # z[k+1] = li z[k] + g[k]
            z[i, 1:], _ = lfilter([1.0], [1.0, -li], g[i], zi=[li * z0[i]])
        Ww = W * weight
        return (Ww.real @ z.real - Ww.imag @ z.imag).T

    def _modal(self):
        """Eigenvalues of Phi with one of each complex-conjugate pair kept (weight 2), real ones
        with weight 1: x = Re(sum_i weight_i W_i z_i) needs half the complex work."""
        cache = self.__dict__.get("_modal_cache")
        if cache is None:
            lam, W = np.linalg.eig(self.Phi)
            Winv = np.linalg.inv(W)
            keep = lam.imag >= 0
            # pair partners must be exact conjugates for the halving to be exact
            if np.count_nonzero(lam.imag > 0) != np.count_nonzero(lam.imag < 0):
                keep = np.ones_like(keep)
            weight = np.where(lam[keep].imag > 0, 2.0, 1.0)
            if keep.all():
                weight = np.ones(lam.size)
            cache = (lam[keep], W[:, keep], Winv[keep], weight)
            object.__setattr__(self, "_modal_cache", cache)
        return cache

    def accelerations(self, state: np.ndarray, u: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The 17 accelerations q'' (SI) at the state, force and track sample (works on batches)."""
        ss = self.ss
        return state @ ss.C_acc.T + u @ ss.D_acc_u.T + w @ ss.D_acc_w.T

    def check_finite(self, state: np.ndarray, limit: float = 1.0) -> None:
        """Raise :class:`PlantDivergedError` if any displacement exceeds ``limit`` (m or rad)."""
        q = state[:N_DOF]
        if not np.all(np.isfinite(state)) or np.max(np.abs(q)) > limit:
            raise PlantDivergedError(
                f"plant diverged: max |q| = {np.max(np.abs(q)):.3g} (limit {limit}); the vehicle is "
                "probably running above its critical (hunting) speed, or an input is not finite")


def discretise(ss: StateSpace, dt: float) -> DiscretePlant:
    """Exact ZOH (forces) / FOH (track) discretisation of ``ss`` at period ``dt``."""
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    n, m_u, m_w = ss.A.shape[0], ss.B_u.shape[1], ss.B_w.shape[1]
    m = m_u + m_w
    B = np.hstack([ss.B_u, ss.B_w])
    big = np.zeros((n + 2 * m, n + 2 * m))
    big[:n, :n] = ss.A * dt
    big[:n, n:n + m] = B * dt
    big[n:n + m, n + m:] = np.eye(m)
    E = expm(big)
    Phi = E[:n, :n]
    Gamma0 = E[:n, n:n + m]          # int_0^T e^{A s} ds B
    Gamma1 = E[:n, n + m:]           # int_0^T e^{A s} (T - s)/T ds B  (ramp part)
    return DiscretePlant(Phi=Phi, Gamma_u=Gamma0[:, :m_u], Gamma_w0=Gamma0[:, m_u:],
                         Gamma_w1=Gamma1[:, m_u:], dt=float(dt), ss=ss)
