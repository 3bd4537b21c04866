"""Damper faults from the current driver's feedback (issue 16): the coil current each damper carries
against the current its command should give.

A current driver reports the current its coil carries (the virtual MR damper node publishes it on
``/railmr/damper/coil_current``, a bench's driver the same). The damper controller knows which command acts
at which sample (what it publishes stamped ``c`` acts at ``c + d``, ``d`` the part of the actuation delay
the MR damper node applies) and its model of the driver (currents clipped to ``[I_min, I_max]``, then the
first-order lag ``exp(-dt / driver_time_constant_s)`` of :class:`railmr_damper.bouc_wen.MRDamperPair`), so it
predicts every reported current. :class:`CoilCurrentMonitor` compares them stamp by stamp, so its verdict
does not depend on when the messages arrive (lock-step: deterministic):

* a damper is *faulty* when its residual ``|I_reported - I_expected|`` exceeds ``coil_tolerance_a`` in
  ``coil_bad_samples`` of its last ``coil_window_samples`` compared samples: an open coil (no current while
  one is commanded), a driver that lags, saturates or delivers the wrong current;
* it is healthy again after ``coil_recover_s`` of compared samples all within the tolerance.

An open coil while the command stays below the tolerance (the controller asks for ~0 A) changes nothing
and is not seen: the fault shows when it matters. The monitor reports (WARN on ``/diagnostics``, events,
counters) and does not change the command: measured (docs/reliability.md, the fault matrix), the car body
is better with the semi-active control going on than with the fail-safe current, for an open coil and for a
lagging driver alike.
"""
from __future__ import annotations

import math
from collections import deque

from railmr_msgs_py.topics import DAMPERS


def _floats(values) -> list[float]:
    """A current pair as Python floats (``ndarray.tolist`` where it is one: indexing a numpy array per element
    costs more than the arithmetic)."""
    tolist = getattr(values, "tolist", None)
    return tolist() if tolist is not None else [float(x) for x in values]


class CoilCurrentMonitor:
    """Reported vs expected coil currents, per damper (see the module docstring).

    :meth:`commanded` ``(act_ns, command)`` for every command, in stamp order, with the stamp at which it
    acts; :meth:`reported` ``(ns, current)`` for every report: returns the events it caused, each
    ``(ns, damper, "detected" | "recovered", reason)``."""

    def __init__(self, i_lo: float, i_hi: float, lag: float, tol_a: float, window: int, bad: int,
                 recover_samples: int, names: tuple[str, ...] = DAMPERS):
        self.i_lo, self.i_hi, self.lag = float(i_lo), float(i_hi), float(lag)
        self.tol_a, self.window, self.bad = float(tol_a), int(window), int(bad)
        self.recover_samples = int(recover_samples)
        self.names = names
        n = len(names)
        self._exp = [self.i_lo] * n                # the driver model's state (the coil starts at I_min)
        self._pending: deque = deque()             # (act_ns, expected currents), stamp order
        self._flags = [deque(maxlen=self.window) for _ in range(n)]
        self._clean = [0] * n                      # compared samples in a row within the tolerance
        self._n_off = [0] * n                      # flags in the window that are off (sum of _flags[j])
        self.faulty = [False] * n
        self.compared = 0
        self.unmatched = 0                          # reports without an expected current (none sent for it)
        self.detections = [0] * n
        self.residual_max_a = [0.0] * n
        self.events: deque = deque(maxlen=40)

    def commanded(self, act_ns: int, command) -> None:
        # (Python floats, per damper: numpy on two elements cost ~6 us per call; the same operations in the
        # same order, so the same numbers)
        lo, hi, lag = self.i_lo, self.i_hi, self.lag
        c = [min(max(x, lo), hi) for x in _floats(command)]
        if lag:
            c = [lag * e + (1.0 - lag) * x for e, x in zip(self._exp, c)]
        self._exp = c
        self._pending.append((int(act_ns), c))

    def reported(self, ns: int, current) -> list[tuple[int, str, str, str]]:
        pend = self._pending
        while pend and pend[0][0] < ns:
            pend.popleft()                          # its report did not come
        if not pend or pend[0][0] != ns:
            self.unmatched += 1
            return []
        _act, exp = pend.popleft()
        self.compared += 1
        out = []
        current = _floats(current)
        for j, name in enumerate(self.names):
            cur, want = current[j], exp[j]
            r = abs(cur - want) if math.isfinite(cur) else math.inf
            if math.isfinite(r) and r > self.residual_max_a[j]:
                self.residual_max_a[j] = r
            off = r > self.tol_a
            flags = self._flags[j]
            if len(flags) == flags.maxlen and flags[0]:
                self._n_off[j] -= 1                 # the oldest flag leaves the window
            flags.append(off)
            if off:
                self._n_off[j] += 1
                self._clean[j] = 0
            else:
                self._clean[j] += 1
            if not self.faulty[j] and self._n_off[j] >= self.bad:
                self.faulty[j] = True
                self.detections[j] += 1
                what = ("no coil current (open coil?)" if abs(cur) <= self.tol_a < want
                        else "coil current off its command (driver lag or fault?)")
                why = (f"{what}: {cur:.3f} A where {want:.3f} A expected ({self._n_off[j]} of the last "
                       f"{len(flags)} samples off by more than {self.tol_a:g} A)")
                out.append((ns, name, "detected", why))
            elif self.faulty[j] and self._clean[j] >= self.recover_samples:
                self.faulty[j] = False
                flags.clear()
                self._n_off[j] = 0
                out.append((ns, name, "recovered", "coil current follows its command again"))
        self.events.extend(out)
        return out

    def message(self) -> str:
        """The WARN text while a damper is faulty ('' when none)."""
        bad = [n for n, f in zip(self.names, self.faulty) if f]
        if not bad:
            return ""
        last = {e[1]: e[3] for e in self.events if e[2] == "detected"}
        return "damper fault: " + "; ".join(f"{n}: {last.get(n, 'faulty')}" for n in bad) + " (control goes on)"
