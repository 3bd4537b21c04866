"""An ideal force actuator (for ``active-hinf``): the force is the commanded force.

Used with no damper controller, the engine hands the actuator the (delayed) active force
in place of a current: :meth:`IdealActuator.step` returns it unchanged - no passivity
constraint, no force limit, no damper dynamics (an upper bound for what the MR dampers
can achieve with the same system controller).
"""
from __future__ import annotations

import numpy as np


class IdealActuator:
    """Implements the ``Actuator`` protocol of :mod:`railmr_plant.interfaces`."""

    def reset(self) -> None:
        pass

    def step(self, piston_displacement_m: np.ndarray, piston_velocity_m_s: np.ndarray,
             current_a: np.ndarray) -> np.ndarray:
        """Returns the commanded force ``current_a`` (N, damper convention) unchanged."""
        return np.asarray(current_a, dtype=float)
