"""The components of a chain, built from the typed parameters (used by :mod:`.chains` and
:mod:`.observer_chains`): the damper side (ANFIS model, Kalman observer, damper controller, MR
dampers) and the system controllers of :data:`railmr_controller.registry.CONTROLLERS`.
"""
from __future__ import annotations

import dataclasses

from railmr_controller.baselines import SkyhookController, ZeroForceController
from railmr_controller.io import load_design
from railmr_controller.registry import spec
from railmr_controller.semi_active import CurrentShapingController
from railmr_damper.anfis import ENVELOPE_MODEL_FILE, LOOP_MODEL_FILE, AnfisModel, load_anfis
from railmr_damper.bouc_wen import BoucWenParams, MRDamperPair, damper_params_from_file
from railmr_damper.damper_controller import ConstantCurrentDamperController, make_damper_controller
from railmr_damper.velocity_estimator import ObserverParams, PlantObserver, ScheduledObserver, observer_params
from railmr_msgs_py.params import with_changes
from railmr_plant.speed import SpeedSchedule

from .design_cache import hinf_design_file
from .params import RailmrParams

#: H-infinity system types of the registry and the design variant they use.
HINF_VARIANT = {"hinf": "paper", "hinf-shaped": "paper", "hinf-delay": "delay"}


# ------------------------------------------------------------------ damper side

#: which ANFIS model: the paper's (section 3.2.1 data), the loop-trained (errata A6), the envelope-trained (A7)
ANFIS_MODELS = ("paper", "loop", "envelope")


def anfis_model(params: RailmrParams, which: str = "paper") -> AnfisModel:
    """The ANFIS inverse model of ``anfis.model_file`` (``which="paper"``, the default), ``anfis.loop_model_file``
    (``"loop"``, errata A6) or ``anfis.envelope_model_file`` (``"envelope"``, A7); an empty file name is the model
    shipped with railmr_damper."""
    if which not in ANFIS_MODELS:
        raise ValueError(f"ANFIS model must be one of {ANFIS_MODELS}, got {which!r}")
    a = params.anfis
    files = {"paper": a.model_file or None, "loop": a.loop_model_file or LOOP_MODEL_FILE,
             "envelope": a.envelope_model_file or ENVELOPE_MODEL_FILE}
    return load_anfis(files[which])


def plant_observer(params: RailmrParams) -> PlantObserver:
    """The Kalman state observer of the damper side (``velocity_estimator.observer_*``)."""
    return PlantObserver(params.plant, params.control_period_s, observer_params(params.velocity_estimator))


def speed_schedule(params: RailmrParams) -> SpeedSchedule:
    """The design grid of the scheduled ``hinf`` (``controller.schedule_speeds_kmh``)."""
    return SpeedSchedule.from_kmh(params.controller.schedule_speeds_kmh)


def hinf_observer_params(params: RailmrParams) -> ObserverParams:
    """The scheduled ``hinf``'s observer settings: its accelerometer model (``controller.semi_observer_*``),
    the track-noise scale of ``velocity_estimator``."""
    cp = params.controller
    return ObserverParams(noise_m_s2=cp.semi_observer_noise_m_s2,
                          track_scale=params.velocity_estimator.observer_track_scale,
                          bias_rate_m_s2=cp.semi_observer_bias_rate_m_s2)


_OBSERVER_GRIDS: dict[str, list[PlantObserver]] = {}


def observer_grid(params: RailmrParams, schedule: SpeedSchedule, settings: ObserverParams) -> list[PlantObserver]:
    """One observer per grid speed (solved once per process and parameter set; the scheduled observers share
    their matrices, each keeps its own state)."""
    key = params.digest("vehicle", "track", extra=[params.control_period_s, schedule.speeds_m_s, repr(settings)])
    if key not in _OBSERVER_GRIDS:
        if len(_OBSERVER_GRIDS) >= 8:
            _OBSERVER_GRIDS.pop(next(iter(_OBSERVER_GRIDS)))
        _OBSERVER_GRIDS[key] = [PlantObserver(params.plant, params.control_period_s, settings, speed_m_s=v)
                                for v in schedule.speeds_m_s]
    return _OBSERVER_GRIDS[key]


