"""rosbag2-compatible MCAP bags: writer, tolerant reader, recovery after a crash.

A bag is a directory (rosbag2 layout)::

    BAG/
      metadata.yaml        rosbag2_bagfile_information, version 9 (written when the bag is closed)
      BAG_0.mcap           profile "ros2"; one schema per type (encoding "ros2msg", the full
                           concatenated .msg definitions); channels with message encoding "cdr" and
                           metadata {offered_qos_profiles, topic_type_hash}; zstd chunks

Run parameters go into the MCAP at the *start* of the file (so they survive a crash): a
metadata record ``railmr_run`` (controller, seed, mode, git revision, params file, ...) and the
params file itself as the attachment ``params.yaml``. On close, the ``rosbag2`` metadata record
(``serialized_metadata``, as rosbag2's MCAP plugin writes it), the summary and footer follow,
then ``metadata.yaml``.

Crash safety: records go straight to the file (no user-space buffer), a chunk is closed when
it exceeds ``chunk_size`` or every ``flush_period_s`` (:meth:`BagWriter.maybe_flush`), so after
SIGKILL the file holds every message up to its last complete chunk. :func:`recover` (``railmr bag
recover BAG``) rewrites such a file with a summary and footer and writes ``metadata.yaml``;
:func:`iter_messages` reads a bag with or without a summary.

This module needs ``mcap`` and the ``.msg`` files under ``$AMENT_PREFIX_PATH/share`` (the venv's
``share/``), not rclpy; :func:`decode` lazily uses rclpy to turn CDR bytes into messages.
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import re
import struct
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

import yaml

ROSBAG2_VERSION = 9
PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
RUN_METADATA = "railmr_run"
PARAMS_ATTACHMENT = "params.yaml"                 # the params file as given
EFFECTIVE_PARAMS_ATTACHMENT = "effective_params.yaml"   # what the node saw (file + -p overrides)
INFINITE_SEC, INFINITE_NSEC = 9223372036, 854775807   # rmw's "infinite" duration, as rosbag2 writes it

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
              "uint32", "int64", "uint64", "string", "wstring"}


class BagError(RuntimeError):
    """A bag that cannot be read or written (message names the file)."""


def _register_user_error() -> None:
    try:
        from railmr_msgs_py.errors import register_user_error
        register_user_error(BagError)
    except Exception:  # pragma: no cover - railmr_msgs_py always present in the workspace
        pass


_register_user_error()


# ------------------------------------------------------------------ message definitions

def _share_dirs() -> list[Path]:
    dirs = [Path(p) / "share" for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    dirs.append(Path(sys.prefix) / "share")
    return dirs


def _normalise(type_name: str) -> tuple[str, str]:
    """``pkg/msg/Type`` or ``pkg/Type`` -> (pkg, Type)."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise BagError(f"not a message type name: {type_name!r}")


def _interface_file(pkg: str, name: str, ext: str) -> Path | None:
    for d in _share_dirs():
        p = d / pkg / "msg" / f"{name}.{ext}"
        if p.is_file():
            return p
    return None


def msg_text(type_name: str) -> str:
    pkg, name = _normalise(type_name)
    p = _interface_file(pkg, name, "msg")
    if p is None:
        raise BagError(f"no .msg file for {type_name} under {', '.join(map(str, _share_dirs()))} "
                       "(set AMENT_PREFIX_PATH to the venv)")
    return p.read_text()


def _field_types(text: str, pkg: str) -> list[str]:
    """Non-primitive field types (``pkg/msg/Type``) of a .msg text, in order of appearance."""
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        tok = line.split()[0]
        base = re.sub(r"\[.*\]$", "", tok)
        base = base.split("<=")[0]
        if base in PRIMITIVES:
            continue
        if "/" in base:
            p, n = _normalise(base)
        elif base == "Header":
            p, n = "std_msgs", "Header"
        else:
            p, n = pkg, base
        out.append(f"{p}/msg/{n}")
    return out


