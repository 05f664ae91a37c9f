"""Recover a bag whose recorder was killed: keep every complete chunk, rewrite index, summary, metadata.

A killed recorder leaves an .mcap without its summary and footer, and no metadata.yaml. Records are
read in order until the first incomplete one (the chunk being written when the process died); every
message before it is written again into a complete file.
"""
from __future__ import annotations

from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from mobmanip_ros.recording.bag_writer import BagWriter, StorageOptions


def surviving_messages(path: Path) -> tuple[dict[int, Schema], dict[int, Channel], list[Message]]:
    """Schemas, channels and messages readable from a possibly truncated .mcap file."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False, validate_crcs=True).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
        except (McapError, EOFError, ValueError, OSError):
            pass                 # the truncated tail: everything before it is kept
    return schemas, channels, messages


def recover_bag(folder: str | Path, output: str | Path | None = None) -> Path:
    """Write a complete bag (default ``<folder>_recovered``) from what survives in ``folder``."""
    folder = Path(folder)
    out = Path(output) if output else folder.with_name(folder.name + "_recovered")
    writer = BagWriter(out, StorageOptions())
    for path in sorted(folder.glob("*.mcap")):
        schemas, channels, messages = surviving_messages(path)
        for channel in channels.values():
            schema = schemas.get(channel.schema_id)
            if schema is not None:
                writer.add_topic(channel.topic, schema.name, channel.metadata.get("offered_qos_profiles", ""))
        for m in messages:
            channel = channels.get(m.channel_id)
            if channel is not None and channel.topic in writer.topics:
                writer.write(channel.topic, m.data, m.log_time, m.publish_time)
    return writer.close()
