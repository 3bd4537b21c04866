"""Kernel-backed components of the observer chains, behind the interfaces of ``railmr_plant.interfaces``.

:func:`kernelize` takes an observer chain built from the readable components
(``railmr_loop.observer_chains``) and returns the same chain on the compiled kernels of
:mod:`.observer_chain`: a :class:`KernelShapingController` (system controller with its replica),
a :class:`KernelDamperController`, :class:`KernelMRDampers` and a fused one-run function
(:class:`FusedRun`, used by ``railmr_loop.engine.run``). The arrays are taken from the reference
objects (the same observer gain, design, tables, ANFIS model), so both give the same numbers.

Compilation: every kernel is ``@njit(cache=True)``; the first use on a machine compiles and
caches them next to the module (:func:`warm_up` does it explicitly, before a node reports ready and
during ``make venv``), later processes load the cache.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from railmr_controller.semi_active import CurrentShapingController
from railmr_damper.anfis import load_anfis
from railmr_damper.bouc_wen import DamperInputError, MRDamperPair
from railmr_damper.damper_controller import MODEL_VELOCITY_LIMIT_M_S, ExactInverseDamperController
from railmr_plant.discrete import PlantDivergedError
from railmr_plant.interfaces import DamperCommand
from railmr_plant.plant import Plant
from railmr_plant.speed import SpeedSchedule

from ..engine import Chain, RunResult, limit_blas_once, run
from . import observer_chain as K
from .anfis import model_arrays
from .bouc_wen import coefs
from .observer_batch import run as batch_run


def _c(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


class KernelDamperController:
    """The damper controller (limiter eq 38 + inverse + rate limit, ``velocity_source: observer``) on the
    kernels; a ``DamperController``. ``step(..., predicted_velocity_m_s=v)`` uses the piston velocity the
    system controller's replica predicted instead of running its own (identical) observer."""

    needs_measured_velocity = False
    #: ``step(..., predicted_velocity_m_s=v)`` is understood (``railmr_plant.interfaces.DamperController``)
    accepts_predicted_velocity = True

    def __init__(self, ref):
        if ref.observer is None:
            raise ValueError("the damper-controller kernel needs velocity_source = observer")
        if ref.config.state_source != "model":
            raise ValueError("the damper-controller kernel needs state_source = model")
        self.ref = ref
        ob = ref.observer
        self.dt = ref.dt
        self.n_delay = int(sum(ref.delay_steps))
        Pk, Gs = ob.prediction_matrices(self.n_delay)
        self.ob = (_c(ob.Phi), _c(ob._GF), _c(ob.Cy), _c(ob._DF), _c(ob.L), _c(ob.damper_rows), _c(Pk),
                   _c(Gs if Gs.size else np.zeros((ob.n, 1))))
        # speed scheduling (issue 14): the grid observers' matrices (one grid point: an unscheduled observer)
        grid = getattr(ob, "grid", None) or [ob]
        self.schedule = getattr(ob, "schedule", None) or SpeedSchedule((ob.speed_m_s,))
        pred = [o.prediction_matrices(self.n_delay) for o in grid]
        self.ob_grid = tuple(_c(np.stack(m)) for m in (
            [o.Phi for o in grid], [o._GF for o in grid], [o.Cy for o in grid], [o._DF for o in grid],
            [o.L for o in grid], [p[0] for p in pred],
            [p[1] if p[1].size else np.zeros((ob.n, 1)) for p in pred]))
        rs = ref.rate_schedule
        if rs is not None and rs[0] != self.schedule and rs[0].scheduled:
            raise ValueError("the damper-controller kernel needs the rate limit on the observer's speed grid")
        self.rate_grid = _c(rs[1] if rs is not None and rs[0].scheduled
                            else np.full(self.schedule.n, ref.rate_a_per_s))
        self.carbody_rows = _c(ob.carbody_rows)
        self.bw = coefs(ref.damper)
        exact = isinstance(ref, ExactInverseDamperController)
        self.anfis = model_arrays(load_anfis() if exact else ref.anfis)
        cfg = np.zeros(K.N_DAMPER_CFG)
        cfg[K.C_DT], cfg[K.C_NPAR] = ref.dt, ref.n_per_bogie
        cfg[K.C_ILO], cfg[K.C_IHI] = ref.damper.current_min_a, ref.damper.current_max_a
        cfg[K.C_VLIM], cfg[K.C_LIMITER] = MODEL_VELOCITY_LIMIT_M_S, 1.0 if ref.config.limiter else 0.0
        cfg[K.C_RATE], cfg[K.C_CURLP] = ref.rate_a_per_s, ref._cur_lp
        cfg[K.C_EXACT], cfg[K.C_LAG] = 1.0 if exact else 0.0, ref.model.lag
        self.cfg = cfg
        self.speed_m_s = ref.speed_m_s
        self.reset()

    @property
    def scheduled(self) -> bool:
        return self.schedule.scheduled

    def set_speed(self, speed_m_s: float) -> None:
        """``_BaseDamperController.set_speed``: the observer's matrices and the rate limit at this speed."""
        if speed_m_s == self.speed_m_s or not self.schedule.scheduled:
            self.speed_m_s = speed_m_s
            return
        self.speed_m_s = speed_m_s
        i, j, a = self.schedule.weights(speed_m_s)
        K.blend_observer(self.ob, self.ob_grid, i, j, a)
        self.cfg[K.C_RATE] = (1.0 - a) * self.rate_grid[i] + a * self.rate_grid[j]

    def reset(self) -> None:
        i_lo = self.cfg[K.C_ILO]
        st = np.zeros(K.N_DAMPER_STATE)
        st[K.MI:K.MI + 2] = st[K.OI:K.OI + 2] = st[K.CURF:K.CURF + 2] = i_lo
        st[K.OREP:K.OREP + 2] = np.nan
        self.st = st
        n = self.ob[0].shape[0]
        self.x, self.pred = np.zeros(n), np.zeros(n)
        nh = max(self.n_delay, 1)
        self.f_hist, self.c_hist = np.zeros((nh, 2)), np.full((nh, 2), i_lo)
        self._nan = np.full(2, np.nan)

    def note_current(self, current) -> None:
        """The coils got ``current`` instead of the one computed (the fail-safe current, issue 16): the
        rate limit continues from it and the observer's damper model uses it."""
        cur = _c(current)
        self.st[K.CURF:K.CURF + 2] = cur
        self.c_hist[-1] = cur

    def report_coil_current(self, current) -> None:
        """The coil current the drivers report for the period the observer models next (the period whose
        force the next sample holds; issue 16): the next observe's damper model uses it where it differs from
        the modelled current by more than ``cfg[C_COILTOL]`` (A). Non-finite values are ignored."""
        cur = _c(current).reshape(-1)
        if cur.size != 2:
            raise ValueError(f"coil current report: expected 2 values, got {cur.size}")
        self.st[K.OREP:K.OREP + 2] = np.where(np.isfinite(cur), cur, np.nan)

    @property
    def force_bounds_n(self) -> np.ndarray:
        return self.st[K.BND:K.BND + 4].reshape(2, 2).copy()

    @property
    def bad_input_count(self) -> int:
        return int(self.st[K.BAD])

    def step(self, accelerometers, active_force_n, *, predicted_velocity_m_s=None) -> DamperCommand:
        acc = _c(accelerometers).reshape(-1)
        fa = _c(active_force_n).reshape(-1)
        if acc.size != 4 or fa.size != 2:
            raise ValueError(f"damper controller: expected 4 accelerometers and 2 active forces, "
                             f"got {acc.size} and {fa.size}")
        v = self._nan if predicted_velocity_m_s is None else _c(predicted_velocity_m_s)
        cur, des, ve = np.empty(2), np.empty(2), np.empty(2)
        K.damper_step(self.st, self.x, self.pred, self.f_hist, self.c_hist, self.bw, self.cfg, self.ob, self.n_delay,
                      self.anfis, acc, fa, v, False, cur, des, ve)
        return DamperCommand(current_a=cur, desired_force_n=des, velocity_estimate_m_s=ve)


