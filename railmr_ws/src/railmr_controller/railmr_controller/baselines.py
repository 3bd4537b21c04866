"""Baseline system controllers behind the same :class:`SystemController` interface.

* ``passive``: no system controller at all (``None`` in a :class:`Chain`: Table A1's
  viscous dampers, C2y = 26,000 N s/m per damper, stay in the plant).
* :class:`ZeroForceController`: a semi-active chain that commands no force (MR dampers at
  their minimum current once the damper side clips).
* :class:`SkyhookController`: skyhook on the absolute lateral velocity of the car body at
  each damper point (Karnopp); "clipped" by the damper side (the force limiter of eq 38
  keeps only what a passive damper can give). The velocity comes from the car-body
  accelerometers through a drift-free integrator ``v = a s/(s + ω_c)^2`` (Tustin): zero
  gain at DC (an accelerometer bias gives no velocity), ``1/s`` above ω_c to within
  ``2 atan(ω_c/ω)`` of phase (14° at 0.8 Hz for ω_c = 2π 0.1 rad/s).
"""
from __future__ import annotations

import numpy as np
from scipy import signal


class ZeroForceController:
    """Commands zero active force (damper convention, N)."""

    def reset(self) -> None:
        pass

    def step(self, accelerometers: np.ndarray) -> np.ndarray:
        return np.zeros(2)


def drift_free_integrator(dt: float, leak_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Discrete (Tustin) state space of ``v = a s/(s + ω_c)^2``, ω_c = 2π leak_hz."""
    wc = 2 * np.pi * leak_hz
    A, B, C, D = signal.tf2ss([1.0, 0.0], [1.0, 2 * wc, wc * wc])
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, D), dt, method="bilinear")
    return np.asarray(Ad), np.asarray(Bd)[:, 0], np.asarray(Cd)[0], float(np.asarray(Dd)[0, 0])


class SkyhookController:
    """``F_i = c_sky v_i`` (damper convention, so u_i = -c_sky v_i on the car body, i.e. a
    force opposing the car body's absolute lateral velocity at damper point i)."""

    def __init__(self, c_sky_n_s_per_m: float, dt: float, leak_hz: float = 0.1):
        self.c_sky = float(c_sky_n_s_per_m)
        self.dt = float(dt)
        self._A, self._B, self._C, self._D = drift_free_integrator(dt, leak_hz)
        self.reset()

    def reset(self) -> None:
        self.state = np.zeros((2, self._A.shape[0]))   # one filter per car-body accelerometer

    def velocity(self, accelerometers: np.ndarray) -> np.ndarray:
        """Advance the integrators with [a1, a2] and return the velocity estimate (m/s)."""
        a = accelerometers[:2]
        v = self.state @ self._C + self._D * a
        self.state = self.state @ self._A.T + np.outer(a, self._B)
        return v

    def step(self, accelerometers: np.ndarray) -> np.ndarray:
        return self.c_sky * self.velocity(accelerometers)
