"""bag_recorder: rosbag2-compatible MCAP read back by two independent readers; crash and disk-full safety."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from rosbag2_schema import SchemaError, check_metadata
from rosbags.rosbag2 import Reader, StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.rosbag2.metadata import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState

from mobmanip_ros.nodes.bag_recorder import BagRecorder, message_class
from mobmanip_ros.recording.bag_writer import BagWriter, RecordingError, qos_profile
from mobmanip_ros.recording.msg_definitions import full_definition
from mobmanip_ros.recording.recover import read_mcap, recover_bag
from mobmanip_ros.ros.graph import RosGraph

pytestmark = pytest.mark.live

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def joint_state(i: int) -> JointState:
    return JointState(name=["a", "b"], position=[float(i), -0.5 * i], velocity=[0.1 * i, 0.0], effort=[])


def published_messages(i: int) -> dict[str, object]:
    odom = Odometry()
    odom.header.frame_id, odom.child_frame_id = "odom", "base_link"
    odom.pose.pose.position.x = 0.01 * i
    pose = PoseStamped()
    pose.header.frame_id = "odom"
    pose.pose.position.z = 1.0 + i
    diag = DiagnosticArray(status=[DiagnosticStatus(name="x", message=f"n{i}", values=[KeyValue(key="k", value="v")])])
    return {"/t/joints": joint_state(i), "/t/odom": odom, "/t/pose": pose, "/t/diag": diag}


def read_with_rosbags(folder: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    with Reader(folder) as reader:
        for connection, _, raw in reader.messages():
            out.setdefault(connection.topic, []).append(TYPESTORE.deserialize_cdr(raw, connection.msgtype))
    return out


def read_with_mcap_ros2(folder: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for path in sorted(folder.glob("*.mcap")):
        for m in read_ros2_messages(str(path)):
            out.setdefault(m.channel.topic, []).append(m.ros_msg)
    return out


def test_schema_is_the_full_definition_with_dependencies() -> None:
    text = full_definition("nav_msgs/msg/Odometry")
    assert text.startswith("# This represents an estimate") or "std_msgs/Header header" in text
    for dep in ("std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/PoseWithCovariance",
                "geometry_msgs/Quaternion", "geometry_msgs/Vector3"):
        assert f"MSG: {dep}\n" in text
    assert text.count("MSG: std_msgs/Header") == 1


def test_every_message_read_back_by_both_readers(tmp_path) -> None:
    folder = tmp_path / "bag"
    with RosGraph([BagRecorder], {"output": str(folder), "topics": list(published_messages(0)),
                                  "discovery_period": 0.1, "max_chunk_interval": 0.1}) as g:
        publishers = {t: g.probe.create_publisher(type(m), t, 10) for t, m in published_messages(0).items()}
        g.wait_for(lambda: len(g.nodes["bag_recorder"]._recorded) == 4, 5.0, "the recorder to subscribe")
        time.sleep(0.5)
        for i in range(50):
            for topic, msg in published_messages(i).items():
                publishers[topic].publish(msg)
            time.sleep(0.005)
        time.sleep(0.5)
    metadata = check_metadata(yaml.safe_load((folder / "metadata.yaml").read_text()))
    assert metadata["message_count"] == 200
    for t in metadata["topics_with_message_count"]:
        topic = t["topic_metadata"]
        # The probe's publishers: depth 10, reliable, volatile, automatic liveliness, infinite durations.
        [offered] = topic["offered_qos_profiles"]
        assert (offered["reliability"], offered["durability"], offered["liveliness"]) == (
            "reliable", "volatile", "automatic")
        assert offered["deadline"] == {"sec": 9223372036, "nsec": 854775807}
        # The hash rclpy reported for the publisher, against rosbags' own RIHS01 computation.
        assert topic["type_description_hash"] == TYPESTORE.hash_rihs01(topic["type"])
    for read in (read_with_rosbags, read_with_mcap_ros2):
        got = read(folder)
        assert [m.position[0] for m in got["/t/joints"]] == [float(i) for i in range(50)]
        assert [m.pose.pose.position.x for m in got["/t/odom"]] == pytest.approx([0.01 * i for i in range(50)])
        assert [m.pose.position.z for m in got["/t/pose"]] == [1.0 + i for i in range(50)]
        assert [m.status[0].message for m in got["/t/diag"]] == [f"n{i}" for i in range(50)]
        assert got["/t/odom"][0].child_frame_id == "base_link"


def write_cdr(writer: BagWriter, n: int, t0: int = 1_000_000_000, dt_ns: int = 4_000_000) -> None:
    writer.add_topic("/j", "sensor_msgs/msg/JointState")
    T = TYPESTORE.types
    for i in range(n):
        msg = T["sensor_msgs/msg/JointState"](
            header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""),
            name=["a"], position=np.array([float(i)]), velocity=np.array([], float), effort=np.array([], float))
        writer.write("/j", bytes(TYPESTORE.serialize_cdr(msg, "sensor_msgs/msg/JointState")), t0 + i * dt_ns)


def test_split_by_size_keeps_every_message(tmp_path) -> None:
    from mobmanip_ros.recording.bag_writer import StorageOptions
    writer = BagWriter(tmp_path / "bag", StorageOptions(chunk_size=4096, split_size=20_000))
    write_cdr(writer, 2000)
    folder = writer.close()
    assert len(list(folder.glob("*.mcap"))) > 2
    got = read_with_rosbags(folder)["/j"]
    assert [m.position[0] for m in got] == [float(i) for i in range(2000)]


def test_disk_full_is_reported_and_what_was_written_kept(tmp_path, monkeypatch) -> None:
    writer = BagWriter(tmp_path / "bag")
    write_cdr(writer, 300)
    writer.flush()
    stream = writer._file.stream

    def full(*_args):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(stream, "write", full)
    with pytest.raises(RecordingError, match="No space left on device"):
        write_cdr(writer, 300, t0=3_000_000_000)
    assert writer.failed
    monkeypatch.undo()
    writer.close()
    messages = read_mcap(next((tmp_path / "bag").glob("*.mcap"))).messages
    assert len(messages) >= 300


def test_recorder_node_reports_a_full_disk_and_keeps_what_it_wrote(tmp_path, monkeypatch) -> None:
    folder = tmp_path / "bag"
    with RosGraph([BagRecorder], {"output": str(folder), "topics": ["/t/joints"], "discovery_period": 0.1,
                                  "max_chunk_interval": 0.1}) as g:
        g.probe.record("/diagnostics", DiagnosticArray)
        publisher = g.probe.create_publisher(JointState, "/t/joints", 10)
        recorder = g.nodes["bag_recorder"]
        g.wait_for(lambda: "/t/joints" in recorder._recorded, 5.0, "the recorder to subscribe")
        time.sleep(0.5)
        for i in range(40):
            publisher.publish(joint_state(i))
            time.sleep(0.005)
        g.wait_for(lambda: recorder.writer.topics["/t/joints"].count == 40, 5.0, "40 messages recorded")
        with recorder._lock:
            recorder.writer.flush()

        def full(*_args):
            raise OSError(28, "No space left on device")
        monkeypatch.setattr(recorder.writer._file.stream, "write", full)
        for i in range(40, 100):
            publisher.publish(joint_state(i))
            time.sleep(0.005)

        def reported() -> bool:
            msg = g.probe.latest("/diagnostics")
            return msg is not None and any(s.level == DiagnosticStatus.ERROR and "No space left" in s.message
                                           for s in msg.status)
        g.wait_for(reported, 5.0, "an ERROR diagnostic naming the full disk")
        monkeypatch.undo()
    messages = read_mcap(next(folder.glob("*.mcap"))).messages
    assert len(messages) >= 40


def run_recorder(folder: Path, domain: str, interval: float, topic: str = "/crash/joints") -> subprocess.Popen:
    env = {**os.environ, "ROS_DOMAIN_ID": domain, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    return subprocess.Popen([sys.executable, "-m", "mobmanip_ros.nodes.bag_recorder", "--ros-args",
                             "-p", f"output:={folder}", "-p", f"topics:=[{topic}]",
                             "-p", f"max_chunk_interval:={interval}", "-p", "discovery_period:=0.1"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


@pytest.mark.parametrize("how", ["SIGKILL", "SIGINT"])
def test_killed_recorder_loses_at_most_the_chunk_interval(tmp_path, how, ros_domain) -> None:
    import rclpy
    from rclpy.node import Node

    folder, interval, domain = tmp_path / "bag", 0.25, str(ros_domain)
    recorder = run_recorder(folder, domain, interval)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(domain))
    node = Node("crash_publisher", context=context)
    pub = node.create_publisher(JointState, "/crash/joints", 100)
    try:
        deadline = time.monotonic() + 15
        while pub.get_subscription_count() == 0:
            assert time.monotonic() < deadline, "the recorder never subscribed"
            time.sleep(0.05)
        time.sleep(0.5)
        sent = []
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end:
            pub.publish(joint_state(len(sent)))
            sent.append(time.time())
            time.sleep(0.004)                              # ~250 Hz
        t_kill = time.time()
        recorder.send_signal(signal.SIGKILL if how == "SIGKILL" else signal.SIGINT)
        recorder.wait(timeout=15)
    finally:
        node.destroy_node()
        context.try_shutdown()
    messages = read_mcap(next(folder.glob("*.mcap"))).messages
    assert len(messages) > 0.5 * len(sent)
    last = max(m.log_time for m in messages) * 1e-9
    if how == "SIGKILL":
        assert not (folder / "metadata.yaml").exists()
        assert t_kill - last < interval + 0.3, f"lost {t_kill - last:.2f} s, more than the chunk interval"
        recovered = recover_bag(folder).output
        got = read_with_rosbags(recovered)["/crash/joints"]
    else:
        assert (folder / "metadata.yaml").exists(), recorder.stderr.read().decode()[-2000:]
        got = read_with_rosbags(folder)["/crash/joints"]
        assert len(got) >= len(sent) - 5
    # Nothing lost before the end, nothing reordered: message i carries position i.
    assert len(got) == len(messages)
    assert [m.position[0] for m in got] == [float(i) for i in range(len(got))]


def goal(i: int) -> PoseStamped:
    pose = PoseStamped()
    pose.header.frame_id = "map"
    pose.pose.position.x, pose.pose.position.y = 1.0 + i, -2.0 * i
    return pose


def test_killed_recorder_keeps_a_sparse_topic(tmp_path, ros_domain) -> None:
    """Three goals, then 5 s of silence, then SIGKILL: the open chunk was flushed on time, not never."""
    import rclpy
    from rclpy.node import Node

    folder, domain = tmp_path / "bag", str(ros_domain)
    recorder = run_recorder(folder, domain, 0.5, "/whole_body/goal")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(domain))
    node = Node("goal_publisher", context=context)
    pub = node.create_publisher(PoseStamped, "/whole_body/goal", 10)
    try:
        deadline = time.monotonic() + 15
        while pub.get_subscription_count() == 0:
            assert time.monotonic() < deadline, "the recorder never subscribed"
            time.sleep(0.05)
        time.sleep(0.5)
        for i in range(3):
            pub.publish(goal(i))
            time.sleep(0.2)
        time.sleep(5.0)
        recorder.send_signal(signal.SIGKILL)
        recorder.wait(timeout=15)
    finally:
        node.destroy_node()
        context.try_shutdown()
    recovered = recover_bag(folder).output
    for read in (read_with_rosbags, read_with_mcap_ros2):
        got = read(recovered).get("/whole_body/goal", [])
        assert [(m.header.frame_id, m.pose.position.x, m.pose.position.y) for m in got] == \
            [("map", 1.0 + i, -2.0 * i) for i in range(3)], read.__name__


PROFILES = {"/t/reliable": qos_profile("keep_last", 10, "reliable", "volatile", "automatic", 0, 0, 0),
            "/t/latched": qos_profile("keep_last", 1, "reliable", "transient_local", "automatic",
                                      2**63 - 1, 2**63 - 1, 2**63 - 1),
            "/t/sensor": qos_profile("unknown", 0, "best_effort", "volatile", "manual_by_topic",
                                     250_000_000, 1_500_000_000, 3_000_000_007)}
TYPES = {"/t/reliable": "sensor_msgs/msg/JointState", "/t/latched": "diagnostic_msgs/msg/DiagnosticArray",
         "/t/sensor": "nav_msgs/msg/Odometry"}


def as_rosbags_qos(p: dict) -> Qos:
    def t(d: dict) -> QosTime:
        return QosTime(d["sec"], d["nsec"])
    return Qos(QosHistory[p["history"].upper()], p["depth"], QosReliability[p["reliability"].upper()],
               QosDurability[p["durability"].upper()], t(p["deadline"]), t(p["lifespan"]),
               QosLiveliness[p["liveliness"].upper()], t(p["liveliness_lease_duration"]),
               p["avoid_ros_namespace_conventions"])


def write_both(tmp_path: Path) -> tuple[Path, Path]:
    """The same three topics and messages by this package's writer and by rosbags' (version 9, MCAP)."""
    ours = BagWriter(tmp_path / "ours")
    for topic, kind in TYPES.items():
        ours.add_topic(topic, kind, [PROFILES[topic]])
    theirs_folder = tmp_path / "theirs"
    with RosbagsWriter(theirs_folder, version=9, storage_plugin=StoragePlugin.MCAP) as theirs:
        connections = {topic: theirs.add_connection(topic, kind, typestore=TYPESTORE,
                                                    offered_qos_profiles=[as_rosbags_qos(PROFILES[topic])])
                       for topic, kind in TYPES.items()}
        for i in range(5):
            for topic, kind in TYPES.items():
                data = serialize_message(message_class(kind)())
                t = 1_000_000_000 + 1_000_000 * (3 * i + list(TYPES).index(topic))
                ours.write(topic, bytes(data), t)
                theirs.write(connections[topic], t, bytes(data))
    ours.close()
    return tmp_path / "ours", theirs_folder


def shape(node: object) -> object:
    """The structure of a YAML tree: maps by key, sequences by element, leaves by type."""
    if isinstance(node, dict):
        return {k: shape(v) for k, v in node.items()}
    if isinstance(node, list):
        return [shape(v) for v in node]
    return type(node).__name__


def test_metadata_has_rosbag2_jazzys_schema_and_matches_the_rosbags_writer(tmp_path) -> None:
    ours_folder, theirs_folder = write_both(tmp_path)
    ours = yaml.safe_load((ours_folder / "metadata.yaml").read_text())
    theirs = yaml.safe_load((theirs_folder / "metadata.yaml").read_text())
    mine = check_metadata(ours)
    reference = theirs["rosbag2_bagfile_information"]
    reference["custom_data"] = reference["custom_data"] or {}   # rosbags writes null for "none"
    check_metadata(theirs)
    assert shape({**mine, "custom_data": {}}) == shape(reference)    # custom_data: each writer's own keys
    for key in ("version", "storage_identifier", "duration", "starting_time", "message_count",
                "topics_with_message_count", "compression_format", "compression_mode"):
        assert mine[key] == reference[key], key
    assert [f["message_count"] for f in mine["files"]] == [f["message_count"] for f in reference["files"]]
    assert mine["ros_distro"] == "jazzy"


def test_each_mcap_channel_and_file_carries_what_rosbag2_storage_mcap_writes(tmp_path) -> None:
    ours_folder, _ = write_both(tmp_path)
    metadata = yaml.safe_load((ours_folder / "metadata.yaml").read_text())
    [path] = sorted(ours_folder.glob("*.mcap"))
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        records = list(reader.iter_metadata())
    for topic, profile in PROFILES.items():
        assert yaml.safe_load(channels[topic].metadata["offered_qos_profiles"]) == [profile]
        assert channels[topic].metadata["topic_type_hash"] == TYPESTORE.hash_rihs01(TYPES[topic])
    [record] = [r for r in records if r.name == "rosbag2"]
    assert yaml.safe_load(record.metadata["serialized_metadata"]) == metadata


def test_the_strict_reader_refuses_the_pre_iron_qos_string(tmp_path) -> None:
    """What this package wrote before (a YAML string of integer enums under version 9): rosbag2 Jazzy stops
    on it, and so must the schema test."""
    ours_folder, _ = write_both(tmp_path)
    document = yaml.safe_load((ours_folder / "metadata.yaml").read_text())
    document["rosbag2_bagfile_information"]["topics_with_message_count"][0]["topic_metadata"][
        "offered_qos_profiles"] = "- history: 1\n  depth: 10\n  reliability: 1\n"
    with pytest.raises(SchemaError, match="must be a sequence"):
        check_metadata(document)
