"""diagnostic_msgs helpers."""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from mobmanip_ros.ros import topics

OK, WARN, ERROR, STALE = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR, DiagnosticStatus.STALE)
QUEUE_DEPTH = 1
"""/diagnostics's history depth, as diagnostic_updater's Updater has it: each array replaces the node's last
one, so a slow reader (the aggregator, a bag) gets the newest state, never a backlog."""


def publisher(node):
    """The node's /diagnostics publisher (``node``: an rclpy Node)."""
    return node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, QUEUE_DEPTH)


def task_name(node, task: str) -> str:
    """A status's name as diagnostic_updater gives it: ``<node>: <task>``, or with ``use_fqn``'s fully qualified
    node name (``/r1/hybrid_controller: <task>``) when the node has a namespace, so that two robots' statuses on
    the one /diagnostics differ. ``node``: an rclpy Node."""
    namespace = node.get_namespace()
    who = node.get_name() if namespace == "/" else node.get_fully_qualified_name()
    return f"{who}: {task}"


def status(name: str, level: bytes, message: str, hardware_id: str = "", **values: object) -> DiagnosticStatus:
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])


def array(stamp, *statuses: DiagnosticStatus) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = list(statuses)
    return msg


def value(status_msg: DiagnosticStatus, key: str) -> str | None:
    for kv in status_msg.values:
        if kv.key == key:
            return kv.value
    return None
