"""Training data for the ANFIS inverse from the vehicle loop itself (errata A6, issue 4).

The paper trains ANFIS on a 0-3 Hz random piston motion of +-40 mm and a 0-1 A random
current (section 3.2.1, :func:`railmr_damper.anfis_data.make_training_data`). In the vehicle
loop the piston moves far less and the current follows a skyhook-like law, so that model is
used mostly where it was not trained (measured: ANFIS costs 4-6 points of car-body RMS
reduction against the exact inverse on the same demand). The loop-trained model keeps the
network (inputs v_k, v_k-1, v_k-2, F_k, F_k-1; 32 rules) and the hybrid training, and
changes only the excitation: the true piston velocity and the coil current of
``observer-skyhook`` runs with the exact inverse on ``anfis.loop_seeds`` (both dampers,
concatenated), the force from the same Bouc-Wen model. First half trains, second half checks,
as in the paper. The seeds are not among the evaluation seeds 1-20.

The envelope-trained model (errata A7, the speed-scheduled ``hinf``'s): the same network and training on the
``hinf-ideal-inverse`` loop at every grid speed (:func:`envelope_training_data`).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from railmr_damper.anfis_data import AnfisData, anfis_data_from_signals

from .components import controller_damper_model
from .engine import run
from .observer_chains import build_observer_chain
from .params import RailmrParams


def trained_on(seeds: Sequence[int]) -> str:
    """The ``trained_on`` metadata of a loop-trained model."""
    return (f"loop excitation (errata A6): piston velocity and coil current of observer-skyhook runs with the "
            f"exact inverse on track seeds {[int(s) for s in seeds]}, both dampers")


def loop_training_data(params: RailmrParams, seeds: Sequence[int] | None = None,
                       progress: Callable[[int, int], None] | None = None) -> AnfisData:
    """:class:`~railmr_damper.anfis_data.AnfisData` from vehicle runs (see the module text)."""
    seeds = tuple(params.anfis.loop_seeds if seeds is None else seeds)
    if not seeds:
        raise ValueError("anfis.loop_seeds is empty")
    return _data_from_runs(params.damper, [(params, "observer-skyhook", s) for s in seeds], progress)


def _data_from_runs(damper, runs, progress: Callable[[int, int], None] | None) -> AnfisData:
    """ANFIS data from vehicle runs ``[(params, chain name, seed), ...]`` of observer chains with the exact inverse:
    the true piston velocity and coil current of both dampers of each run, one after the other in the order given,
    the force from ``damper``'s model."""
    velocity, current = [], []
    for k, (p, name, seed) in enumerate(runs):
        r = run(p.plant, build_observer_chain(name, p, inverse="exact"), seed=int(seed))
        velocity += list(r.piston_velocity_m_s.T)        # both dampers, one after the other
        current += list(r.current_a.T)
        if progress is not None:
            progress(k + 1, len(runs))
    v, cur = np.concatenate(velocity), np.concatenate(current)
    dt = runs[0][0].plant.simulation.control_period_s
    return anfis_data_from_signals(damper, dt, np.cumsum(v) * dt, v, cur)


#: the chain whose loop makes the envelope-trained model's data (errata A7): the scheduled ``hinf`` itself with
#: the exact inverse, so the data are the current law ANFIS has to reproduce
ENVELOPE_CHAIN = "hinf-ideal-inverse"
#: the damper-side current rate limits of the training runs (A/s per grid speed): the H18 schedule before A7, with
#: which the shipped model was made (the shipped rates, 10 / 20 / 15 / 15, were then tuned with that model), so that
#: ``railmr damper train-anfis --excitation envelope`` makes the shipped model again; a grid of another length trains
#: with its own ``controller.schedule_current_rate_a_per_s``
ENVELOPE_TRAINING_RATES_A_PER_S = (6.0, 12.0, 15.0, 15.0)


def envelope_training_rates(params: RailmrParams) -> tuple[float, ...]:
    """The current rate limits of the envelope training runs (:data:`ENVELOPE_TRAINING_RATES_A_PER_S` on a
    four-speed grid, else the grid's own)."""
    own = tuple(float(r) for r in params.controller.schedule_current_rate_a_per_s)
    return ENVELOPE_TRAINING_RATES_A_PER_S if len(own) == len(ENVELOPE_TRAINING_RATES_A_PER_S) else own


def envelope_trained_on(seeds: Sequence[int], speeds_kmh: Sequence[float], rates_a_per_s: Sequence[float]) -> str:
    """The ``trained_on`` metadata of an envelope-trained model."""
    return (f"envelope excitation (errata A7): piston velocity and coil current of {ENVELOPE_CHAIN} runs on track "
            f"seeds {[int(s) for s in seeds]} at {[float(v) for v in speeds_kmh]} km/h (current rate limits "
            f"{[float(r) for r in rates_a_per_s]} A/s), both dampers, force from the controller's damper model")


def envelope_training_data(params: RailmrParams, seeds: Sequence[int] | None = None,
                           speeds_kmh: Sequence[float] | None = None,
                           progress: Callable[[int, int], None] | None = None) -> AnfisData:
    """The data of the envelope-trained ANFIS of the speed-scheduled ``hinf`` (errata A7).

    The A6 data are ``observer-skyhook`` runs at one speed with the Table 2 force; the scheduled ``hinf`` runs
    at every speed of its grid, with another current law and the identified damper model on its controller side,
    and the A6 model misses its wanted current by 0.12-0.14 A on average at 200 km/h (p99 0.9 A, measured
    without the rate limit), which rolls the bogies. Here: :data:`ENVELOPE_CHAIN` (the same chain with the exact
    inverse of the controller's damper model, the rate limits of :func:`envelope_training_rates`) on
    ``anfis.loop_seeds`` at each of ``speeds_kmh`` (default ``controller.schedule_speeds_kmh``), the true piston
    velocity and the coil current of both dampers; the
    force from the controller's damper model (``controller.semi_damper_model``: the one the damper side inverts).
    Ordered seed by seed, so with two seeds the first trains and the second checks (as A6)."""
    seeds = tuple(params.anfis.loop_seeds if seeds is None else seeds)
    speeds = tuple(params.controller.schedule_speeds_kmh if speeds_kmh is None else speeds_kmh)
    if not seeds or not speeds:
        raise ValueError("envelope training data need at least one seed (anfis.loop_seeds) and one speed")
    rates = list(envelope_training_rates(params))
    grid = [params.with_overrides({"simulation.speed_kmh": float(kmh),
                                   "controller.schedule_current_rate_a_per_s": rates}) for kmh in speeds]
    return _data_from_runs(controller_damper_model(params), [(p, ENVELOPE_CHAIN, s) for s in seeds for p in grid],
                           progress)
