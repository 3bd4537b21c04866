"""What the nodes write to stderr, and the tools that read it: a node must not stop because of its log."""
from __future__ import annotations

import subprocess
import sys

from railmr_msgs_py import node_runtime as R
from railmr_msgs_py.process import PipeReader


class _Logger:
    def __init__(self):
        self.lines = []

    def warning(self, text):
        self.lines.append(("warning", text))

    def info(self, text):
        self.lines.append(("info", text))


class _Node:
    """Just what :meth:`GraphNode._log_state` uses."""
    count = R.GraphNode.count
    _log_state = R.GraphNode._log_state

    def __init__(self):
        self.counters = {}
        self._state_logged = {}
        self.logger = _Logger()

    def get_logger(self):
        return self.logger


def test_a_state_that_flaps_every_sample_is_logged_once_a_second(monkeypatch):
    """A WARN entered and left with every sample (a speed message late now and then) writes its two lines once per
    ``STATE_LOG_REPEAT_S``, the rest counted ``log_lines_suppressed``; another text is logged at once."""
    clock = [100.0]
    monkeypatch.setattr(R.time, "monotonic", lambda: clock[0])
    node = _Node()
    for _ in range(1000):                      # 1 s at 1 kHz
        node._log_state("warning", "vehicle speed missing")
        node._log_state("info", "cleared: vehicle speed missing")
        clock[0] += 0.001
    node._log_state("warning", "carbody_front implausible")
    assert node.logger.lines == [("warning", "vehicle speed missing"), ("info", "cleared: vehicle speed missing"),
                                 ("warning", "carbody_front implausible")]
    assert node.counters["log_lines_suppressed"] == 1998
    clock[0] += R.STATE_LOG_REPEAT_S
    node._log_state("warning", "vehicle speed missing")
    assert node.logger.lines[-1] == ("warning", "vehicle speed missing")


def test_a_pipe_reader_keeps_a_chatty_child_from_blocking():
    """A child that writes far more than a pipe holds (64 KiB) to a stderr pipe nobody else reads ends at once
    with :class:`PipeReader` on it (without, it would block in ``write()``); the reader keeps the end."""
    code = "import sys\nfor i in range(20000):\n    print(f'line {i:06d} ' + 'x' * 40, file=sys.stderr)\n"
    p = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True)
    reader = PipeReader(p.stderr, keep_chars=10_000)
    assert p.wait(timeout=60) == 0
    text = reader.text()
    assert text.endswith("line 019999 " + "x" * 40 + "\n") and len(text) <= 10_000 + 60
    assert "line 000000" not in text


def test_state_lines_at_every_severity_go_through_rclpy_logging(capfd):
    """Through rclpy's own logger: WARN, cleared (INFO), ERROR, recovered (INFO) from one node. rclpy raises
    ValueError when one call site logs at two severities; in a node that exception surfaced in a raw subscription's
    guard, which counted the message as malformed (seen: the lock-step speed-fault run then differed from the
    engine)."""
    import rclpy.logging

    class _RealNode(_Node):
        logger = rclpy.logging.get_logger("railmr_test_node_output")     # one logger, as a node's get_logger()

        def get_logger(self):
            return self.logger
    node = _RealNode()
    node.logger = _RealNode.logger
    for level, text in (("warning", "vehicle speed missing"), ("info", "cleared: vehicle speed missing"),
                        ("error", "no plausible speed"), ("info", "recovered from: no plausible speed")):
        node._log_state(level, text)
    err = capfd.readouterr().err
    for text in ("vehicle speed missing", "cleared: vehicle speed missing", "no plausible speed", "recovered from"):
        assert text in err, err


def test_interrupt_stops_a_child_that_ignores_ctrl_c_by_killing_it():
    """:func:`railmr_msgs_py.process.interrupt`: SIGINT first; a child still running after the timeout is killed."""
    import signal

    from railmr_msgs_py.process import interrupt
    code = "import signal, sys, time\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\nprint('up', flush=True)\ntime.sleep(60)\n"
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline() == "up\n"                 # its handler is in place
    assert interrupt(p, 0.5) == -signal.SIGKILL
    q = subprocess.Popen([sys.executable, "-c", "import time\ntime.sleep(60)\n"], stderr=subprocess.DEVNULL)
    assert interrupt(q, 30) != -signal.SIGKILL           # Ctrl-C ends it before the timeout
