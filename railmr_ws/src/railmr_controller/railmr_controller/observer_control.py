"""System controllers driven by the model-based observer (issue 4, docs/controller.md O1-O5).

The damper side (``damper_controller.velocity_source: observer``) runs a steady-state
Kalman filter on the 17-DOF semi-active plant (``railmr_damper.velocity_estimator.PlantObserver``)
on the 25 ms old accelerometers, with its own Bouc-Wen model forces as the known input, and
predicts the plant state to the moment the current it sends now reaches the damper
(25 + 25 ms ahead). The system controller needs the same prediction. It is a separate
component (another node on the ROS graph), so it runs a *replica* of the damper controller:
same class, same parameters, same inputs (the accelerometers and its own active force), hence
the same currents, model forces and observer state, to rounding. Cost: one more damper
controller per step.

:class:`ObserverDemandController` then computes the active force from the predicted state:

* ``hinf``: the H-infinity controller of eqs (31)-(37) fed with the *predicted* car-body
  accelerometer signals (delay compensation; otherwise the paper's controller unchanged);
* ``skyhook``: ``F = c v_b``, v_b the car-body lateral velocity at the damper points
  (``y_c' +- l phi_c' - h2 theta_c'``), predicted.
"""
from __future__ import annotations

import numpy as np


class ObserverDemandController:
    """SystemController: observer prediction -> active force (damper convention)."""

    def __init__(self, damper_replica, *, hinf=None, c_sky: float = 0.0, hinf_gain: float = 1.0):
        if damper_replica.observer is None:
            raise ValueError("the damper-controller replica must use velocity_source = observer")
        self.dc = damper_replica
        self.ob = damper_replica.observer
        self.hinf, self.c_sky, self.hinf_gain = hinf, float(c_sky), float(hinf_gain)
        self.demand_n = np.zeros(2)

    def reset(self) -> None:
        self.dc.reset()
        if self.hinf is not None:
            self.hinf.reset()

    def step(self, accelerometers: np.ndarray) -> np.ndarray:
        acc = np.asarray(accelerometers, dtype=float)
        x = self.dc.observe(acc)
        if self.hinf is not None:
            # predicted accelerometers at the time the force acts (feedthrough of the latest force)
            f_last = self.dc._f_hist[-1]
            y = self.ob.Cy @ x + self.ob._DF @ f_last
            y = np.where(np.isfinite(y), y, 0.0)
            fa = self.hinf_gain * np.asarray(self.hinf.step(y), dtype=float)
        else:
            fa = self.c_sky * (self.ob.carbody_rows @ x)
        self.demand_n = fa
        self.dc.step(acc, fa)      # the replica: same inputs as the damper side
        return fa
