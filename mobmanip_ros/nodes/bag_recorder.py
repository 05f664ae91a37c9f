"""``bag_recorder``: record topics to a rosbag2-compatible MCAP bag folder (``recording.bag_writer``).

Subscriptions are raw (the CDR bytes as DDS delivered them, as rosbag2 records them), with a QoS
that matches every publisher (reliable and transient-local only when all publishers are); each
topic's offered QoS goes into the metadata. With ``topics`` empty every topic is recorded, new ones
picked up every ``discovery_period``. A type is imported only if the ament index lists it as an
installed interface (``message_class``); a topic whose type is not, or whose schema cannot be
assembled, is not recorded: the rejection is logged with its reason and counted in /diagnostics
(WARN). A steady-clock timer flushes the open chunk once its oldest message is due, whether or not
more messages arrive, so a sparse topic is on disk within ``max_chunk_interval`` too. SIGINT/SIGTERM
close the bag and write metadata.yaml; after a SIGKILL, ``bag_recover`` rebuilds it from the complete
chunks (at most ``max_chunk_interval`` lost).
"""
from __future__ import annotations

import datetime
import importlib
import re
import threading
from pathlib import Path

from ament_index_python.resources import get_resource
from diagnostic_msgs.msg import KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from mobmanip_ros.recording.bag_writer import BagWriter, QosProfile, RecordingError, StorageOptions, qos_profile
from mobmanip_ros.ros import diagnostics
from mobmanip_ros.ros.parameters import ParameterSpec, declare

DEFAULTS = StorageOptions()
FLUSH_CHECKS_PER_INTERVAL = 4
"""The flush timer runs this often per ``max_chunk_interval`` and flushes data older than all but one
period of it, so nothing waits longer than the interval and chunks are not cut needlessly small."""
SPECS = [
    ParameterSpec("topics", [], "topics to record; empty: every topic", array_of=str),
    ParameterSpec("exclude", ["/rosout", "/parameter_events"], "topics never recorded", array_of=str),
    ParameterSpec("output", "", "bag folder; empty: bags/rosbag2_<UTC time> in the working directory"),
    ParameterSpec("chunk_size", DEFAULTS.chunk_size, "largest chunk (bytes)", 1024, 1 << 30),
    ParameterSpec("max_chunk_interval", DEFAULTS.max_chunk_interval, "oldest data a chunk may hold before it is "
                  "written (s): the loss window if the recorder is killed", 0.01, 60.0),
    ParameterSpec("compression", DEFAULTS.compression, "chunk compression: zstd, lz4 or none"),
    ParameterSpec("split_size", DEFAULTS.split_size, "start a new file at this size (bytes); 0 = never", 0, 1 << 40),
    ParameterSpec("split_duration", DEFAULTS.split_duration, "start a new file after this long (s); 0 = never",
                  0.0, 1e6),
    ParameterSpec("fsync", DEFAULTS.fsync, "fsync after every chunk (survives power loss)"),
    ParameterSpec("discovery_period", 1.0, "how often new topics are looked for (s)", 0.05, 60.0),
]


MESSAGE_TYPE = re.compile(r"[A-Za-z][A-Za-z0-9_]*/msg/[A-Z][A-Za-z0-9]*")


class UnknownMessageType(ValueError):
    """A type name the recorder does not import; the message says why."""


def message_class(type_name: str) -> type:
    """The Python class of 'pkg/msg/Type', imported only once the ament index lists ``pkg`` as an installed
    interface package (resource type ``rosidl_interfaces``) with ``msg/Type.msg``; else ``UnknownMessageType``."""
    if not MESSAGE_TYPE.fullmatch(type_name):
        raise UnknownMessageType(f"{type_name!r} is not a message type name (pkg/msg/Name)")
    package, _, name = type_name.split("/")
    try:
        interfaces, _ = get_resource("rosidl_interfaces", package)
    except LookupError:
        raise UnknownMessageType(f"{package} is not an installed interface package (not in the ament index "
                                 "as rosidl_interfaces)") from None
    except OSError as exc:
        raise UnknownMessageType(f"the ament index cannot be read: {exc}") from None
    if f"msg/{name}.msg" not in interfaces.splitlines():
        raise UnknownMessageType(f"{package} has no message {name} (the ament index lists no msg/{name}.msg)")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError) as exc:
        raise UnknownMessageType(f"{package}'s Python type support lacks {name}: {exc}") from None


