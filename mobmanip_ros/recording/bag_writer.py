"""A rosbag2 bag folder: ``metadata.yaml`` plus ``<name>_<n>.mcap`` files (ros2msg schemas, CDR messages).

The form is rosbag2 Jazzy's (rosbag2_storage's yaml.hpp and qos.cpp, rosbag2_storage_mcap's
mcap_storage.cpp on the jazzy branch): metadata version 9, each topic's ``offered_qos_profiles`` a
sequence of profiles with policy names (``reliable``, ``keep_last``, ...) and ``{sec, nsec}`` durations,
its ``type_description_hash`` the type's RIHS01 hash, ``ros_distro`` and ``custom_data``. Each MCAP
channel carries ``offered_qos_profiles`` (that sequence as YAML text) and ``topic_type_hash``, and each
file ends with a ``rosbag2`` metadata record holding the bag's metadata (``serialized_metadata``), as
rosbag2_storage_mcap writes them: ``ros2 bag info`` can read a file without its metadata.yaml.

Loss window: besides closing a chunk when it reaches ``chunk_size`` bytes, the writer closes it and
flushes the file when a message arrives ``max_chunk_interval`` seconds after the chunk's first one
(``mcap.Writer.flush``). A topic that falls silent leaves its chunk open, so whoever owns the writer
calls ``flush_older_than`` from a timer (``bag_recorder`` does): then a process killed without
warning loses at most ``max_chunk_interval``; ``fsync`` also survives power loss. The file's header
is on disk as soon as the file is opened. Files split by size or duration. A write error (disk full)
is raised once as ``RecordingError``; what was written stays readable and the metadata is still
written.
"""
from __future__ import annotations

import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.writer import CompressionType, Writer

from mobmanip_ros.recording.msg_definitions import full_definition, type_hash

COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
ROSBAG2_VERSION = 9
ROS_DISTRO = "jazzy"
QosProfile = dict
"""One offered QoS profile in rosbag2's version-9 form (see ``qos_profile``)."""


