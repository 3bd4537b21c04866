"""Modified Bouc-Wen model of the MR damper, eqs (19)-(23), Table 2.

    F  = c1 y'                                                        (19)
    y' = (alpha z + c0 x') / (c0 + c1)                                (20)
    z' = -gamma |x' - y'| z |z|^(n-1) - beta (x' - y') |z|^n + A (x' - y')   (21)
    alpha = alpha_a + alpha_b I + alpha_c I^2                         (22)
    c0 = c0a + c0b I                                                  (23)

Units. Table 2 is in mm, N, s (beta and gamma in mm^-2 for n = 2), so the
equations are evaluated in mm and mm/s *inside this module only*; every public
function takes and returns SI (m, m/s, A, N, s). ``x`` is the piston
displacement (car-body side minus bogie side, :mod:`railmr_plant.interfaces`) and
F is positive when it resists a positive piston velocity (damper convention).

Time discretisation (one period ``dt`` from ``t_k`` to ``t_{k+1}``):

* the force at ``t_k`` is ``F_k = F(z_k, x'_k, I_k)`` (eqs 19-20, algebraic);
* the state ``(z, y)`` is advanced with classical RK4, the current held (ZOH, as the
  driver holds it) and the piston velocity varying linearly from ``x'_k`` to
  ``x'_{k+1}`` (or held, when the next velocity is not known). The number of RK4
  sub-steps is chosen from a bound on the Jacobian of eq (21) so that
  ``|lambda| h <= 0.5`` (one sub-step at the vehicle's piston velocities at 1 kHz;
  PAPER-NOTES: the z equation is only mildly stiff, RK4 at 1 ms is accurate).
* ``z`` is clamped to ``|z| <= z_bound = (A / (beta + gamma))^(1/n)``, the invariant
  set of the exact eq (21) (a safety net against RK4 overshoot; inactive in normal use).

:class:`MRDamperPair` is the :class:`railmr_plant.interfaces.Actuator` for the two
secondary lateral dampers; it uses plain Python floats (faster than tiny numpy arrays).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from railmr_msgs_py.errors import register_user_error
from railmr_msgs_py.params import ParameterError, bounded, dataclass_from_section, load_params_file, section

MM = 1000.0  # mm per m
#: Largest |lambda| h per RK4 sub-step (RK4's real-axis stability limit is 2.78).
LAMBDA_H_MAX = 0.5
#: Upper limit of RK4 sub-steps per call (reached only for absurd velocities).
MAX_SUBSTEPS = 2000
#: Piston motion beyond these magnitudes is rejected by the actuator as absurd.
ABSURD_VELOCITY_M_S = 50.0
ABSURD_DISPLACEMENT_M = 10.0


@register_user_error
class DamperInputError(ValueError):
    """A non-finite or physically absurd input reached the damper model."""


@dataclass(frozen=True)
class BoucWenParams:
    """The ``damper`` section of the parameter file: Table 2 in paper units (mm, N, s).

    Only the ten parameters of eqs (22)-(23) plus the current limits, the optional
    first-order current-driver lag and the number of dampers per bogie.
    """

    c0a_n_s_per_mm: float = bounded(gt=0, unit="N s/mm", doc="c0a, eq (23)")
    c0b_n_s_per_mm_per_a: float = bounded(unit="N s/(mm A)", doc="c0b, eq (23)")
    alpha_a_n_per_mm: float = bounded(unit="N/mm", doc="alpha_a, eq (22)")
    alpha_b_n_per_mm_per_a: float = bounded(unit="N/(mm A)", doc="alpha_b, eq (22)")
    alpha_c_n_per_mm_per_a2: float = bounded(unit="N/(mm A^2)", doc="alpha_c, eq (22)")
    c1_n_s_per_mm: float = bounded(gt=0, unit="N s/mm", doc="c1, eq (19)")
    beta_per_mm2: float = bounded(unit="mm^-n", doc="beta, eq (21)")
    gamma_per_mm2: float = bounded(unit="mm^-n", doc="gamma, eq (21)")
    a_bw: float = bounded(gt=0, doc="A, eq (21)")
    n_bw: float = bounded(min=1.0, max=10.0, doc="n, eq (21)")
    current_min_a: float = bounded(min=0.0, unit="A", default=0.0)
    current_max_a: float = bounded(gt=0.0, max=100.0, unit="A", default=1.2)
    driver_time_constant_s: float = bounded(min=0.0, unit="s", default=0.0)
    dampers_per_bogie: int = bounded(min=1, max=4, default=1)

    def __post_init__(self):
        if not self.current_max_a > self.current_min_a:
            raise ParameterError(f"damper.current_max_a ({self.current_max_a}) must exceed "
                                 f"damper.current_min_a ({self.current_min_a})")
        if not self.beta_per_mm2 + self.gamma_per_mm2 > 0:
            raise ParameterError("damper: beta + gamma must be > 0 (else z of eq 21 is unbounded)")
        for i in (self.current_min_a, self.current_max_a):
            if not self.c0(i) > 0:
                raise ParameterError(f"damper: c0 of eq (23) must stay > 0 in the current range (I = {i} A)")

    # --- eqs (22)-(23), paper units ------------------------------------------------------
    def alpha(self, current_a: float) -> float:
        """alpha(I) of eq (22), N/mm."""
        return self.alpha_a_n_per_mm + current_a * (self.alpha_b_n_per_mm_per_a
                                                    + current_a * self.alpha_c_n_per_mm_per_a2)

    def c0(self, current_a: float) -> float:
        """c0(I) of eq (23), N s/mm."""
        return self.c0a_n_s_per_mm + self.c0b_n_s_per_mm_per_a * current_a

    @property
    def z_bound_mm(self) -> float:
        """Invariant bound of |z| for eq (21): (A / (beta + gamma))^(1/n), mm."""
        return (self.a_bw / (self.beta_per_mm2 + self.gamma_per_mm2)) ** (1.0 / self.n_bw)

    def clip_current(self, current_a: float) -> float:
        """Clip a current to [current_min_a, current_max_a]; NaN is an error."""
        if current_a != current_a:
            raise DamperInputError("damper current is NaN")
        return min(max(current_a, self.current_min_a), self.current_max_a)

    def as_vector(self) -> np.ndarray:
        """The ten identified parameters in :data:`PARAM_NAMES` order."""
        return np.array([getattr(self, k) for k in PARAM_NAMES])

    def with_vector(self, vec) -> BoucWenParams:
        """A copy with the ten parameters of eqs (19)-(23) replaced by ``vec``."""
        return dataclasses.replace(self, **{k: float(v) for k, v in zip(PARAM_NAMES, vec)})


#: The ten parameters of eqs (19)-(23), in the order used by the identification.
PARAM_NAMES = ("c0a_n_s_per_mm", "c0b_n_s_per_mm_per_a", "alpha_a_n_per_mm", "alpha_b_n_per_mm_per_a",
               "alpha_c_n_per_mm_per_a2", "c1_n_s_per_mm", "beta_per_mm2", "gamma_per_mm2", "a_bw", "n_bw")


def damper_params_from_mapping(params) -> BoucWenParams:
    """Build :class:`BoucWenParams` from a loaded ``ros__parameters`` mapping."""
    return dataclass_from_section(BoucWenParams, section(params, "damper"), "damper")


#: the damper model identified from rig data of the Table 2 damper (``railmr damper identify``; the
#: controller's model of the ``hinf`` chain, issue 14)
IDENTIFIED_DAMPER_FILE = Path(__file__).resolve().parent / "data" / "damper_identified.yaml"


def damper_params_from_file(path=None) -> BoucWenParams:
    """The ``damper`` section of a params file, e.g. the output of ``railmr damper identify`` (``None``:
    :data:`IDENTIFIED_DAMPER_FILE`)."""
    return damper_params_from_mapping(load_params_file(path or IDENTIFIED_DAMPER_FILE))


@dataclass(frozen=True)
class BoucWenState:
    """State of one damper, SI: evolutionary variable z and internal displacement y (m)."""

    z_m: float = 0.0
    y_m: float = 0.0


# ---------------------------------------------------------------------------------------
# scalar kernels (mm, mm/s, N) -- plain floats, shared by every scalar code path
# ---------------------------------------------------------------------------------------
class _Coefs:
    """Current-independent constants of eq (21), unpacked once for speed."""

    __slots__ = ("c1", "beta", "gamma", "A", "n", "n_is_2", "zb", "zbn", "c0a", "c0b", "aa", "ab", "ac")

    def __init__(self, p: BoucWenParams):
        self.c1, self.beta, self.gamma = p.c1_n_s_per_mm, p.beta_per_mm2, p.gamma_per_mm2
        self.A, self.n = p.a_bw, p.n_bw
        self.n_is_2 = p.n_bw == 2.0
        self.zb = p.z_bound_mm
        self.zbn = self.zb * self.zb if self.n_is_2 else self.zb ** self.n   # z_b^n of the sub-step bound
        self.c0a, self.c0b = p.c0a_n_s_per_mm, p.c0b_n_s_per_mm_per_a
        self.aa, self.ab, self.ac = p.alpha_a_n_per_mm, p.alpha_b_n_per_mm_per_a, p.alpha_c_n_per_mm_per_a2


def _force_mm(k: _Coefs, z: float, v: float, current: float) -> float:
    """Eqs (19)-(20), (22)-(23): F (N) from z (mm), x' (mm/s), I (A)."""
    c0 = k.c0a + k.c0b * current
    alpha = k.aa + current * (k.ab + current * k.ac)
    return k.c1 * (alpha * z + c0 * v) / (c0 + k.c1)


