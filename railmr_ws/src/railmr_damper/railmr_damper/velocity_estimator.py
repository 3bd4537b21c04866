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
from scipy.linalg import expm, solve_discrete_are

from railmr_msgs_py.params import bounded, dataclass_from_section, section
from railmr_plant.parameters import PlantParams
from railmr_plant.vehicle import N_DOF, accelerometer_matrix, build_matrices, state_space


@dataclass(frozen=True)
class VelocityEstimatorParams:
    """The ``velocity_estimator`` section."""

    cutoff_hz: float = bounded(gt=0.0, max=50.0, unit="Hz", default=0.2)
    order: int = bounded(min=1, max=2, default=2)
    max_abs_accel_m_s2: float = bounded(gt=0.0, unit="m/s^2", default=200.0)
    max_abs_velocity_m_s: float = bounded(gt=0.0, unit="m/s", default=5.0)
    #: PlantObserver (damper_controller.velocity_source = observer): assumed accelerometer noise
    observer_noise_m_s2: float = bounded(gt=0.0, unit="m/s^2", default=0.01)
    #: PlantObserver: scale of the track process noise implied by the PSD of eqs (15)-(16)
    observer_track_scale: float = bounded(gt=0.0, default=1.0)
    #: PlantObserver: accelerometer bias model, a random walk per accelerometer of this intensity
    #: (m/s^2 per sqrt(s)); 0 = no bias states (the issue-4 observer)
    observer_bias_rate_m_s2: float = bounded(min=0.0, unit="m/s^2/sqrt(s)", default=0.0)


def velocity_estimator_params_from_mapping(params) -> VelocityEstimatorParams:
    if "velocity_estimator" not in params:
        return VelocityEstimatorParams()
    return dataclass_from_section(VelocityEstimatorParams, section(params, "velocity_estimator"),
                                  "velocity_estimator")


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


# ---------------------------------------------------------------------------------------
# Model-based observer (issue 4): steady-state Kalman filter on the 17-DOF semi-active plant


@dataclass(frozen=True)
class ObserverParams:
    """The ``velocity_estimator.observer_*`` keys (used when ``velocity_source: observer``).

    ``observer_noise_m_s2``: accelerometer noise standard deviation assumed by the Kalman
    filter (the sensors are ideal in simulation; this sets how much the filter trusts the
    model: smaller = faster, more sensitive to the damper-force error).
    ``observer_track_scale``: multiplies the track process-noise intensity implied by the
    PSD of eqs (15)-(16).
    """

    noise_m_s2: float = 0.01
    track_scale: float = 1.0
    #: random-walk intensity of one bias state per accelerometer (m/s^2 per sqrt(s)); 0 = no bias states
    bias_rate_m_s2: float = 0.0


def _track_shaping(tp, V: float):
    """Continuous shaping filters of the track PSD (eqs 15-18), per wheelset (5 states).

    alignment: ``y = xi / ((s + w_r)(s + w_c))`` (states [y, v], y' = -w_r y + v);
    cross-level: ``theta = s xi / ((s + w_r)(s + w_c)(s + w_s))`` (chain e1 -> e2 -> e3).
    Returns (At, Bt, Cw_one): Cw_one maps the 5 states to [y, theta, y', theta'].
    """
    wr, wc, ws = tp.omega_r * V, tp.omega_c * V, tp.omega_s * V
    At = np.zeros((5, 5))
    At[0, 0], At[0, 1], At[1, 1] = -wr, 1.0, -wc             # alignment y, v
    At[2, 2] = -ws                                           # e1' = -ws e1 + xi
    At[3, 3], At[3, 2] = -wc, 1.0                            # e2' = -wc e2 + e1
    At[4, 4], At[4, 3] = -wr, 1.0                            # e3' = -wr e3 + e2
    Bt = np.zeros((5, 2))
    Bt[1, 0] = 1.0
    Bt[2, 1] = 1.0
    Cw = np.zeros((4, 5))
    Cw[0, 0] = 1.0                                           # y
    Cw[1, 3], Cw[1, 4] = 1.0, -wr                            # theta = e3' = e2 - wr e3
    Cw[2] = At[0]                                            # y' = -wr y + v
    Cw[3] = At[3] - wr * At[4]                               # theta' = e2' - wr e3'
    return At, Bt, Cw


