"""Plausibility checks on the four accelerometers, ROS-free (issue 16).

:class:`SensorMonitor` looks at every sample the system controller receives (after the stamp guard
and the collection by stamp) and decides, per accelerometer, whether it may update the observer:

* **missing** (a drop, a gap, a duplicate / reordered / back-jumping stamp that the stamp guard
  rejected, so the sample of this stamp never came): left out of this sample's update (the other
  three update the observer; the Kalman gain without it is swapped in); WARN while samples were
  lost within the last ``monitor_recover_s``; a run of ``monitor_gap_samples`` missing samples makes
  it *faulty* (a gap: once its samples are back they update the observer at once, it counts as
  faulty, for the fail-safe, until ``monitor_recover_s`` later; meanwhile no innovation check: the
  filter re-converges);
* **flat** (``monitor_flat_samples`` identical consecutive values: stuck, or a clipped peak): faulty;
* **innovation** (the observer's innovation ``y - y_predicted`` normalised by its standard deviation,
  learnt online while every sensor is healthy, ``monitor_sigma_tau_s``): ``|z| > monitor_z`` in
  ``monitor_hits`` of the last 5 samples, the largest ``|z|`` of the four (a bad sensor's innovation
  leaks into the others' through the state), or beyond ``monitor_z_jump`` in one sample (a step the
  filter would absorb within a sample or two; in real time over ``monitor_realtime_z_jump_samples``), or
  beyond ``monitor_z`` in one sample while the other three stay below ``monitor_isolated_others_z``
  (*isolated*, judged while all four are present and plausible: a sensor's own fault shows on it alone at
  its onset, a late or held damper force on several sensors at once): faulty (noise burst, bias step,
  stuck, clipping); the mean of the normalised innovation over ``monitor_mean_tau_s`` (EWMA) beyond
  ``monitor_mean_z``: faulty (a bias step too small for the per-sample test);
* stamps rejected by the guard (duplicates, reordering, stamps that jump back) are counted per sensor
  and reported (WARN), the samples themselves are then missing as above.

Reaction: a faulty sensor is excluded (:attr:`excluded`) until it has been clean for
``monitor_recover_s`` (no flat run, no missing sample, its innovation plausible for the filter
without it); a sensor found faulty again within ``monitor_probation_s`` of coming back is held out
twice as long (up to 8 x). With ``monitor_failsafe_count`` (2) or more faulty sensors,
:attr:`failsafe` asks for the fail-safe current. The monitor arms ``monitor_arm_s`` after the first
complete sample (the observer converges first; zeros from the delay relay before it has a sample).
When the fail-safe has lasted ``monitor_reset_s`` (the observer has been running on its model, which
drifts), or the observer's prediction is absurd, the controller resets the observer and the monitor
restarts: fail-safe until it has armed again on ``monitor_arm_s`` of complete samples.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

SENSORS = ("carbody_front", "carbody_rear", "bogie_front", "bogie_rear")
OK, WARN, ERROR = 0, 1, 2
#: after a sensor comes back, its innovation is judged on the scale of the filter without it this long
#: (the state re-converges on it; measured: a bogie sensor's first innovations are ~20 four-sensor sd)
SETTLE_S = 0.5
#: an excluded sensor comes back only if its mean offset over its clean window from the filter without it is
#: below this fraction of that filter's innovation sd for it (measured fault-free, 0.5 s windows: car body
#: <= 0.0019 m/s^2 against 0.3 x 0.0107; bogie <= 0.17 against 0.3 x 0.24: a bogie sensor may wait longer)
OFFSET_CLEAR = 0.3
#: while the monitor arms, the innovation variance is the mean square of the innovations seen, with the
#: filter's own variance counted as this many samples (then the EWMA of ``monitor_sigma_tau_s``)
SIGMA_PRIOR_SAMPLES = 10


@dataclass(frozen=True)
class MonitorSettings:
    """The ``reliability.monitor_*`` settings (see :class:`railmr_msgs_py.reliability.ReliabilityParams`)."""

    arm_s: float = 1.0
    z: float = 8.0
    hits: int = 3
    flat_samples: int = 5
    gap_samples: int = 10
    recover_s: float = 0.5
    probation_s: float = 0.2
    sigma_tau_s: float = 1.0
    sigma_floor_m_s2: float = 1e-4
    failsafe_count: int = 2
    mean_z: float = 4.0
    z_jump: float = 12.0
    z_jump_samples: int = 1
    mean_tau_s: float = 0.02
    isolated_others_z: float = 3.0
    isolated_confirm_z: float = 1.5

    @classmethod
    def from_reliability(cls, rel) -> MonitorSettings:
        return cls(arm_s=rel.monitor_arm_s, z=rel.monitor_z, hits=rel.monitor_hits,
                   flat_samples=rel.monitor_flat_samples, gap_samples=rel.monitor_gap_samples,
                   recover_s=rel.monitor_recover_s, probation_s=rel.monitor_probation_s,
                   sigma_tau_s=rel.monitor_sigma_tau_s, sigma_floor_m_s2=rel.monitor_sigma_floor_m_s2,
                   failsafe_count=rel.monitor_failsafe_count, mean_z=rel.monitor_mean_z,
                   mean_tau_s=rel.monitor_mean_tau_s, z_jump=rel.monitor_z_jump,
                   z_jump_samples=rel.monitor_z_jump_samples,
                   isolated_others_z=rel.monitor_isolated_others_z,
                   isolated_confirm_z=rel.monitor_isolated_confirm_z)


def _others(z, i: int) -> str:
    """The other sensors' |z| of the same sample, for the event text (a late force shows on several sensors, a
    sensor's own fault on one)."""
    return " (others " + ", ".join(f"{SENSORS[j]} {z[j]:.1f}" for j in range(len(z)) if j != i) + ")"