def _n_substeps(k: _Coefs, v0: float, v1: float, alpha: float, c0: float, h: float) -> int:
    """Sub-steps so that a bound on |d z'/d z| times the sub-step is <= LAMBDA_H_MAX."""
    s = 1.0 / (c0 + k.c1)
    zb = k.zb
    bg = abs(k.beta) + abs(k.gamma)
    zbn = k.zbn
    u_max = (k.c1 * max(abs(v0), abs(v1)) + abs(alpha) * zb) * s
    lam = k.n * bg * u_max * (zbn / zb if zb > 0 else 0.0) + (k.A + bg * zbn) * abs(alpha) * s
    m = lam * h / LAMBDA_H_MAX
    if m <= 1.0:
        return 1
    return int(min(math.ceil(m), MAX_SUBSTEPS))


def _advance_mm(k: _Coefs, z: float, y: float, v0: float, v1: float, current: float, h: float):
    """RK4 of eqs (20)-(21) over ``h`` s: current held, x' linear from v0 to v1 (mm/s)."""
    c0 = k.c0a + k.c0b * current
    alpha = k.aa + current * (k.ab + current * k.ac)
    s = 1.0 / (c0 + k.c1)
    m = _n_substeps(k, v0, v1, alpha, c0, h)
    hs = h / m
    dv = (v1 - v0) / m
    beta, gamma, A, zb = k.beta, k.gamma, k.A, k.zb
    if k.n_is_2:
        def f(z, xd):
            yd = (alpha * z + c0 * xd) * s
            u = xd - yd
            return -gamma * abs(u) * z * abs(z) - beta * u * z * z + A * u, yd
    else:
        n = k.n

        def f(z, xd):
            yd = (alpha * z + c0 * xd) * s
            u = xd - yd
            az = abs(z)
            zn1 = az ** (n - 1.0)
            return -gamma * abs(u) * z * zn1 - beta * u * az * zn1 + A * u, yd
    va = v0
    for _ in range(m):
        vm = va + 0.5 * dv
        vb = va + dv
        k1, l1 = f(z, va)
        k2, l2 = f(z + 0.5 * hs * k1, vm)
        k3, l3 = f(z + 0.5 * hs * k2, vm)
        k4, l4 = f(z + hs * k3, vb)
        z = z + hs / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        y = y + hs / 6.0 * (l1 + 2.0 * l2 + 2.0 * l3 + l4)
        if z > zb:
            z = zb
        elif z < -zb:
            z = -zb
        va = vb
    return z, y


