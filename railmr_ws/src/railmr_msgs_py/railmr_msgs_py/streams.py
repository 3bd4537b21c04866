"""ROS-free stream logic the node shells share: delays in stamps, sample collection, timing statistics.

* :class:`StampDelay`: the sensing / actuation delay applied in the stamps' own time base,
  identical to the in-process engine's zero-primed FIFO on the lock-step grid;
* :class:`StampCollector`: the inputs of one sample (one stamp) collected from several topics;
* :class:`Stats`: running percentiles of a timing quantity for ``/diagnostics``.

No rclpy here: these are tested without DDS (tests/graph/test_contract.py).
"""
from __future__ import annotations

from collections import deque

import numpy as np


class StampDelay:
    """Delay a stream by ``delay_ns`` in its own stamps' time base.

    :meth:`push` takes the sample stamped ``t`` and returns the newest sample stamped
    ``<= t - delay + tol`` (``tol`` = half a period absorbs stamp jitter), or ``None`` when
    nothing is that old yet (the caller emits zeros). On a lock-step grid (stamps ``j dt``)
    with ``delay = d dt`` this is exactly the engine's FIFO primed with ``d`` zeros: at step
    ``j`` it returns the sample of ``j - d``, or ``None`` for ``j < d``.
    """

    def __init__(self, delay_ns: int, tol_ns: int):
        if delay_ns < 0:
            raise ValueError("delay must be >= 0")
        self.delay_ns, self.tol_ns = int(delay_ns), int(tol_ns)
        self.buf: deque = deque()

    def push(self, ns: int, value):
        self.buf.append((ns, value))
        target = ns - self.delay_ns + self.tol_ns
        buf = self.buf
        while len(buf) > 1 and buf[1][0] <= target:
            buf.popleft()
        return buf[0][1] if buf[0][0] <= target else None


class StampCollector:
    """Collect ``n`` inputs that belong to the same stamp; hand out complete sets in stamp order.

    A newer stamp completing before an older one means the older one will not complete in
    time (real-time mode): it is dropped and counted in :attr:`dropped`.

    ``optional_slot`` with ``release_ns`` (real time, issue 16: the vehicle speed): a set complete but for
    that slot is handed out with ``None`` there when that slot's stream has skipped it (delivered a newer
    stamp: the stream is in stamp order) or is more than ``release_ns`` behind it (the newest stamp it
    delivered is older than ``ns - release_ns``, or it never delivered), counted in :attr:`released`;
    without ``release_ns`` every set waits for all its inputs (lock-step).
    At most :attr:`MAX_PENDING` incomplete sets are kept (the oldest go first, counted as dropped).
    """

    MAX_PENDING = 4096

    def __init__(self, n: int, optional_slot: int | None = None, release_ns: int | None = None):
        self.n = n
        self.pending: dict[int, list] = {}
        self.dropped = 0
        self.optional_slot = optional_slot
        self.release_ns = None if release_ns is None or optional_slot is None else int(release_ns)
        self.optional_newest: int | None = None
        self.released = 0

    def put(self, ns: int, slot: int, value) -> list | None:
        vals = self.pending.get(ns)
        if vals is None:
            if len(self.pending) >= self.MAX_PENDING:
                del self.pending[min(self.pending)]
                self.dropped += 1
            vals = self.pending[ns] = [None] * self.n
        vals[slot] = value
        opt = self.optional_slot
        if slot == opt and (self.optional_newest is None or ns > self.optional_newest):
            self.optional_newest = ns
        if any(v is None for v in vals):
            newest = self.optional_newest
            if (self.release_ns is None or vals[opt] is not None
                    or any(v is None for i, v in enumerate(vals) if i != opt)
                    or (newest is not None and ns - self.release_ns <= newest <= ns)):
                return None
            self.released += 1          # never came, skipped (its stream is newer: in order), or overdue
        del self.pending[ns]
        stale = [s for s in self.pending if s < ns]
        for s in stale:
            del self.pending[s]
        self.dropped += len(stale)
        return vals


