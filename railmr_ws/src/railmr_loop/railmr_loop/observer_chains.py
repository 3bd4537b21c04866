"""Observer-based semi-active chains (docs/controller.md O1-O5, errata H13-H16, A6).

These chains need the damper side with ``damper_controller.velocity_source: observer`` and the
current rate limit, matching the replica inside the system controller, so they are composed
together here; :mod:`.chains` registers them under their names.

* ``hinf`` (the paper's structure with corrections, errata H13-H16, A6, and across the operating
  envelope, issue 14): the semi-active H∞ re-synthesis (``railmr control synth --variant semi-active``) on
  the observer's damper-point velocity predicted 50 ms ahead -> current shaping (a feasible current for
  the H∞ force, S1) -> limiter (eq 38) -> envelope-trained ANFIS (A7) -> current rate limit -> MR damper; speed-
  scheduled (the observer, one H∞ design per grid speed, the allocation's yaw weight and the rate limit,
  interpolated on ``controller.schedule_speeds_kmh``) and designed from what a user has (the identified
  damper model, an observer with accelerometer noise and bias states, the nominal vehicle);
  ``hinf-ideal-inverse``: the same with the exact inverse (of the controller's damper model) instead of ANFIS;
* ``hinf-unscheduled``: the issue-4 ``hinf`` (one design at ``simulation.speed_kmh``, the plant's own
  Table 2 damper, the ``velocity_estimator`` observer without bias states), for comparison;
* ``hinf-observer``: the ``hinf-printed`` H∞ controller (eqs 31-37, corrections H1-H11) fed with the
  observer's accelerometers predicted 50 ms ahead -> limiter (eq 38, predicted piston velocity)
  -> ANFIS -> current rate limit (10 A/s) -> MR damper;
* ``observer-skyhook`` (own design): current shaping (semi_active.py) with v_b, v_r from the
  observer prediction -> limiter -> ANFIS -> current rate limit (15 A/s) -> MR damper.
"""
from __future__ import annotations

import dataclasses

from railmr_controller.hinf_controller import ScheduledHinfController
from railmr_controller.io import load_design
from railmr_controller.observer_control import ObserverDemandController
from railmr_controller.parameters import ControllerParams
from railmr_controller.semi_active import CurrentShapingController

from .components import (
    anfis_model,
    controller_damper_model,
    damper_controller,
    mr_dampers,
    scheduled_observer,
    speed_schedule,
    system_controller,
)
from .design_cache import hinf_design_file
from .engine import Chain
from .kernels.components import kernelize
from .params import RailmrParams

#: the speed-scheduled chains of the semi-active H-infinity re-synthesis (ANFIS / exact inverse; issue 14)
SCHEDULED_HINF = ("hinf", "hinf-ideal-inverse")
#: every chain of the semi-active H-infinity re-synthesis
SEMI_ACTIVE_HINF = (*SCHEDULED_HINF, "hinf-unscheduled")
NAMES = (*SEMI_ACTIVE_HINF, "hinf-observer", "observer-skyhook")
#: the chains the compiled kernels implement (``hinf-observer`` runs on the reference components)
KERNEL_NAMES = (*SEMI_ACTIVE_HINF, "observer-skyhook")


def damper_overrides(name: str, cp: ControllerParams) -> dict:
    """Damper-controller settings of an observer chain (O2, O5; the replica inside the system
    controller must use the same ones); ``cp`` is the ``controller`` section."""
    if name in SEMI_ACTIVE_HINF:
        rate = cp.semi_current_rate_a_per_s
    elif name == "hinf-observer":
        rate = cp.hinf_observer_current_rate_a_per_s
    else:
        rate = cp.observer_sky_current_rate_a_per_s
    return {"velocity_source": "observer", "current_lowpass_hz": 0.0, "current_rate_a_per_s": rate}


def grid_design_params(params: RailmrParams, k: int) -> RailmrParams:
    """The parameters of the H-infinity design at grid speed ``k`` of the scheduled ``hinf``: the semi-active
    variant with that speed's velocity-weight gains (``controller.schedule_*_velocity_gain``)."""
    cp = params.controller
    cp_k = cp.with_(semi_yaw_velocity_weight=dataclasses.replace(cp.semi_yaw_velocity_weight,
                                                                 gain=cp.schedule_yaw_velocity_gain[k]),
                    semi_lateral_velocity_weight=dataclasses.replace(cp.semi_lateral_velocity_weight,
                                                                     gain=cp.schedule_lateral_velocity_gain[k]))
    return dataclasses.replace(params, controller=cp_k)


