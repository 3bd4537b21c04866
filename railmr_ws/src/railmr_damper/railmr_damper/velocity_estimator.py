"""Piston relative velocity from the four lateral accelerometers only (section 4.3).

The paper measures no displacement and no force: "another two acceleration sensors
are used to measure the lateral accelerations of the two bogies. Then the relative
velocities can be obtained according to the measured outputs." Here

    a_rel,i = a_carbody,i - a_bogie,i          (front: sensors 0 - 2, rear: 1 - 3)
    v_hat,i = H(s) a_rel,i,   H(s) = s / (s + w_c)^2            (order 2, default)
                              H(s) = 1 / (s + w_c)              (order 1, leaky integrator)

``H`` is an integrator ``1/s`` followed by a high-pass (``s^2/(s+w_c)^2`` or
``s/(s+w_c)``): above ``f_c = w_c / 2 pi`` it integrates, below it forgets, so an
accelerometer offset or a slow drift cannot accumulate. Order 2 is *drift free*: its
DC gain is 0, so a constant accelerometer bias b gives no lasting velocity offset
(order 1 leaves an offset b / w_c). The filter is discretised with the bilinear
(Tustin) transform at the control period.

What it cannot see: the piston velocity is
``y_c' + s l phi_c' - h2 theta_c' - y_t' - h5 theta_t'`` (vehicle.secondary_damper_vector)
while the accelerometers of Fig 23 measure lateral motion without the roll terms
(``y_c + s l phi_c`` and ``y_t``), so ``-h2 theta_c' - h5 theta_t'`` is missing by
construction; docs/damper.md reports the resulting error on a passive run.

Non-finite accelerometer samples are replaced by 0 for the filter (the estimate
decays instead of being poisoned) and counted in :attr:`VelocityEstimator.bad_samples`;
finite samples are clipped to +-``max_abs_accel_m_s2`` and the estimate to
+-``max_abs_velocity_m_s``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from railmr_msgs_py.params import bounded, dataclass_from_section, load_params_file, section


@dataclass(frozen=True)
class VelocityEstimatorParams:
    """The ``velocity_estimator`` section."""

    cutoff_hz: float = bounded(gt=0.0, max=50.0, unit="Hz", default=0.2)
    order: int = bounded(min=1, max=2, default=2)
    max_abs_accel_m_s2: float = bounded(gt=0.0, unit="m/s^2", default=200.0)
    max_abs_velocity_m_s: float = bounded(gt=0.0, unit="m/s", default=5.0)


def velocity_estimator_params_from_mapping(params) -> VelocityEstimatorParams:
    if "velocity_estimator" not in params:
        return VelocityEstimatorParams()
    return dataclass_from_section(VelocityEstimatorParams, section(params, "velocity_estimator"),
                                  "velocity_estimator")


def load_velocity_estimator_params(path=None) -> VelocityEstimatorParams:
    return velocity_estimator_params_from_mapping(load_params_file(path))


def _tustin_coefficients(order: int, wc: float, dt: float):
    """(b0, b1, b2, a1, a2) of the bilinear transform of H(s) (normalised, a0 = 1)."""
    K = 2.0 / dt
    if order == 1:       # 1 / (s + wc)
        a0 = K + wc
        return 1.0 / a0, 1.0 / a0, 0.0, (wc - K) / a0, 0.0
    # s / (s + wc)^2 = s / (s^2 + 2 wc s + wc^2)
    a0 = K * K + 2.0 * wc * K + wc * wc
    return (K / a0, 0.0, -K / a0, (2.0 * wc * wc - 2.0 * K * K) / a0, (K * K - 2.0 * wc * K + wc * wc) / a0)


class VelocityEstimator:
    """Filtered integration of (car-body point - bogie) lateral acceleration, per damper."""

    def __init__(self, params: VelocityEstimatorParams, dt: float):
        self.params = params
        self.dt = float(dt)
        self._c = _tustin_coefficients(params.order, 2.0 * math.pi * params.cutoff_hz, self.dt)
        self.reset()

    def reset(self) -> None:
        self._s1 = [0.0, 0.0]  # transposed direct-form-II states
        self._s2 = [0.0, 0.0]
        self.estimate = [0.0, 0.0]
        self.bad_samples = 0

    def relative_acceleration(self, accelerometers) -> list[float]:
        a = [float(v) for v in np.asarray(accelerometers, dtype=float).reshape(-1)[:4]]
        if len(a) != 4:
            raise ValueError("expected 4 accelerometer values")
        lim = self.params.max_abs_accel_m_s2
        out = []
        for i in range(4):
            v = a[i]
            if not math.isfinite(v):
                self.bad_samples += 1
                v = 0.0
            a[i] = min(max(v, -lim), lim)
        out.append(a[0] - a[2])
        out.append(a[1] - a[3])
        return out

    def step(self, accelerometers) -> np.ndarray:
        """(4,) m/s^2 [carbody_front, carbody_rear, bogie_front, bogie_rear] -> (2,) m/s."""
        b0, b1, b2, a1, a2 = self._c
        vmax = self.params.max_abs_velocity_m_s
        ar = self.relative_acceleration(accelerometers)
        for i in range(2):
            x = ar[i]
            y = b0 * x + self._s1[i]
            self._s1[i] = b1 * x - a1 * y + self._s2[i]
            self._s2[i] = b2 * x - a2 * y
            y = min(max(y, -vmax), vmax)
            self.estimate[i] = y
        return np.array(self.estimate)

    def run(self, accelerometers: np.ndarray) -> np.ndarray:
        """Estimates for a whole (n, 4) record (resets first)."""
        self.reset()
        return np.array([self.step(a) for a in np.asarray(accelerometers, dtype=float)])