def offered_qos_profiles(infos) -> list[QosProfile]:
    """rosbag2's offered_qos_profiles: one entry per publisher, as rosbag2 Jazzy records them (a policy
    the middleware does not report, such as Fast DDS's history, is ``unknown``)."""
    return [qos_profile(i.qos_profile.history.short_key, i.qos_profile.depth, i.qos_profile.reliability.short_key,
                        i.qos_profile.durability.short_key, i.qos_profile.liveliness.short_key,
                        i.qos_profile.deadline.nanoseconds, i.qos_profile.lifespan.nanoseconds,
                        i.qos_profile.liveliness_lease_duration.nanoseconds,
                        i.qos_profile.avoid_ros_namespace_conventions) for i in infos]


def subscription_qos(infos) -> QoSProfile:
    """A QoS every offered profile is compatible with."""
    reliable = bool(infos) and all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    latched = bool(infos) and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE if reliable else
                      ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class BagRecorder(Node):
    NODE_NAME = "bag_recorder"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        p = self.params = declare(self, SPECS)
        stamp = datetime.datetime.now(datetime.UTC).strftime("%Y_%m_%d-%H_%M_%S")
        self.folder = Path(p["output"] or f"bags/rosbag2_{stamp}")
        self.writer = BagWriter(self.folder, StorageOptions(p["chunk_size"], p["max_chunk_interval"],
                                                            p["compression"], p["split_size"],
                                                            p["split_duration"], p["fsync"]))
        self._lock = threading.Lock()
        self._recorded: dict[str, object] = {}
        self._rejected: dict[str, str] = {}           # topic: why it is not recorded
        self._error: str | None = None
        self._diagnostics_pub = diagnostics.publisher(self)
        self.create_timer(p["discovery_period"], self._discover)
        self._flush_age = p["max_chunk_interval"] * (1 - 1 / FLUSH_CHECKS_PER_INTERVAL)
        self.create_timer(p["max_chunk_interval"] / FLUSH_CHECKS_PER_INTERVAL, self._flush_due_chunk,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.create_timer(1.0, self._publish_diagnostics)
        self._discover()
        self.get_logger().info(f"recording to {self.folder}")

    def _discover(self) -> None:
        wanted = set(self.params["topics"])
        for name, types in self.get_topic_names_and_types():
            if name in self._recorded or name in self.params["exclude"] or (wanted and name not in wanted):
                continue
            infos = self.get_publishers_info_by_topic(name)
            if not infos:
                continue
            type_name = types[0]
            try:
                msg_type = message_class(type_name)
                with self._lock:
                    hashes = {str(i.topic_type_hash) for i in infos} - {"INVALID"}    # rclpy's "not known"
                    self.writer.add_topic(name, type_name, offered_qos_profiles(infos),
                                          rihs01=hashes.pop() if len(hashes) == 1 else None)
            except (ValueError, OSError) as exc:       # UnknownMessageType, or no readable schema
                self._rejected[name] = f"{type_name}: {exc}"
                self._recorded[name] = None
                self.get_logger().warning(f"not recording {name}: {self._rejected[name]}")
                continue
            self._recorded[name] = self.create_subscription(
                msg_type, name, lambda data, topic=name: self._on_message(topic, data), subscription_qos(infos),
                raw=True)
            self.get_logger().info(f"recording {name} ({type_name})")

    def _on_message(self, topic: str, data: bytes) -> None:
        now = self.get_clock().now().nanoseconds
        with self._lock:
            try:
                self.writer.write(topic, data, now)
            except RecordingError as exc:
                self._report_error(exc)

    def _flush_due_chunk(self) -> None:
        with self._lock:
            try:
                self.writer.flush_older_than(self._flush_age)
            except RecordingError as exc:
                self._report_error(exc)

    def _report_error(self, exc: RecordingError) -> None:
        self._error = str(exc)
        self.get_logger().error(self._error)

    def _publish_diagnostics(self) -> None:
        with self._lock:
            counts = {t.name: t.count for t in self.writer.topics.values()}
        rejected = dict(self._rejected)
        level = diagnostics.ERROR if self._error else diagnostics.WARN if rejected else diagnostics.OK
        summary = f"recording {len(counts)} topics to {self.folder}"
        if rejected:
            summary += f"; not recording {len(rejected)} whose type is unknown here: {', '.join(sorted(rejected))}"
        status = diagnostics.status(diagnostics.task_name(self, "recording"), level, self._error or summary,
                                    messages=sum(counts.values()), files=len(self.writer.files) + 1,
                                    folder=str(self.folder), rejected_topics=len(rejected))
        status.values += [KeyValue(key=f"rejected {topic}", value=why) for topic, why in sorted(rejected.items())]
        self._diagnostics_pub.publish(diagnostics.array(self.get_clock().now().to_msg(), status))

    def destroy_node(self) -> None:
        with self._lock:
            self.writer.close()
        self.get_logger().info(f"bag closed: {self.folder}")
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    from mobmanip_ros.ros.spin import spin_nodes
    raise SystemExit(spin_nodes(args, BagRecorder))


if __name__ == "__main__":
    main()