def _scheduled_hinf(name: str, params: RailmrParams, inverse: str) -> tuple:
    """System and damper controller of the scheduled ``hinf`` (see the module docstring)."""
    cp, dt = params.controller, params.control_period_s
    sched = speed_schedule(params)
    design = dataclasses.replace(params, damper=controller_damper_model(params))   # the controller's model
    model = anfis_model(design, which="envelope") if inverse == "anfis" else None    # errata A7
    rates = cp.schedule_current_rate_a_per_s
    changes = {"velocity_source": "observer", "current_lowpass_hz": 0.0, "current_rate_a_per_s": rates[0]}
    sides = [damper_controller(design, inverse=inverse, model=model, observer=scheduled_observer(design),
                               rate_schedule=(sched, rates), **changes) for _ in range(2)]
    designs = [load_design(hinf_design_file(grid_design_params(design, k), "semi-active")).system_controller("hinf")
               for k in range(sched.n)]
    system = CurrentShapingController(
        design.damper, design.velocity_estimator, dt, predict_s=cp.semi_predict_s, leak_hz=cp.skyhook_leak_hz,
        clip=True, current_lowpass_hz=cp.semi_current_lowpass_hz, current_rate_a_per_s=0.0,
        observer_replica=sides[0], demand=ScheduledHinfController(designs, sched), demand_input="damper_point_velocity",
        allocation_yaw_weight=cp.schedule_yaw_priority[0], yaw_weight_schedule=(sched, cp.schedule_yaw_priority))
    return system, sides[1]


def build_observer_chain(name: str, params: RailmrParams, *, inverse: str | None = None,
                         kernels: bool = True) -> Chain:
    """The chain ``name`` (one of :data:`NAMES`).

    ``inverse`` overrides the damper side's inverse model (``anfis`` / ``exact``; default: ANFIS,
    exact for ``hinf-ideal-inverse``). The speed-scheduled ``hinf`` uses the envelope-trained ANFIS model
    (``anfis.envelope_model_file``, errata A7), ``hinf-unscheduled`` the loop-trained one (``anfis.loop_model_file``,
    errata A6). ``kernels``: run the chains of :data:`KERNEL_NAMES` on
    the compiled kernels (``railmr_loop.kernels``: the same numbers, ~100x faster); ``False``: the
    readable reference components."""
    if name not in NAMES:
        raise ValueError(f"unknown observer chain {name!r} (known: {', '.join(NAMES)})")
    cp, dt = params.controller, params.control_period_s
    inverse = inverse or ("exact" if name == "hinf-ideal-inverse" else "anfis")
    if name in SCHEDULED_HINF:
        system, damper = _scheduled_hinf(name, params, inverse)
        ds, da = params.delay_steps()
        chain = Chain(name=name, system_controller=system, damper_controller=damper, actuator=mr_dampers(params),
                      sensing_delay_steps=ds, actuation_delay_steps=da,
                      info={"observer": True, "scheduled": system.scheduled})
        return kernelize(chain) if kernels else chain
    model = anfis_model(params, "loop" if name in SEMI_ACTIVE_HINF else "paper") if inverse == "anfis" else None
    changes = damper_overrides(name, cp)
    replica = damper_controller(params, inverse=inverse, model=model, **changes)
    damper = damper_controller(params, inverse=inverse, model=model, **changes)
    if name in SEMI_ACTIVE_HINF:
        # the semi-active H-infinity re-synthesis (errata H13-H16) on the observer's predicted
        # damper-point velocity, its force turned into a feasible current (S1)
        hinf = load_design(hinf_design_file(params, "semi-active")).system_controller("hinf")
        system = CurrentShapingController(
            params.damper, params.velocity_estimator, dt, predict_s=cp.semi_predict_s, leak_hz=cp.skyhook_leak_hz,
            clip=True, current_lowpass_hz=cp.semi_current_lowpass_hz, current_rate_a_per_s=0.0,
            observer_replica=replica, demand=hinf, demand_input="damper_point_velocity",
            allocation_yaw_weight=cp.semi_yaw_priority)
    elif name == "hinf-observer":
        system = ObserverDemandController(replica, hinf=system_controller("hinf-printed", params))
    else:
        system = CurrentShapingController(
            params.damper, params.velocity_estimator, dt, c_sky=cp.observer_sky_c_n_s_per_m,
            predict_s=cp.observer_sky_predict_s, leak_hz=cp.skyhook_leak_hz, clip=True,
            current_lowpass_hz=cp.observer_sky_current_lowpass_hz, current_rate_a_per_s=0.0,
            observer_replica=replica)
    ds, da = params.delay_steps()
    chain = Chain(name=name, system_controller=system, damper_controller=damper, actuator=mr_dampers(params),
                  sensing_delay_steps=ds, actuation_delay_steps=da, info={"observer": True})
    if kernels and name in KERNEL_NAMES:
        return kernelize(chain)
    return chain