def _check_finite(name: str, value: float, absurd: float | None = None) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise DamperInputError(f"damper {name} is not finite: {value!r}")
    if absurd is not None and abs(value) > absurd:
        raise DamperInputError(f"damper {name} is absurd: |{value!r}| > {absurd}")
    return value


# ---------------------------------------------------------------------------------------
# pure SI functions
# ---------------------------------------------------------------------------------------
def force(p: BoucWenParams, state: BoucWenState, piston_velocity_m_s: float, current_a: float) -> float:
    """Damper force F (N) of eqs (19)-(20) at the present state, velocity and current."""
    return _force_mm(_Coefs(p), state.z_m * MM, piston_velocity_m_s * MM, current_a)


def advance(p: BoucWenParams, state: BoucWenState, v0_m_s: float, v1_m_s: float, current_a: float,
            dt: float) -> BoucWenState:
    """Integrate eqs (20)-(21) over ``dt`` (current held, velocity linear from v0 to v1)."""
    z, y = _advance_mm(_Coefs(p), state.z_m * MM, state.y_m * MM, v0_m_s * MM, v1_m_s * MM, current_a, dt)
    return BoucWenState(z / MM, y / MM)


def step(p: BoucWenParams, state: BoucWenState, piston_displacement_m: float, piston_velocity_m_s: float,
         current_a: float, dt: float, next_velocity_m_s: float | None = None):
    """One period of the modified Bouc-Wen damper, eqs (19)-(23), SI in and out.

    Returns ``(F_k, state_{k+1})``: the force (N) at the start of the period and the state
    at its end. The current is clipped to the damper's limits and held over the period;
    the velocity is held, or linear up to ``next_velocity_m_s`` when given (the
    displacement is not needed by eqs 19-23, which have no spring term; it is checked
    only). Non-finite or absurd (|x| > 10 m, |x'| > 50 m/s) inputs raise
    :class:`DamperInputError`.
    """
    _check_finite("piston displacement", piston_displacement_m, ABSURD_DISPLACEMENT_M)
    v = _check_finite("piston velocity", piston_velocity_m_s, ABSURD_VELOCITY_M_S)
    v1 = v if next_velocity_m_s is None else _check_finite("next piston velocity", next_velocity_m_s,
                                                           ABSURD_VELOCITY_M_S)
    i = p.clip_current(_check_finite("current", current_a))
    k = _Coefs(p)
    z, y = state.z_m * MM, state.y_m * MM
    f = _force_mm(k, z, v * MM, i)
    z, y = _advance_mm(k, z, y, v * MM, v1 * MM, i, dt)
    return f, BoucWenState(z / MM, y / MM)


