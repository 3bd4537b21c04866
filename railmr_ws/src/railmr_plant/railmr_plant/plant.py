"""The plant as one object: vehicle + track + exact discretisation + sensors.

Used by the in-process engine and by the plant node alike, so both advance the
vehicle with exactly the same arithmetic.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .discrete import FORCING_CHUNK, DiscretePlant, PlantDivergedError, discretise
from .measured_track import load_measured_track, measured_track_inputs, measured_track_inputs_profile
from .parameters import PlantParams
from .track import TrackInputs, generate_track, generate_track_profile
from .vehicle import N_DOF, accelerometer_matrix, build_matrices, state_space


@dataclass(frozen=True)
class PlantOutputs:
    """What the plant reports at one sample (SI)."""

    accelerations: np.ndarray        # (17,) q''
    accelerometers: np.ndarray       # (4,) carbody_front, carbody_rear, bogie_front, bogie_rear
    piston_displacement_m: np.ndarray  # (2,)
    piston_velocity_m_s: np.ndarray    # (2,)


class Plant:
    """Vehicle + track + accelerometers for one run; :meth:`step` advances one control period.

    The track is the seeded random track of ``track.spectrum`` or the measured one
    (``track.spectrum: measured``, the same for every seed); the accelerometers read the
    vehicle's motion plus the ``sensors`` section's bias and seeded white noise.

    ``semi_active=True`` removes the passive secondary lateral dampers (C2y = 0): the
    MR dampers replace them (section 5).

    Speed profile (``simulation.speed_profile: points``, issue 14): :attr:`speed_samples` holds the speed
    at every sample; the track is generated along the distance travelled (each wheelset reads it where
    it is: the delays follow the speed); the speed-dependent matrices (creep terms of eq 11) are
    discretised at the speed of each block of ``simulation.speed_update_s`` (one block for a constant
    speed: then everything is as without a profile, bit for bit).
    """

    def __init__(self, params: PlantParams, *, semi_active: bool, seed: int | None = None,
                 divergence_limit: float = 1.0):
        self.params = params
        sim = params.simulation
        self.dt = sim.control_period_s
        self.semi_active = semi_active
        self.seed = sim.seed if seed is None else int(seed)
        self.n_warmup = int(round(sim.warmup_s / self.dt))
        self.n_steps = sim.n_steps
        # samples t_{-warmup} .. t_{n}: n + 1 samples for n periods (FOH needs the end sample)
        n_samples, t0 = self.n_warmup + self.n_steps + 1, -self.n_warmup * self.dt
        self.varying_speed = sim.varying_speed
        #: the speed (m/s) at every sample t_{-warmup} .. t_n
        self.speed_samples = sim.speed_m_s_at(t0 + self.dt * np.arange(n_samples))
        c2y = 0.0 if semi_active else None
        if self.varying_speed:
            # one discretisation per block of speed_update_s, at the block's first sample's speed
            # (blocks of the same speed share it)
            self.block_steps = max(1, int(round(sim.speed_update_s / self.dt)))
            speeds = self.speed_samples[::self.block_steps]
            unique, self.block_index = np.unique(speeds, return_inverse=True)
            self.discretisations = [discretise(state_space(build_matrices(params.vehicle, float(v), c2y=c2y)), self.dt)
                                    for v in unique]
        else:
            self.block_steps = n_samples
            self.block_index = np.zeros(1, dtype=np.intp)
            self.discretisations = [discretise(state_space(build_matrices(params.vehicle, sim.speed_m_s, c2y=c2y)),
                                               self.dt)]
        self.matrices = self.discretisations[int(self.block_index[0])].ss.matrices
        self.sensor_matrix = accelerometer_matrix(params.vehicle)
        self.damper_vectors = self.matrices.damper_vectors
        measured = load_measured_track(params.track.measured_file, params.vehicle.b) if params.track.measured else None
        if self.varying_speed and measured is not None:
            self.track: TrackInputs = measured_track_inputs_profile(
                measured, params.vehicle, self.speed_samples, self.dt, t0=t0,
                include_cross_level=params.track.include_cross_level)
        elif self.varying_speed:
            self.track = generate_track_profile(params.vehicle, params.track, self.speed_samples, self.dt, self.seed,
                                                t0=t0)
        elif measured is not None:       # the same measured track for every seed
            self.track = measured_track_inputs(
                measured, params.vehicle, sim.speed_m_s, self.dt, n_samples, t0=t0,
                include_cross_level=params.track.include_cross_level)
        else:
            self.track = generate_track(params.vehicle, params.track, sim.speed_m_s, self.dt, n_samples,
                                        self.seed, t0=t0)
        self.sensors = params.sensors
        self._forcing_cache = None
        self._sensor_cache = None
        self.divergence_limit = divergence_limit
        self.reset()

    #: periods of track forcing computed at a time. The block is computed inside the step that first needs
    #: it, so in real time its cost is a stall of the loop (of every node, composed): measured on the 2-core
    #: VM, 65536 periods took 28 ms (median; up to 85 ms, the first), 8192 take 1.6 ms (max 2.8 ms), and
    #: less per period (0.20 against 0.43 µs). The numbers do not depend on it (tests/plant/test_plant_forcing.py).
    FORCING_BLOCK = 8192

    def discretisation_index(self, row: int) -> int:
        """Index into :attr:`discretisations` of the period starting at sample ``row`` (row 0 = the
        first warm-up sample)."""
        return int(self.block_index[row // self.block_steps])

    def discrete_at(self, row: int) -> DiscretePlant:
        """The discretisation that advances the period starting at sample ``row``."""
        return self.discretisations[self.discretisation_index(row)]

    @property
    def discrete(self) -> DiscretePlant:
        """The discretisation of the present period (the only one at a constant speed)."""
        return self.discrete_at(self._row())

    @property
    def speed_m_s(self) -> float:
        """The vehicle speed at the present sample (m/s)."""
        return float(self.speed_samples[min(self._row(), self.speed_samples.size - 1)])

    def forcing(self, lo: int, hi: int) -> np.ndarray:
        """Track forcing of periods ``lo .. hi - 1`` (``Gamma_w0 w_k + Gamma_w1 (w_{k+1} - w_k)``), each
        with its period's discretisation."""
        out, row = [], lo
        n_all, c = self.track.w.shape[0] - 1, FORCING_CHUNK
        while row < hi:
            seg = (row // self.block_steps) * self.block_steps            # this discretisation's first row
            seg_end = min(seg + self.block_steps, n_all)
            end = min(hi, seg_end)
            # whole chunks from the segment's start (the rows of any block equal the whole run's, bit for bit)
            a = seg + ((row - seg) // c) * c
            b = min(seg + -(-(end - seg) // c) * c, seg_end)
            out.append(self.discrete_at(row).track_forcing(self.track.w[a:b + 1])[row - a:end - a])
            row = end
        return out[0] if len(out) == 1 else np.vstack(out)

    def _forcing_row(self, row: int) -> np.ndarray:
        """Track forcing of period ``row`` (computed a block at a time on first use; the passive
        fast path never needs it). One block, not the whole run: for a 3600 s run the whole
        (n, 34) array is ~1 GB and took over 10 s inside the first step under load, during which
        the plant could not answer a stop signal (seen: SIGINT and SIGTERM ignored until SIGKILL)."""
        b = row // self.FORCING_BLOCK
        cache = self._forcing_cache
        if cache is None or cache[0] != b:
            lo = b * self.FORCING_BLOCK
            hi = min(lo + self.FORCING_BLOCK, self.track.w.shape[0] - 1)
            cache = self._forcing_cache = (b, self.forcing(lo, hi))
        return cache[1][row - b * self.FORCING_BLOCK]

    #: periods of accelerometer noise drawn at a time (block b from its own seed: any access order
    #: gives the same numbers)
    SENSOR_BLOCK = 65536

    def _sensor_block(self, b: int) -> np.ndarray:
        cache = self._sensor_cache
        if cache is None or cache[0] != b:
            rng = np.random.default_rng([self.seed, 0x5E4503, b])
            cache = self._sensor_cache = (b, rng.standard_normal((self.SENSOR_BLOCK, 4)) * self.sensors.noise_m_s2
                                          + self.sensors.bias_m_s2)
        return cache[1]

    def sensor_errors(self, lo: int, hi: int) -> np.ndarray:
        """(hi - lo, 4) accelerometer errors (bias + noise, ``sensors`` section) of sample rows lo..hi-1
        (row 0 = the first warm-up sample); zeros for ideal sensors."""
        out = np.zeros((hi - lo, 4))
        if self.sensors.ideal:
            return out
        row = lo
        while row < hi:
            b, off = divmod(row, self.SENSOR_BLOCK)
            take = min(hi - row, self.SENSOR_BLOCK - off)
            out[row - lo:row - lo + take] = self._sensor_block(b)[off:off + take]
            row += take
        return out

    def reset(self) -> None:
        self.k = -self.n_warmup
        self.state = self.discrete.initial_state()            # index of the present sample (t_k = k dt)
        self.last_force = np.zeros(2)      # plant-convention u held since the last step

    @property
    def time_s(self) -> float:
        return self.k * self.dt

    @property
    def finished(self) -> bool:
        return self.k >= self.n_steps

    def _row(self) -> int:
        return self.k + self.n_warmup

    def outputs(self) -> PlantOutputs:
        """Outputs at the present sample, with the force held since the previous period."""
        row = self._row()
        w = self.track.w[row]
        # the model at the speed of this sample (its block's matrices)
        acc = self.discrete_at(row).accelerations(self.state, self.last_force, w)
        q, qd = self.state[:N_DOF], self.state[N_DOF:]
        sensed = self.sensor_matrix @ acc
        if not self.sensors.ideal:
            b, off = divmod(self._row(), self.SENSOR_BLOCK)
            sensed = sensed + self._sensor_block(b)[off]
        return PlantOutputs(accelerations=acc, accelerometers=sensed,
                            piston_displacement_m=self.damper_vectors @ q,
                            piston_velocity_m_s=self.damper_vectors @ qd)

    def outputs_with_force(self, damper_force_n: np.ndarray) -> PlantOutputs:
        """:meth:`outputs` as if force ``damper_force_n`` (damper convention) already acted at this sample
        (the other sampling convention; :func:`railmr_loop.engine.run`'s ``sample_after_force``)."""
        saved = self.last_force
        self.last_force = -np.asarray(damper_force_n, dtype=float)
        try:
            return self.outputs()
        finally:
            self.last_force = saved

    def step(self, damper_force_n: np.ndarray) -> None:
        """Advance one period with the damper forces (damper convention, N) held over it."""
        if self.finished:
            raise RuntimeError("the run is finished")
        u = -np.asarray(damper_force_n, dtype=float)
        if u.shape != (2,) or not np.all(np.isfinite(u)):
            raise ValueError(f"damper forces must be 2 finite numbers, got {damper_force_n!r}")
        d = self.discrete
        self.state = d.Phi @ self.state + d.Gamma_u @ u + self._forcing_row(self._row())
        self.last_force = u
        self.k += 1
        try:
            self.discrete.check_finite(self.state, self.divergence_limit)
        except PlantDivergedError as exc:
            raise PlantDivergedError(str(exc).replace(
                "plant diverged:", f"plant diverged at t = {self.time_s:.3f} s ({self.speed_m_s * 3.6:g} km/h):", 1)
            ) from None

