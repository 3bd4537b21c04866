"""Force limiter of eq (38): what an MR damper can produce at the present moment.

    F_desired = F_max     if F_active >= F_max
                F_active  if F_min < F_active < F_max
                F_min     if F_active <= F_min                       (38)

``F_min`` and ``F_max`` are the forces of the modified Bouc-Wen model (eqs 19-23) at
the damper's present state ``z`` and piston velocity with the coil at ``I_min`` (0 A)
and at ``I_max`` (1.2 A): the two constraints of Fig 16 follow from them,

* *passivity*: a damper can only dissipate, so a force whose sign opposes what the
  damper can push (e.g. F_active < 0 while x' > 0 and z > 0) is raised to F_min (the
  0 A force, which has the sign of x'), and
* *limitation*: a force beyond the 1.2 A force is cut to F_max.

All forces in the damper convention (positive resists positive piston velocity), N.
"""
from __future__ import annotations

import math

from .bouc_wen import BoucWenParams, BoucWenState, force_bounds


def limit_force(active_force_n: float, f_bound_a: float, f_bound_b: float) -> float:
    """Eq (38): clip ``active_force_n`` to [min(a, b), max(a, b)].

    A non-finite active force gives the bound nearer zero (the low-current end, the
    damper's fail-safe); non-finite bounds give 0 N.
    """
    lo, hi = (f_bound_a, f_bound_b) if f_bound_a <= f_bound_b else (f_bound_b, f_bound_a)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return 0.0
    if not math.isfinite(active_force_n):
        return lo if abs(lo) <= abs(hi) else hi
    return hi if active_force_n >= hi else (lo if active_force_n <= lo else active_force_n)


def desired_force(params: BoucWenParams, state: BoucWenState, piston_velocity_m_s: float,
                  active_force_n: float) -> tuple[float, float, float]:
    """``(F_desired, F_min, F_max)`` (N) of eq (38) for one damper at its present state."""
    f0, f1 = force_bounds(params, state, piston_velocity_m_s)
    lo, hi = min(f0, f1), max(f0, f1)
    return limit_force(active_force_n, lo, hi), lo, hi