def force_bounds(p: BoucWenParams, state: BoucWenState, piston_velocity_m_s: float):
    """``(F at I_min, F at I_max)`` (N) for the present state and piston velocity.

    The two ends of the force the damper can produce *now* (eq 38, Fig 16): eqs (19)-(20)
    with the present z and x'. Usually F(I_max) >= F(I_min) has the sign of the velocity,
    but just after a velocity reversal (z and x' of opposite signs) their order flips; the
    limiter takes min and max.
    """
    k = _Coefs(p)
    z, v = state.z_m * MM, piston_velocity_m_s * MM
    return _force_mm(k, z, v, p.current_min_a), _force_mm(k, z, v, p.current_max_a)


def current_for_force(p: BoucWenParams, state: BoucWenState, piston_velocity_m_s: float,
                      force_n: float) -> float:
    """Exact inverse of eqs (19)-(23) at the present state: the current giving ``force_n``.

    F (c0(I) + c1) = c1 (alpha(I) z + c0(I) x') is a quadratic in I; the root in
    [I_min, I_max] is returned, or the limit whose force is nearer when no root lies in
    the range. Non-finite inputs give I_min (the safe, minimum-damping current).
    """
    return _current_for_force_mm(_Coefs(p), p.current_min_a, p.current_max_a, state.z_m * MM,
                                 piston_velocity_m_s * MM, force_n)


def _current_for_force_mm(k: _Coefs, i_lo: float, i_hi: float, z: float, v: float, fd: float) -> float:
    if not (math.isfinite(z) and math.isfinite(v) and math.isfinite(fd)):
        return i_lo
    c1 = k.c1
    # a I^2 + b I + c = 0
    a = c1 * k.ac * z
    b = c1 * k.ab * z + c1 * k.c0b * v - fd * k.c0b
    c = c1 * k.aa * z + c1 * k.c0a * v - fd * (k.c0a + c1)
    roots = []
    scale = abs(b) + abs(c) + 1e-300
    if abs(a) <= 1e-12 * scale:
        if b != 0.0:
            roots.append(-c / b)
    else:
        disc = b * b - 4.0 * a * c
        if disc >= 0.0:
            sq = math.sqrt(disc)
            q = -0.5 * (b + math.copysign(sq, b))  # numerically stable roots
            roots.append(q / a)
            if q != 0.0:
                roots.append(c / q)
    tol = 1e-9 * (i_hi - i_lo)
    inside = [r for r in roots if i_lo - tol <= r <= i_hi + tol]
    if inside:
        return min(max(min(inside), i_lo), i_hi)
    f_lo, f_hi = _force_mm(k, z, v, i_lo), _force_mm(k, z, v, i_hi)
    return i_lo if abs(f_lo - fd) <= abs(f_hi - fd) else i_hi