class KernelShapingController:
    """The current-shaping system controller (``hinf``: the semi-active H∞ force shaped to a feasible
    current, S1; ``observer-skyhook``) with its replica of the damper side, on the kernels; a
    ``SystemController``. After :meth:`step`, :attr:`predicted_piston_velocity_m_s` is the replica's
    prediction of the piston velocity when this force acts (the damper side takes it)."""

    def __init__(self, ref: CurrentShapingController):
        if not isinstance(ref, CurrentShapingController) or ref.replica is None:
            raise ValueError("the shaping kernel needs a current-shaping controller with its observer replica")
        if ref._anfis is not None:
            raise ValueError("the shaping kernel does not implement the ANFIS replica")
        if ref.demand is not None and ref.demand_input != "damper_point_velocity":
            raise ValueError("the shaping kernel needs demand_input = damper_point_velocity")
        self.ref = ref
        self.replica = KernelDamperController(ref.replica)
        self.dt = ref.dt
        h = np.zeros(K.N_SHAPING_CFG)
        h[K.H_DT], h[K.H_NPAR], h[K.H_TAU] = ref.dt, ref.n_par, ref.tau
        h[K.H_CLIP], h[K.H_LP], h[K.H_DI] = 1.0 if ref.clip else 0.0, ref.lp, ref.di
        h[K.H_ILO], h[K.H_IHI], h[K.H_HINF] = ref.i_lo, ref.i_hi, 0.0 if ref.demand is None else 1.0
        h[K.H_CSKY], h[K.H_GAIN], h[K.H_CLP] = ref.c_sky, ref.demand_gain, ref.clp
        h[K.H_W], h[K.H_NG] = ref.allocation_yaw_weight, getattr(ref.demand, "n_designs", 1)
        i, j, a = getattr(ref.demand, "weights", (0, 0, 0.0))
        h[K.H_I], h[K.H_J], h[K.H_A] = i, j, a
        self.hcfg = h
        self.tables = (_c(ref._I), _c(ref._fz), _c(ref._cv))
        h[K.H_MONO] = 1.0 if (ref._fz.size >= 2 and np.all(np.diff(ref._fz) >= 0)
                              and np.all(np.diff(ref._cv) >= 0)) else 0.0
        if ref.demand is not None:
            self.hM, self.hN = _c(ref.demand._M), _c(ref.demand._N)
        else:
            self.hM, self.hN = np.zeros((2, 1)), np.zeros((2, 2))
        # speed scheduling (issue 14): on the replica's observer grid
        self.schedule = self.replica.schedule
        for part in (ref.demand, None if ref.yaw_weight_schedule is None else ref.yaw_weight_schedule):
            sched = part[0] if isinstance(part, tuple) else getattr(part, "schedule", None)
            if sched is not None and sched.scheduled and sched != self.schedule:
                raise ValueError("the shaping kernel needs every scheduled part on the observer's speed grid")
        ws = ref.yaw_weight_schedule
        self.w_grid = _c(ws[1] if ws is not None and ws[0].scheduled else np.full(self.schedule.n, h[K.H_W]))
        self.speed_m_s = ref.speed_m_s
        self.reset()

    @property
    def scheduled(self) -> bool:
        return self.schedule.scheduled

    def set_speed(self, speed_m_s: float) -> None:
        """``CurrentShapingController.set_speed``: the replica, the yaw weight, the demand's blend."""
        self.replica.set_speed(speed_m_s)
        if speed_m_s == self.speed_m_s or not self.schedule.scheduled:
            self.speed_m_s = speed_m_s
            return
        self.speed_m_s = speed_m_s
        i, j, a = self.schedule.weights(speed_m_s)
        self.hcfg[K.H_W] = (1.0 - a) * self.w_grid[i] + a * self.w_grid[j]
        if self.hcfg[K.H_NG] > 1:
            self.hcfg[K.H_I], self.hcfg[K.H_J], self.hcfg[K.H_A] = i, j, a

    def reset(self) -> None:
        sh = np.zeros(K.N_SHAPING_STATE)
        sh[K.SIPREV:K.SIPREV + 2] = sh[K.SCUR:K.SCUR + 2] = self.hcfg[K.H_ILO]
        self.sh = sh
        self.hx = np.zeros(self.hM.shape[1])
        self.replica.reset()
        self.predicted_piston_velocity_m_s = np.zeros(2)
        self.replica_current_a, self.replica_desired_force_n = np.zeros(2), np.zeros(2)

    def note_coil_current(self, current) -> None:
        """The coils got ``current`` (the fail-safe current the damper side commanded, e.g. for a lost speed
        signal, issue 16): the replica's rate limit and damper model continue from it."""
        self.replica.note_current(current)

    @property
    def demand_n(self) -> np.ndarray:
        return self.sh[K.SDEM:K.SDEM + 2].copy()

    @property
    def current(self) -> np.ndarray:
        return self.sh[K.SCUR:K.SCUR + 2].copy()

    def step(self, accelerometers: np.ndarray) -> np.ndarray:
        r = self.replica
        out, v = np.empty(2), np.empty(2)
        K.shaping_step(self.sh, self.hcfg, *self.tables, self.hx, self.hM, self.hN, r.bw, r.st, r.x, r.pred,
                       r.f_hist, r.c_hist, r.cfg, r.ob, r.n_delay, r.anfis, r.carbody_rows,
                       _c(accelerometers).reshape(-1), out, v, self.replica_current_a, self.replica_desired_force_n)
        self.predicted_piston_velocity_m_s = v
        return out


