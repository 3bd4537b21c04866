"""Weighting functions of the H-infinity design, eqs (32)-(33) and (35)-(36).

The paper prints ``alpha_Yy W_Yy = (s^2 + 1.17 s + 25)/(s^2 + 15.54 s + 25)`` and calls it a
band-pass "ranging from 0.1 to 10 Hz, centring at 0.8 Hz"; as printed it is a *notch*
(gain 1 at 0 and infinity, 0.075 at 5 rad/s). Likewise ``W_Yu`` is printed as a low-pass
(1 -> 1/20 above ~100 Hz) although it is meant to penalise high-frequency force, which
needs a high-pass. Both readings are available (``reading``):

* ``"printed"``: W exactly as printed;
* ``"inverted"``: 1/W, a resonant peak of 13.3 (yaw) / 5.6 (lateral) at the body modes
  and a force penalty rising 20x above ~100 Hz - what the text describes. (MATLAB's
  loop-shaping conventions often specify the *inverse* of the performance weight, which
  is the likely origin of the printed form.)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from .parameters import WeightParams


@dataclass(frozen=True)
class Weight:
    """A proper SISO weight as a state-space ``(A, B, C, D)`` and its transfer function."""

    num: np.ndarray
    den: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    def __call__(self, s: complex | np.ndarray) -> complex | np.ndarray:
        """Frequency response at complex ``s`` (e.g. ``1j * omega``)."""
        return np.polyval(self.num, s) / np.polyval(self.den, s)

    @property
    def order(self) -> int:
        return self.A.shape[0]


def make_weight(p: WeightParams, reading: str = "inverted") -> Weight:
    """``alpha W(s)`` (``reading="printed"``) or ``alpha / W(s)`` (``"inverted"``).

    The static gain alpha multiplies the weight in both readings (eqs 32-36: W has
    unit static gain, alpha sets the level).
    """
    num = np.asarray(p.num, dtype=float)
    den = np.asarray(p.den, dtype=float)
    if reading == "inverted":
        num, den = den, num
    elif reading != "printed":
        raise ValueError(f"weight reading must be 'printed' or 'inverted', got {reading!r}")
    if len(np.trim_zeros(num, "f")) > len(np.trim_zeros(den, "f")):
        raise ValueError("weight is improper in this reading")
    num = p.gain * num / den[0]
    den = den / den[0]
    A, B, C, D = signal.tf2ss(num, den)
    return Weight(num=num, den=den, A=np.atleast_2d(A), B=np.atleast_2d(B), C=np.atleast_2d(C),
                  D=np.atleast_2d(D))