def observer_params(ve: VelocityEstimatorParams) -> ObserverParams:
    """The observer's settings from the ``velocity_estimator.observer_*`` keys."""
    return ObserverParams(noise_m_s2=ve.observer_noise_m_s2, track_scale=ve.observer_track_scale,
                          bias_rate_m_s2=ve.observer_bias_rate_m_s2)


class PlantObserver:
    """Steady-state Kalman filter on the semi-active 17-DOF plant plus a track model.

    State: the 34 plant states and 5 track-shaping states per wheelset (54), plus, with
    ``bias_rate_m_s2 > 0``, one bias state per accelerometer (a random walk: 58). Inputs: the
    two damper forces (damper convention, the caller's own estimate) and white noise
    driving the track shaping filters (intensity from the PSD) and the bias walks. Outputs: the
    four accelerometers (``accelerometer_matrix @ q''`` + bias). The gain is solved offline with
    ``scipy.linalg.solve_discrete_are``.

    ``speed_m_s`` (default: the simulation section's speed) is the speed the model (creep terms of
    eq 11, track shaping) is built at: the speed-scheduled observer builds one per grid speed
    (:class:`ScheduledObserver`).

    Timing: :meth:`update` takes the accelerometers of t_m and the force applied over
    [t_{m-1}, t_m) (the one in those accelerometers); :meth:`predict` then returns the
    state ``steps`` periods ahead given the forces over those periods.
    """

    def __init__(self, plant_params: PlantParams, dt: float, params: ObserverParams | None = None,
                 speed_m_s: float | None = None):
        self.params = params or ObserverParams()
        vp, tp = plant_params.vehicle, plant_params.track
        V = plant_params.simulation.speed_m_s if speed_m_s is None else float(speed_m_s)
        self.speed_m_s = V
        ss = state_space(build_matrices(vp, V, c2y=0.0))
        At1, Bt1, Cw1 = _track_shaping(tp, V)
        n_b = 4 if self.params.bias_rate_m_s2 > 0 else 0
        n_p, n_t = ss.A.shape[0], 20 + n_b       # the bias walks ride with the track states
        At = np.kron(np.eye(4), At1)
        Bt = np.kron(np.eye(4), Bt1)                 # noise order: [al1, cl1, al2, cl2, ...]
        Cw = np.zeros((16, n_t))
        for k in range(4):
            for r, base in enumerate((0, 4, 8, 12)):
                Cw[base + k, 5 * k:5 * k + 5] = Cw1[r]
        n = n_p + n_t
        A = np.zeros((n, n))
        A[:n_p, :n_p] = ss.A
        A[:n_p, n_p:] = ss.B_w @ Cw
        A[n_p:n - n_b, n_p:n - n_b] = At          # bias walks: zero rows of A
        Bu = np.vstack([ss.B_u, np.zeros((n_t, 2))])
        # intensity of the white noise: one-sided PSD per rad/s S1 = q |G|^2 / pi
        scale = tp.psd_scale * self.params.track_scale * math.pi * tp.omega_c ** 2 * V ** 3
        q_al, q_cl = scale * tp.a_a, scale * tp.a_v / vp.b ** 2
        Qc = np.kron(np.eye(4), np.diag([q_al, q_cl]))
        G = np.vstack([np.zeros((n_p, 8)), Bt, np.zeros((n_b, 8))])
        if n_b:
            q_b = np.eye(n_b) * self.params.bias_rate_m_s2 ** 2
            Qc = np.block([[Qc, np.zeros((8, n_b))], [np.zeros((n_b, 8)), q_b]])
            G = np.hstack([G, np.vstack([np.zeros((n - n_b, n_b)), np.eye(n_b)])])
        # discretisation: ZOH for the forces, Van Loan for the process noise
        big = np.zeros((n + 2, n + 2))
        big[:n, :n], big[:n, n:] = A * dt, Bu * dt
        E = expm(big)
        Phi, Gam = E[:n, :n], E[:n, n:]
        vl = np.zeros((2 * n, 2 * n))
        vl[:n, :n], vl[:n, n:], vl[n:, n:] = -A * dt, G @ Qc @ G.T * dt, A.T * dt
        F = expm(vl)
        Qd = F[n:, n:].T @ F[:n, n:]
        Qd = 0.5 * (Qd + Qd.T)
        S = accelerometer_matrix(vp)
        Cy = np.hstack([S @ ss.C_acc, S @ ss.D_acc_w @ Cw])
        if n_b:
            Cy[:, n - n_b:] = np.eye(n_b)            # each accelerometer reads its own bias
        Dy = S @ ss.D_acc_u
        R = np.eye(4) * self.params.noise_m_s2 ** 2
        P = solve_discrete_are(Phi.T, Cy.T, Qd, R)
        L = P @ Cy.T @ np.linalg.inv(Cy @ P @ Cy.T + R)
        self.n, self.n_p, self.n_bias, self.dt = n, n_p, n_b, float(dt)
        self.plant_params = plant_params             # the design model (a second filter on it: issue 16's monitor)
        self.Phi, self.Gam, self.Cy, self.Dy, self.L = Phi, Gam, Cy, Dy, L
        self._Qd, self._R = Qd, R
        # plant input u = -F (damper convention F)
        self._GF = -Gam
        self._DF = -Dy
        self._ImLC = np.eye(n) - L @ Cy
        dv = np.asarray(ss.matrices.damper_vectors)
        self.damper_rows = np.hstack([np.zeros((2, N_DOF)), dv, np.zeros((2, n_t))])   # piston velocity
        # car-body lateral velocity at the damper points (height h2): yc' +- l phic' - h2 thc'
        cb = np.zeros((2, n))
        for j, s in enumerate((1.0, -1.0)):
            cb[j, N_DOF + 0], cb[j, N_DOF + 1], cb[j, N_DOF + 2] = 1.0, s * vp.l, -vp.h2
        self.carbody_rows = cb
        self._pred_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._without: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self._twins: dict[ObserverParams, PlantObserver] = {}
        self.reset()

    def reset(self) -> None:
        self.x = np.zeros(self.n)

    def twin(self, params: ObserverParams) -> PlantObserver:
        """An observer of the same design model and speed with other settings (built once per settings)."""
        if params not in self._twins:
            self._twins[params] = PlantObserver(self.plant_params, self.dt, params, speed_m_s=self.speed_m_s)
        return self._twins[params]

    def filter_without(self, excluded) -> tuple[np.ndarray, np.ndarray]:
        """The steady-state Kalman filter on the accelerometers not in ``excluded`` (indices 0-3):
        ``(L, sd)``, the gain (n x 4, the excluded sensors' columns zero) and the standard deviation of
        each sensor's innovation ``y - Cy x_prior - Dy u`` under that filter (all four, the excluded ones
        included: what their prediction error is). A sensor found faulty is left out of the update by
        swapping this gain in (issue 16); ``excluded`` empty: :attr:`L`.

        With accelerometer-bias states an excluded sensor's bias walk is not observable from the others (the
        full problem has no stabilising Riccati solution): the reduced filter is solved without those bias
        states (they do not couple to the rest: zero rows of A, their own process noise, only their own
        sensor reads them), their gain rows are zero, so each stays at its last estimate while its sensor is
        out and that sensor's prediction carries it. Its walk's growing uncertainty (``bias_rate_m_s2``^2 per
        s: 1e-6 (m/s^2)^2 per s at the shipped 1e-3, against a car-body innovation variance of ~1e-4) is left
        out of the sd."""
        drop = tuple(sorted({int(i) for i in excluded}))
        if drop not in self._without:            # solved once per observer (a Riccati equation each)
            self._without[drop] = self._solve_without(drop)
        L, sd = self._without[drop]
        return L.copy(), sd.copy()

    def _solve_without(self, drop: tuple) -> tuple[np.ndarray, np.ndarray]:
        keep = [i for i in range(4) if i not in drop]
        L = np.zeros_like(self.L)
        if not keep:
            return L, np.full(4, np.inf)
        first_bias = self.n - self.n_bias
        states = [s for s in range(self.n) if s < first_bias or (s - first_bias) not in drop]
        ix = np.ix_(states, states)
        C, R = self.Cy[np.ix_(keep, states)], self._R[np.ix_(keep, keep)]
        P_kept = solve_discrete_are(self.Phi[ix].T, C.T, self._Qd[ix], R)
        L[np.ix_(states, keep)] = P_kept @ C.T @ np.linalg.inv(C @ P_kept @ C.T + R)
        P = np.zeros_like(self._Qd)
        P[ix] = P_kept
        S = self.Cy @ P @ self.Cy.T + self._R
        return (self.L.copy() if not drop else L), np.sqrt(np.diag(S))

    def update(self, accelerometers, force_prev_n) -> np.ndarray:
        """One filter step: predict with the force over the last period, correct with the
        accelerometers of now (which contain that force's feedthrough). Returns the state."""
        f = np.asarray(force_prev_n, dtype=float)
        xp = self.Phi @ self.x + self._GF @ f
        innov = np.asarray(accelerometers, dtype=float) - self.Cy @ xp - self._DF @ f
        self.x = xp + self.L @ innov
        return self.x

    def prediction_matrices(self, steps: int):
        """(Phi^steps, [Phi^(steps-1) G_F, ..., G_F]) for :meth:`predict`."""
        if steps not in self._pred_cache:
            Pk = np.linalg.matrix_power(self.Phi, steps)
            cols, M = [], np.eye(self.n)
            for _ in range(steps):
                cols.append(M @ self._GF)
                M = M @ self.Phi
            Gs = np.hstack(cols[::-1]) if cols else np.zeros((self.n, 0))   # oldest force first
            self._pred_cache[steps] = (Pk, Gs)
        return self._pred_cache[steps]

    def predict(self, steps: int, forces_n) -> np.ndarray:
        """State ``steps`` periods ahead; ``forces_n``: (steps, 2) forces, oldest first."""
        Pk, Gs = self.prediction_matrices(steps)
        return Pk @ self.x + Gs @ np.asarray(forces_n, dtype=float).reshape(-1)


