"""Process-wide settings every railmr entry point applies before it starts work.

* :func:`set_ros_defaults`: DDS stays on this host unless the user chose otherwise (networking rule:
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), before rclpy starts; and Fast DDS reads railmr's participant
  profile (``config/fastdds_railmr.xml``: a dead participant is dropped after a 3 s lease instead of 20 s, so
  the writers of a graph whose node was killed stop serving its dead readers) unless the user names a
  profiles file (``FASTRTPS_DEFAULT_PROFILES_FILE`` / ``FASTDDS_DEFAULT_PROFILES_FILE``) or another RMW;
* :func:`limit_blas_threads`: one BLAS thread per process. The loop's matrix-vector products are
  small (at most 54 x 100), but OpenBLAS splits some of them over its threads, which (a) makes their
  last bits depend on the number of threads, i.e. on the machine's core count (measured: a ``hinf``
  run's forces differ by 1e-12 relative with 1 and 2 threads, and a graph whose nodes ran with
  other settings than the engine no longer equalled it), and (b) only adds synchronisation to each
  of them (an in-process ``hinf`` run took 2x longer with 2 threads on 2 cores) while competing with
  the other nodes and workers for the cores. ``threadpoolctl`` sets it at run time for every BLAS
  loaded (numpy's and scipy's, the one numba's kernels call), which an environment variable set
  after import cannot. The CLI, every node and ``railmr_loop.engine.run`` apply it.
* :func:`fix_malloc_mmap_threshold`: every node process. glibc raises its mmap threshold to the size of
  the largest block freed (up to 32 MiB), so after the plant's first 65536-period block of track
  forcing (17.8 MB, and its temporaries) had been freed, the next blocks came from the heap and their
  memory stayed with the process: measured in a composed real-time ``hinf`` run (the run record kept
  out), RSS +20 MB at each block (every 65.5 s), i.e. a soak's RSS grew with time. A fixed 1 MiB threshold
  (glibc's ``M_MMAP_THRESHOLD``; what ``MALLOC_MMAP_THRESHOLD_`` sets) keeps large blocks on mmap,
  returned when freed: the same run stayed flat (297-301 MB over 110 s). Allocation policy only: no
  number changes.
* :class:`PipeReader`: for a tool that starts a graph (a bench, a test driver) with its stderr on a pipe:
  reads the pipe while the child runs. A child whose pipe is not read blocks in ``write()`` once the pipe's
  64 KiB are full, and with it the loop of whichever node logged: seen in ``bench/hil_stream.py``, whose
  controller side stopped 212 ms into the stream in about half of the runs (the speed warnings of its first
  samples filled the pipe the bench read only at the end). :func:`interrupt` stops such a child as Ctrl-C
  does.
"""
from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import threading
from collections import deque
from pathlib import Path

from threadpoolctl import threadpool_limits

#: railmr's Fast DDS participant profile (the participant lease; see the file's comment)
FASTDDS_PROFILE = Path(__file__).with_name("config") / "fastdds_railmr.xml"
_PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")

#: glibc's mallopt parameter number of M_MMAP_THRESHOLD (malloc.h)
_M_MMAP_THRESHOLD = -3


def set_ros_defaults() -> None:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rmw = os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if rmw.startswith("rmw_fastrtps") and not any(os.environ.get(v) for v in _PROFILE_VARS) \
            and FASTDDS_PROFILE.is_file():
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(FASTDDS_PROFILE)


def limit_blas_threads(n: int = 1) -> None:
    threadpool_limits(limits=n, user_api="blas")


def fix_malloc_mmap_threshold(nbytes: int = 1 << 20) -> bool:
    """Blocks of ``nbytes`` and more on mmap for good (glibc; see the module docstring). Returns
    whether it was set (False: not glibc, or the user set ``MALLOC_MMAP_THRESHOLD_`` themselves)."""
    if "MALLOC_MMAP_THRESHOLD_" in os.environ:
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
        return bool(libc.mallopt(_M_MMAP_THRESHOLD, int(nbytes)))
    except (OSError, AttributeError):
        return False


class PipeReader:
    """Reads ``stream`` (a child's ``stderr=subprocess.PIPE``, text mode) line by line in a daemon thread, so
    the child never blocks on a full pipe; keeps the last ``keep_chars`` characters. Use :meth:`text` after
    the child has ended (instead of ``communicate()``: one reader per pipe)."""

    def __init__(self, stream, keep_chars: int = 4_000_000):
        self._lines: deque[str] = deque()
        self._chars, self._keep = 0, int(keep_chars)
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream) -> None:
        for line in stream:
            with self._lock:
                self._lines.append(line)
                self._chars += len(line)
                while self._chars > self._keep and len(self._lines) > 1:
                    self._chars -= len(self._lines.popleft())

    def text(self, timeout_s: float = 10.0) -> str:
        """What was read (the end of it, at most ``keep_chars``); waits up to ``timeout_s`` for the end of
        the stream."""
        self._thread.join(timeout_s)
        with self._lock:
            return "".join(self._lines)


def interrupt(proc: subprocess.Popen, timeout_s: float) -> int:
    """Stop a child as Ctrl-C does (SIGINT, if it still runs), wait up to ``timeout_s`` for it, kill it after
    that; its exit status."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait()
