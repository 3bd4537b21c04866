"""The in-process engine: plant, delays, controllers and dampers in one loop (no ROS).

It runs the control period of :mod:`railmr_plant.interfaces` step by step; the
lock-step ROS graph runs the same components in the same order, so for the same
parameters and seed both give the same numbers.
"""
from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from railmr_msgs_py.process import limit_blas_threads
from railmr_plant.discrete import PlantDivergedError
from railmr_plant.interfaces import Actuator, DamperController, SystemController
from railmr_plant.parameters import PlantParams
from railmr_plant.plant import Plant


@dataclass
class Chain:
    """A control configuration: which components close the loop.

    ``None`` components make the passive vehicle (Table A1's viscous dampers in the plant).
    """

    name: str
    system_controller: SystemController | None = None
    damper_controller: DamperController | None = None
    actuator: Actuator | None = None
    sensing_delay_steps: int = 0
    actuation_delay_steps: int = 0
    info: dict = field(default_factory=dict)
    #: optional ``fused(plant, chain) -> RunResult``: the whole run in one compiled loop (kernel chains,
    #: ``railmr_loop.kernels``); :func:`run` uses it, it gives the same numbers as the loop below
    fused: Callable | None = None

    @property
    def semi_active(self) -> bool:
        return self.actuator is not None


@dataclass
class RunResult:
    """Time series of one run (SI). Arrays are (n, ...) over the n recorded samples."""

    controller: str
    seed: int
    dt: float
    t: np.ndarray
    accelerations: np.ndarray          # (n, 17)
    accelerometers: np.ndarray         # (n, 4)
    piston_displacement_m: np.ndarray  # (n, 2)
    piston_velocity_m_s: np.ndarray    # (n, 2)
    active_force_n: np.ndarray         # (n, 2)
    desired_force_n: np.ndarray        # (n, 2)
    damper_force_n: np.ndarray         # (n, 2)
    current_a: np.ndarray              # (n, 2)
    velocity_estimate_m_s: np.ndarray  # (n, 2)
    alignment_m: np.ndarray            # (n,) track at the leading wheelset
    cross_level_rad: np.ndarray        # (n,)


class _Delay:
    """A FIFO of ``steps`` periods, primed with zeros (nothing arrived yet)."""

    def __init__(self, steps: int, shape):
        self.buf = deque([np.zeros(shape) for _ in range(steps)])

    def push(self, value: np.ndarray) -> np.ndarray:
        if not self.buf:
            return value
        self.buf.append(value)
        return self.buf.popleft()


_BLAS_LIMITED = False


def limit_blas_once() -> None:
    """BLAS single-threaded in this process (:func:`railmr_msgs_py.process.limit_blas_threads`), once."""
    global _BLAS_LIMITED
    if not _BLAS_LIMITED:
        limit_blas_threads()
        _BLAS_LIMITED = True


def run(params: PlantParams, chain: Chain, seed: int | None = None,
        progress: Callable[[int, int], None] | None = None, *, sample_after_force: bool = False) -> RunResult:
    """Simulate one run; samples with t >= 0 are recorded (the warm-up is not).

    Sampling convention (the contract, docs/ros_graph.md "Timing"): accelerometer sample k is taken
    at t_k *before* damper force k acts, so it holds the force applied over [t_{k-1}, t_k).
    ``sample_after_force=True`` measures the other convention (a bench whose DAQ samples after its
    current driver has applied the command of step k): sample k then includes force k. It needs an
    actuation delay of at least one period (force k must not depend on sample k) and runs the
    period-by-period loop.

    BLAS runs single-threaded in this process from the first run on (results independent of the
    core count, as the CLI and the nodes run: :func:`railmr_msgs_py.process.limit_blas_threads`)."""
    limit_blas_once()
    plant = Plant(params, semi_active=chain.semi_active, seed=seed)
    if not chain.semi_active:
        return _run_passive(plant, chain)
    if chain.fused is not None and progress is None and not sample_after_force:
        return chain.fused(plant, chain)
    if sample_after_force and chain.actuation_delay_steps < 1:
        raise ValueError("sample_after_force needs an actuation delay of at least one period")
    for comp in (chain.system_controller, chain.damper_controller, chain.actuator):
        if comp is not None:
            comp.reset()
    n = plant.n_steps
    rec = {k: np.zeros((n, w)) for k, w in (
        ("acc", 17), ("sens", 4), ("x", 2), ("v", 2), ("fa", 2), ("fd", 2), ("f", 2), ("i", 2), ("ve", 2))}
    one_observer = (getattr(chain.damper_controller, "accepts_predicted_velocity", False)
                    and hasattr(chain.system_controller, "predicted_piston_velocity_m_s"))
    sense_delay = _Delay(chain.sensing_delay_steps, 4)
    act_delay = _Delay(chain.actuation_delay_steps, 2)
    zeros2 = np.zeros(2)
    total = n + plant.n_warmup
    done = 0
    # speed scheduling (issue 14): the controllers read the speed of the present sample, undelayed (in the
    # graph: /railmr/vehicle/speed, stamped with the sample)
    schedule = [c.set_speed for c in (chain.system_controller, chain.damper_controller) if hasattr(c, "set_speed")]
    while not plant.finished:
        out = plant.outputs()
        fa = fd = cur = ve = zeros2
        force = zeros2
        if schedule:
            v = plant.speed_m_s
            for set_speed in schedule:
                set_speed(v)
        if sample_after_force:          # force k from the command due now, then sample k with it
            force = chain.actuator.step(out.piston_displacement_m, out.piston_velocity_m_s, act_delay.buf[0])
            out = plant.outputs_with_force(force)
        if chain.semi_active:
            seen = sense_delay.push(out.accelerometers)
            fa = chain.system_controller.step(seen) if chain.system_controller else zeros2
            if chain.damper_controller is not None:
                if one_observer:    # the damper side takes the system controller's velocity prediction
                    cmd = chain.damper_controller.step(
                        seen, fa, predicted_velocity_m_s=chain.system_controller.predicted_piston_velocity_m_s)
                else:
                    cmd = chain.damper_controller.step(seen, fa)
                cur, fd, ve = cmd.current_a, cmd.desired_force_n, cmd.velocity_estimate_m_s
            else:
                fd = fa
            applied = act_delay.push(cur if chain.damper_controller is not None else fd)
            if not sample_after_force:
                force = chain.actuator.step(out.piston_displacement_m, out.piston_velocity_m_s, applied)
        j = plant.k
        if j >= 0:
            rec["acc"][j], rec["sens"][j] = out.accelerations, out.accelerometers
            rec["x"][j], rec["v"][j] = out.piston_displacement_m, out.piston_velocity_m_s
            rec["fa"][j], rec["fd"][j], rec["f"][j], rec["i"][j], rec["ve"][j] = fa, fd, force, cur, ve
        plant.step(force)
        done += 1
        if progress is not None and done % 1000 == 0:
            progress(done, total)
    w0 = plant.n_warmup
    return RunResult(controller=chain.name, seed=plant.seed, dt=plant.dt, t=plant.dt * np.arange(n),
                     accelerations=rec["acc"], accelerometers=rec["sens"], piston_displacement_m=rec["x"],
                     piston_velocity_m_s=rec["v"], active_force_n=rec["fa"], desired_force_n=rec["fd"],
                     damper_force_n=rec["f"], current_a=rec["i"], velocity_estimate_m_s=rec["ve"],
                     alignment_m=plant.track.alignment[w0:w0 + n],
                     cross_level_rad=plant.track.cross_level[w0:w0 + n])


