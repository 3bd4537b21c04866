"""Fault handling settings and the ROS-free guards every node uses (issue 7).

The ``reliability`` section of the params file (all optional; defaults below):

* ``sensor_timeout_s``: the damper controller's inputs (four accelerometers + active force
  of one sample) older than this -> fail-safe current, ERROR on ``/diagnostics``;
* ``command_timeout_s``: the virtual MR damper's current command older than this (relative
  to the sample it is needed for) -> fail-safe current;
* ``failsafe_current_a``: the constant "passive-on" coil current of the fail-safe, inside
  ``[damper.current_min_a, damper.current_max_a]``;
* ``max_abs_accel_m_s2``, ``max_abs_force_n``, ``max_abs_piston_m``,
  ``max_abs_piston_velocity_m_s``, ``max_abs_current_a``: finite values beyond these are
  absurd and the message is rejected (and counted);
* ``max_speed_m_s``, ``max_speed_rate_m_s2``, ``speed_hold_s``: the vehicle speed
  (``/railmr/vehicle/speed``) of a speed-scheduled chain must be finite, in ``[0, max_speed_m_s]``
  (150 m/s = 540 km/h) and reachable from the last plausible one at ``max_speed_rate_m_s2`` (5 m/s^2);
  else (:class:`SpeedSignal`) the nodes hold the last plausible speed for up to ``speed_hold_s`` (2 s,
  WARN), then the damper controller commands the fail-safe current (ERROR) until a plausible speed is back;
  ``speed_gap_samples``: in real time a speed *message* that does not come counts as missing once the speed
  stream is that many periods behind the sample (the sample is computed without waiting longer);
* ``max_stamp_lead_s``: a stamp further ahead of the node's clock than this is rejected
  (a forged far-future stamp would otherwise make every later sample "out of order");
* ``restart_nodes``: roles the launcher restarts when they die (comma-separated string or
  list; the plant is never restarted: it owns the run), ``max_restarts`` per role,
  ``restart_delay_s``.

Time base: stamps. In lock-step the node clock is sim time (``/clock``), and the
effective timeouts are never shorter than the largest lag a healthy lock-step graph can
have (actuation delay + 2 periods), so a healthy lock-step run never trips a watchdog and
stays bit-identical to the in-process engine.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .params import ParameterError, bounded, dataclass_from_section

#: exit status of the plant node when the vehicle diverged (above the critical speed)
EXIT_DIVERGED = 3
#: Roles the launcher may restart (the plant owns the run and the recorder its file).
RESTARTABLE = ("sensor_delay", "system_controller", "damper_controller", "mr_damper")


@dataclass(frozen=True)
class ReliabilityParams:
    sensor_timeout_s: float = bounded(gt=0.0, max=10.0, unit="s", default=0.1)
    command_timeout_s: float = bounded(gt=0.0, max=10.0, unit="s", default=0.1)
    failsafe_current_a: float = bounded(min=0.0, max=100.0, unit="A", default=0.5)
    max_abs_accel_m_s2: float = bounded(gt=0.0, unit="m/s^2", default=1000.0)
    max_abs_force_n: float = bounded(gt=0.0, unit="N", default=1.0e6)
    max_abs_piston_m: float = bounded(gt=0.0, unit="m", default=1.0)
    max_abs_piston_velocity_m_s: float = bounded(gt=0.0, unit="m/s", default=20.0)
    max_abs_current_a: float = bounded(gt=0.0, unit="A", default=100.0)
    max_stamp_lead_s: float = bounded(gt=0.0, max=60.0, unit="s", default=0.1)
    #: ``/railmr/vehicle/speed`` beyond this (or negative, non-finite) is rejected (issue 14)
    max_speed_m_s: float = bounded(gt=0.0, max=1000.0, unit="m/s", default=150.0)
    #: issue 16, the speed signal: a speed that changes faster than this since the last plausible one is
    #: implausible (a high-speed train brakes at ~1.2 m/s^2 in an emergency); raise it for a test profile
    max_speed_rate_m_s2: float = bounded(gt=0.0, max=1e6, unit="m/s^2", default=5.0)
    #: how long the speed-scheduled nodes hold the last plausible speed before the fail-safe current
    speed_hold_s: float = bounded(min=0.0, max=60.0, unit="s", default=2.0)
    #: real time: a sample whose speed message has not come while the speed stream is this many periods
    #: behind it is computed with its speed missing (judged as a NaN speed: held, then fail-safe); in
    #: lock-step every sample waits for its speed. The speed is undelayed, its sample's accelerometers come
    #: through the sensing delay (25 periods later), so 5 means 30 periods overdue
    speed_gap_samples: int = bounded(min=0, max=100000, default=5)
    #: issue 16, damper faults (railmr_damper.coil_monitor): a damper's reported coil current farther than
    #: this from what its command gives, in coil_bad_samples of its last coil_window_samples: faulty;
    #: healthy again after coil_recover_s within it
    coil_tolerance_a: float = bounded(gt=0.0, max=100.0, unit="A", default=0.1)
    coil_window_samples: int = bounded(min=1, max=100000, default=20)
    coil_bad_samples: int = bounded(min=1, max=100000, default=10)
    coil_recover_s: float = bounded(min=0.0, max=60.0, unit="s", default=0.5)
    #: issue 16, coil feedback into the observers: the monitored system controller (sensor monitor on) takes
    #: ``/railmr/damper/coil_current`` too, and its observers' damper model uses the reported current of the
    #: period it models where it differs from the modelled one by more than coil_feedback_tolerance_a (an open
    #: coil, a lagging driver: the sensors of that end are then not blamed for the damper's force); within it
    #: the model's current stays (fault-free numbers unchanged). Needs loop.sensing_delay_s >= one period (the
    #: report of a period comes when that period's force acts)
    coil_feedback: bool = True
    coil_feedback_tolerance_a: float = bounded(min=0.0, max=100.0, unit="A", default=0.005)
    restart_nodes: str = ""
    max_restarts: int = bounded(min=0, max=1000, default=3)
    restart_delay_s: float = bounded(min=0.0, max=60.0, unit="s", default=0.2)
    overrun_slack_s: float = bounded(gt=0.0, max=86400.0, unit="s", default=60.0)
    # the system controller's accelerometer monitor (issue 16; railmr_controller.sensor_monitor)
    monitor: bool = True
    monitor_arm_s: float = bounded(min=0.0, max=60.0, unit="s", default=1.0)
    monitor_z: float = bounded(gt=1.0, max=1e6, default=8.0)
    monitor_hits: int = bounded(min=1, max=5, default=3)
    monitor_flat_samples: int = bounded(min=2, max=100_000, default=5)
    monitor_gap_samples: int = bounded(min=1, max=20, default=10)
    monitor_realtime_gap_samples: int = bounded(min=1, max=1000, default=40)
    monitor_recover_s: float = bounded(gt=0.0, max=60.0, unit="s", default=0.5)
    monitor_probation_s: float = bounded(min=0.0, max=60.0, unit="s", default=0.2)
    monitor_sigma_tau_s: float = bounded(gt=0.0, max=600.0, unit="s", default=1.0)
    monitor_sigma_floor_m_s2: float = bounded(gt=0.0, unit="m/s^2", default=1e-4)
    monitor_failsafe_count: int = bounded(min=1, max=4, default=2)
    monitor_reset_s: float = bounded(gt=0.0, max=600.0, unit="s", default=1.0)
    monitor_z_jump: float = bounded(gt=1.0, max=1e6, default=12.0)
    #: ... in this many consecutive samples (1: one sample is enough)
    monitor_z_jump_samples: int = bounded(min=1, max=10, default=1)
    #: the same in real time (a late command, held by the plant, gives one-sample spikes: docs/reliability.md)
    monitor_realtime_z_jump_samples: int = bounded(min=1, max=10, default=2)
    #: one sensor beyond ``monitor_z`` in a single sample while the other three stay below this (all four
    #: present and plausible): that sensor is faulty, in every time mode, once the next sample confirms it
    #: (``monitor_isolated_confirm_z``; with 0 there, at once) (a sensor's own fault shows on
    #: it alone at its onset; a late or held damper force on several sensors at once; measured fault-free: no
    #: sensor beyond 4.2 sd); 0: off
    monitor_isolated_others_z: float = bounded(min=0.0, max=1e6, default=3.0)
    #: ... confirmed by the next sample: the same sensor's innovation of the same sign beyond this many sd (a step
    #: the filter has only partly absorbed; a force missed for one sample rebounds); 0: no confirmation
    monitor_isolated_confirm_z: float = bounded(min=0.0, max=1e6, default=1.5)
    monitor_mean_z: float = bounded(gt=0.0, max=1e6, default=4.0)
    monitor_mean_tau_s: float = bounded(gt=0.0, max=10.0, unit="s", default=0.02)

    @property
    def restart_roles(self) -> tuple[str, ...]:
        return tuple(r.strip() for r in self.restart_nodes.split(",") if r.strip())


def reliability_params_from_section(sec: Mapping[str, Any] | None, *,
                                    current_limits: tuple[float, float] | None = None) -> ReliabilityParams:
    """The ``reliability`` section (defaults if absent), validated.

    ``current_limits``: ``(I_min, I_max)`` of the damper, to check the fail-safe current.
    """
    sec = dict(sec or {})
    rn = sec.get("restart_nodes")
    if isinstance(rn, (list, tuple)):
        sec["restart_nodes"] = ",".join(str(r) for r in rn)
    rp = dataclass_from_section(ReliabilityParams, sec, "reliability")
    bad = [r for r in rp.restart_roles if r not in RESTARTABLE]
    if bad:
        raise ParameterError(f"reliability.restart_nodes: cannot restart {', '.join(bad)} "
                             f"(restartable: {', '.join(RESTARTABLE)})")
    if current_limits is not None:
        lo, hi = current_limits
        if not lo <= rp.failsafe_current_a <= hi:
            raise ParameterError(f"reliability.failsafe_current_a = {rp.failsafe_current_a} A is outside "
                                 f"[damper.current_min_a, damper.current_max_a] = [{lo}, {hi}] A")
    return rp


# ------------------------------------------------------------------ input guards (ROS-free)

REJECT_NONFINITE = "rejected_nonfinite"
REJECT_RANGE = "rejected_out_of_range"
REJECT_STAMP = "rejected_stamp_order"        # duplicated or out-of-order stamp
REJECT_FUTURE = "rejected_stamp_future"
REJECT_MALFORMED = "rejected_malformed"      # not decodable / wrong shape / wrong names
REJECT_STALE = "rejected_stale"              # older than the watchdog timeout on arrival
REJECT_NO_VELOCITY = "rejected_active_force_without_velocity"   # observer chains need active_force.velocity
REJECT_KEYS = (REJECT_NONFINITE, REJECT_RANGE, REJECT_STAMP, REJECT_FUTURE, REJECT_MALFORMED,
               REJECT_STALE, REJECT_NO_VELOCITY)


def check_values(values, limit: float) -> str | None:
    """None if every value is finite and ``|v| <= limit``, else the reject counter's key."""
    for v in values:
        if not math.isfinite(v):
            return REJECT_NONFINITE
    for v in values:
        if abs(v) > limit:
            return REJECT_RANGE
    return None