class GapCollector:
    """Collect ``n`` streams by stamp and hand out every sample in stamp order, with ``None`` where a
    stream's sample of that stamp will not come (issue 16): a stream is known to have missed stamp
    ``k`` when it has delivered a newer stamp (streams are in stamp order: the stamp guard rejects the
    rest), or when another stream is ``gap_ns`` ahead of ``k`` (a silent stream). :meth:`put` returns
    the ``[(ns, values), ...]`` now complete or decided.

    ``pacing``: only the first ``pacing`` streams count as "ahead" (default all): the vehicle speed of a
    speed-scheduled sample comes from the plant, not through the sensing relay, and may run ahead of the
    accelerometers in lock-step; counted, it gave up accelerometer samples that were only late (seen in
    lock-step, timing-dependent). ``release_ns`` (real time, issue 16: like :class:`StampCollector`'s optional
    slot): a stream after the pacing ones whose newest stamp is older than ``k - release_ns`` (or that never
    delivered) is given up for ``k`` at once, without waiting for the gap.

    ``hold_given_up`` (real time, issue 16): once a stream's stamp has been given up for the gap, the later stamps
    do not wait for that stream until it delivers again (a silent sensor delays only the first ``gap_ns`` of its
    outage, not every sample of it: without this, each sample of a 200 ms gap waited the full 40 ms and the loop's
    commands were late for the whole gap). Lock-step keeps waiting (the hand-out then does not depend on the order
    in which DDS delivers the first samples after an outage).

    ``optional``: streams (after the pacing ones) that no stamp waits for before their first delivery (the coil
    currents a bench may not report at all, issue 16: without this a lock-step sample would wait for them until
    the gap; lock-step only: in real time the node keeps them beside the collector)."""

    def __init__(self, n: int, gap_ns: int, pacing: int | None = None, release_ns: int | None = None,
                 hold_given_up: bool = False, optional: tuple[int, ...] = ()):
        self.n, self.gap_ns = n, int(gap_ns)
        self.optional = frozenset(int(j) for j in optional)
        self.pacing = n if pacing is None else int(pacing)
        self.release_ns = None if release_ns is None else int(release_ns)
        self.hold_given_up = bool(hold_given_up)
        self.pending: dict[int, list] = {}
        self.last: list[int | None] = [None] * n
        self.given_up = [False] * n         # hold_given_up: a pacing stream given up for the gap, silent since
        self.done_ns: int | None = None
        self.late_by_stream = [0] * n       # deliveries for a stamp already handed out, per stream

    @property
    def late(self) -> int:
        """Deliveries for a stamp already handed out (all streams)."""
        return sum(self.late_by_stream)

    def put(self, ns: int, slot: int, value) -> list:
        self.given_up[slot] = False         # it delivers (even late): the next stamps wait for it again
        if self.last[slot] is None or ns > self.last[slot]:
            self.last[slot] = ns            # (also when late: else a stream whose first delivery came late
            #                                 would count as never delivered, and with release_ns no stamp would
            #                                 wait for it again: seen, the speed of every sample given up)
        if self.done_ns is not None and ns <= self.done_ns:
            self.late_by_stream[slot] += 1
            return []
        vals = self.pending.get(ns)
        if vals is None:
            vals = self.pending[ns] = [None] * self.n
        vals[slot] = value
        newest = max((x for x in self.last[:self.pacing] if x is not None), default=None)
        if newest is None:
            return []
        out = []
        while self.pending:
            k = min(self.pending)
            vals = self.pending[k]
            if newest - k < self.gap_ns and any(self._waits(j, k) for j, v in enumerate(vals) if v is None):
                break
            if self.hold_given_up:
                for j, v in enumerate(vals[:self.pacing]):
                    if v is None and self._waits(j, k):
                        self.given_up[j] = True     # given up for the gap: silent until it delivers
            del self.pending[k]
            self.done_ns = k
            out.append((k, vals))
        return out

    def _waits(self, j: int, k: int) -> bool:
        """Whether stamp ``k`` still waits for stream ``j`` (its value missing so far)."""
        last = self.last[j]
        if last is not None and last > k:
            return False                    # it delivered a newer stamp: in order, so it skipped k
        if self.given_up[j]:
            return False                    # silent since it was given up for the gap (hold_given_up)
        if last is None and j in self.optional:
            return False                    # an optional stream that has never delivered
        if j >= self.pacing and self.release_ns is not None:
            return last is not None and last >= k - self.release_ns
        return True


#: values a node's periodic status summarises (:meth:`Stats.summary`); its final status takes them all
STATUS_WINDOW = 5_000


class Stats:
    """Running sample of a timing quantity (seconds); percentiles over the last ``keep`` values.

    The values sit in a preallocated ring (``keep`` float64, 1.6 MB by default), so a long run's
    memory does not grow (a deque of Python floats grew by ~13 MB a minute at 1 kHz per two stats)."""

    def __init__(self, keep: int = 200_000):
        self._ring = np.empty(keep)
        self.count = 0
        self.max_seen = -np.inf

    @property
    def values(self) -> np.ndarray:
        """The kept values, oldest first (a copy)."""
        return self.recent(self._ring.size).copy()

    def add(self, v: float) -> None:
        self._ring[self.count % self._ring.size] = v
        self.count += 1
        if v > self.max_seen:
            self.max_seen = v

    def recent(self, n: int) -> np.ndarray:
        """The newest ``n`` kept values, oldest first (a view where the ring allows)."""
        count, keep = self.count, self._ring.size
        n = min(int(n), count, keep)
        i = count % keep                        # the next write position
        if i >= n:
            return self._ring[i - n:i]
        return np.concatenate([self._ring[keep - (n - i):], self._ring[:i]])

    def summary(self, scale: float = 1e3, window: int | None = None) -> dict:
        """``n`` (all values seen), ``mean``, ``p50``, ``p99`` over the kept values, or over the newest
        ``window`` of them, and ``max`` (all values seen). A node's periodic status uses a window
        (:data:`STATUS_WINDOW`): over the full ring of 200,000 values a summary took 8 ms, and with three of them
        published each second the composed real-time graph stalled tens of ms once a second (the plant's
        ``resyncs``, seen in a 10-minute soak)."""
        if not self.count:
            return {"n": 0}
        a = self.recent(self._ring.size if window is None else window) * scale
        p50, p99 = np.percentile(a, (50.0, 99.0))
        return {"n": self.count, "mean": float(a.mean()), "p50": float(p50), "p99": float(p99),
                "max": float(self.max_seen * scale)}