def _check_diverged(plant: Plant, states: np.ndarray) -> None:
    """The check :meth:`Plant.step` makes every period, on a whole precomputed trajectory."""
    q = np.abs(states[:, :states.shape[1] // 2])
    bad = ~np.isfinite(states).all(axis=1) | (np.nan_to_num(q, nan=np.inf).max(axis=1) > plant.divergence_limit)
    if bad.any():
        j = int(np.argmax(bad))
        try:
            plant.discrete.check_finite(states[j], plant.divergence_limit)
        except PlantDivergedError as exc:
            t = (j - plant.n_warmup + 1) * plant.dt
            v = plant.speed_samples[min(j + 1, plant.speed_samples.size - 1)]
            raise PlantDivergedError(str(exc).replace(
                "plant diverged:", f"plant diverged at t = {t:.3f} s ({v * 3.6:g} km/h):", 1)) from None


def _speed_blocks(plant: Plant, lo: int, hi: int) -> list[tuple[int, int]]:
    """Rows ``lo .. hi - 1`` cut where the plant's discretisation changes (speed profiles)."""
    out, row = [], lo
    while row < hi:
        end = min(hi, (row // plant.block_steps + 1) * plant.block_steps)
        out.append((row, end))
        row = end
    return out


def _run_passive(plant: Plant, chain: Chain) -> RunResult:
    """Passive vehicle: no force input, so the loop is one matrix product per period.

    The same linear recursion as stepping :class:`Plant` with zero forces (modal form, equal to rounding);
    with a speed profile, one recursion per block of the plant's discretisations."""
    n, w0 = plant.n_steps, plant.n_warmup
    total = n + w0
    w_all = plant.track.w
    if len(plant.discretisations) == 1:
        states = plant.discrete.free_response(plant.state, w_all[:total])
        _check_diverged(plant, states)
    else:
        parts, x0 = [], plant.state
        for row, end in _speed_blocks(plant, 0, total):
            block = plant.discrete_at(row).free_response(x0, w_all[row:end + 1])   # states row .. end
            parts.append(block[:end - row])
            x0 = block[-1]
        states = np.vstack(parts)
        _check_diverged(plant, states)
    if len(plant.discretisations) == 1:
        acc = plant.discrete.accelerations(states[w0:], np.zeros((n, 2)), w_all[w0:w0 + n])
    else:
        acc = np.vstack([plant.discrete_at(a).accelerations(states[a:b], np.zeros((b - a, 2)), w_all[a:b])
                         for a, b in _speed_blocks(plant, w0, total)])
    states = states[w0:]
    nd = acc.shape[1]
    z2 = np.zeros((n, 2))
    return RunResult(controller=chain.name, seed=plant.seed, dt=plant.dt, t=plant.dt * np.arange(n),
                     accelerations=acc, accelerometers=acc @ plant.sensor_matrix.T + plant.sensor_errors(w0, w0 + n),
                     piston_displacement_m=states[:, :nd] @ plant.damper_vectors.T,
                     piston_velocity_m_s=states[:, nd:] @ plant.damper_vectors.T,
                     active_force_n=z2, desired_force_n=z2, damper_force_n=z2.copy(), current_a=z2,
                     velocity_estimate_m_s=z2, alignment_m=plant.track.alignment[w0:w0 + n],
                     cross_level_rad=plant.track.cross_level[w0:w0 + n])