def simulate(p: BoucWenParams, dt: float, velocity_m_s, current_a, state: BoucWenState | None = None,
             return_state: bool = False):
    """Force time series (N) for sampled velocity and current series (SI), eqs (19)-(23).

    ``F_k = F(z_k, x'_k, I_k)``; between samples the current is held and the velocity
    linear (the same arithmetic as :class:`MRDamperPair` step by step). Currents are
    clipped to the damper's limits. ``return_state`` also returns z (m) per sample.
    """
    v = np.asarray(velocity_m_s, dtype=float) * MM
    cur = np.clip(np.broadcast_to(np.asarray(current_a, dtype=float), v.shape),
                  p.current_min_a, p.current_max_a)
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(cur))):
        raise DamperInputError("simulate: velocity and current must be finite")
    k = _Coefs(p)
    st = state or BoucWenState()
    z, y = st.z_m * MM, st.y_m * MM
    n = v.shape[0]
    out = np.empty(n)
    zs = np.empty(n)
    vl, cl = v.tolist(), cur.tolist()
    for j in range(n):
        if j:
            z, y = _advance_mm(k, z, y, vl[j - 1], vl[j], cl[j - 1], dt)
        out[j] = _force_mm(k, z, vl[j], cl[j])
        zs[j] = z
    if return_state:
        return out, zs / MM
    return out


# ---------------------------------------------------------------------------------------
# vectorised kernel (numpy, any broadcastable shape, per-lane parameters allowed)
# ---------------------------------------------------------------------------------------
def simulate_batch(theta: np.ndarray, velocity_mm_s: np.ndarray, current_a: np.ndarray, dt,
                   substeps: int = 2) -> np.ndarray:
    """Vectorised forces (N) of eqs (19)-(23) for many lanes at once (paper units inside).

    ``theta`` (10, *L) holds :data:`PARAM_NAMES` per lane (broadcastable), ``velocity_mm_s``
    (T, *L), ``current_a`` (*L) (constant per lane, as in the rig tests) and the sample
    period ``dt`` (scalar or *L, s). Fixed
    ``substeps`` RK4 sub-steps per sample, velocity linear between samples, z clamped
    to its invariant bound. Used by the identification (many parameter sets x tests).
    """
    c0a, c0b, aa, ab, ac, c1, beta, gamma, A, n = (np.asarray(t, dtype=float) for t in theta)
    cur = np.asarray(current_a, dtype=float)
    c0 = c0a + c0b * cur
    alpha = aa + cur * (ab + cur * ac)
    with np.errstate(all="ignore"):
        s = 1.0 / (c0 + c1)
        zb = (A / np.maximum(beta + gamma, 1e-12)) ** (1.0 / n)
    v = np.asarray(velocity_mm_s, dtype=float)
    T = v.shape[0]
    shape = np.broadcast_shapes(v.shape[1:], c0.shape, zb.shape)
    z = np.zeros(shape)
    out = np.empty((T,) + shape)
    hs = np.asarray(dt, dtype=float) / substeps
    n_is_2 = bool(np.all(n == 2.0))

    def f(z, xd):
        u = xd - (alpha * z + c0 * xd) * s
        if n_is_2:
            return -gamma * np.abs(u) * z * np.abs(z) - beta * u * z * z + A * u
        az = np.abs(z)
        zn1 = az ** (n - 1.0)
        return -gamma * np.abs(u) * z * zn1 - beta * u * az * zn1 + A * u

    with np.errstate(all="ignore"):
        out[0] = c1 * (alpha * z + c0 * v[0]) * s
        for j in range(1, T):
            dv = (v[j] - v[j - 1]) / substeps
            va = v[j - 1]
            for _ in range(substeps):
                vm, vb = va + 0.5 * dv, va + dv
                k1 = f(z, va)
                k2 = f(z + 0.5 * hs * k1, vm)
                k3 = f(z + 0.5 * hs * k2, vm)
                k4 = f(z + hs * k3, vb)
                z = np.clip(z + hs / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4), -zb, zb)
                va = vb
            out[j] = c1 * (alpha * z + c0 * v[j]) * s
    return out


