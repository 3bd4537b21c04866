"""Fault scripts and the ROS-free fault injectors of the bench (issue 16).

A fault script (YAML) says *at time t, on target X, do F for d seconds*::

    seed: 7                      # the random faults (noise, drop) are seeded from it
    faults:
      - {t_s: 6.0, duration_s: 1.0, target: bogie_front, kind: bias, value: 0.5}
      - {t_s: 8.0, duration_s: 0.2, target: carbody_rear, kind: drop, value: 1.0}   # a 200 ms gap
      - {t_s: 9.0, duration_s: 1.0, target: damper_front, kind: coil_open}
      - {t_s: 9.5, duration_s: 0.1, target: system_controller, kind: stall}

``t_s`` counts from the run's first sample (warm-up included: with ``simulation.warmup_s: 5`` the
recorded part starts at ``t_s = 5``). Kinds (``value`` in SI units):

================  ====================  =====================================================================
kind              target                effect (``value``)
================  ====================  =====================================================================
``stuck``         an accelerometer      holds the value it had at ``t_s``
``saturate``      an accelerometer      clipped at +-``value`` m/s^2
``noise``         an accelerometer      + white noise of sd ``value`` m/s^2 (seeded)
``bias``          an accelerometer      + ``value`` m/s^2
``drop``          an accelerometer      each sample lost with probability ``value`` (1 = a gap)
``duplicate``     an accelerometer      each sample sent twice (same stamp)
``reorder``       an accelerometer      samples swapped in pairs (the later one first)
``stamp_back``    an accelerometer      stamped ``value`` s too early (default 1 s; more than ``duration_s``)
``coil_open``     a damper              the damper's coil carries no current: force as at 0 A
``driver_lag``    a damper              the current driver lags: first-order, time constant ``value`` s
``stall``         a node role           the launcher stops the node's process (SIGSTOP) for ``duration_s``
``speed_lost``    ``speed``             the vehicle speed signal carries no value (NaN: a dead speed sensor)
``speed_offset``  ``speed``             + ``value`` m/s on the vehicle speed (a wrong wheel diameter, a spike)
``speed_silent``  ``speed``             no speed message at all (a dead bus, an unplugged sensor); real time
                                        only: in lock-step every sample waits for its speed
================  ====================  =====================================================================

Accelerometer faults act on the accelerometers as the controllers receive them (the sensing-delay
relay's output, ``/railmr/accel_delayed/*``; the in-process engine: the delayed samples), so the
engine and the lock-step graph see the same faulty samples. :class:`SensorFaultInjector` returns, per
sample, the deliveries (stamp, value) a stream makes; :func:`received` is what a controller with a
strictly-increasing stamp guard keeps of them. :class:`ActuatorFaultInjector` turns the current
command into the current the coil carries. Speed faults act on ``/railmr/vehicle/speed`` as the plant
publishes it (:class:`SpeedFaultInjector`; only speed-scheduled chains take that topic); the nodes'
reaction is :class:`railmr_msgs_py.reliability.SpeedSignal`.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .errors import RailmrUserError
from .topics import ACCELEROMETERS, DAMPERS

SENSOR_KINDS = ("stuck", "saturate", "noise", "bias", "drop", "duplicate", "reorder", "stamp_back")
ACTUATOR_KINDS = ("coil_open", "driver_lag")
NODE_KINDS = ("stall",)
SPEED_KINDS = ("speed_lost", "speed_offset", "speed_silent")
#: kinds a lock-step graph cannot run (it would wait for the withheld messages forever)
REALTIME_ONLY_KINDS = ("speed_silent",)
KINDS = SENSOR_KINDS + ACTUATOR_KINDS + NODE_KINDS + SPEED_KINDS
#: the target of a speed fault
SPEED_TARGET = "speed"
#: roles a stall may stop (the plant owns the run's clock; stalling it is not a controller-host fault)
STALLABLE = ("sensor_delay", "system_controller", "damper_controller", "mr_damper")
#: default ``value`` per kind (None: required)
DEFAULT_VALUE = {"stuck": 0.0, "saturate": None, "noise": None, "bias": None, "drop": 1.0, "duplicate": 0.0,
                 "reorder": 0.0, "stamp_back": 1.0, "coil_open": 0.0, "driver_lag": None, "stall": 0.0,
                 "speed_lost": 0.0, "speed_offset": None, "speed_silent": 0.0}


@dataclass(frozen=True)
class Fault:
    kind: str
    target: str
    t_s: float
    duration_s: float
    value: float = 0.0

    def active(self, t: float) -> bool:
        return self.t_s <= t < self.t_s + self.duration_s

    def describe(self) -> str:
        v = "" if self.kind in ("stuck", "duplicate", "reorder", "coil_open", "stall", "speed_lost", "speed_silent") \
            else f" {self.value:g}"
        return f"{self.kind}{v} on {self.target} at {self.t_s:g} s for {self.duration_s * 1e3:g} ms"


@dataclass(frozen=True)
class FaultScript:
    faults: tuple[Fault, ...] = ()
    seed: int = 0

    def __bool__(self) -> bool:
        return bool(self.faults)

    def of_kinds(self, kinds: Sequence[str]) -> tuple[Fault, ...]:
        return tuple(f for f in self.faults if f.kind in kinds)

    @property
    def sensor_faults(self) -> tuple[Fault, ...]:
        return self.of_kinds(SENSOR_KINDS)

    @property
    def actuator_faults(self) -> tuple[Fault, ...]:
        return self.of_kinds(ACTUATOR_KINDS)

    @property
    def stalls(self) -> tuple[Fault, ...]:
        return self.of_kinds(NODE_KINDS)

    @property
    def speed_faults(self) -> tuple[Fault, ...]:
        return self.of_kinds(SPEED_KINDS)


def _fault_from(i: int, d: Any) -> Fault:
    where = f"fault script: fault {i}"
    if not isinstance(d, Mapping):
        raise RailmrUserError(f"{where}: expected a mapping, got {d!r}")
    unknown = set(d) - {"kind", "target", "t_s", "duration_s", "value"}
    if unknown:
        raise RailmrUserError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
    kind, target = d.get("kind"), d.get("target")
    if kind not in KINDS:
        raise RailmrUserError(f"{where}: kind {kind!r} unknown (known: {', '.join(KINDS)})")
    targets = (ACCELEROMETERS if kind in SENSOR_KINDS else DAMPERS if kind in ACTUATOR_KINDS
               else (SPEED_TARGET,) if kind in SPEED_KINDS else STALLABLE)
    if target not in targets:
        raise RailmrUserError(f"{where}: target {target!r} of a {kind} fault must be one of {', '.join(targets)}")
    try:
        t_s, dur = float(d["t_s"]), float(d["duration_s"])
    except KeyError as exc:
        raise RailmrUserError(f"{where}: missing {exc.args[0]}") from None
    except (TypeError, ValueError):
        raise RailmrUserError(f"{where}: t_s and duration_s must be numbers") from None
    value = d.get("value", DEFAULT_VALUE[kind])
    if value is None:
        raise RailmrUserError(f"{where}: a {kind} fault needs a value")
    value = float(value)
    if not (math.isfinite(t_s) and t_s >= 0 and math.isfinite(dur) and dur > 0 and math.isfinite(value)):
        raise RailmrUserError(f"{where}: t_s >= 0, duration_s > 0 and value must be finite")
    if kind == "drop" and not 0 < value <= 1:
        raise RailmrUserError(f"{where}: a drop's value is a probability in (0, 1]")
    if kind in ("saturate", "driver_lag", "stamp_back") and value <= 0:
        raise RailmrUserError(f"{where}: a {kind}'s value must be > 0")
    if kind == "stamp_back" and value <= dur:
        raise RailmrUserError(f"{where}: a stamp_back jumps back by more than its duration_s (every sample of "
                              "the window then lands before the last good one)")
    if kind == "noise" and value < 0:
        raise RailmrUserError(f"{where}: a noise sd must be >= 0")
    if kind == "stall" and not 0 < dur <= 10:
        raise RailmrUserError(f"{where}: a stall lasts (0, 10] s")
    return Fault(kind=kind, target=target, t_s=t_s, duration_s=dur, value=value)


def fault_script_from(data: Any) -> FaultScript:
    """A :class:`FaultScript` from parsed YAML (``{seed, faults: [...]}`` or just the list)."""
    if data is None:
        return FaultScript()
    if isinstance(data, list):
        data = {"faults": data}
    if not isinstance(data, Mapping):
        raise RailmrUserError("fault script: expected a mapping with 'faults' (a list)")
    unknown = set(data) - {"seed", "faults"}
    if unknown:
        raise RailmrUserError(f"fault script: unknown key(s) {', '.join(sorted(unknown))}")
    faults = data.get("faults") or []
    if not isinstance(faults, list):
        raise RailmrUserError("fault script: 'faults' must be a list")
    return FaultScript(faults=tuple(_fault_from(i, d) for i, d in enumerate(faults)), seed=int(data.get("seed", 0)))


def load_fault_script(path: str | Path | None) -> FaultScript:
    """The fault script of a YAML file ('' / None: no faults)."""
    if not path:
        return FaultScript()
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as exc:
        raise RailmrUserError(f"fault script {p}: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise RailmrUserError(f"fault script {p}: not YAML: {exc}") from None
    try:
        return fault_script_from(data)
    except RailmrUserError as exc:
        raise RailmrUserError(f"{p}: {exc}") from None


def _uniform(seed: int, fault: int, row: int) -> float:
    """A uniform draw that depends only on (seed, fault, sample): the same whoever asks, in any order."""
    return float(np.random.default_rng((seed, fault, row)).random())


def _normal(seed: int, fault: int, row: int) -> float:
    return float(np.random.default_rng((seed, fault, row, 1)).standard_normal())


class SensorFaultInjector:
    """The accelerometer faults of a script, per stream (see the module docstring).

    :meth:`deliver` ``(i, row, ns, value)`` -> the ``[(stamp ns, value), ...]`` stream ``i`` sends for
    its sample ``row`` (periods since the run's first sample), stamped ``ns``: ``[]`` (dropped, or held
    back for a reorder), one, or two deliveries. Streams must be fed in their order of samples.
    """

    def __init__(self, script: FaultScript, dt: float):
        self.script, self.dt = script, float(dt)
        self.dt_ns = int(round(dt * 1e9))
        self.by_sensor: list[list[tuple[int, Fault]]] = [[] for _ in ACCELEROMETERS]
        for idx, f in enumerate(script.faults):
            if f.kind in SENSOR_KINDS:
                self.by_sensor[ACCELEROMETERS.index(f.target)].append((idx, f))
        self._stuck: dict[int, float] = {}
        self._held: list[tuple[int, float] | None] = [None] * len(ACCELEROMETERS)

    def __bool__(self) -> bool:
        return any(self.by_sensor)

    def deliver(self, i: int, row: int, ns: int, value: float) -> list[tuple[int, float]]:
        faults = self.by_sensor[i]
        held = self._held[i]
        if not faults:
            return [(ns, value)]
        t = row * self.dt
        v = float(value)
        out_ns, copies, drop, reorder = ns, 1, False, False
        seed = self.script.seed
        for idx, f in faults:
            if not f.active(t):
                self._stuck.pop(idx, None)
                continue
            k = f.kind
            if k == "stuck":
                v = self._stuck.setdefault(idx, v)
            elif k == "saturate":
                v = min(max(v, -f.value), f.value)
            elif k == "noise":
                v += f.value * _normal(seed, idx, row)
            elif k == "bias":
                v += f.value
            elif k == "drop":
                drop = drop or f.value >= 1.0 or _uniform(seed, idx, row) < f.value
            elif k == "duplicate":
                copies = 2
            elif k == "reorder":
                reorder = True
            elif k == "stamp_back":
                out_ns = ns - int(round(f.value * 1e9))
        out: list[tuple[int, float]] = []
        if drop:
            out = []
        elif reorder and held is None:
            self._held[i] = (out_ns, v)          # held back: goes out after the next sample
            return []
        else:
            out = [(out_ns, v)] * copies
        if held is not None:                     # the held-back sample, after the newer one
            out.append(held)
            self._held[i] = None
        return out


def received(deliveries: Sequence[tuple[int, float]], last_ns: int | None, ns: int) -> tuple[float | None, int, int]:
    """What a strictly-increasing stamp guard (``railmr_msgs_py.reliability.StampGuard``) keeps of one
    sample's ``deliveries``: ``(value stamped ns or None, newest accepted stamp, rejected count)``."""
    value, rejected = None, 0
    for s, v in deliveries:
        if s < 0 or (last_ns is not None and s <= last_ns):
            rejected += 1
            continue
        last_ns = s
        if s == ns:
            value = v
    return value, last_ns, rejected


