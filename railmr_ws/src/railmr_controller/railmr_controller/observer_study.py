"""Observer-based semi-active chains (issue 4, docs/controller.md O1-O5).

These chains need the damper side with ``damper_controller.velocity_source: observer`` and the
current rate limit, matching the replica inside the system controller, so they are composed
here; ``railmr_bringup.chains`` registers them under their names (``railmr sim/compare``), and
``python -m railmr_controller.semi_active_study hinf-observer observer-skyhook`` runs their study.

* ``hinf`` (the paper's structure with corrections, errata H13-H16, A6): the semi-active H∞
  re-synthesis (``railmr control synth --variant semi-active``) on the observer's damper-point
  velocity predicted 50 ms ahead -> current shaping (a feasible current for the H∞ force, S1; its
  low-pass off by default) -> limiter (eq 38) -> loop-trained ANFIS -> current rate limit (15 A/s, the
  anti-chatter filter) -> MR damper;
  ``hinf-ideal-inverse``: the same with the exact inverse instead of ANFIS;
* ``hinf-observer``: the ``hinf-printed`` H∞ controller (eqs 31-37, corrections H1-H11) fed with the
  observer's accelerometers predicted 50 ms ahead -> limiter (eq 38, predicted piston velocity)
  -> ANFIS -> current rate limit (10 A/s) -> MR damper;
* ``observer-skyhook`` (own design): current shaping (semi_active.py) with v_b, v_r from the
  observer prediction -> limiter -> ANFIS -> current rate limit (15 A/s) -> MR damper.
"""
from __future__ import annotations

import copy

#: damper-side settings of the observer chains (O2, O5), per chain (the measured 20-seed settings)
def damper_overrides(name: str, cp) -> dict:
    """Damper-controller settings of an observer chain (the replica inside the system controller
    must use the same ones); ``cp`` is the :class:`ControllerParams` of the parameter file."""
    if name in SEMI_ACTIVE_HINF:
        rate = cp.semi_current_rate_a_per_s
    elif name == "hinf-observer":
        rate = cp.hinf_observer_current_rate_a_per_s
    else:
        rate = cp.observer_sky_current_rate_a_per_s
    return {"velocity_source": "observer", "current_lowpass_hz": 0.0, "current_rate_a_per_s": rate}


#: the chains of the semi-active H-infinity re-synthesis (ANFIS / exact inverse)
SEMI_ACTIVE_HINF = ("hinf", "hinf-ideal-inverse")
NAMES = (*SEMI_ACTIVE_HINF, "hinf-observer", "observer-skyhook")


def build_observer_chain(name: str, mapping, *, inverse: str | None = None):
    """An engine :class:`~railmr_bringup.engine.Chain` of ``name`` (one of :data:`NAMES`).

    ``inverse`` overrides the damper side's inverse model (``anfis`` / ``exact``; default: ANFIS,
    exact for ``hinf-ideal-inverse``). The ``hinf`` chains use the loop-trained ANFIS model
    (``anfis.loop_model_file``, errata A6)."""
    from railmr_bringup.chains import _delay_steps, _dt, hinf_design_file, loop_params_from_mapping
    from railmr_bringup.engine import Chain
    from railmr_damper.bouc_wen import damper_params_from_mapping
    from railmr_damper.damper_controller import make_damper_controller, make_damper_pair
    from railmr_damper.velocity_estimator import velocity_estimator_params_from_mapping

    from .io import load_design
    from .observer_control import ObserverDemandController
    from .registry import build_system_controller
    from .semi_active import CurrentShapingController
    if name not in NAMES:
        raise ValueError(f"unknown observer chain {name!r} (known: {', '.join(NAMES)})")
    m = copy.deepcopy(dict(mapping))
    from .parameters import controller_params_from_mapping
    cp = controller_params_from_mapping(m)
    m["damper_controller"] = dict(m.get("damper_controller", {}), **damper_overrides(name, cp))
    if name in SEMI_ACTIVE_HINF:
        from railmr_damper.anfis import LOOP_MODEL_FILE
        from railmr_damper.anfis_data import anfis_params_from_mapping
        loop_file = anfis_params_from_mapping(m).loop_model_file or str(LOOP_MODEL_FILE)
        m["anfis"] = dict(m.get("anfis", {}), model_file=loop_file)
    inverse = inverse or ("exact" if name == "hinf-ideal-inverse" else "anfis")
    dt = _dt(m)
    lp = loop_params_from_mapping(m)
    replica = make_damper_controller(m, dt=dt, overrides={"inverse": inverse})
    damper = make_damper_controller(m, dt=dt, overrides={"inverse": inverse})
    if name in SEMI_ACTIVE_HINF:
        # the semi-active H-infinity re-synthesis (errata H13-H16) on the observer's predicted
        # damper-point velocity, its force turned into a feasible current (S1)
        hinf = load_design(hinf_design_file(m, "semi-active")).system_controller("hinf")
        system = CurrentShapingController(
            damper_params_from_mapping(m), velocity_estimator_params_from_mapping(m), dt,
            predict_s=cp.semi_predict_s, leak_hz=cp.skyhook_leak_hz, clip=True,
            current_lowpass_hz=cp.semi_current_lowpass_hz, current_rate_a_per_s=0.0, observer_replica=replica,
            demand=hinf, demand_input="damper_point_velocity", allocation_yaw_weight=cp.semi_yaw_priority)
    elif name == "hinf-observer":
        hinf = build_system_controller("hinf-printed", m, design_file=hinf_design_file(m, "paper"))
        system = ObserverDemandController(replica, hinf=hinf)
    else:
        system = CurrentShapingController(
            damper_params_from_mapping(m), velocity_estimator_params_from_mapping(m), dt, c_sky=cp.observer_sky_c_n_s_per_m,
            predict_s=cp.observer_sky_predict_s, leak_hz=cp.skyhook_leak_hz, clip=True,
            current_lowpass_hz=cp.observer_sky_current_lowpass_hz,
            current_rate_a_per_s=0.0, observer_replica=replica)
    return Chain(name=name, system_controller=system, damper_controller=damper, actuator=make_damper_pair(m, dt=dt),
                 sensing_delay_steps=_delay_steps(lp.sensing_delay_s, dt),
                 actuation_delay_steps=_delay_steps(lp.actuation_delay_s, dt), info={"observer": True})