class KernelMRDampers:
    """The virtual MR dampers (``MRDamperPair``) on the kernels; an ``Actuator``."""

    def __init__(self, ref: MRDamperPair):
        if ref.n != 2:
            raise ValueError("the damper kernel is for the two secondary dampers")
        self.ref = ref
        p = ref.params
        self.bw, self.dt, self.lag = coefs(p), ref.dt, ref._lag
        self.i_lo, self.i_hi, self.mult = p.current_min_a, p.current_max_a, float(p.dampers_per_bogie)
        self.reset()

    def reset(self) -> None:
        sa = np.zeros(K.N_DAMPERS_STATE)
        sa[K.AI:K.AI + 2] = self.i_lo
        self.sa = sa

    @property
    def coil_current_a(self) -> np.ndarray:
        """The effective coil currents (after clipping and the driver lag) of the last step."""
        return self.sa[K.AI:K.AI + 2].copy()

    def step(self, piston_displacement_m, piston_velocity_m_s, current_a) -> np.ndarray:
        out = np.empty(2)
        xs, vs, cs = (_c(a).reshape(-1) for a in (piston_displacement_m, piston_velocity_m_s, current_a))
        if xs.size != 2 or vs.size != 2 or cs.size != 2:
            raise DamperInputError("damper inputs must each have 2 values")
        if not K.dampers_step(self.sa, self.bw, self.i_lo, self.i_hi, self.dt, self.lag, self.mult, xs, vs, cs, out):
            raise DamperInputError(f"damper input not finite or absurd (|x| > 10 m, |x'| > 50 m/s, NaN current): "
                                   f"x = {xs}, v = {vs}, I = {cs}")
        return out