class ActuatorFaultInjector:
    """The damper faults of a script: :meth:`apply` ``(row, current)`` -> the current the coils carry."""

    def __init__(self, script: FaultScript, dt: float):
        self.dt = float(dt)
        self.faults = [(DAMPERS.index(f.target), f) for f in script.actuator_faults]
        self._lag = np.zeros(len(DAMPERS))
        self._lag_on = [False] * len(DAMPERS)

    def __bool__(self) -> bool:
        return bool(self.faults)

    def apply(self, row: int, current) -> np.ndarray:
        cur = np.array(current, dtype=float)
        if not self.faults:
            return cur
        t = row * self.dt
        lagging = [False] * len(DAMPERS)
        for j, f in self.faults:
            if not f.active(t):
                continue
            if f.kind == "coil_open":
                cur[j] = 0.0
            elif f.kind == "driver_lag":
                a = math.exp(-self.dt / f.value)
                if not self._lag_on[j]:
                    self._lag[j] = cur[j]
                self._lag[j] = a * self._lag[j] + (1.0 - a) * cur[j]
                cur[j] = self._lag[j]
                lagging[j] = True
        self._lag_on = lagging
        return cur


class SpeedFaultInjector:
    """The speed faults of a script: :meth:`apply` ``(row, speed)`` -> the speed the plant publishes (None:
    it publishes none)."""

    def __init__(self, script: FaultScript, dt: float):
        self.dt = float(dt)
        self.faults = list(script.speed_faults)

    def __bool__(self) -> bool:
        return bool(self.faults)

    def apply(self, row: int, speed_m_s: float) -> float | None:
        """The speed published at sample ``row``; None: no message (``speed_silent``)."""
        v = float(speed_m_s)
        t = row * self.dt
        for f in self.faults:
            if not f.active(t):
                continue
            if f.kind == "speed_silent":
                return None
            if f.kind == "speed_lost":
                v = math.nan
            elif f.kind == "speed_offset":
                v += f.value
        return v


def row_of(ns: int, origin_ns: int, dt_ns: int) -> int:
    """The sample index of stamp ``ns`` in a run whose first sample was stamped ``origin_ns``."""
    return int(round((ns - origin_ns) / dt_ns))
