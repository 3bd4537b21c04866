"""The system controllers by name, and what each needs from the damper side.

:func:`build_system_controller` returns the :class:`SystemController` of a name (``None``
for ``passive``: the passive vehicle runs with no components). The damper-side pieces
(force limiter eq 38, ANFIS / exact inverse, virtual MR damper) are built in
``railmr_damper``; :data:`CONTROLLERS` says which each name needs, so the chains can be
composed (``railmr_bringup``):

==========================  =====================  ==================================  ============
name                        system controller      damper controller                   actuator
==========================  =====================  ==================================  ============
passive                     none                   none                                none (C2y)
hinf-printed                H∞ (printed design)    limiter (eq 38) + ANFIS inverse      MR damper
hinf-printed-ideal-inverse  H∞ (printed design)    limiter (eq 38) + exact inverse      MR damper
active-hinf                 H∞ (printed design)    none                                 IdealActuator
skyhook                     skyhook (clipped)      limiter (eq 38) + ANFIS inverse      MR damper
hinf-delay                  delay-aware H∞         limiter (eq 38) + ANFIS inverse      MR damper
active-hinf-delay           delay-aware H∞         none                                 IdealActuator
predictive-skyhook          current shaping (sky)  limiter (eq 38) + ANFIS inverse      MR damper
hinf-shaped                 current shaping (H∞)   limiter (eq 38) + ANFIS inverse      MR damper
==========================  =====================  ==================================  ============

``hinf`` and ``hinf-ideal-inverse`` (the semi-active H∞ re-synthesis on the Kalman observer,
errata H13-H16) and the other observer chains are composed in :mod:`.observer_study`.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Literal

from railmr_msgs_py.errors import RailmrUserError

DamperSide = Literal["none", "limiter+anfis", "limiter+exact-inverse"]
ActuatorKind = Literal["none", "mr-damper", "ideal"]


@dataclass(frozen=True)
class ControllerSpec:
    name: str
    description: str
    system: Literal["none", "hinf", "hinf-delay", "skyhook", "predictive-skyhook", "hinf-shaped"]
    damper_side: DamperSide
    actuator: ActuatorKind

    @property
    def semi_active(self) -> bool:
        """True if the plant runs without its passive lateral dampers (C2y = 0)."""
        return self.actuator != "none"


CONTROLLERS: dict[str, ControllerSpec] = {s.name: s for s in (
    ControllerSpec("passive", "Table A1 passive viscous dampers (C2y), no control", "none", "none", "none"),
    ControllerSpec("hinf-printed", "H-infinity K_Y + K_L as printed (eqs 31-37, corrections H1-H12) -> limiter "
                   "(eq 38, accelerometer velocity estimate) -> ANFIS -> MR dampers",
                   "hinf", "limiter+anfis", "mr-damper"),
    ControllerSpec("hinf-printed-ideal-inverse", "as hinf-printed, exact inverse of the damper model instead of ANFIS",
                   "hinf", "limiter+exact-inverse", "mr-damper"),
    ControllerSpec("active-hinf", "the hinf-printed system controller on an ideal force actuator (no damper limits)",
                   "hinf", "none", "ideal"),
    ControllerSpec("skyhook", "clipped skyhook on the car-body damper-point velocity, MR dampers",
                   "skyhook", "limiter+anfis", "mr-damper"),
    ControllerSpec("hinf-delay", "delay-aware H-infinity (Pade loop-delay model, force roll-off), MR dampers",
                   "hinf-delay", "limiter+anfis", "mr-damper"),
    ControllerSpec("active-hinf-delay", "the hinf-delay system controller on an ideal force actuator",
                   "hinf-delay", "none", "ideal"),
    ControllerSpec("predictive-skyhook", "own design: skyhook demand predicted 50 ms ahead -> smooth current -> "
                   "feasible force (semi_active.py), MR dampers, ANFIS inverse",
                   "predictive-skyhook", "limiter+anfis", "mr-damper"),
    ControllerSpec("hinf-shaped", "the hinf-printed H-infinity force as demand of the current-shaping controller "
                   "(semi_active.py), MR dampers, ANFIS inverse", "hinf-shaped", "limiter+anfis", "mr-damper"),
)}

_DESIGN_CACHE: dict[str, object] = {}


class UnknownControllerError(RailmrUserError):
    pass


def controller_names() -> tuple[str, ...]:
    return tuple(CONTROLLERS)


def spec(name: str) -> ControllerSpec:
    try:
        return CONTROLLERS[name]
    except KeyError:
        raise UnknownControllerError(
            f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})") from None


def _params(params):
    from railmr_msgs_py.params import load_params_file
    from railmr_plant.parameters import plant_params_from_mapping

    from .parameters import controller_params_from_mapping
    mapping = load_params_file(params) if params is None or not isinstance(params, dict) else params
    return mapping, plant_params_from_mapping(mapping), controller_params_from_mapping(mapping)


def hinf_design(params=None, variant: str = "paper"):
    """The (cached) :class:`~railmr_controller.design.HinfDesign` for these parameters."""
    from .design import design_hinf
    mapping, pp, cp = _params(params)
    key = hashlib.sha256(json.dumps([mapping.get("controller"), mapping.get("vehicle"),
                                     pp.simulation.control_period_s, variant],
                                    sort_keys=True, default=str).encode()).hexdigest()
    if key not in _DESIGN_CACHE:
        _DESIGN_CACHE[key] = design_hinf(pp.vehicle, cp, pp.simulation.control_period_s, variant)
    return _DESIGN_CACHE[key]


def build_system_controller(name: str, params=None, *, design_file=None):
    """The :class:`SystemController` called ``name`` (``None`` for ``passive``).

    ``params``: a loaded ``ros__parameters`` mapping, a params-file path, or ``None`` (the
    shipped file). ``design_file``: a saved H-infinity design (:mod:`.io`) to use instead
    of synthesising (synthesis takes a few seconds; designs are cached per parameters).
    """
    s = spec(name)
    if s.system == "none":
        return None
    if s.system == "skyhook":
        from .baselines import SkyhookController
        _, pp, cp = _params(params)
        return SkyhookController(cp.skyhook_c_n_s_per_m, pp.simulation.control_period_s, cp.skyhook_leak_hz)
    if s.system in ("predictive-skyhook", "hinf-shaped"):
        return _shaping_controller(name, params, design_file)
    if design_file is not None:
        from .io import load_design
        design = load_design(design_file)
    else:
        design = hinf_design(params, "paper" if s.system == "hinf" else "delay")
    return design.system_controller(name)


def _shaping_controller(name: str, params, design_file=None):
    from railmr_damper.bouc_wen import damper_params_from_mapping
    from railmr_damper.velocity_estimator import velocity_estimator_params_from_mapping

    from .semi_active import CurrentShapingController
    mapping, pp, cp = _params(params)
    demand = None
    if spec(name).system == "hinf-shaped":
        demand = build_system_controller("hinf-printed", mapping, design_file=design_file)
    return CurrentShapingController(
        damper_params_from_mapping(mapping), velocity_estimator_params_from_mapping(mapping),
        pp.simulation.control_period_s, c_sky=cp.shaping_c_sky_n_s_per_m, predict_s=cp.shaping_predict_s,
        leak_hz=cp.skyhook_leak_hz, clip=cp.shaping_clip, current_lowpass_hz=cp.shaping_current_lowpass_hz,
        current_rate_a_per_s=cp.shaping_current_rate_a_per_s, demand=demand, demand_gain=cp.shaping_hinf_gain)


def build_actuator(name: str):
    """The actuator a name needs from this package: :class:`IdealActuator` for ``active-*``
    names, ``None`` otherwise (MR dampers come from railmr_damper, or the passive plant)."""
    if spec(name).actuator == "ideal":
        from .actuators import IdealActuator
        return IdealActuator()
    return None
