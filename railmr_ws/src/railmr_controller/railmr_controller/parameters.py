"""Typed parameters of the system controllers (section 4.2, eqs 30-37).

The ``controller:`` section of the one YAML file (``railmr_msgs_py/config/railmr.yaml``), typed by
:func:`controller_params_from_mapping` (``railmr_loop.params.load_params`` builds every section).
Each choice between the printed reading of the paper and a corrected one is a
named parameter (see docs/controller.md, "Errata decisions (H∞)").
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

from railmr_msgs_py.params import ParameterError, bounded, dataclass_from_section, section


@dataclass(frozen=True)
class WeightParams:
    """One weight ``alpha * W(s)``, ``W = num(s) / den(s)`` (eqs 32, 33, 35, 36)."""

    gain: float = bounded(gt=0)
    num: tuple[float, ...] = ()
    den: tuple[float, ...] = ()

    def __post_init__(self):
        if not self.num or not self.den or len(self.num) > len(self.den):
            raise ParameterError("controller weight: num/den must be non-empty and proper")
        if self.den[0] == 0:
            raise ParameterError("controller weight: leading denominator coefficient is 0")


@dataclass(frozen=True)
class ControllerParams:
    """The ``controller:`` section. SI units unless the name says otherwise."""

    default: str
    #: eq (37): u1 = (alpha u_L + beta u_Y)/2, u2 = (alpha u_L - beta u_Y)/2
    alpha: float = bounded(min=0)
    beta: float = bounded(min=0)
    #: "printed": W of eqs 32-36 used as printed (notch on the acceleration, low-pass on
    #: the force); "inverted": 1/W (peak around the body modes, high-pass on the force),
    #: which is what the text says the weights do.
    weight_reading: Literal["printed", "inverted"] = "inverted"
    yaw_acc_weight: WeightParams = field(default_factory=lambda: WeightParams(1.0, (1, 1.17, 25), (1, 15.54, 25)))
    yaw_force_weight: WeightParams = field(
        default_factory=lambda: WeightParams(1e-6, (1, 132, 507400), (20, 3532, 507400)))
    lateral_acc_weight: WeightParams = field(
        default_factory=lambda: WeightParams(1.0, (1, 2.77, 23), (1, 15.54, 23)))
    lateral_force_weight: WeightParams = field(
        default_factory=lambda: WeightParams(1e-6, (1, 132, 507400), (20, 3532, 507400)))
    #: secondary lateral damping in the design models (eqs 31, 34): "table" = Table A1's
    #: C2y (as printed), "zero" = the semi-active plant, whose passive dampers are removed.
    design_c2y: Literal["table", "zero"] = "table"
    #: eq (34) row 3 of A_L: "corrected" (restoring roll stiffness/damping, as eq 29) or
    #: "as_printed" (no minus signs: unstable roll).
    lateral_a_row3: Literal["corrected", "as_printed"] = "corrected"
    #: z_L of eq (34): "acceleration" (C1L is the acceleration row) or "velocity" (text).
    lateral_performance: Literal["acceleration", "velocity"] = "acceleration"
    #: numerical scaling of the control input: the synthesised K outputs force / scale.
    force_scale_n: float = bounded(gt=0, unit="N", default=1000.0)
    #: regularisation: accelerometer noise input of this size (m/s^2 per unit noise).
    sensor_noise_m_s2: float = bounded(gt=0, unit="m/s^2", default=1e-3)
    synthesis_timeout_s: float = bounded(gt=0, unit="s", default=30.0)
    #: bounds of the gamma bisection (python-control's hinfsyn starts SB10AD at 1e100)
    gamma_max: float = bounded(gt=0, default=1e4)
    gamma_min: float = bounded(gt=0, default=1e-3)
    gamma_tol: float = bounded(gt=0, max=0.5, default=1e-3)
    #: the controller is the central suboptimal one at gamma = gamma_factor * gamma_opt
    gamma_factor: float = bounded(min=1, max=100, default=1.1)
    #: relative tolerance of the independent norm check (verified <= gamma (1 + tol))
    verify_tol: float = bounded(gt=0, max=1, default=0.02)
    discretisation: Literal["tustin", "zoh"] = "tustin"
    #: eq (37): scale K_L by 2/alpha and K_Y by 1/beta so that the loop applied is the loop
    #: designed (B2L = 2/M_c, B2Y = l^2/J_cz); false = as printed (alpha = 8: 4x K_L)
    eq37_gain_compensation: bool = True
    #: delay-aware H-infinity (``hinf-delay``): force weight (used as given, not inverted)
    delay_force_weight: WeightParams = field(default_factory=lambda: WeightParams(
        3e-6, (2.533e-2, 0.2228, 1.0), (2.814e-5, 7.427e-3, 1.0)))
    #: C2y of the hinf-delay design models (see design_c2y)
    delay_design_c2y: Literal["table", "zero"] = "zero"
    #: loop delay modelled by a Pade approximant of this order in the hinf-delay design
    design_delay_s: float = bounded(min=0, unit="s", default=0.05)
    pade_order: int = bounded(min=1, max=6, default=3)
    #: skyhook (clipped): force = c_sky * absolute velocity at the damper point
    skyhook_c_n_s_per_m: float = bounded(min=0, unit="N s/m", default=60000.0)
    #: corner of the leaky integrator acceleration -> velocity (drift-free), Hz
    skyhook_leak_hz: float = bounded(gt=0, unit="Hz", default=0.1)
    #: current-shaping semi-active controllers (``predictive-skyhook``, ``hinf-shaped``;
    #: semi_active.py): skyhook gain, prediction horizon, current low-pass, clipping on the
    #: predicted piston velocity, scale of the H-infinity demand
    shaping_c_sky_n_s_per_m: float = bounded(min=0, unit="N s/m", default=150000.0)
    shaping_predict_s: float = bounded(min=0, max=1, unit="s", default=0.08)
    shaping_current_lowpass_hz: float = bounded(min=0, unit="Hz", default=3.0)
    shaping_current_rate_a_per_s: float = bounded(min=0, unit="A/s", default=0.0)
    shaping_clip: bool = True
    shaping_hinf_gain: float = bounded(min=0, default=0.5)
    #: observer chains (railmr_loop.observer_chains, errata O1-O2): observer-skyhook demand gain, prediction on
    #: top of the observer's 50 ms, current low-pass; coil-current rate limits of the damper side
    observer_sky_c_n_s_per_m: float = bounded(min=0, unit="N s/m", default=150000.0)
    observer_sky_predict_s: float = bounded(min=0, max=1, unit="s", default=0.03)
    observer_sky_current_lowpass_hz: float = bounded(min=0, unit="Hz", default=3.0)
    observer_sky_current_rate_a_per_s: float = bounded(min=0, unit="A/s", default=15.0)
    hinf_observer_current_rate_a_per_s: float = bounded(min=0, unit="A/s", default=10.0)
    #: semi-active H-infinity design (``hinf``, variant "semi-active", errata H13-H16): weights used as
    #: given (not inverted) on the damper-point velocity (performance) and on the force
    semi_yaw_velocity_weight: WeightParams = field(default_factory=lambda: WeightParams(45.0, (1.0,), (0.008, 1.0)))
    semi_lateral_velocity_weight: WeightParams = field(
        default_factory=lambda: WeightParams(40.0, (1.0,), (0.008, 1.0)))
    semi_yaw_force_weight: WeightParams = field(
        default_factory=lambda: WeightParams(1e-4, (1.59, 1.0), (0.000796, 1.0)))
    semi_lateral_force_weight: WeightParams = field(
        default_factory=lambda: WeightParams(1e-4, (0.0159, 1.0), (0.000796, 1.0)))
    #: C2y of the semi-active design models, per loop (see design_c2y; H14)
    semi_yaw_design_c2y: Literal["table", "zero"] = "zero"
    semi_lateral_design_c2y: Literal["table", "zero"] = "table"
    #: hinf chain (railmr_loop.observer_chains): prediction on top of the observer's 50 ms for the
    #: current low-pass lag, shaping low-pass, damper-side coil-current rate limit
    semi_predict_s: float = bounded(min=0, max=1, unit="s", default=0.0)
    semi_current_lowpass_hz: float = bounded(min=0, unit="Hz", default=0.0)
    semi_current_rate_a_per_s: float = bounded(min=0, unit="A/s", default=15.0)
    #: yaw priority of the joint allocation of the two dampers' forces inside their bounds
    #: (semi_active.allocate_forces; 1 = each damper clipped alone, the shipped setting)
    semi_yaw_priority: float = bounded(gt=0, max=100, default=1.0)
    #: ``constant-current`` chain (issue 14): the coil current held on both dampers, A (clipped to the
    #: damper's range)
    constant_current_a: float = bounded(min=0, max=100, unit="A", default=0.0)
    #: ``hinf`` across the operating envelope (issue 14; docs/controller.md): the design grid of speeds (km/h,
    #: increasing; one point = unscheduled), and per grid speed the yaw / lateral velocity-weight gains
    #: (alpha_v of H15), the yaw weight of the force allocation (semi_yaw_priority) and the damper-side
    #: current rate limit; linear in the speed between grid points, clamped outside
    schedule_speeds_kmh: tuple[float, ...] = (200.0, 250.0, 300.0, 350.0)
    schedule_yaw_velocity_gain: tuple[float, ...] = (45.0, 45.0, 45.0, 45.0)
    schedule_lateral_velocity_gain: tuple[float, ...] = (40.0, 40.0, 40.0, 40.0)
    schedule_yaw_priority: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    schedule_current_rate_a_per_s: tuple[float, ...] = (10.0, 20.0, 15.0, 15.0)
    #: ``hinf``: designed from what a user has (issue 14): the controller's damper model (``identified``: the
    #: ``railmr damper identify`` result of ``semi_damper_model_file``, "" = the shipped one; ``table``: the
    #: plant's own Table 2) and the observer's accelerometer model (white noise, random-walk bias per sensor)
    semi_damper_model: Literal["identified", "table"] = "identified"
    semi_damper_model_file: str = ""
    semi_observer_noise_m_s2: float = bounded(gt=0, unit="m/s^2", default=0.08)
    semi_observer_bias_rate_m_s2: float = bounded(min=0, unit="m/s^2/sqrt(s)", default=1.0e-3)

    def __post_init__(self):
        v = self.schedule_speeds_kmh
        if not v or any(b <= a for a, b in zip(v, v[1:])) or not all(x > 0 for x in v):
            raise ParameterError(f"controller.schedule_speeds_kmh must be positive and increasing, got {list(v)}")
        for name in ("schedule_yaw_velocity_gain", "schedule_lateral_velocity_gain", "schedule_yaw_priority",
                     "schedule_current_rate_a_per_s"):
            vals = getattr(self, name)
            if len(vals) != len(v):
                raise ParameterError(f"controller.{name}: one value per schedule speed ({len(v)}), got {len(vals)}")
            if not all(x > 0 if name != "schedule_current_rate_a_per_s" else x >= 0 for x in vals):
                raise ParameterError(f"controller.{name}: values must be > 0 (rates >= 0), got {list(vals)}")

    def with_(self, **changes) -> ControllerParams:
        """A copy with some fields changed (for tests and studies)."""
        return replace(self, **changes)


def controller_params_from_mapping(params) -> ControllerParams:
    return dataclass_from_section(ControllerParams, section(params, "controller"), "controller")