# ---------------------------------------------------------------------------------------
# the Actuator: two (or more) dampers, optional current-driver lag
# ---------------------------------------------------------------------------------------
class MRDamperPair:
    """The virtual MR dampers of both bogies: implements ``railmr_plant.interfaces.Actuator``.

    ``step(x, v, I)`` at ``t_k`` first advances each damper's (z, y) from ``t_{k-1}`` to
    ``t_k`` (RK4, the previous effective current held, velocity linear from the previous
    to the present sample), then returns ``F_k = F(z_k, x'_k, I_k)`` (eqs 19-23), so the
    force the plant holds over the next period belongs to the present state. Commanded
    currents are clipped to [I_min, I_max]. With ``driver_time_constant_s = tau > 0``, the
    coil current follows the command through a first-order lag,
    ``I_k = a I_{k-1} + (1 - a) I_cmd,k``, ``a = exp(-dt / tau)`` (tau = 0: ideal driver).
    ``dampers_per_bogie`` dampers act in parallel (forces add).

    Non-finite or absurd inputs (|x| > 10 m, |x'| > 50 m/s, NaN current) raise
    :class:`DamperInputError`; finite currents outside the limits are clipped.
    """

    def __init__(self, params: BoucWenParams, dt: float, n_dampers: int = 2):
        if not dt > 0:
            raise ParameterError(f"damper period must be > 0 s, got {dt!r}")
        self.params = params
        self.dt = float(dt)
        self.n = int(n_dampers)
        self._k = _Coefs(params)
        tau = params.driver_time_constant_s
        self._lag = math.exp(-self.dt / tau) if tau > 0 else 0.0
        self.reset()

    def reset(self) -> None:
        self._z = [0.0] * self.n
        self._y = [0.0] * self.n
        self._v = [0.0] * self.n
        self._i = [self.params.current_min_a] * self.n
        self._started = False
        self.last_force_n = np.zeros(self.n)

    @property
    def states(self) -> tuple[BoucWenState, ...]:
        """Present (z, y) of each damper, SI."""
        return tuple(BoucWenState(z / MM, y / MM) for z, y in zip(self._z, self._y))

    @property
    def coil_current_a(self) -> np.ndarray:
        """The effective coil currents (after clipping and the driver lag) of the last step."""
        return np.array(self._i)

    def step(self, piston_displacement_m, piston_velocity_m_s, current_a) -> np.ndarray:
        """(n,) m, (n,) m/s, (n,) A -> (n,) N, damper convention."""
        n, k, dt, lag = self.n, self._k, self.dt, self._lag
        p = self.params
        mult = p.dampers_per_bogie
        out = [0.0] * n
        xs, vs, cs = (np.asarray(a, dtype=float).reshape(-1) for a in
                      (piston_displacement_m, piston_velocity_m_s, current_a))
        if xs.size != n or vs.size != n or cs.size != n:
            raise DamperInputError(f"damper inputs must each have {n} values")
        for j in range(n):
            _check_finite("piston displacement", xs[j], ABSURD_DISPLACEMENT_M)
            v = _check_finite("piston velocity", vs[j], ABSURD_VELOCITY_M_S) * MM
            ic = cs[j]
            if ic != ic:
                raise DamperInputError("damper current is NaN")
            ic = p.current_min_a if ic < p.current_min_a else (p.current_max_a if ic > p.current_max_a else ic)
            if self._started:
                self._z[j], self._y[j] = _advance_mm(k, self._z[j], self._y[j], self._v[j], v, self._i[j], dt)
            if lag:  # the coil starts de-energised (self._i = I_min after reset)
                ic = lag * self._i[j] + (1.0 - lag) * ic
            self._i[j] = ic
            self._v[j] = v
            out[j] = mult * _force_mm(k, self._z[j], v, ic)
        self._started = True
        f = np.array(out)
        self.last_force_n = f
        return f
