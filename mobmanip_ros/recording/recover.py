"""Recover a bag whose recorder was killed or whose files are damaged: keep every chunk that decodes.

A killed recorder leaves .mcap files without summary and footer, and no metadata.yaml; a damaged disk
leaves chunks that no longer decode. Each file is walked record by record. A chunk that does not
decompress or fails its CRC is skipped and reported, and the walk goes on after it: where its declared
length ends if a record starts there, otherwise at the next chunk that decodes. An incomplete last
record (the chunk being written when the recorder died) ends the file. Every surviving message is
written into a new, complete bag, with the schemas the files carry.
"""
from __future__ import annotations

import mmap
import struct
from dataclasses import dataclass, field, replace
from io import BytesIO
from pathlib import Path
from typing import BinaryIO

import lz4.frame
import yaml
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, McapRecord, Message, Schema
from mcap.stream_reader import breakup_chunk

from mobmanip_ros.recording.bag_writer import BagWriter, StorageOptions

MAGIC = b"\x89MCAP0\r\n"
RECORD_HEADER = struct.Struct("<BQ")              # opcode, body length
CHUNK_HEADER = struct.Struct("<QQQII")            # start, end time, uncompressed size, CRC, compression length
LENGTH = struct.Struct("<Q")
MAX_CHUNK_BYTES = 4 << 30                         # a larger declared size is damage, not data
KNOWN_OPCODES = frozenset(int(op) for op in Opcode)
DECODE_ERRORS = (McapError, ValueError, struct.error, RuntimeError, EOFError, zstandard.ZstdError)
"""What the decompressors and mcap's record parsers raise on damaged bytes."""
TOP_LEVEL_RECORDS = {Opcode.SCHEMA: Schema.read, Opcode.CHANNEL: Channel.read}


class RecoveryError(ValueError):
    """Nothing can be recovered from the input, or the output would replace something; says which."""


@dataclass(frozen=True)
class Damage:
    """Bytes of a file that were skipped: a chunk that does not decode, or an unreadable record."""

    file: str
    offset: int
    length: int
    reason: str

    def __str__(self) -> str:
        return f"{self.file} bytes {self.offset}-{self.offset + self.length}: {self.reason}"


