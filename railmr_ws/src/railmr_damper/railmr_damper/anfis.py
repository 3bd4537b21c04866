"""ANFIS inverse MR-damper model, numpy evaluation (section 3.2, Figs 8-9).

A first-order Sugeno fuzzy inference system with a grid partition of the inputs and
generalised-bell membership functions (the five layers of Fig 8):

1. ``mu_ij(u_i) = 1 / (1 + |(u_i - c_ij) / a_ij|^(2 b_ij))``           (bell MFs)
2. ``w_r = prod_i mu_{i, m_ri}(u_i)``   for every rule r of the grid      (firing)
3. ``wbar_r = w_r / sum_r w_r``                                           (normalise)
4. ``f_r = p_r . u + q_r``                                                (first order)
5. ``I = sum_r wbar_r f_r``                                               (output)

Inputs (section 3.2.1): ``(v_k, v_{k-1}, v_{k-2}, F_k, F_{k-1})`` -- piston velocity
(m/s) at the present and two previous samples and the desired damper force (N) at the
present and the previous sample; output: the coil current ``I_k`` (A). Inputs are
normalised, ``u = (x - mean) / scale``, and clipped to the range seen in training
(plus a margin), so that an out-of-range or absurd input cannot drive every firing
strength to zero; the current is clipped to [I_min, I_max] by the damper controller.

The model is trained by :mod:`railmr_damper.anfis_train` (PyTorch) and stored in a small
``.npz`` file; this module needs numpy only. The model shipped with the package is
``railmr_damper/data/anfis_inverse.npz`` (regenerate: ``railmr damper train-anfis``).
"""
from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from railmr_msgs_py.errors import RailmrUserError

#: The model shipped with the package.
DEFAULT_MODEL_FILE = Path(str(resources.files("railmr_damper") / "data" / "anfis_inverse.npz"))
#: The model trained on the vehicle loop's excitation (errata A6; ``railmr damper train-anfis
#: --excitation loop``), used by the ``hinf-unscheduled`` chain.
LOOP_MODEL_FILE = DEFAULT_MODEL_FILE.with_name("anfis_inverse_loop.npz")
#: The model trained on the speed-scheduled ``hinf``'s own loop across its speed grid (errata A7;
#: ``railmr damper train-anfis --excitation envelope``), used by ``hinf`` (``hinf-unscheduled`` keeps A6's).
ENVELOPE_MODEL_FILE = DEFAULT_MODEL_FILE.with_name("anfis_inverse_envelope.npz")
INPUT_NAMES = ("v_k", "v_k-1", "v_k-2", "F_k", "F_k-1")
INPUT_UNITS = ("m/s", "m/s", "m/s", "N", "N")
FORMAT_VERSION = 1


def grid_rules(n_mfs) -> np.ndarray:
    """(R, n_inputs) MF index of every rule of the grid partition (last input fastest)."""
    return np.array(list(itertools.product(*[range(int(m)) for m in n_mfs])), dtype=np.int64)


def gbell(u, a, b, c):
    """Generalised bell membership ``1 / (1 + |(u - c)/a|^(2b))`` (numpy, elementwise)."""
    return 1.0 / (1.0 + np.abs((u - c) / a) ** (2.0 * b))