class ScheduledObserver(PlantObserver):
    """The Kalman observer scheduled on the vehicle speed (issue 14): one :class:`PlantObserver` per grid
    speed of a :class:`~railmr_plant.speed.SpeedSchedule` (its model's creep terms and track shaping at that
    speed, its own steady-state gain), every matrix interpolated linearly between the two grid points
    around the present speed (:meth:`set_speed`; clamped outside the grid). The state (plant, track and
    bias states) has the same meaning at every speed, so the estimate carries over when the speed changes:
    no transient. At a grid speed the filter is that grid point's exactly.

    ``grid``: the observers (built once, shared: several scheduled observers, e.g. the damper side's and
    its replica's, hold their own state on the same matrices)."""

    _BLENDED = ("Phi", "_GF", "Cy", "_DF", "L", "Gam", "Dy")

    def __init__(self, grid: list[PlantObserver], schedule, speed_m_s: float | None = None):
        if len(grid) != schedule.n:
            raise ValueError(f"{len(grid)} observers for {schedule.n} grid speeds")
        o0 = grid[0]
        if any(o.n != o0.n for o in grid):
            raise ValueError("the grid observers must have the same states")
        self.grid, self.schedule = list(grid), schedule
        self.params, self.n, self.n_p, self.n_bias, self.dt = o0.params, o0.n, o0.n_p, o0.n_bias, o0.dt
        self.plant_params = o0.plant_params
        self.damper_rows, self.carbody_rows = o0.damper_rows, o0.carbody_rows
        self._stacks = {k: np.stack([getattr(o, k) for o in grid]) for k in self._BLENDED}
        self._pred_stacks: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._pred_cache = {}
        self.speed_m_s = None
        self.weights = None
        self.set_speed(o0.speed_m_s if speed_m_s is None else speed_m_s)
        self.reset()

    def set_speed(self, speed_m_s: float) -> None:
        """Schedule the matrices at ``speed_m_s`` (nothing to do if it did not change)."""
        v = float(speed_m_s)
        if v == self.speed_m_s:
            return
        i, j, a = self.schedule.weights(v)
        self.speed_m_s, self.weights = v, (i, j, a)
        for k, st in self._stacks.items():
            setattr(self, k, (1.0 - a) * st[i] + a * st[j])
        self._pred_cache = {}

    @property
    def _ImLC(self) -> np.ndarray:
        return np.eye(self.n) - self.L @ self.Cy

    def filter_without(self, excluded) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`PlantObserver.filter_without` (issue 16's sensor monitor) of the grid design nearest
        the present speed: the gains without a sensor are not blended between designs."""
        i, j, a = self.weights
        return self.grid[i if a < 0.5 else j].filter_without(excluded)

    def prediction_matrices(self, steps: int):
        if steps not in self._pred_cache:
            if steps not in self._pred_stacks:
                mats = [o.prediction_matrices(steps) for o in self.grid]
                self._pred_stacks[steps] = (np.stack([m[0] for m in mats]), np.stack([m[1] for m in mats]))
            Pk, Gs = self._pred_stacks[steps]
            i, j, a = self.weights
            self._pred_cache[steps] = ((1.0 - a) * Pk[i] + a * Pk[j], (1.0 - a) * Gs[i] + a * Gs[j])
        return self._pred_cache[steps]