@dataclass
class McapContents:
    """What decodes in one .mcap file."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    chunks: int = 0                        # chunks that decoded
    damage: list[Damage] = field(default_factory=list)
    incomplete_tail: int = 0               # bytes of an incomplete last record (a killed writer's)

    def add(self, record: McapRecord) -> None:
        if isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Message):
            self.messages.append(record)


@dataclass
class Recovery:
    """What ``recover_bag`` wrote, and what it could not keep."""

    output: Path
    files: int
    messages: int
    chunks: int
    damage: list[Damage]
    orphaned: int                          # messages whose channel or schema was only in a skipped chunk
    incomplete_tails: dict[str, int]       # file name: bytes of its incomplete last record

    @property
    def lost_data(self) -> bool:
        return bool(self.damage or self.orphaned)


def chunk_at(data: mmap.mmap, offset: int) -> Chunk | None:
    """The chunk record at ``offset`` if its framing is consistent (its records not yet decoded)."""
    body = offset + RECORD_HEADER.size
    if body + CHUNK_HEADER.size > len(data):
        return None
    opcode, length = RECORD_HEADER.unpack_from(data, offset)
    end = body + length
    if opcode != Opcode.CHUNK or end > len(data):
        return None
    start_ns, end_ns, size, crc, name_length = CHUNK_HEADER.unpack_from(data, body)
    name_at = body + CHUNK_HEADER.size
    records_at = name_at + name_length + LENGTH.size
    if name_length > 8 or size > MAX_CHUNK_BYTES or records_at > end:
        return None
    (records_length,) = LENGTH.unpack_from(data, name_at + name_length)
    if records_at + records_length > end:
        return None
    compression = data[name_at:name_at + name_length].decode("ascii", errors="replace")
    return Chunk(compression=compression, data=data[records_at:records_at + records_length],
                 message_start_time=start_ns, message_end_time=end_ns, uncompressed_crc=crc,
                 uncompressed_size=size)


def chunk_records(chunk: Chunk) -> list[McapRecord]:
    """The records of ``chunk``; raises one of ``DECODE_ERRORS`` if it does not decompress or its CRC fails.

    Decompression stops one byte past the declared size, so damage cannot make it allocate more."""
    limit = chunk.uncompressed_size + 1
    if chunk.compression == "zstd":
        with zstandard.ZstdDecompressor().stream_reader(chunk.data) as reader:
            raw = reader.read(limit)
    elif chunk.compression == "lz4":
        raw = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=limit)
    elif chunk.compression == "":
        raw = chunk.data
    else:
        raise ValueError(f"unknown compression {chunk.compression!r}")
    if len(raw) != chunk.uncompressed_size:
        raise ValueError(f"decompressed to {len(raw)} bytes, the chunk declares {chunk.uncompressed_size}")
    return breakup_chunk(replace(chunk, compression="", data=raw), validate_crc=True)


def next_good_chunk(data: mmap.mmap, start: int) -> int | None:
    """Offset of the first chunk at or after ``start`` that carries a CRC and decodes."""
    offset = data.find(bytes([Opcode.CHUNK]), start)
    while offset != -1:
        chunk = chunk_at(data, offset)
        if chunk is not None and chunk.uncompressed_crc != 0:
            try:
                chunk_records(chunk)
                return offset
            except DECODE_ERRORS:
                pass
        offset = data.find(bytes([Opcode.CHUNK]), offset + 1)
    return None


def record_starts_at(data: mmap.mmap, offset: int) -> bool:
    """Whether a whole record of a known kind starts at ``offset`` (or the file ends there)."""
    if offset == len(data):
        return True
    if offset + RECORD_HEADER.size > len(data):
        return False
    opcode, length = RECORD_HEADER.unpack_from(data, offset)
    return opcode in KNOWN_OPCODES and offset + RECORD_HEADER.size + length <= len(data)


def incomplete_record_at(data: mmap.mmap, offset: int) -> bool:
    """Whether the file ends inside a record of a known kind starting at ``offset``: a killed writer's tail."""
    if offset + RECORD_HEADER.size > len(data):
        return True
    opcode, length = RECORD_HEADER.unpack_from(data, offset)
    return opcode in KNOWN_OPCODES and offset + RECORD_HEADER.size + length > len(data)


def holds_records(f: BinaryIO, path: Path) -> bool:
    """Whether the open file ``f`` has more than (a prefix of) the MCAP magic; ``RecoveryError`` if it is
    not an MCAP file. A shorter file is one whose recorder was killed before its header reached the disk."""
    head = f.read(len(MAGIC))
    if head != MAGIC[:len(head)]:
        raise RecoveryError(f"{path}: not an MCAP file (it does not start with the MCAP magic)")
    return len(head) == len(MAGIC)


def read_mcap(path: Path) -> McapContents:
    """Everything that decodes in ``path``; raises ``RecoveryError`` if it is not an MCAP file."""
    contents = McapContents()
    with open(path, "rb") as f:
        if not holds_records(f, path):
            contents.incomplete_tail = f.tell()
            return contents
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
            walk(data, path.name, contents)
    return contents


def walk(data: mmap.mmap, name: str, contents: McapContents) -> None:
    """Add the records of ``data`` (after the magic) to ``contents``, skipping and noting damage."""
    offset = len(MAGIC)
    while offset < len(data):
        if not record_starts_at(data, offset):
            resume = next_good_chunk(data, offset + 1)
            if resume is None and incomplete_record_at(data, offset):
                contents.incomplete_tail = len(data) - offset
                return
            resume = resume or len(data)
            contents.damage.append(Damage(name, offset, resume - offset, "unreadable record header" + (
                "; resumed at the next chunk that decodes" if resume < len(data) else "")))
            offset = resume
            continue
        opcode, length = RECORD_HEADER.unpack_from(data, offset)
        end = offset + RECORD_HEADER.size + length
        if opcode == Opcode.FOOTER:
            return
        try:
            read_record(data, offset, opcode, end, contents)
        except DECODE_ERRORS as exc:
            resume = end if record_starts_at(data, end) else next_good_chunk(data, offset + 1) or len(data)
            contents.damage.append(Damage(name, offset, resume - offset, f"{Opcode(opcode).name.lower()} "
                                          f"does not decode ({type(exc).__name__}: {exc})"))
            offset = resume
            continue
        offset = end