def qos_profile(history: str, depth: int, reliability: str, durability: str, liveliness: str,
                deadline_ns: int, lifespan_ns: int, lease_ns: int, avoid_ros_namespace_conventions: bool = False
                ) -> QosProfile:
    """A profile as rosbag2 Jazzy writes it: policies by rmw's names, durations as ``{sec, nsec}``."""
    def duration(ns: int) -> dict[str, int]:
        return {"sec": int(ns) // 1_000_000_000, "nsec": int(ns) % 1_000_000_000}
    return {"history": history, "depth": int(depth), "reliability": reliability, "durability": durability,
            "deadline": duration(deadline_ns), "lifespan": duration(lifespan_ns), "liveliness": liveliness,
            "liveliness_lease_duration": duration(lease_ns),
            "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions)}


class _PlainDumper(yaml.SafeDumper):
    """Block YAML without anchors: a value repeated in two places is written twice, as rosbag2 writes it."""

    def ignore_aliases(self, data: object) -> bool:
        return True


def dump_yaml(value: object) -> str:
    return yaml.dump(value, Dumper=_PlainDumper, sort_keys=False, default_flow_style=False)


class RecordingError(RuntimeError):
    """The bag could not be written (disk full, permissions); the message says which file."""


@dataclass(frozen=True)
class StorageOptions:
    chunk_size: int = 1 << 20              # bytes
    max_chunk_interval: float = 0.5        # s: the most data a killed recorder can lose
    compression: str = "zstd"
    split_size: int = 0                    # bytes per file; 0 = never
    split_duration: float = 0.0            # s per file; 0 = never
    fsync: bool = False                    # fsync after every chunk (power-loss safe, slower)

    def __post_init__(self) -> None:
        if self.compression not in COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(COMPRESSION)}, got {self.compression!r}")
        if self.chunk_size <= 0 or self.max_chunk_interval <= 0:
            raise ValueError("chunk_size and max_chunk_interval must be > 0")


@dataclass
class TopicRecord:
    name: str
    type: str
    qos_profiles: list[QosProfile] = field(default_factory=list)
    type_hash: str = ""
    schema_encoding: str = "ros2msg"
    schema_data: bytes = b""
    count: int = 0


@dataclass
class _File:
    path: Path
    stream: object
    writer: Writer
    channels: dict[str, int] = field(default_factory=dict)
    first_ns: int | None = None
    last_ns: int = 0
    count: int = 0


class BagWriter:
    """Writes messages given as (topic, type, CDR bytes, receive time ns)."""

    def __init__(self, folder: str | Path, options: StorageOptions | None = None) -> None:
        self.folder = Path(folder)
        if self.folder.exists() and any(self.folder.iterdir()):
            raise RecordingError(f"{self.folder}: bag folder exists and is not empty")
        self.folder.mkdir(parents=True, exist_ok=True)
        self.options = options or StorageOptions()
        self.topics: dict[str, TopicRecord] = {}
        self.files: list[dict] = []
        self._schemas: dict[str, int] = {}
        self._file: _File | None = None
        self._chunk_started_ns: int | None = None
        self._unflushed_since: float | None = None     # time.monotonic() of the oldest unflushed message
        self._start_ns: int | None = None
        self._end_ns = 0
        self.failed: str | None = None
        self._open_file()

    def _open_file(self) -> None:
        path = self.folder / f"{self.folder.name}_{len(self.files)}.mcap"
        stream = open(path, "wb")
        writer = Writer(stream, chunk_size=self.options.chunk_size,
                        compression=COMPRESSION[self.options.compression])
        writer.start(profile="ros2", library="mobmanip_ros")
        stream.flush()
        self._file = _File(path, stream, writer)
        self._schemas = {}
        self._chunk_started_ns = None
        self._unflushed_since = None

    def add_topic(self, name: str, type_name: str, qos_profiles: list[QosProfile] = (),
                  schema: tuple[str, bytes] | None = None, rihs01: str | None = None) -> None:
        """Declare a topic (before its first message). ``schema`` is (encoding, text) and ``rihs01`` the type
        hash as a bag or a publisher carries them; by default both from the installed interface files, and
        ``ValueError`` or ``FileNotFoundError`` if those cannot be found. A topic given its schema but no hash,
        of a type not installed here, gets an empty hash (what rosbag2 recorded before hashes existed)."""
        if name in self.topics:
            return
        encoding, data = schema or ("ros2msg", full_definition(type_name).encode())
        if not rihs01:
            try:
                rihs01 = type_hash(type_name)
            except FileNotFoundError:
                if schema is None:
                    raise
                rihs01 = ""
        self.topics[name] = TopicRecord(name, type_name, list(qos_profiles), rihs01, encoding, data)

    def _channel(self, topic: TopicRecord) -> int:
        f = self._file
        if topic.name not in f.channels:
            if topic.type not in self._schemas:
                self._schemas[topic.type] = f.writer.register_schema(
                    name=topic.type, encoding=topic.schema_encoding, data=topic.schema_data)
            f.channels[topic.name] = f.writer.register_channel(
                topic=topic.name, message_encoding="cdr", schema_id=self._schemas[topic.type],
                metadata={"offered_qos_profiles": dump_yaml(topic.qos_profiles),
                          "topic_type_hash": topic.type_hash})
        return f.channels[topic.name]

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one serialized message; raises ``RecordingError`` once if the disk refuses it."""
        if self.failed:
            return
        record = self.topics[topic]
        with self._stop_on_os_error():
            self._maybe_split(log_time_ns)
            f = self._file
            f.writer.add_message(self._channel(record), log_time=log_time_ns, data=data,
                                 publish_time=publish_time_ns or log_time_ns, sequence=record.count)
            record.count += 1
            f.count += 1
            f.first_ns = log_time_ns if f.first_ns is None else min(f.first_ns, log_time_ns)
            f.last_ns = max(f.last_ns, log_time_ns)
            self._start_ns = log_time_ns if self._start_ns is None else min(self._start_ns, log_time_ns)
            self._end_ns = max(self._end_ns, log_time_ns)
            if self._unflushed_since is None:
                self._unflushed_since = time.monotonic()
            if self._chunk_started_ns is None:
                self._chunk_started_ns = log_time_ns
            elif (log_time_ns - self._chunk_started_ns) * 1e-9 >= self.options.max_chunk_interval:
                self.flush()

    def flush_older_than(self, age_s: float) -> None:
        """Flush if the oldest unflushed message was written ``age_s`` or more ago (wall time); raises
        ``RecordingError`` once if the disk refuses it."""
        if self.failed or self._unflushed_since is None or time.monotonic() - self._unflushed_since < age_s:
            return
        with self._stop_on_os_error():
            self.flush()

    @contextmanager
    def _stop_on_os_error(self) -> Iterator[None]:
        """Turn the first OSError into ``failed`` and one ``RecordingError``."""
        try:
            yield
        except OSError as exc:
            self.failed = f"{self._file.path}: {exc.strerror or exc}"
            raise RecordingError(f"recording stopped, {self.failed}; what was written is kept") from exc

    def flush(self) -> None:
        """Close the open chunk and push it to the file (and the disk, with ``fsync``)."""
        self._file.writer.flush()
        if self.options.fsync:
            os.fsync(self._file.stream.fileno())
        self._chunk_started_ns = None
        self._unflushed_since = None

    def _maybe_split(self, now_ns: int) -> None:
        f, o = self._file, self.options
        too_big = o.split_size and f.stream.tell() >= o.split_size
        too_long = o.split_duration and f.first_ns is not None and (now_ns - f.first_ns) * 1e-9 >= o.split_duration
        if f.count and (too_big or too_long):
            self._close_file()
            self._open_file()

    def _close_file(self) -> None:
        f = self._file
        self.files.append({"path": f.path.name, "starting_time": {"nanoseconds_since_epoch": f.first_ns or 0},
                           "duration": {"nanoseconds": f.last_ns - (f.first_ns or f.last_ns)},
                           "message_count": f.count})
        try:
            f.writer.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(self.metadata())})
            f.writer.finish()
        finally:
            f.stream.close()

    def metadata(self) -> dict:
        """The bag's metadata so far (the files closed until now)."""
        start = self._start_ns or 0
        return bag_metadata(list(self.topics.values()), self.files, start, self._end_ns - (self._start_ns or start))

    def close(self) -> Path:
        """Finish the open file and write metadata.yaml; returns the folder."""
        if self._file is not None and not self._file.stream.closed:    # closed: a split that failed already
            try:
                self._close_file()
            except OSError as exc:
                self.failed = self.failed or f"{self._file.path}: {exc.strerror or exc}"
            self._file = None
            self._unflushed_since = None
        (self.folder / "metadata.yaml").write_text(dump_yaml(self.metadata()))
        return self.folder


def bag_metadata(topics: list[TopicRecord], files: list[dict], start_ns: int, duration_ns: int) -> dict:
    """rosbag2's metadata.yaml content (version 9, storage mcap)."""
    return {"rosbag2_bagfile_information": {
        "version": ROSBAG2_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": int(duration_ns)},
        "starting_time": {"nanoseconds_since_epoch": int(start_ns)},
        "message_count": sum(t.count for t in topics),
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": "cdr",
                                "offered_qos_profiles": t.qos_profiles, "type_description_hash": t.type_hash},
             "message_count": t.count} for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f["path"] for f in files],
        "files": files,
        "custom_data": {"recorded_by": "mobmanip_ros"},
        "ros_distro": ROS_DISTRO,
    }}