def message_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition: the root text, then every dependency (depth first,
    once each) after a line of 80 ``=`` and ``MSG: pkg/msg/Type`` (rosbag2's format)."""
    pkg, name = _normalise(type_name)
    root = f"{pkg}/msg/{name}"
    texts: dict[str, str] = {}

    def visit(t: str) -> None:
        if t in texts:
            return
        txt = msg_text(t)
        texts[t] = txt
        for dep in _field_types(txt, _normalise(t)[0]):
            visit(dep)

    visit(root)
    parts = [texts[root].rstrip("\n")]
    for t, txt in texts.items():
        if t != root:
            parts.append("=" * 80 + f"\nMSG: {t}\n" + txt.rstrip("\n"))
    return "\n".join(parts) + "\n"


def type_hash(type_name: str) -> str:
    """The RIHS01 type hash from the type's ``.json`` description ('' if unknown)."""
    pkg, name = _normalise(type_name)
    p = _interface_file(pkg, name, "json")
    if p is None:
        return ""
    try:
        doc = json.loads(p.read_text())
        for h in doc.get("type_hashes", []):
            if h.get("type_name") == f"{pkg}/msg/{name}":
                return h.get("hash_string", "")
    except (OSError, ValueError):
        pass
    return ""


# ------------------------------------------------------------------ QoS (rosbag2 v9 form)

def _duration(ns: int | None) -> dict:
    if ns is None or ns >= INFINITE_SEC * 10**9 + INFINITE_NSEC or ns < 0:
        return {"sec": INFINITE_SEC, "nsec": INFINITE_NSEC}
    if ns == 0:
        return {"sec": INFINITE_SEC, "nsec": INFINITE_NSEC}   # rmw reports 0 for "default" (infinite)
    return {"sec": ns // 10**9, "nsec": ns % 10**9}


def qos_dict(history: str = "keep_last", depth: int = 100, reliability: str = "reliable",
             durability: str = "volatile", liveliness: str = "automatic") -> dict:
    inf = {"sec": INFINITE_SEC, "nsec": INFINITE_NSEC}
    return {"history": history, "depth": int(depth), "reliability": reliability, "durability": durability,
            "deadline": dict(inf), "lifespan": dict(inf), "liveliness": liveliness,
            "liveliness_lease_duration": dict(inf), "avoid_ros_namespace_conventions": False}


def qos_from_rclpy(profile) -> dict:
    """An rclpy ``QoSProfile`` (e.g. a publisher's offered QoS) -> rosbag2 v9 QoS dict."""
    def name(v, default):
        n = getattr(v, "name", None)
        return n.lower() if n else default

    def ns(d):
        return getattr(d, "nanoseconds", None) if d is not None else None

    d = qos_dict(name(profile.history, "keep_last"), profile.depth, name(profile.reliability, "reliable"),
                 name(profile.durability, "volatile"), name(profile.liveliness, "automatic"))
    d["deadline"], d["lifespan"] = _duration(ns(profile.deadline)), _duration(ns(profile.lifespan))
    d["liveliness_lease_duration"] = _duration(ns(profile.liveliness_lease_duration))
    return d


def qos_yaml(profiles: list[dict]) -> str:
    return yaml.safe_dump(profiles, default_flow_style=False, sort_keys=False).strip() if profiles else ""


# ------------------------------------------------------------------ run information

def git_revision(start: str | os.PathLike | None = None) -> str:
    """``HEAD`` of the repository the code runs from (read-only git), with ``-dirty`` if the
    work tree differs from it; ``unknown`` outside a repository."""
    cwd = Path(start) if start else Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True,
                             timeout=5).stdout.strip()
        if not rev:
            return "unknown"
        dirty = subprocess.run(["git", "diff-index", "--quiet", "HEAD", "--"], cwd=cwd, capture_output=True,
                               timeout=5).returncode
        return rev + ("-dirty" if dirty == 1 else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def effective_params_yaml(mapping: dict) -> str:
    """The parameters a node runs with, as a ROS 2 params file (``/**: ros__parameters:``)."""
    return yaml.safe_dump({"/**": {"ros__parameters": mapping}}, sort_keys=False)


def utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


# ------------------------------------------------------------------ writer

class _DirectFile:
    """A write-only file without a user-space buffer (what the writer hands to the OS is in the
    page cache, so it survives SIGKILL); the writer only ever writes whole records or chunks."""

    def __init__(self, path: Path):
        self.f = open(path, "wb", buffering=0)
        self.pos = 0

    def write(self, data) -> int:
        mv = memoryview(data)
        while mv:
            n = self.f.write(mv)
            mv = mv[n:]
        self.pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.f.close()


@dataclass
class _Topic:
    name: str
    type: str
    channel_id: int
    qos: list
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None


class BagWriter:
    """Write one rosbag2 MCAP bag directory.

    ``add_topic(name, type, qos_profiles)`` -> channel id; ``write(channel_id, data, log_time_ns)``
    with CDR bytes; ``close()`` finishes the MCAP (summary, footer) and writes metadata.yaml.
    """

    def __init__(self, path: str | os.PathLike, *, chunk_size: int = 512 * 1024, compression: str = "zstd",
                 flush_period_s: float = 1.0, run_info: dict | None = None, params_text: str | None = None,
                 overwrite: bool = False, attachments: dict[str, str] | None = None):
        from mcap.writer import CompressionType, Writer
        self.dir = Path(path)
        if self.dir.exists() and any(self.dir.iterdir()):
            if not overwrite:
                raise BagError(f"bag directory {self.dir} exists and is not empty")
            for p in self.dir.iterdir():
                if p.is_file():
                    p.unlink()
        self.dir.mkdir(parents=True, exist_ok=True)
        self.mcap_path = self.dir / f"{self.dir.name}_0.mcap"
        self._file = _DirectFile(self.mcap_path)
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
        self._w = Writer(self._file, chunk_size=chunk_size, compression=comp)
        from mcap import __version__ as mcap_version
        self._w.start(profile=PROFILE, library=f"railmr bag.py (mcap {mcap_version})")
        self.flush_period_s = float(flush_period_s)
        self._next_flush = time.monotonic() + self.flush_period_s
        self._schemas: dict[str, int] = {}
        self.topics: dict[str, _Topic] = {}
        self._by_id: dict[int, _Topic] = {}
        self.run_info = {k: str(v) for k, v in (run_info or {}).items()}
        self.message_count = 0
        self.closed = False
        if self.run_info:
            self._w.add_metadata(RUN_METADATA, self.run_info)
        if params_text is not None:
            now = time.time_ns()
            self._w.add_attachment(create_time=now, log_time=now, name=PARAMS_ATTACHMENT,
                                   media_type="application/yaml", data=params_text.encode())
        for name, text in (attachments or {}).items():
            now = time.time_ns()
            self._w.add_attachment(create_time=now, log_time=now, name=name, media_type="application/yaml",
                                   data=text.encode())

    # --- topics and messages
    def add_topic(self, name: str, type_name: str, qos_profiles: list[dict] | None = None) -> int:
        if name in self.topics:
            return self.topics[name].channel_id
        pkg, cls = _normalise(type_name)
        type_name = f"{pkg}/msg/{cls}"
        sid = self._schemas.get(type_name)
        if sid is None:
            sid = self._w.register_schema(type_name, SCHEMA_ENCODING, message_definition(type_name).encode())
            self._schemas[type_name] = sid
        qos = list(qos_profiles or [])
        cid = self._w.register_channel(name, MESSAGE_ENCODING, sid,
                                       metadata={"offered_qos_profiles": qos_yaml(qos),
                                                 "topic_type_hash": type_hash(type_name)})
        t = self.topics[name] = _Topic(name, type_name, cid, qos)
        self._by_id[cid] = t
        return cid

    def write(self, channel_id: int, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        t = self._by_id[channel_id]
        t.count += 1
        if t.first_ns is None:
            t.first_ns = log_time_ns
        t.last_ns = log_time_ns
        self._w.add_message(channel_id, log_time_ns, data,
                            log_time_ns if publish_time_ns is None else publish_time_ns, t.count)
        self.message_count += 1

    def maybe_flush(self, now: float | None = None) -> bool:
        """Close the chunk in progress if ``flush_period_s`` has passed (crash safety)."""
        now = time.monotonic() if now is None else now
        if now < self._next_flush:
            return False
        self._next_flush = now + self.flush_period_s
        self._w.flush()
        return True

    def flush(self) -> None:
        self._w.flush()

    # --- closing
    def close(self) -> Path:
        if self.closed:
            return self.dir
        self.closed = True
        meta = bag_metadata(self.mcap_path.name, [(t.name, t.type, t.qos, t.count, t.first_ns, t.last_ns)
                                                  for t in self.topics.values()], custom=self.run_info)
        self._w.add_metadata("rosbag2", {"serialized_metadata": yaml.safe_dump(
            meta["rosbag2_bagfile_information"], sort_keys=False)})
        self._w.finish()
        self._file.close()
        write_metadata_yaml(self.dir, meta)
        return self.dir

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def bag_metadata(file_name: str, topics: Iterable[tuple], custom: dict | None = None) -> dict:
    """rosbag2 metadata (version 9) from ``(name, type, qos dicts, count, first_ns, last_ns)`` rows."""
    topics = list(topics)
    firsts = [t[4] for t in topics if t[4] is not None]
    lasts = [t[5] for t in topics if t[5] is not None]
    start = min(firsts) if firsts else 0
    duration = (max(lasts) - start) if lasts else 0
    count = sum(t[3] for t in topics)
    info = {
        "version": ROSBAG2_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": int(duration)},
        "starting_time": {"nanoseconds_since_epoch": int(start)},
        "message_count": int(count),
        "topics_with_message_count": [
            {"topic_metadata": {"name": name, "type": typ, "serialization_format": MESSAGE_ENCODING,
                                "offered_qos_profiles": list(qos), "type_description_hash": type_hash(typ)},
             "message_count": int(n)}
            for name, typ, qos, n, _f, _l in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": int(start)},
                   "duration": {"nanoseconds": int(duration)}, "message_count": int(count)}],
        "custom_data": {k: str(v) for k, v in (custom or {}).items()},
        "ros_distro": "jazzy",
    }
    return {"rosbag2_bagfile_information": info}


def write_metadata_yaml(bag_dir: Path, meta: dict) -> Path:
    path = Path(bag_dir) / "metadata.yaml"
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(yaml.safe_dump(meta, default_flow_style=False, sort_keys=False))
    os.replace(tmp, path)
    return path


# ------------------------------------------------------------------ reading

def mcap_file(bag: str | os.PathLike) -> Path:
    """The .mcap of a bag directory (or the path itself if it is an .mcap file)."""
    p = Path(bag)
    if p.is_file():
        return p
    if not p.is_dir():
        raise BagError(f"no bag at {p}")
    meta = p / "metadata.yaml"
    if meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            files = [p / Path(f).name for f in info["relative_file_paths"]]
            if files and files[0].is_file():
                return files[0]
        except (KeyError, TypeError, yaml.YAMLError):
            pass
    found = sorted(p.glob("*.mcap"))
    if not found:
        raise BagError(f"no .mcap file in {p}")
    return found[0]


@dataclass
class Scan:
    """Everything in an MCAP, read sequentially (works without summary / footer)."""
    schemas: dict = field(default_factory=dict)       # id -> Schema
    channels: dict = field(default_factory=dict)      # id -> Channel
    metadata: dict = field(default_factory=dict)      # name -> dict
    attachments: dict = field(default_factory=dict)   # name -> bytes
    complete: bool = False                            # footer reached
    error: str = ""                                   # why reading stopped early


def _records(path: Path, scan: Scan, emit_chunks: bool = False) -> Iterator:
    from mcap.records import Attachment, Channel, Footer, Metadata, Schema
    from mcap.stream_reader import StreamReader
    with open(path, "rb") as f:
        reader = StreamReader(f, emit_chunks=emit_chunks)
        it = reader.records
        while True:
            try:
                rec = next(it)
            except StopIteration:
                break
            except Exception as exc:  # truncated record / chunk (crash): stop at the last complete one
                scan.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                break
            if isinstance(rec, Schema):
                scan.schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                scan.channels[rec.id] = rec
            elif isinstance(rec, Metadata):
                scan.metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Attachment):
                scan.attachments[rec.name] = bytes(rec.data)
            elif isinstance(rec, Footer):
                scan.complete = True
            yield rec


def iter_messages(bag, topics: Iterable[str] | None = None, scan: Scan | None = None) -> Iterator[tuple]:
    """``(topic, type, log_time_ns, cdr bytes)`` of every message in file order; tolerant of a
    bag cut off by a crash (reads up to the last complete chunk)."""
    from mcap.records import Message
    wanted = set(topics) if topics is not None else None
    scan = scan if scan is not None else Scan()
    for rec in _records(mcap_file(bag), scan):
        if isinstance(rec, Message):
            ch = scan.channels[rec.channel_id]
            if wanted is None or ch.topic in wanted:
                sch = scan.schemas.get(ch.schema_id)
                yield ch.topic, (sch.name if sch else ""), rec.log_time, rec.data


def info(bag) -> dict:
    """Topics, counts, time range, run information of a bag (scans the file)."""
    scan = Scan()
    counts: dict[str, int] = {}
    types: dict[str, str] = {}
    t0 = t1 = None
    for topic, typ, t, _ in iter_messages(bag, scan=scan):
        counts[topic] = counts.get(topic, 0) + 1
        types[topic] = typ
        t0 = t if t0 is None else min(t0, t)
        t1 = t if t1 is None else max(t1, t)
    return {"file": str(mcap_file(bag)), "complete": scan.complete, "stopped_at": scan.error,
            "message_count": sum(counts.values()), "topics": {k: {"type": types[k], "count": counts[k]}
                                                              for k in sorted(counts)},
            "start_ns": t0, "end_ns": t1, "run": scan.metadata.get(RUN_METADATA, {}),
            "attachments": sorted(scan.attachments)}


def run_info(bag) -> tuple[dict, dict]:
    """(the ``railmr_run`` metadata, {attachment name: text}) of a bag (records near the start)."""
    from mcap.records import Chunk, Message
    scan = Scan()
    for rec in _records(mcap_file(bag), scan, emit_chunks=True):
        if isinstance(rec, (Chunk, Message)):
            break
    texts = {k: v.decode(errors="replace") for k, v in scan.attachments.items()}
    return scan.metadata.get(RUN_METADATA, {}), texts


def effective_params(bag) -> dict:
    """The physics parameters the run used (from the ``effective_params.yaml`` attachment, else
    the ``params.yaml`` one); {} if the bag has neither."""
    _, texts = run_info(bag)
    for name in (EFFECTIVE_PARAMS_ATTACHMENT, PARAMS_ATTACHMENT):
        if name in texts:
            doc = yaml.safe_load(texts[name]) or {}
            for v in doc.values():
                if isinstance(v, dict) and "ros__parameters" in v:
                    return v["ros__parameters"]
    return {}


def decode(type_name: str, data: bytes):
    """CDR bytes -> an rclpy message (needs the message package)."""
    from rclpy.serialization import deserialize_message
    from railmr_msgs_py.topics import msg_type
    return deserialize_message(data, msg_type(type_name))


def cdr_stamp_ns(data: bytes) -> int:
    """The stamp of a message whose first field is a ``builtin_interfaces/Time`` (any message
    with a Header first, and ``rosgraph_msgs/Clock``), straight from the CDR bytes."""
    sec, nsec = struct.unpack_from("<iI" if data[1] == 1 else ">iI", data, 4)
    return sec * 1_000_000_000 + nsec


# ------------------------------------------------------------------ recovery

def recover(bag, out: str | os.PathLike | None = None) -> dict:
    """Make a bag cut off by a crash (no summary / footer / metadata.yaml) whole again.

    Reads every complete record, writes a new MCAP with summary and footer (the run metadata
    and attachments kept) and ``metadata.yaml``. In place by default: the damaged file is kept
    as ``<name>.mcap.damaged``. Returns ``info``-style counts.
    """
    from mcap.records import Message
    src = mcap_file(bag)
    bag_dir = src.parent if out is None else Path(out)
    scan = Scan()
    # read everything first (the bag fits in memory per chunk; we stream into a temporary file)
    tmp_dir = bag_dir if out is None else Path(out)
    tmp_dir.mkdir(parents=True, exist_ok=True)
    tmp = tmp_dir / (src.name + ".recovering")
    from mcap.writer import CompressionType, Writer
    f = _DirectFile(tmp)
    w = Writer(f, chunk_size=512 * 1024, compression=CompressionType.ZSTD)
    w.start(profile=PROFILE, library="railmr bag.py recover")
    schema_map: dict[int, int] = {}
    chan_map: dict[int, int] = {}
    written_meta: set = set()
    written_att: set = set()
    rows: dict[int, list] = {}
    n_seen = 0
    for rec in _records(src, scan):
        for name, md in scan.metadata.items():
            if name not in written_meta and name != "rosbag2":
                w.add_metadata(name, md)
                written_meta.add(name)
        for name, data in scan.attachments.items():
            if name not in written_att:
                now = time.time_ns()
                w.add_attachment(create_time=now, log_time=now, name=name,
                                 media_type="application/yaml" if name.endswith(".yaml") else "application/octet-stream",
                                 data=data)
                written_att.add(name)
        if isinstance(rec, Message):
            n_seen += 1
            ch = scan.channels[rec.channel_id]
            if rec.channel_id not in chan_map:
                sch = scan.schemas.get(ch.schema_id)
                if sch is not None and ch.schema_id not in schema_map:
                    schema_map[ch.schema_id] = w.register_schema(sch.name, sch.encoding, sch.data)
                chan_map[rec.channel_id] = w.register_channel(ch.topic, ch.message_encoding,
                                                              schema_map.get(ch.schema_id, 0), dict(ch.metadata))
                qos = yaml.safe_load(ch.metadata.get("offered_qos_profiles", "") or "[]") or []
                rows[rec.channel_id] = [ch.topic, sch.name if sch else "", qos, 0, None, None]
            r = rows[rec.channel_id]
            r[3] += 1
            r[4] = rec.log_time if r[4] is None else min(r[4], rec.log_time)
            r[5] = rec.log_time if r[5] is None else max(r[5], rec.log_time)
            w.add_message(chan_map[rec.channel_id], rec.log_time, rec.data, rec.publish_time, rec.sequence)
    custom = scan.metadata.get(RUN_METADATA, {})
    dst = (bag_dir / f"{bag_dir.name}_0.mcap") if out is not None else src
    meta = bag_metadata(dst.name, [tuple(r) for r in rows.values()], custom=custom)
    w.add_metadata("rosbag2", {"serialized_metadata": yaml.safe_dump(meta["rosbag2_bagfile_information"],
                                                                     sort_keys=False)})
    w.finish()
    f.close()
    if out is None:
        os.replace(src, src.with_name(src.name + ".damaged"))
    os.replace(tmp, dst)
    write_metadata_yaml(dst.parent, meta)
    return {"file": str(dst), "was_complete": scan.complete, "stopped_at": scan.error,
            "message_count": n_seen, "topics": {r[0]: r[3] for r in rows.values()}}