def read_record(data: mmap.mmap, offset: int, opcode: int, end: int, contents: McapContents) -> None:
    """Add the chunk, schema, channel or message record at ``offset`` to ``contents``; ignore the rest."""
    body = offset + RECORD_HEADER.size
    if opcode == Opcode.CHUNK:
        chunk = chunk_at(data, offset)
        if chunk is None:
            raise ValueError("inconsistent chunk framing")
        records = chunk_records(chunk)
        contents.chunks += 1
        for record in records:
            contents.add(record)
    elif opcode in TOP_LEVEL_RECORDS:
        contents.add(TOP_LEVEL_RECORDS[opcode](ReadDataStream(BytesIO(data[body:end]))))
    elif opcode == Opcode.MESSAGE:
        contents.add(Message.read(ReadDataStream(BytesIO(data[body:end])), end - body))


def channel_qos_profiles(channel: Channel) -> list[dict]:
    """The channel's offered QoS profiles (rosbag2's version-9 sequence, stored as YAML text); none when the
    text is missing or in another form (a pre-Jazzy recording), as rosbag2 reads an empty string."""
    try:
        profiles = yaml.safe_load(channel.metadata.get("offered_qos_profiles", "")) or []
    except yaml.YAMLError:
        return []
    if not (isinstance(profiles, list) and all(isinstance(p, dict) and isinstance(p.get("reliability"), str)
                                                for p in profiles)):
        return []
    return profiles


def copy_messages(contents: McapContents, writer: BagWriter) -> int:
    """Write the messages of ``contents`` whose channel and schema survived; how many did not."""
    topics: dict[int, str] = {}
    for channel_id, channel in contents.channels.items():
        schema = contents.schemas.get(channel.schema_id)
        if schema is not None:
            writer.add_topic(channel.topic, schema.name, channel_qos_profiles(channel),
                             schema=(schema.encoding, schema.data), rihs01=channel.metadata.get("topic_type_hash"))
            topics[channel_id] = channel.topic
    for m in contents.messages:
        if m.channel_id in topics:
            writer.write(topics[m.channel_id], m.data, m.log_time, m.publish_time)
    return sum(m.channel_id not in topics for m in contents.messages)


def default_output(folder: Path) -> Path:
    """``<folder>_recovered`` next to ``folder`` (also for '.' or a trailing slash)."""
    folder = folder.resolve()
    return folder.with_name(folder.name + "_recovered")


def recover_bag(folder: str | Path, output: str | Path | None = None) -> Recovery:
    """Write a complete bag (default ``<folder>_recovered``, never an existing path) from what decodes in
    ``folder``; raises ``RecoveryError`` before writing anything if there is nothing to recover from."""
    folder = Path(folder)
    if not folder.exists():
        raise RecoveryError(f"{folder}: no such bag folder")
    if not folder.is_dir():
        raise RecoveryError(f"{folder}: not a folder (give the bag folder that holds the .mcap files)")
    files = sorted(p for p in folder.glob("*.mcap") if p.is_file())
    if not files:
        raise RecoveryError(f"{folder}: no .mcap files in this folder")
    out = Path(output) if output is not None else default_output(folder)
    if out.exists() or out.is_symlink():
        raise RecoveryError(f"{out}: already exists; give a new output folder (-o), nothing is overwritten")
    for path in files:
        with open(path, "rb") as f:
            holds_records(f, path)
    writer = BagWriter(out, StorageOptions())
    chunks = orphaned = 0
    damage: list[Damage] = []
    tails: dict[str, int] = {}
    try:
        for path in files:
            contents = read_mcap(path)
            chunks += contents.chunks
            damage += contents.damage
            if contents.incomplete_tail:
                tails[path.name] = contents.incomplete_tail
            orphaned += copy_messages(contents, writer)
    finally:
        writer.close()
    return Recovery(out, len(files), sum(t.count for t in writer.topics.values()), chunks, damage, orphaned, tails)