@dataclass(frozen=True)
class AnfisModel:
    """A trained first-order Sugeno ANFIS (all arrays float64).

    ``a, b, c``: (n_inputs, M) bell parameters in normalised input units (``M`` MFs per
    input, the same for all inputs); ``rules``: (R, n_inputs); ``consequents``: (R,
    n_inputs + 1) ``[p_r, q_r]``; ``in_mean``, ``in_scale``: normalisation;
    ``u_min``, ``u_max``: the clipping range of the normalised inputs.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    rules: np.ndarray
    consequents: np.ndarray
    in_mean: np.ndarray
    in_scale: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray
    metadata: dict

    @property
    def n_inputs(self) -> int:
        return self.a.shape[0]

    @property
    def n_rules(self) -> int:
        return self.rules.shape[0]

    def normalise(self, x) -> np.ndarray:
        """(N, n) raw inputs -> clipped normalised inputs; non-finite entries -> the mean."""
        x = np.asarray(x, dtype=float)
        u = (x - self.in_mean) / self.in_scale
        u = np.where(np.isfinite(u), u, 0.0)
        return np.clip(u, self.u_min, self.u_max)

    def evaluate_normalised(self, u: np.ndarray) -> np.ndarray:
        """Layers 1-5 on (N, n) normalised inputs -> (N,)."""
        u = np.atleast_2d(u)
        n = self.n_inputs
        mu = gbell(u[:, :, None], self.a[None], self.b[None], self.c[None])   # (N, n, M)
        w = mu[:, 0, self.rules[:, 0]]
        for i in range(1, n):
            w = w * mu[:, i, self.rules[:, i]]                                  # (N, R)
        s = w.sum(axis=1)
        f = u @ self.consequents[:, :n].T + self.consequents[:, n]             # (N, R)
        num = (w * f).sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = num / s
        return np.where(s > 0, out, float(self.metadata.get("fallback_output", 0.0)))

    def __call__(self, x) -> np.ndarray:
        """(N, n) or (n,) raw inputs (SI) -> (N,) or scalar output (A, before clipping)."""
        x = np.asarray(x, dtype=float)
        y = self.evaluate_normalised(self.normalise(np.atleast_2d(x)))
        return y if x.ndim == 2 else float(y[0])

    def save(self, path) -> None:
        np.savez(path, a=self.a, b=self.b, c=self.c, rules=self.rules, consequents=self.consequents,
                 in_mean=self.in_mean, in_scale=self.in_scale, u_min=self.u_min, u_max=self.u_max,
                 format_version=np.array(FORMAT_VERSION),
                 metadata=np.array(json.dumps(self.metadata, sort_keys=True)))


def load_anfis(path=None) -> AnfisModel:
    """Load a model file (default: the one shipped with the package)."""
    path = Path(path) if path else DEFAULT_MODEL_FILE
    if not path.is_file():
        raise RailmrUserError(f"ANFIS model file not found: {path} (make one: railmr damper train-anfis)")
    try:
        with np.load(path, allow_pickle=False) as d:
            if int(d["format_version"]) != FORMAT_VERSION:
                raise RailmrUserError(f"{path}: unsupported ANFIS model format {int(d['format_version'])}")
            arrs = {k: np.array(d[k], dtype=float) for k in
                    ("a", "b", "c", "consequents", "in_mean", "in_scale", "u_min", "u_max")}
            rules = np.array(d["rules"], dtype=np.int64)
            meta = json.loads(str(d["metadata"]))
    except (KeyError, ValueError, OSError) as exc:
        raise RailmrUserError(f"{path}: not a railmr ANFIS model file ({exc})") from exc
    for k, v in arrs.items():
        if not np.all(np.isfinite(v)):
            raise RailmrUserError(f"{path}: non-finite values in '{k}'")
    if np.any(arrs["a"] == 0) or np.any(arrs["in_scale"] <= 0):
        raise RailmrUserError(f"{path}: degenerate ANFIS model (zero MF width or input scale)")
    return AnfisModel(rules=rules, metadata=meta, **arrs)


class AnfisScalar:
    """Fast single-sample evaluation for the 1 kHz loop (plain floats, same arithmetic).

    ``__call__(x)`` takes a sequence of ``n`` raw inputs and returns the output (A).
    """

    def __init__(self, model: AnfisModel):
        self.model = model
        self._mean = model.in_mean.tolist()
        self._scale = model.in_scale.tolist()
        self._lo, self._hi = model.u_min.tolist(), model.u_max.tolist()
        self._a, self._b2, self._c = model.a.tolist(), (2.0 * model.b).tolist(), model.c.tolist()
        self._rules = model.rules.tolist()
        self._cons = model.consequents.tolist()
        self._fallback = float(model.metadata.get("fallback_output", 0.0))
        self._n = model.n_inputs
        self._cons_t = np.ascontiguousarray(model.consequents.T)
        self._mf = [list(zip(self._a[i], self._b2[i], self._c[i])) for i in range(model.n_inputs)]
        if not np.array_equal(model.rules, grid_rules([model.a.shape[1]] * model.n_inputs)):
            raise ValueError("AnfisScalar needs the full grid partition in itertools.product order")

    def __call__(self, x) -> float:
        n = self._n
        u = [0.0] * n
        w = [1.0]
        for i in range(n):
            xi = x[i]
            ui = (xi - self._mean[i]) / self._scale[i] if math.isfinite(xi) else 0.0
            lo, hi = self._lo[i], self._hi[i]
            ui = lo if ui < lo else (hi if ui > hi else ui)
            u[i] = ui
            mu = [1.0 / (1.0 + abs((ui - c) / a) ** b2) for a, b2, c in self._mf[i]]
            w = [wr * m for wr in w for m in mu]   # grid rules, last input fastest
        s = sum(w)
        if not s > 0:
            return self._fallback
        g = (self._cons_t @ np.array(w)).tolist()   # (n + 1,): sum_r w_r [p_r, q_r]
        num = g[n]
        for i in range(n):
            num += g[i] * u[i]
        return num / s
