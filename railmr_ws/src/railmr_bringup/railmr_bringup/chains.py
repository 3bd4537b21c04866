"""Which components close the loop: the one place that composes a control chain.

``build_chain(name, params_mapping, seed) -> Chain`` is used by the in-process engine
(``railmr sim``) and by every ROS node (each node takes its own component from the chain:
the system-controller node ``chain.system_controller``, the damper-controller node
``chain.damper_controller``, the virtual MR damper node ``chain.actuator``, the plant node
``chain.semi_active``, the delay relay ``chain.sensing_delay_steps``), so the graph and the
engine always run the same objects.

Chains here today:

* ``passive``: the vehicle with its passive viscous lateral dampers (Table A1), no control.
* ``test-linear``: a tiny deterministic linear chain for tests of the graph (a low-pass +
  gain system controller, a pass-through damper controller, a viscous "damper" whose force
  follows the command, 3 periods of sensing and 2 of actuation delay). Not physics of the
  paper; it exercises every topic, both delays and the stamps.

and every controller of ``railmr_controller.registry`` (``hinf``, ``hinf-ideal-inverse``,
``active-hinf``, ``skyhook``, ``hinf-delay``, ...), composed with the damper side of
``railmr_damper`` and the delays of the ``loop`` parameter section.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from railmr_msgs_py.errors import RailmrUserError
from railmr_msgs_py.params import bounded
from railmr_plant.interfaces import DamperCommand

from .engine import Chain

#: The chain ``railmr launch`` runs without ``--controller``.
DEFAULT_CHAIN = "passive"


# ------------------------------------------------------------------ test-linear components

class LinearTestSystemController:
    """First-order low-pass (coefficient ``a``) of the accelerometers, then a 2x4 gain."""

    def __init__(self, dt: float, corner_hz: float = 5.0, gain_n_per_m_s2: float = 2000.0):
        self.a = float(np.exp(-2 * np.pi * corner_hz * dt))
        g = gain_n_per_m_s2
        # front damper: car-body front minus bogie front, rear likewise
        self.K = np.array([[g, 0.0, -0.5 * g, 0.0],
                           [0.0, g, 0.0, -0.5 * g]])
        self.reset()

    def reset(self) -> None:
        self.y = np.zeros(4)

    def step(self, accelerometers: np.ndarray) -> np.ndarray:
        self.y = self.a * self.y + (1.0 - self.a) * np.asarray(accelerometers, dtype=float)
        return self.K @ self.y


class PassThroughTestDamperController:
    """Desired force = active force; current = force / ``force_per_amp`` (no limits);
    the velocity estimate is a leaky integral of the car-body minus bogie accelerations."""

    def __init__(self, dt: float, force_per_amp: float = 1000.0, leak_hz: float = 0.2):
        self.dt, self.k_i = dt, float(force_per_amp)
        self.leak = float(np.exp(-2 * np.pi * leak_hz * dt))
        self.reset()

    def reset(self) -> None:
        self.v = np.zeros(2)

    def step(self, accelerometers: np.ndarray, active_force_n: np.ndarray) -> DamperCommand:
        acc = np.asarray(accelerometers, dtype=float)
        self.v = self.leak * self.v + self.dt * (acc[:2] - acc[2:])
        fa = np.asarray(active_force_n, dtype=float)
        return DamperCommand(current_a=fa / self.k_i, desired_force_n=fa.copy(),
                             velocity_estimate_m_s=self.v.copy())


class ViscousTestActuator:
    """``F = c v + k_i I`` per damper (a viscous damper plus the commanded force)."""

    def __init__(self, c_n_s_per_m: float, force_per_amp: float = 1000.0):
        self.c, self.k_i = float(c_n_s_per_m), float(force_per_amp)

    def reset(self) -> None:
        pass

    def step(self, piston_displacement_m, piston_velocity_m_s, current_a) -> np.ndarray:
        return self.c * np.asarray(piston_velocity_m_s, dtype=float) + self.k_i * np.asarray(current_a, dtype=float)


# ------------------------------------------------------------------ chains

def _dt(params: Mapping[str, Any]) -> float:
    from railmr_msgs_py.params import section
    return float(section(params, "simulation")["control_period_s"])


def _passive(params: Mapping[str, Any], seed: int | None) -> Chain:
    return Chain(name="passive")


def _test_linear(params: Mapping[str, Any], seed: int | None) -> Chain:
    from railmr_msgs_py.params import section
    dt = _dt(params)
    c = 0.5 * float(section(params, "vehicle")["c2y"])   # c2y is both dampers of a bogie
    return Chain(name="test-linear", system_controller=LinearTestSystemController(dt),
                 damper_controller=PassThroughTestDamperController(dt),
                 actuator=ViscousTestActuator(c), sensing_delay_steps=3, actuation_delay_steps=2,
                 info={"test_chain": True})


@dataclass(frozen=True)
class LoopParams:
    """Delays of the semi-active loop (section 5: 50 ms in total)."""

    sensing_delay_s: float = bounded(min=0, max=1.0, unit="s")
    actuation_delay_s: float = bounded(min=0, max=1.0, unit="s")


def loop_params_from_mapping(params: Mapping[str, Any]) -> LoopParams:
    from railmr_msgs_py.params import dataclass_from_section, section
    return dataclass_from_section(LoopParams, section(params, "loop"), "loop")


def _delay_steps(seconds: float, dt: float) -> int:
    return int(round(seconds / dt))


#: H-infinity system types and the design variant they use.
_HINF_VARIANT = {"hinf": "paper", "hinf-shaped": "paper", "hinf-delay": "delay"}


def design_cache_dir() -> Path:
    """Where synthesised H-infinity designs are kept between processes.

    ``$RAILMR_CACHE_DIR``, else ``$XDG_CACHE_HOME/railmr``, else ``~/.cache/railmr``.
    """
    if os.environ.get("RAILMR_CACHE_DIR"):
        return Path(os.environ["RAILMR_CACHE_DIR"])
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "railmr"


def hinf_design_file(params: Mapping[str, Any], variant: str) -> Path:
    """The design file for these parameters: synthesised once, then loaded by every process.

    The key hashes everything a design depends on (the ``controller`` and ``vehicle``
    sections, the control period, the variant), so a changed parameter makes a new file.
    Written atomically (temporary file + rename): nodes starting together never read a
    half-written design.
    """
    from railmr_controller.io import save_design
    from railmr_controller.registry import hinf_design

    key = hashlib.sha256(json.dumps([params.get("controller"), params.get("vehicle"), _dt(params), variant],
                                    sort_keys=True, default=str).encode()).hexdigest()[:20]
    path = design_cache_dir() / f"hinf-{variant}-{key}.npz"
    if not path.is_file():
        design = hinf_design(dict(params), variant)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.npz")
        save_design(design, tmp)
        os.replace(tmp, path)
    return path


def _controlled(name: str):
    """Factory of a chain of railmr_controller.registry's controller ``name``.

    System controller from ``railmr_controller``; damper side and MR dampers from
    ``railmr_damper`` (limiter eq 38 + ANFIS or exact inverse; Bouc-Wen eqs 19-23); the
    ``active-*`` names use an ideal force actuator (no damper limits, no inverse).
    """
    def factory(params: Mapping[str, Any], seed: int | None) -> Chain:
        from railmr_controller.registry import build_actuator, build_system_controller, spec
        from railmr_damper.damper_controller import make_damper_controller, make_damper_pair

        sp = spec(name)
        dt = _dt(params)
        lp = loop_params_from_mapping(params)
        variant = _HINF_VARIANT.get(sp.system)
        design_file = hinf_design_file(params, variant) if variant else None
        system = build_system_controller(name, dict(params), design_file=design_file)
        if sp.actuator == "ideal":
            actuator, damper_ctrl = build_actuator(name), None
        else:
            actuator = make_damper_pair(dict(params), dt=dt)
            inverse = "exact" if sp.damper_side == "limiter+exact-inverse" else "anfis"
            damper_ctrl = make_damper_controller(dict(params), dt=dt, overrides={"inverse": inverse})
        return Chain(name=name, system_controller=system, damper_controller=damper_ctrl, actuator=actuator,
                     sensing_delay_steps=_delay_steps(lp.sensing_delay_s, dt),
                     actuation_delay_steps=_delay_steps(lp.actuation_delay_s, dt),
                     info={"description": sp.description})
    return factory


def _observer(name: str):
    """Chains whose system controller and damper controller share the Kalman state observer
    (``railmr_controller.observer_study``: the damper-side overrides must match the replica
    inside the system controller, so they are built together)."""
    def factory(params: Mapping[str, Any], seed: int | None) -> Chain:
        from railmr_controller.observer_study import build_observer_chain
        return build_observer_chain(name, dict(params))
    return factory


def _registered() -> dict:
    from railmr_controller.observer_study import NAMES as OBSERVER_NAMES
    from railmr_controller.registry import CONTROLLERS
    return {**{n: _controlled(n) for n in CONTROLLERS if n != "passive"},
            **{n: _observer(n) for n in OBSERVER_NAMES}}


#: name -> factory(params_mapping, seed) -> Chain.
CHAINS: dict[str, Callable[[Mapping[str, Any], int | None], Chain]] = {
    "passive": _passive,
    "test-linear": _test_linear,
    **_registered(),
}


def chain_names() -> list[str]:
    return sorted(CHAINS)


def build_chain(name: str, params_mapping: Mapping[str, Any], seed: int | None = None) -> Chain:
    """Build the chain ``name`` from a loaded ``ros__parameters`` mapping (fresh components)."""
    try:
        factory = CHAINS[name]
    except KeyError:
        raise RailmrUserError(f"unknown controller chain {name!r} (known: {', '.join(chain_names())})") from None
    return factory(params_mapping, seed)