def scheduled_observer(params: RailmrParams) -> ScheduledObserver:
    """The speed-scheduled Kalman observer of the ``hinf`` chain (issue 14)."""
    sched = speed_schedule(params)
    return ScheduledObserver(observer_grid(params, sched, hinf_observer_params(params)), sched)


def controller_damper_model(params: RailmrParams) -> BoucWenParams:
    """The damper model the ``hinf`` chain's controller side uses (``controller.semi_damper_model``): the
    identified one (the ten Bouc-Wen coefficients of ``railmr damper identify``; current range, driver and
    dampers per bogie from ``damper``) or Table 2 itself (``damper``, the plant's own)."""
    cp = params.controller
    if cp.semi_damper_model == "table":
        return params.damper
    ident = damper_params_from_file(cp.semi_damper_model_file or None)
    keep = ("current_min_a", "current_max_a", "driver_time_constant_s", "dampers_per_bogie")
    return dataclasses.replace(ident, **{k: getattr(params.damper, k) for k in keep})


def damper_controller(params: RailmrParams, *, inverse: str | None = None, model: AnfisModel | None = None,
                      actuator=None, observer=None, rate_schedule=None, **config_changes):
    """The damper controller of the ``damper_controller`` section (``inverse`` and ``config_changes``
    override its keys; ``model``: the ANFIS model, default :func:`anfis_model`; ``observer``: the
    observer with ``velocity_source: observer``, default :func:`plant_observer`; ``rate_schedule``: a
    scheduled rate limit, ``(SpeedSchedule, rates)``)."""
    if inverse is not None:
        config_changes["inverse"] = inverse
    cfg = with_changes(params.damper_controller, "damper_controller", **config_changes)
    extra = {"rate_schedule": rate_schedule}
    if cfg.velocity_source == "observer":
        extra.update(observer=observer or plant_observer(params), delay_steps=params.delay_steps())
    if cfg.inverse == "anfis" and model is None:
        model = anfis_model(params)
    return make_damper_controller(params.damper, cfg, params.velocity_estimator, params.control_period_s,
                                  anfis_model=model, actuator=actuator, **extra)


def constant_current_controller(params: RailmrParams, current_a: float) -> ConstantCurrentDamperController:
    """The damper side of the ``constant-*`` chains: ``current_a`` on both dampers."""
    return ConstantCurrentDamperController(params.damper, params.control_period_s, current_a, params.velocity_estimator)


def mr_dampers(params: RailmrParams) -> MRDamperPair:
    """The virtual MR dampers of both bogies (modified Bouc-Wen, Table 2)."""
    return MRDamperPair(params.damper, params.control_period_s)


# ------------------------------------------------------------------ system controllers

def system_controller(name: str, params: RailmrParams, *, design_file=None):
    """The system controller of the registry's controller ``name`` (``None`` for ``passive``).

    ``design_file``: a saved H-infinity design (:mod:`railmr_controller.io`); by default the cached
    design of the variant this controller uses (:func:`~railmr_loop.design_cache.hinf_design_file`).
    """
    s = spec(name)
    cp, dt = params.controller, params.control_period_s
    if s.system == "none":
        return None
    if s.system == "zero":
        return ZeroForceController()
    if s.system == "skyhook":
        return SkyhookController(cp.skyhook_c_n_s_per_m, dt, cp.skyhook_leak_hz)
    if design_file is None and s.system in HINF_VARIANT:
        design_file = hinf_design_file(params, HINF_VARIANT[s.system])
    if s.system == "predictive-skyhook" or s.system == "hinf-shaped":
        demand = system_controller("hinf-printed", params, design_file=design_file) \
            if s.system == "hinf-shaped" else None
        return CurrentShapingController(
            params.damper, params.velocity_estimator, dt, c_sky=cp.shaping_c_sky_n_s_per_m,
            predict_s=cp.shaping_predict_s, leak_hz=cp.skyhook_leak_hz, clip=cp.shaping_clip,
            current_lowpass_hz=cp.shaping_current_lowpass_hz, current_rate_a_per_s=cp.shaping_current_rate_a_per_s,
            demand=demand, demand_gain=cp.shaping_hinf_gain)
    return load_design(design_file).system_controller(name)
