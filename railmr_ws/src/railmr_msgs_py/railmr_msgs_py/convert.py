"""Converters between the cores' numpy arrays and the common_interfaces messages of the contract.

Stamps are integer nanoseconds throughout: the lock-step sample ``j`` (``j = k + warm-up
periods``, so ROS time starts at 0) is stamped ``j * dt_ns`` exactly, and
:func:`index_from_ns` recovers ``j`` exactly (no float time in the handshake).
Floats cross DDS bit-exactly (CDR float64), so a graph run reproduces the in-process
engine to the last bit when the components are the same.

Writers keep one preallocated message per topic (:class:`ImuWriter` ...) and only change
the stamp and the values: building an ``Imu`` costs ~6 us, mutating one ~1 us.
"""
from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from .params import ParameterError
from .topics import CURRENT_DIM_LABEL, DAMPERS, STAMP_LABEL_PREFIX

NS = 1_000_000_000


def period_ns(dt_s: float) -> int:
    """The control period in integer nanoseconds; it must be a whole number of ns."""
    ns = int(round(dt_s * NS))
    if ns <= 0 or abs(ns - dt_s * NS) > 1e-3:
        raise ParameterError(f"simulation.control_period_s = {dt_s!r} is not a whole number of nanoseconds")
    return ns


def stamp(ns: int) -> Time:
    ns = int(ns)
    return Time(sec=ns // NS, nanosec=ns % NS)


def set_stamp(t: Time, ns: int) -> None:
    ns = int(ns)
    t.sec, t.nanosec = ns // NS, ns % NS


def ns_of(t: Time) -> int:
    return t.sec * NS + t.nanosec


def index_from_ns(ns: int, dt_ns: int) -> int:
    """The sample index of a lock-step stamp; raises if the stamp is not on the grid."""
    j, rem = divmod(int(ns), dt_ns)
    if rem:
        raise ValueError(f"stamp {ns} ns is not a multiple of the period {dt_ns} ns")
    return j


# --- accelerometers (sensor_msgs/Imu) --------------------------------------------------------

class ImuWriter:
    """One accelerometer topic: lateral acceleration in ``linear_acceleration.y``."""

    def __init__(self, frame_id: str):
        m = Imu()
        m.header.frame_id = frame_id
        m.orientation_covariance[0] = -1.0          # orientation not provided (REP 145)
        m.angular_velocity_covariance[0] = -1.0     # angular velocity not provided
        self.msg = m

    def fill(self, ns: int, lateral_m_s2: float) -> Imu:
        set_stamp(self.msg.header.stamp, ns)
        self.msg.linear_acceleration.y = float(lateral_m_s2)
        return self.msg


def imu_value(msg: Imu) -> float:
    return msg.linear_acceleration.y


def imu(ns: int, lateral_m_s2: float, frame_id: str = "") -> Imu:
    return ImuWriter(frame_id).fill(ns, lateral_m_s2)


# --- per-damper quantities (sensor_msgs/JointState) ------------------------------------------

class JointStateWriter:
    """Per-damper values; ``fields`` picks which of position / velocity / effort are filled."""

    def __init__(self, frame_id: str, fields: tuple[str, ...], names=DAMPERS):
        m = JointState()
        m.header.frame_id = frame_id
        m.name = list(names)
        self.msg, self.fields = m, fields

    def fill(self, ns: int, *values) -> JointState:
        set_stamp(self.msg.header.stamp, ns)
        for f, v in zip(self.fields, values):
            setattr(self.msg, f, np.asarray(v, dtype=float).tolist())
        return self.msg


def joint_values(msg: JointState, field: str) -> np.ndarray:
    v = np.asarray(getattr(msg, field), dtype=float)
    if v.shape != (len(DAMPERS),):
        raise ValueError(f"JointState.{field} must have {len(DAMPERS)} values, got {v.shape}")
    if list(msg.name) and list(msg.name) != list(DAMPERS):
        raise ValueError(f"JointState.name must be {list(DAMPERS)}, got {list(msg.name)}")
    return v


# --- coil-current command (std_msgs/Float64MultiArray, forward-command style) ----------------

class CurrentWriter:
    """``data = [I_front, I_rear]`` (A). ``layout.dim[0]`` = the dampers (size 2), ``layout.dim[1]``
    (size 1, so the data length stays 2) carries the sample stamp as ``label = "stamp_ns=<int>"``."""

    def __init__(self):
        self.msg = Float64MultiArray()
        self.stamp_dim = MultiArrayDimension(label=STAMP_LABEL_PREFIX + "0", size=1, stride=1)
        self.msg.layout = MultiArrayLayout(
            dim=[MultiArrayDimension(label=CURRENT_DIM_LABEL, size=len(DAMPERS), stride=len(DAMPERS)),
                 self.stamp_dim], data_offset=0)

    def fill(self, ns: int, current_a) -> Float64MultiArray:
        self.msg.layout.dim[1].label = STAMP_LABEL_PREFIX + str(int(ns))
        self.msg.data = np.asarray(current_a, dtype=float).tolist()
        return self.msg


def current_command(ns: int, current_a) -> Float64MultiArray:
    return CurrentWriter().fill(ns, current_a)


def current_values(msg: Float64MultiArray) -> tuple[int, np.ndarray]:
    """(stamp ns, (2,) A) of a current command; a command without a stamp label is rejected."""
    dims = msg.layout.dim
    if len(dims) < 2 or not dims[1].label.startswith(STAMP_LABEL_PREFIX):
        raise ValueError("current command without a stamp: layout.dim[1].label must be 'stamp_ns=<int>'")
    v = np.asarray(msg.data, dtype=float)
    if v.shape != (len(DAMPERS),):
        raise ValueError(f"current command must have {len(DAMPERS)} values, got {v.shape}")
    return int(dims[1].label[len(STAMP_LABEL_PREFIX):]), v


# --- plant ground truth (trajectory_msgs/JointTrajectory, one point) -------------------------

class StateWriter:
    def __init__(self, dof_names, frame_id: str = "vehicle"):
        m = JointTrajectory()
        m.header.frame_id = frame_id
        m.joint_names = list(dof_names)
        self.point = JointTrajectoryPoint()
        m.points = [self.point]
        self.msg = m

    def fill(self, ns: int, q, qd, qdd) -> JointTrajectory:
        set_stamp(self.msg.header.stamp, ns)
        p = self.point
        p.positions, p.velocities, p.accelerations = (np.asarray(a, dtype=float).tolist() for a in (q, qd, qdd))
        self.msg.points = [p]
        return self.msg


# --- fast codecs: serialized CDR <-> values, for the per-period hot path ---------------------
#
# The nodes subscribe with ``raw=True`` and publish bytes: building / parsing rclpy message
# objects (an Imu carries three numpy covariance arrays) costs 20-30 us each, these
# ~2 us. Plain XCDR1 little-endian as rmw_fastrtps writes it; tests check them byte for
# byte against ``rclpy.serialization``. Any conforming publisher's messages decode.

import struct as _struct

_ENCAP_LE = b"\x00\x01\x00\x00"


class _Reader:
    __slots__ = ("b", "o")

    def __init__(self, data: bytes):
        if data[:2] != b"\x00\x01":
            raise ValueError("only little-endian plain CDR is supported")
        self.b, self.o = data, 4

    def align(self, n: int) -> None:
        r = (self.o - 4) % n
        if r:
            self.o += n - r

    def u32(self) -> int:
        self.align(4)
        v = _struct.unpack_from("<I", self.b, self.o)[0]
        self.o += 4
        return v

    def i32(self) -> int:
        self.align(4)
        v = _struct.unpack_from("<i", self.b, self.o)[0]
        self.o += 4
        return v

    def string(self) -> str:
        n = self.u32()
        s = self.b[self.o:self.o + n - 1].decode() if n else ""
        self.o += n
        return s

    def f64s(self, n: int) -> tuple:
        self.align(8)
        v = _struct.unpack_from(f"<{n}d", self.b, self.o)
        self.o += 8 * n
        return v

    def f64_seq(self) -> tuple:
        n = self.u32()
        return self.f64s(n) if n else ()

    def stamp_ns(self) -> int:
        sec = self.i32()
        return sec * NS + self.u32()


class _Writer:
    __slots__ = ("parts", "o")

    def __init__(self):
        self.parts, self.o = [_ENCAP_LE], 0

    def _pad(self, n: int) -> None:
        r = self.o % n
        if r:
            self.parts.append(b"\x00" * (n - r))
            self.o += n - r

    def u32(self, v: int) -> None:
        self._pad(4)
        self.parts.append(_struct.pack("<I", v))
        self.o += 4

    def i32(self, v: int) -> None:
        self._pad(4)
        self.parts.append(_struct.pack("<i", v))
        self.o += 4

    def string(self, s: str) -> None:
        b = s.encode() + b"\x00"
        self.u32(len(b))
        self.parts.append(b)
        self.o += len(b)

    def f64s(self, vals) -> None:
        if len(vals):
            self._pad(8)
            self.parts.append(_struct.pack(f"<{len(vals)}d", *vals))
            self.o += 8 * len(vals)

    def f64_seq(self, vals) -> None:
        self.u32(len(vals))
        self.f64s(vals)

    def stamp(self, ns: int) -> None:
        self.i32(ns // NS)
        self.u32(ns % NS)

    def bytes(self) -> bytes:
        return b"".join(self.parts)


def decode_imu(data: bytes) -> tuple[int, float]:
    """(stamp ns, linear_acceleration.y) of a serialized sensor_msgs/Imu."""
    r = _Reader(data)
    ns = r.stamp_ns()
    r.string()                       # frame_id
    r.align(8)
    y = _struct.unpack_from("<d", data, r.o + 8 * (4 + 9 + 3 + 9) + 8)[0]
    return ns, y


class ImuEncoder:
    """Serialized Imu for one frame id; only the stamp and ``linear_acceleration.y`` change."""

    def __init__(self, frame_id: str):
        from rclpy.serialization import serialize_message
        tmpl = serialize_message(ImuWriter(frame_id).fill(0, 0.0))
        self.buf = bytearray(tmpl)
        r = _Reader(bytes(tmpl))
        r.stamp_ns()
        r.string()
        r.align(8)
        self.y_off = r.o + 8 * (4 + 9 + 3 + 9) + 8

    def encode(self, ns: int, y: float) -> bytes:
        b = self.buf
        _struct.pack_into("<iI", b, 4, ns // NS, ns % NS)
        _struct.pack_into("<d", b, self.y_off, y)
        return bytes(b)


def decode_joint_state(data: bytes) -> tuple[int, list, tuple, tuple, tuple]:
    """(stamp ns, names, position, velocity, effort) of a serialized sensor_msgs/JointState."""
    r = _Reader(data)
    ns = r.stamp_ns()
    r.string()
    names = [r.string() for _ in range(r.u32())]
    return ns, names, r.f64_seq(), r.f64_seq(), r.f64_seq()


def joint_field(decoded, field: str) -> np.ndarray:
    _ns, names, pos, vel, eff = decoded
    v = {"position": pos, "velocity": vel, "effort": eff}[field]
    if len(v) != len(DAMPERS):
        raise ValueError(f"JointState.{field} must have {len(DAMPERS)} values, got {len(v)}")
    if names and list(names) != list(DAMPERS):
        raise ValueError(f"JointState.name must be {list(DAMPERS)}, got {names}")
    return np.array(v)


class JointStateEncoder:
    """Serialized JointState for the dampers; ``fields`` are filled, the others empty."""

    def __init__(self, frame_id: str, fields: tuple[str, ...], names=DAMPERS):
        self.frame_id, self.fields, self.names = frame_id, fields, list(names)

    def encode(self, ns: int, *values) -> bytes:
        w = _Writer()
        w.stamp(ns)
        w.string(self.frame_id)
        w.u32(len(self.names))
        for n in self.names:
            w.string(n)
        given = dict(zip(self.fields, values))
        for f in ("position", "velocity", "effort"):
            v = given.get(f)
            w.f64_seq(() if v is None else [float(x) for x in v])
        return w.bytes()


def decode_current(data: bytes) -> tuple[int, np.ndarray]:
    """(stamp ns, (2,) A) of a serialized current command (see :class:`CurrentWriter`)."""
    r = _Reader(data)
    dims = []
    for _ in range(r.u32()):
        label = r.string()
        dims.append((label, r.u32(), r.u32()))
    r.u32()                            # data_offset
    data_v = r.f64_seq()
    if len(dims) < 2 or not dims[1][0].startswith(STAMP_LABEL_PREFIX):
        raise ValueError("current command without a stamp: layout.dim[1].label must be 'stamp_ns=<int>'")
    if len(data_v) != len(DAMPERS):
        raise ValueError(f"current command must have {len(DAMPERS)} values, got {len(data_v)}")
    return int(dims[1][0][len(STAMP_LABEL_PREFIX):]), np.array(data_v)


def encode_current(ns: int, current_a) -> bytes:
    w = _Writer()
    w.u32(2)
    w.string(CURRENT_DIM_LABEL)
    w.u32(len(DAMPERS))
    w.u32(len(DAMPERS))
    w.string(STAMP_LABEL_PREFIX + str(int(ns)))
    w.u32(1)
    w.u32(1)
    w.u32(0)
    w.f64_seq([float(x) for x in current_a])
    return w.bytes()