@dataclass
class FusedRun:
    """One whole run of a kernel chain in one compiled loop (``railmr_loop.engine.run`` calls it)."""

    system: KernelShapingController
    actuator: KernelMRDampers

    def __call__(self, plant, chain: Chain) -> RunResult:
        s, r, a = self.system, self.system.replica, self.actuator
        s.reset()
        a.reset()
        n, w0 = plant.n_steps, plant.n_warmup
        total = n + w0
        forcing = np.ascontiguousarray(_forcing(plant))
        ds = plant.discretisations                                      # one per speed block (1: constant)
        disc = np.ascontiguousarray(plant.block_index[np.arange(total) // plant.block_steps], dtype=np.int64)
        stack = [_c(np.stack([getattr(d, m) for d in ds])) for m in ("Phi", "Gamma_u")]
        stack += [_c(np.stack([getattr(d.ss, m) for d in ds])) for m in ("C_acc", "D_acc_u", "D_acc_w")]
        rec = {key: np.zeros((n, width)) for key, width in
               (("acc", 17), ("sens", 4), ("x", 2), ("v", 2), ("fa", 2), ("fd", 2), ("f", 2), ("i", 2), ("ve", 2))}
        x = plant.state.copy()
        status, period = K.run(
            w0, n, chain.sensing_delay_steps, chain.actuation_delay_steps, plant.divergence_limit,
            x, forcing, _c(plant.track.w), *stack, disc,
            _c(plant.sensor_matrix), _c(plant.damper_vectors), plant.sensor_errors(0, total),
            _c(plant.speed_samples[:total]), _c(r.schedule.as_array()), r.ob_grid, s.w_grid, r.rate_grid,
            s.sh, s.hcfg, *s.tables, s.hx, s.hM, s.hN, r.bw, r.carbody_rows,
            r.st, r.x, r.pred, r.f_hist, r.c_hist, r.cfg, r.ob, r.n_delay, r.anfis,
            a.sa, a.bw, a.i_lo, a.i_hi, a.lag, a.mult,
            rec["acc"], rec["sens"], rec["x"], rec["v"], rec["fa"], rec["fd"], rec["f"], rec["i"], rec["ve"])
        # the kernel scheduled the arrays in place at the last period's speed
        s.speed_m_s = r.speed_m_s = float(plant.speed_samples[total - 1])
        if status == K.DIVERGED:
            q = x[:x.size // 2]
            raise PlantDivergedError(
                f"plant diverged at t = {period * plant.dt:.3f} s "
                f"({plant.speed_samples[min(period + w0, total)] * 3.6:g} km/h): max |q| = "
                f"{np.max(np.abs(q)):.3g} (limit {plant.divergence_limit}); the vehicle is probably running above "
                "its critical (hunting) speed, or an input is not finite")
        if status == K.BAD_DAMPER_INPUT:
            raise DamperInputError(f"damper input not finite or absurd at t = {period * plant.dt:.3f} s")
        return _result(plant, chain, rec)


#: seeds one batched call runs at most (memory: ~0.7 kB per seed and period of inputs and records)
BATCH_SEEDS = 32


def _result(plant, chain, rec, s=None) -> RunResult:
    n, w0 = plant.n_steps, plant.n_warmup
    g = (lambda k: rec[k]) if s is None else (lambda k: rec[k][s])
    return RunResult(controller=chain.name, seed=plant.seed, dt=plant.dt, t=plant.dt * np.arange(n),
                     accelerations=g("acc"), accelerometers=g("sens"), piston_displacement_m=g("x"),
                     piston_velocity_m_s=g("v"), active_force_n=g("fa"), desired_force_n=g("fd"),
                     damper_force_n=g("f"), current_a=g("i"), velocity_estimate_m_s=g("ve"),
                     alignment_m=plant.track.alignment[w0:w0 + n],
                     cross_level_rad=plant.track.cross_level[w0:w0 + n])


def _forcing(plant) -> np.ndarray:
    total = plant.n_steps + plant.n_warmup
    blocks = [plant.forcing(lo, min(lo + plant.FORCING_BLOCK, total))
              for lo in range(0, total, plant.FORCING_BLOCK)]       # the plant's own blocks
    return np.vstack(blocks)


def _tile(v, n: int) -> np.ndarray:
    """``n`` copies of the array ``v`` along a new first axis (one per seed), contiguous."""
    return np.ascontiguousarray(np.broadcast_to(v, (n, *np.shape(v))))


def run_many(params, chain: Chain, seeds) -> list[RunResult]:
    """``[engine.run(params, chain, seed) for seed in seeds]`` of a kernel observer chain, the seeds run
    together in batches of up to :data:`BATCH_SEEDS` (:mod:`.observer_batch`: one matrix product over the
    seeds per product of the period loop). Equal to the per-seed runs to rounding (~1e-11 of a signal's scale;
    the sums inside the products are in another order). A batch in which a seed diverges or gives the dampers an
    absurd input is run again seed by seed, so the error raised is the per-seed run's."""
    limit_blas_once()
    seeds = list(seeds)
    fused = chain.fused
    if not isinstance(fused, FusedRun):
        return [run(params, chain, seed=q) for q in seeds]
    out: list[RunResult] = []
    for lo in range(0, len(seeds), BATCH_SEEDS):
        part = seeds[lo:lo + BATCH_SEEDS]
        if len(part) == 1:
            out.append(run(params, chain, seed=part[0]))
            continue
        s, r, a = fused.system, fused.system.replica, fused.actuator
        plants = [Plant(params, semi_active=True, seed=q) for q in part]
        plant = plants[0]
        n, w0 = plant.n_steps, plant.n_warmup
        total = n + w0
        S = len(part)
        s.reset()
        a.reset()
        XP = np.ascontiguousarray(np.stack([p.state for p in plants]))
        W = np.empty((S, *plant.track.w.shape))
        sens_err = np.empty((S, total, 4))
        for i, p in enumerate(plants):
            W[i] = p.track.w
            sens_err[i] = p.sensor_errors(0, total)
        ds = plant.discretisations
        n_dof = plant.damper_vectors.shape[1]
        dv = _c(plant.damper_vectors)
        Dv = np.zeros((2 * n_dof, 4))
        Dv[:n_dof, 0:2] = dv.T
        Dv[n_dof:, 2:4] = dv.T
        G0T, G1T = _c(np.stack([d.Gamma_w0.T for d in ds])), _c(np.stack([d.Gamma_w1.T for d in ds]))
        PhiT = _c(np.stack([d.Phi.T for d in ds]))
        GuT = _c(np.stack([d.Gamma_u.T for d in ds]))
        Cout = _c(np.stack([np.hstack([d.ss.C_acc.T, Dv]) for d in ds]))
        Du = _c(np.stack([np.hstack([d.ss.D_acc_u.T, np.zeros((2, 4))]) for d in ds]))
        Dw = _c(np.stack([np.hstack([d.ss.D_acc_w.T, np.zeros((d.ss.D_acc_w.shape[1], 4))]) for d in ds]))
        disc = np.ascontiguousarray(plant.block_index[np.arange(total) // plant.block_steps], dtype=np.int64)
        rec = {key: np.zeros((S, n, width)) for key, width in
               (("acc", 17), ("sens", 4), ("x", 2), ("v", 2), ("fa", 2), ("fd", 2), ("f", 2), ("i", 2), ("ve", 2))}
        status, bad_seed, period = batch_run(
            w0, n, chain.sensing_delay_steps, chain.actuation_delay_steps, plant.divergence_limit,
            XP, W, G0T, G1T, PhiT, GuT, Cout, Du, Dw, disc, _c(plant.sensor_matrix), sens_err,
            _c(plant.speed_samples[:total]), _c(r.schedule.as_array()), r.ob_grid, s.w_grid, r.rate_grid,
            _tile(s.sh, S), s.hcfg, *s.tables, _tile(s.hx, S), s.hM, s.hN, r.bw, r.carbody_rows,
            _tile(r.st, S), _tile(r.x, S), _tile(r.f_hist, S), _tile(r.c_hist, S), r.cfg, r.ob, r.n_delay, r.anfis,
            _tile(a.sa, S), a.bw, a.i_lo, a.i_hi, a.lag, a.mult,
            rec["acc"], rec["sens"], rec["x"], rec["v"], rec["fa"], rec["fd"], rec["f"], rec["i"], rec["ve"])
        s.speed_m_s = r.speed_m_s = float(plant.speed_samples[total - 1])
        if status != K.OK:                 # the per-seed runs raise the error of the seed concerned
            out.extend(run(params, chain, seed=q) for q in part)
            continue
        out.extend(_result(p, chain, rec, i) for i, p in enumerate(plants))
    return out


def kernelize(chain: Chain) -> Chain:
    """The observer chain ``chain`` on the compiled kernels (the same components' arrays)."""
    system = KernelShapingController(chain.system_controller)
    damper = KernelDamperController(chain.damper_controller)
    actuator = KernelMRDampers(chain.actuator)
    return Chain(name=chain.name, system_controller=system, damper_controller=damper, actuator=actuator,
                 sensing_delay_steps=chain.sensing_delay_steps, actuation_delay_steps=chain.actuation_delay_steps,
                 info={**chain.info, "kernels": True}, fused=FusedRun(system, actuator))


def warm_up(chain: Chain) -> float:
    """Run each kernel of ``chain`` once (compiles it, or loads the compiled cache); returns the seconds."""
    t0 = time.perf_counter()
    acc = np.zeros(4)
    f = chain.system_controller.step(acc)
    chain.damper_controller.step(acc, f, predicted_velocity_m_s=chain.system_controller.predicted_piston_velocity_m_s)
    chain.damper_controller.step(acc, f)
    chain.actuator.step(np.zeros(2), np.zeros(2), np.zeros(2))
    for c in (chain.system_controller, chain.damper_controller, chain.actuator):
        c.reset()
    return time.perf_counter() - t0

