"""bag_recorder imports a message type only through the ament index; advertised nonsense is rejected, logged
in /diagnostics, and costs nothing else."""
from __future__ import annotations

import subprocess
import sys
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from test_recording import joint_state, read_with_mcap_ros2, read_with_rosbags

from mobmanip_ros.nodes.bag_recorder import BagRecorder, UnknownMessageType, message_class
from mobmanip_ros.ros import diagnostics
from mobmanip_ros.ros.graph import RosGraph

pytestmark = pytest.mark.live

ADVERTISED_NONSENSE = {"/bogus/this": ("this/msg/X", "this is not an installed interface package"),
                       "/bogus/os": ("os/msg/Path", "os is not an installed interface package"),
                       "/bogus/dots": ("../x/msg/Y", "is not a message type name"),
                       "/bogus/nosuch": ("sensor_msgs/msg/NoSuch", "sensor_msgs has no message NoSuch")}


def test_message_class_refuses_names_without_importing_anything() -> None:
    code = ("import sys\n"
            "from mobmanip_ros.nodes.bag_recorder import UnknownMessageType, message_class\n"
            "before = set(sys.modules)\n"
            f"for name in {[t for t, _ in ADVERTISED_NONSENSE.values()]!r}:\n"
            "    try:\n"
            "        message_class(name)\n"
            "    except UnknownMessageType as exc:\n"
            "        print(exc)\n"
            "print('new modules:', sorted(set(sys.modules) - before))\n")
    # A fresh interpreter: no earlier test has imported sensor_msgs.msg or this.
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[-1] == "new modules: []"
    assert "Zen of Python" not in result.stdout                    # `import this` prints it
    for line, (_, reason) in zip(lines[:-1], ADVERTISED_NONSENSE.values(), strict=True):
        assert reason in line


@pytest.mark.parametrize("type_name", ["sensor_msgs/msg/JointState\n", "sensor_msgs/msg/JointState/x",
                                       "sensor_msgs/srv/JointState", "sensor_msgs/msg/jointState", ""])
def test_message_class_wants_the_exact_format(type_name: str) -> None:
    with pytest.raises(UnknownMessageType, match="not a message type name"):
        message_class(type_name)


def test_message_class_resolves_an_installed_type() -> None:
    from sensor_msgs.msg import JointState
    assert message_class("sensor_msgs/msg/JointState") is JointState


def test_recorder_rejects_advertised_nonsense_and_records_the_rest(tmp_path, monkeypatch) -> None:
    """The graph (as if some DDS participant advertised them) also offers the four nonsense types."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    def names_and_types(node: Node) -> list[tuple[str, list[str]]]:
        return Node.get_topic_names_and_types(node) + [(t, [n]) for t, (n, _) in ADVERTISED_NONSENSE.items()]

    def publishers_info(node: Node, topic: str) -> list:
        return [object()] if topic in ADVERTISED_NONSENSE else Node.get_publishers_info_by_topic(node, topic)
    monkeypatch.setattr(BagRecorder, "get_topic_names_and_types", names_and_types)
    monkeypatch.setattr(BagRecorder, "get_publishers_info_by_topic", publishers_info)
    folder = tmp_path / "bag"
    with RosGraph([BagRecorder], {"output": str(folder), "topics": ["/t/joints", *ADVERTISED_NONSENSE],
                                  "discovery_period": 0.1, "max_chunk_interval": 0.1}) as g:
        g.probe.record("/diagnostics", DiagnosticArray)
        publisher = g.probe.create_publisher(JointState, "/t/joints", 10)
        recorder = g.nodes["bag_recorder"]
        g.wait_for(lambda: recorder._recorded.get("/t/joints") is not None, 5.0, "the recorder to subscribe")
        time.sleep(0.5)
        for i in range(30):
            publisher.publish(joint_state(i))
            time.sleep(0.005)

        def warned() -> bool:
            msg = g.probe.latest("/diagnostics")
            return msg is not None and diagnostics.value(msg.status[0], "messages") == "30"
        g.wait_for(warned, 5.0, "diagnostics counting the 30 recorded messages")
        status = g.probe.latest("/diagnostics").status[0]
    assert status.level == DiagnosticStatus.WARN
    assert diagnostics.value(status, "rejected_topics") == "4"
    for topic, (type_name, reason) in ADVERTISED_NONSENSE.items():
        why = diagnostics.value(status, f"rejected {topic}")
        assert topic in status.message and why.startswith(f"{type_name}: ") and reason in why
    for read in (read_with_rosbags, read_with_mcap_ros2):
        got = read(folder)
        assert list(got) == ["/t/joints"]
        assert [m.position[0] for m in got["/t/joints"]] == [float(i) for i in range(30)]