#: the change of the speed allowed between two samples whatever their spacing (a speed sensor's noise)
SPEED_STEP_TOLERANCE_M_S = 0.5

SPEED_OK, SPEED_HELD, SPEED_LOST = "ok", "held", "lost"


class SpeedSignal:
    """Plausibility of the vehicle speed of a speed-scheduled chain (issue 16), one sample at a time.

    A speed is *plausible* when it is finite, in ``[0, max_speed_m_s]`` and within
    ``max_speed_rate_m_s2 * (t - t_good) + SPEED_STEP_TOLERANCE_M_S`` of the last plausible speed
    ``v_good`` (taken at ``t_good``): a train's speed cannot jump. An implausible or missing (NaN) speed is
    replaced by ``v_good`` for up to ``speed_hold_s`` (state ``held``: the schedule stays where it was, WARN);
    later, or with no plausible speed yet, there is no speed (``lost``: the damper controller commands the
    fail-safe current, ERROR). The first plausible speed again ends it (``ok``); since the bound grows with
    ``t - t_good``, a speed that really changed during the fault is accepted once it is reachable.

    ``judge(t_s, v) -> (speed to use or None, state, reason)``; ``reason`` is '' when plausible, else
    ``nonfinite`` / ``out of range`` / ``jump of X m/s in Y s``.
    """

    def __init__(self, max_speed_m_s: float, max_rate_m_s2: float, hold_s: float):
        self.max_speed_m_s, self.max_rate_m_s2, self.hold_s = max_speed_m_s, max_rate_m_s2, hold_s
        self.t_good: float | None = None
        self.v_good: float | None = None
        self.state = SPEED_OK
        self.implausible = 0          # samples judged implausible (held or lost)
        self.held = 0                 # ... of which replaced by the last plausible speed
        self.lost = 0                 # ... of which without any speed (fail-safe)

    def reason(self, t_s: float, v: float) -> str:
        if not math.isfinite(v):
            return "missing (non-finite)"
        if v < 0.0 or v > self.max_speed_m_s:
            return f"out of range ({v:.3g} m/s)"
        if self.t_good is not None:
            dt = max(t_s - self.t_good, 0.0)
            dv = abs(v - self.v_good)
            if dv > self.max_rate_m_s2 * dt + SPEED_STEP_TOLERANCE_M_S:
                return f"a jump of {v - self.v_good:+.3g} m/s in {dt:.3g} s"
        return ""

    def judge(self, t_s: float, v: float) -> tuple[float | None, str, str]:
        why = self.reason(t_s, v)
        if not why:
            self.t_good, self.v_good, self.state = t_s, float(v), SPEED_OK
            return float(v), SPEED_OK, ""
        self.implausible += 1
        if self.t_good is not None and t_s - self.t_good <= self.hold_s:
            self.state = SPEED_HELD
            self.held += 1
            return self.v_good, SPEED_HELD, why
        self.state = SPEED_LOST
        self.lost += 1
        return None, SPEED_LOST, why


class StampGuard:
    """Per input stream: stamps must increase strictly and not lead the clock by more than ``lead_ns``."""

    __slots__ = ("last", "lead_ns")

    def __init__(self, lead_ns: int):
        self.last: int | None = None
        self.lead_ns = int(lead_ns)

    def check(self, ns: int, now_ns: int | None) -> str | None:
        if ns < 0:
            return REJECT_STAMP
        if self.last is not None and ns <= self.last:
            return REJECT_STAMP
        if now_ns is not None and ns > now_ns + self.lead_ns:
            return REJECT_FUTURE
        return None

    def accept(self, ns: int) -> None:
        self.last = ns
