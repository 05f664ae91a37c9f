"""A strict reader of rosbag2 Jazzy's metadata (version 9), written from rosbag2's own decoder
(rosbag2_storage/include/rosbag2_storage/yaml.hpp and src/rosbag2_storage/qos.cpp, jazzy branch
64717ee): every field that decoder reads must be there with the type it converts it to, QoS policies by
the names rmw's ``*_policy_from_str`` knows, durations as ``{sec, nsec}``. Unlike rosbags' reader it
accepts no older form (a YAML string of integer enums in a version-9 file is what made ``ros2 bag info``
fail), and it refuses keys rosbag2 neither reads nor writes."""
from __future__ import annotations

import re

POLICIES = {
    "history": {"system_default", "keep_last", "keep_all", "unknown"},
    "reliability": {"system_default", "reliable", "best_effort", "best_available", "unknown"},
    "durability": {"system_default", "transient_local", "volatile", "best_available", "unknown"},
    "liveliness": {"system_default", "automatic", "manual_by_topic", "best_available", "unknown"},
}
DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")
QOS_KEYS = {"history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
            "liveliness_lease_duration", "avoid_ros_namespace_conventions"}
BAG_KEYS = {"version", "storage_identifier", "duration", "starting_time", "message_count",
            "topics_with_message_count", "compression_format", "compression_mode", "relative_file_paths", "files",
            "custom_data", "ros_distro"}
TOPIC_KEYS = {"name", "type", "serialization_format", "offered_qos_profiles", "type_description_hash"}
RIHS01 = re.compile(r"RIHS01_[0-9a-f]{64}")


class SchemaError(AssertionError):
    pass


def _need(condition: bool, where: str, what: str) -> None:
    if not condition:
        raise SchemaError(f"{where}: {what}")


def _exact_keys(node: object, keys: set[str], where: str) -> None:
    _need(isinstance(node, dict), where, f"must be a map, got {type(node).__name__}")
    _need(set(node) == keys, where, f"keys {sorted(node)} != {sorted(keys)}")


def _uint(value: object, where: str) -> None:
    _need(isinstance(value, int) and not isinstance(value, bool) and value >= 0, where,
          f"must be an unsigned integer, got {value!r}")


def check_qos(profile: object, where: str) -> None:
    _exact_keys(profile, QOS_KEYS, where)
    for policy, names in POLICIES.items():
        _need(profile[policy] in names, f"{where}.{policy}", f"{profile[policy]!r} is not one of {sorted(names)}")
    _uint(profile["depth"], f"{where}.depth")
    for key in DURATIONS:
        _exact_keys(profile[key], {"sec", "nsec"}, f"{where}.{key}")
        _uint(profile[key]["sec"], f"{where}.{key}.sec")
        _uint(profile[key]["nsec"], f"{where}.{key}.nsec")
    _need(isinstance(profile["avoid_ros_namespace_conventions"], bool), where, "avoid_ros_namespace_conventions")


def check_metadata(document: object) -> dict:
    """The bag information of a parsed metadata.yaml, or ``SchemaError`` naming the first violation."""
    _exact_keys(document, {"rosbag2_bagfile_information"}, "document")
    bag = document["rosbag2_bagfile_information"]
    _exact_keys(bag, BAG_KEYS, "rosbag2_bagfile_information")
    _need(bag["version"] == 9, "version", f"this reader knows version 9, got {bag['version']!r}")
    _need(bag["storage_identifier"] == "mcap", "storage_identifier", repr(bag["storage_identifier"]))
    _exact_keys(bag["duration"], {"nanoseconds"}, "duration")
    _uint(bag["duration"]["nanoseconds"], "duration.nanoseconds")
    _exact_keys(bag["starting_time"], {"nanoseconds_since_epoch"}, "starting_time")
    _uint(bag["starting_time"]["nanoseconds_since_epoch"], "starting_time.nanoseconds_since_epoch")
    _uint(bag["message_count"], "message_count")
    _need(isinstance(bag["topics_with_message_count"], list), "topics_with_message_count", "must be a sequence")
    for i, entry in enumerate(bag["topics_with_message_count"]):
        where = f"topics_with_message_count[{i}]"
        _exact_keys(entry, {"topic_metadata", "message_count"}, where)
        _uint(entry["message_count"], f"{where}.message_count")
        topic = entry["topic_metadata"]
        _exact_keys(topic, TOPIC_KEYS, f"{where}.topic_metadata")
        for key in ("name", "type", "serialization_format", "type_description_hash"):
            _need(isinstance(topic[key], str), f"{where}.{key}", "must be a string")
        _need(topic["type_description_hash"] == "" or RIHS01.fullmatch(topic["type_description_hash"]) is not None,
              f"{where}.type_description_hash", repr(topic["type_description_hash"]))
        _need(isinstance(topic["offered_qos_profiles"], list), f"{where}.offered_qos_profiles",
              f"must be a sequence (version 9), got {type(topic['offered_qos_profiles']).__name__}")
        for k, profile in enumerate(topic["offered_qos_profiles"]):
            check_qos(profile, f"{where}.offered_qos_profiles[{k}]")
    for key in ("compression_format", "compression_mode", "ros_distro"):
        _need(isinstance(bag[key], str), key, "must be a string")
    _need(isinstance(bag["relative_file_paths"], list) and all(isinstance(p, str) for p in bag["relative_file_paths"]),
          "relative_file_paths", "must be a sequence of strings")
    _need(isinstance(bag["files"], list), "files", "must be a sequence")
    for i, f in enumerate(bag["files"]):
        _exact_keys(f, {"path", "starting_time", "duration", "message_count"}, f"files[{i}]")
        _need(isinstance(f["path"], str), f"files[{i}].path", "must be a string")
        _uint(f["starting_time"]["nanoseconds_since_epoch"], f"files[{i}].starting_time")
        _uint(f["duration"]["nanoseconds"], f"files[{i}].duration")
        _uint(f["message_count"], f"files[{i}].message_count")
    _need(isinstance(bag["custom_data"], dict) and all(isinstance(k, str) and isinstance(v, str)
                                                       for k, v in bag["custom_data"].items()),
          "custom_data", "must be a map of strings to strings")
    return bag