class SensorMonitor:
    """See the module docstring. ``sd_full``: the innovation sd of the four-sensor filter (a start for
    the online estimate); ``sd_without[(i, ...)]``: the four innovation sds of the filter without the
    sensors ``(i, ...)`` (sorted tuples; None: no observer, innovation checks off)."""

    def __init__(self, settings: MonitorSettings, dt: float, sd_full=None, sd_without=None):
        self.s, self.dt = settings, float(dt)
        self.sd_full = None if sd_full is None else np.asarray(sd_full, dtype=float)
        self.sd_without = None if sd_without is None else {tuple(k): np.asarray(v, dtype=float)
                                                            for k, v in dict(sd_without).items()}
        self.n_arm = int(round(settings.arm_s / dt))
        self.n_recover = max(int(round(settings.recover_s / dt)), 1)
        self.n_probation = int(round(settings.probation_s / dt))
        self.n_settle = int(round(SETTLE_S / dt))
        self.alpha = math.exp(-dt / settings.sigma_tau_s)
        #: the compiled routine period (railmr_loop.kernels.monitor.routine_step), set by its user; None: Python
        self.fast = None
        self.beta = math.exp(-dt / settings.mean_tau_s)
        self.gamma = math.exp(-dt / settings.recover_s)
        self.reset()
        self._cfg = np.array([settings.z, settings.z_jump, settings.mean_z, self.alpha, self.beta,
                              settings.sigma_floor_m_s2, settings.isolated_others_z])
        self._icfg = np.array([settings.hits, settings.flat_samples, self.n_probation + self.n_recover,
                               settings.z_jump_samples], dtype=np.int64)
        self._none = np.zeros(len(SENSORS), dtype=bool)

    def restart(self, why: str) -> None:
        """Start over (the observer was reset): unarmed, and the fail-safe is asked for until the monitor
        has armed again (the observer re-converges meanwhile); counts and events are kept."""
        counts, events, restarts, k, t = self.counts, self.events, self.restarts + 1, self.k, self.t
        self.reset()
        self.counts, self.events, self.restarts, self.k, self.t = counts, events, restarts, k, t
        self.hold_failsafe = True
        self.failsafe = True
        self.events.append((self.t, "observer", f"reset ({why}); fail-safe until re-armed"))

    def reset(self) -> None:
        n = len(SENSORS)
        self.hold_failsafe = False
        self.restarts = 0
        self.n_complete = 0                         # samples with all four present (arming counts these)
        self.k = 0
        self.var = None if self.sd_full is None else np.array(self.sd_full ** 2, dtype=float)
        self.n_learn = 0                            # samples the arming mean square has taken
        self.last = np.full(n, np.nan)
        self.flat = np.zeros(n, dtype=np.int64)
        self.miss_run = np.zeros(n, dtype=np.int64)
        self.hits = np.zeros((n, 5), dtype=bool)
        self.faulty = np.zeros(n, dtype=bool)
        self.gap = np.zeros(n, dtype=bool)          # faulty for a gap: its samples, once back, are used at once
        self.reason = [""] * n
        self.clean = np.zeros(n, dtype=np.int64)        # samples clean since the last problem
        self.last_miss = np.full(n, -10 ** 9)
        self.last_reject = np.full(n, -10 ** 9)
        self.readmitted = np.full(n, -10 ** 9)
        self.hold = np.ones(n, dtype=np.int64)          # hold multiplier (doubles on a relapse)
        self.counts = {"samples_missing": np.zeros(n, dtype=int), "stamps_rejected": np.zeros(n, dtype=int),
                       "detections": np.zeros(n, dtype=int)}
        self.excluded = np.zeros(n, dtype=bool)     # this sample: left out of the update
        self.failsafe = False
        self.z = np.zeros(n)
        self.jump_run = np.zeros(n, dtype=np.int64)     # consecutive samples beyond monitor_z_jump
        self.win_sum, self.win_n = np.zeros(n), np.zeros(n, dtype=int)   # excluded: offset over the clean window
        self.mean = np.zeros(n)                     # EWMA of the signed normalised innovation
        self.settling = -1                          # readmitted sensor whose filter is re-converging
        #: last sample's isolated jumps, to confirm in this one: {sensor: (innovation m/s^2, that sample's |z|)}
        self.isolated_onset: dict[int, tuple[float, np.ndarray]] = {}
        self.t = 0.0
        self.events: list[tuple[float, str, str]] = []   # (t s, sensor, what): detections and recoveries

    def use_z_jump_samples(self, n: int) -> None:
        """Judge the single-sample jump over ``n`` consecutive samples (real time:
        ``monitor_realtime_z_jump_samples``)."""
        self.s = dataclasses.replace(self.s, z_jump_samples=int(n))
        self._icfg[3] = int(n)

    @property
    def armed(self) -> bool:
        return self.n_complete >= self.n_arm

    def rejected(self, i: int, n: int = 1) -> None:
        """``n`` deliveries of sensor ``i`` were rejected by the stamp guard (duplicate / out of order)."""
        if self.k - self.last_reject[i] > self.n_recover:
            self.events.append((self.t, SENSORS[i], "stamps rejected (duplicate / out of order)"))
        self.counts["stamps_rejected"][i] += n
        self.last_reject[i] = self.k

    def _flag(self, i: int, why: str) -> None:
        if not self.faulty[i]:
            self.reason[i] = why                    # the reason it was found faulty (fixed until it recovers)
            self.gap[i] = why.startswith("no samples")
            self.faulty[i] = True
            self.counts["detections"][i] += 1
            self.events.append((self.t, SENSORS[i], why))
            if self.k - self.readmitted[i] <= self.n_probation:
                self.hold[i] = min(self.hold[i] * 2, 8)
        self.clean[i] = 0

    def update(self, values, predicted=None, t: float | None = None) -> np.ndarray:
        """One sample: ``values`` (4,) with NaN where the sample is missing, ``predicted`` (4,) the
        observer's prediction of them (None: no observer), ``t`` its time (s since the first sample; for
        :attr:`events`; default: samples x dt). Returns :attr:`excluded` (bool (4,)) and sets
        :attr:`failsafe`."""
        s = self.s
        self.t = self.k * self.dt if t is None else float(t)
        v = np.asarray(values, dtype=float)
        fast = self.fast
        if (fast is not None and predicted is not None and self.sd_full is not None and not self.hold_failsafe
                and self.n_complete + 1 >= self.n_arm and not self.faulty.any() and not self.isolated_onset
                and not (self.settling >= 0 and self.k - self.readmitted[self.settling] < self.n_settle)
                and fast(v, predicted, self.last, self.flat, self.miss_run, self.var, self.mean, self.hits,
                         self.clean, self.hold, self.z, self.jump_run, self._cfg, self._icfg)):
            self.n_complete += 1                       # a routine sample, done by the compiled kernel
            self.excluded = self._none
            self.failsafe = False
            self.k += 1
            return self._none
        present = np.isfinite(v)
        if present.all():
            self.n_complete += 1
        armed = self.armed
        for i in range(4):
            if present[i]:
                self.miss_run[i] = 0
                self.flat[i] = self.flat[i] + 1 if v[i] == self.last[i] else 1
                self.last[i] = v[i]
            else:
                if self.k - self.last_miss[i] > self.n_recover:
                    self.events.append((self.t, SENSORS[i], "samples missing (updated from the other three)"))
                self.miss_run[i] += 1
                self.last_miss[i] = self.k
                self.counts["samples_missing"][i] += 1
        problem = ~present
        if armed:
            for i in range(4):
                if self.flat[i] >= s.flat_samples:
                    self._flag(i, f"flat: {self.flat[i]} identical samples ({self.last[i]:.4g} m/s^2; "
                                  "stuck or clipped)")
                    problem[i] = True
                if self.miss_run[i] >= s.gap_samples:
                    self._flag(i, f"no samples for {self.miss_run[i] * self.dt * 1e3:.0f} ms")
        if predicted is not None and self.sd_full is not None:
            self._innovation(v, np.asarray(predicted, dtype=float), present, armed, problem)
        # recovery
        for i in range(4):
            if problem[i] or (self.faulty[i] and self.miss_run[i] > 0):
                self.clean[i] = 0
                self.win_sum[i], self.win_n[i] = 0.0, 0
            else:
                self.clean[i] += 1
            if self.faulty[i] and self.clean[i] >= self.n_recover * self.hold[i] and not self._offset_ok(i):
                self.clean[i] = 0                      # clean, but offset from the filter without it: not yet
                self.win_sum[i], self.win_n[i] = 0.0, 0
            if self.faulty[i] and self.clean[i] >= self.n_recover * self.hold[i]:
                self.faulty[i] = False
                self.readmitted[i] = self.k
                self.settling = i
                self.events.append((self.t, SENSORS[i], "recovered"))
                self.reason[i] = ""
            if not self.faulty[i] and self.clean[i] > self.n_probation + self.n_recover:
                self.hold[i] = 1
        self.excluded = (self.faulty & ~self.gap) | ~present
        if self.hold_failsafe and armed:
            self.hold_failsafe = False
        self.failsafe = int(self.faulty.sum()) >= s.failsafe_count or self.hold_failsafe
        self.k += 1
        return self.excluded

    def _isolated(self, z) -> np.ndarray:
        """Per sensor: beyond ``monitor_z`` in this sample while every other sensor is below
        ``monitor_isolated_others_z`` (a fault of that sensor's own, not a force the model missed). Judged only
        while all four are present and none is excluded or settling: a late force shows on several sensors,
        and with one of them missing the others' jump could look alone (seen in real time: a sensor in a gap,
        the held commands of the gap's first samples, one bogie sensor at 9-21 sd)."""
        s = self.s
        out = np.zeros(len(z), dtype=bool)
        if s.isolated_others_z <= 0.0:
            return out
        for i in range(len(z)):
            if z[i] > s.z:
                out[i] = bool(np.all(np.delete(z, i) < s.isolated_others_z))
        return out

    def _sd_out(self, out) -> np.ndarray:
        """Innovation sds of the filter without the sensors ``out`` (inf if none is known)."""
        key = tuple(int(i) for i in np.flatnonzero(out))
        return self.sd_without.get(key, np.full(4, np.inf)) if self.sd_without is not None else np.full(4, np.inf)

    def _offset_ok(self, i: int) -> bool:
        if self.sd_without is None or self.win_n[i] == 0 or self.gap[i]:
            return True
        return abs(self.win_sum[i] / self.win_n[i]) <= OFFSET_CLEAR * self._sd_out(self.faulty)[i]

    def _innovation(self, v, yp, present, armed, problem) -> None:
        s = self.s
        onset, self.isolated_onset = self.isolated_onset, {}
        faulty_before = self.faulty.copy()
        settling = self.settling >= 0 and self.k - self.readmitted[self.settling] < self.n_settle
        if (faulty_before & ~self.gap).any():          # the filter runs without the faulty ones
            sd = self._sd_out(faulty_before & ~self.gap)
        else:
            sd = np.sqrt(np.maximum(self.var, s.sigma_floor_m_s2 ** 2))
            if not present.all():
                # this sample's update goes without the missing ones: the others' innovations are those of the
                # filter without them, no smaller than that filter's sd (seen with the scheduled hinf's
                # observer: a bogie sensor in a gap, the car-body sensor of its end flagged at 5 learnt sds)
                sd = np.maximum(sd, self._sd_out(~present))
        if settling:                                   # just readmitted: no smaller than the filter without it
            back = faulty_before.copy()
            back[self.settling] = True
            sd = np.maximum(sd, self._sd_out(back))
        r = np.where(present, v - yp, 0.0)
        zs = r / sd
        z = np.abs(zs)
        self.z = z
        if np.all(np.isfinite(zs)):
            self.mean = self.beta * self.mean + (1.0 - self.beta) * zs      # a persistent offset (bias)
        # an excluded sensor's offset from the filter without it, summed over its clean window: the mean
        # must be small before the sensor comes back (a bias hides in that filter's larger sd)
        on = faulty_before & present
        self.win_sum[on] += r[on]
        self.win_n[on] += 1
        if (self.faulty & self.gap & present).any():
            return                   # back after a gap: the filter re-converges on it (fail-safe if 2+ had gaps)
        hit = (z > s.z) & present
        self.jump_run = np.where((z > s.z_jump) & present, self.jump_run + 1, 0)
        self.hits[:, :-1] = self.hits[:, 1:]
        self.hits[:, -1] = hit
        healthy = not faulty_before.any() and present.all() and not settling
        if healthy and not armed:
            # arming: the mean square of the innovations so far, the filter's own sd as a prior worth
            # SIGMA_PRIOR_SAMPLES (a filter designed on a pessimistic noise model, as the scheduled hinf's
            # 0.08 m/s^2, has an innovation sd several times the real one: an EWMA from it would still be
            # ~3x too large when the monitor arms)
            self.n_learn += 1
            w = 1.0 / (SIGMA_PRIOR_SAMPLES + self.n_learn)
            self.var = (1.0 - w) * self.var + w * r * r
        elif healthy and not hit.any():                # learn the sd while everything is plausible
            self.var = self.alpha * self.var + (1.0 - self.alpha) * r * r
        if not armed:
            return
        n_hits = self.hits.sum(axis=1)
        # an isolated jump is confirmed by the next sample's innovation of the same sign: a step (bias, stuck,
        # clipping) the filter has only partly absorbed; a force the model missed for one sample rebounds
        isolated = self._isolated(z) if healthy else np.zeros(4, dtype=bool)
        if s.isolated_confirm_z > 0.0:
            confirmed = np.array([healthy and i in onset
                                  and math.copysign(1.0, onset[i][0]) * zs[i] > s.isolated_confirm_z for i in range(4)])
            self.isolated_onset = {int(i): (r[i], z.copy()) for i in np.flatnonzero(isolated)}
        else:
            confirmed, onset = isolated, {}
        cand = [i for i in range(4) if n_hits[i] >= s.hits or abs(self.mean[i]) > s.mean_z
                or self.jump_run[i] >= s.z_jump_samples or confirmed[i]]
        if not cand:
            return
        if not faulty_before.any():
            worst = max(cand, key=lambda i: z[i])      # the culprit; its error shows in the others too
            if confirmed[worst] and worst in onset:
                r0, z0 = onset[worst]
                self._flag(worst, f"implausible: a jump of {r0:+.3g} m/s^2 = {z0[worst]:.0f} sd "
                                  f"alone{_others(z0, worst)}, "
                                  f"the same sign in the next sample ({z[worst]:.1f} sd)")
            else:
                self._flag(worst, f"implausible: innovation {r[worst]:+.3g} m/s^2 = {z[worst]:.0f} sd"
                                  f"{_others(z, worst)}")
            problem[worst] = True
        else:
            for i in cand:
                if faulty_before[i]:
                    problem[i] = True               # still implausible without it: not clean
                elif faulty_before.sum() < s.failsafe_count:
                    self._flag(i, f"implausible: innovation {r[i]:+.3g} m/s^2 = {z[i]:.0f} sd{_others(z, i)}")
                    problem[i] = True
        self.hits[:] = False                        # the evidence is spent on this verdict
        self.jump_run[:] = 0
        self.isolated_onset = {}
        self.mean[:] = 0.0

    # ------------------------------------------------------------------ reporting
    def level(self) -> int:
        if self.failsafe:
            return ERROR
        if self.faulty.any() or self.lossy().any() or self.rejecting().any():
            return WARN
        return OK

    def lossy(self) -> np.ndarray:
        return (self.k - self.last_miss) <= self.n_recover

    def rejecting(self) -> np.ndarray:
        return (self.k - self.last_reject) <= self.n_recover

    def message(self) -> str:
        parts = []
        for i, name in enumerate(SENSORS):
            if self.faulty[i]:
                parts.append(f"{name} excluded ({self.reason[i]})")
            elif self.lossy()[i]:
                parts.append(f"{name} losing samples (updates from the other three)")
            if self.rejecting()[i]:
                parts.append(f"{name} duplicated / out-of-order stamps (rejected)")
        if self.hold_failsafe:
            parts.append("observer reset, re-converging: fail-safe current")
        elif self.failsafe:
            parts.append(f"{int(self.faulty.sum())} accelerometers faulty: fail-safe current")
        return "; ".join(parts)

    def events_text(self, last: int = 40) -> str:
        """The newest events, ``t_s sensor: what`` separated by `` | ``."""
        return " | ".join(f"{t:.3f} {name}: {what}" for t, name, what in self.events[-last:])

    def status(self) -> dict:
        out = {"monitor_armed": self.armed, "monitor_failsafe": self.failsafe, "monitor_events": self.events_text(),
               "monitor_event_count": len(self.events), "observer_resets": self.restarts,
               "sensors_excluded": ",".join(n for n, f in zip(SENSORS, self.faulty) if f) or "-"}
        for key, arr in self.counts.items():
            for name, c in zip(SENSORS, arr):
                out[f"{key}.{name}"] = int(c)
        return out
