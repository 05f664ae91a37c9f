"""bag_recover: bad input is a clear error; a damaged chunk costs only its own messages; schemas travel along."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.records import ChunkIndex
from rclpy.serialization import serialize_message
from rosbag2_schema import check_metadata
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from test_recording import PROFILES, TYPES, read_with_mcap_ros2, read_with_rosbags, write_cdr

from mobmanip_ros.nodes.bag_recorder import message_class
from mobmanip_ros.recording.bag_writer import BagWriter, StorageOptions
from mobmanip_ros.recording.recover import RecoveryError, recover_bag
from mobmanip_ros.tools.bag_recover import main as bag_recover

T0_NS, DT_NS, COUNT = 1_000_000_000, 4_000_000, 600


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of the bag_recover command line; an exception out of it fails the test."""
    code = bag_recover(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def closed_bag(folder: Path, compression: str = "zstd") -> Path:
    """A complete bag of COUNT JointStates (position i at T0 + i·DT) in many small chunks; its file."""
    writer = BagWriter(folder, StorageOptions(chunk_size=4096, compression=compression))
    write_cdr(writer, COUNT, T0_NS, DT_NS)
    writer.close()
    return next(folder.glob("*.mcap"))


def chunks_of(path: Path) -> list[ChunkIndex]:
    """The chunk index of a complete file, as the mcap library reads its summary."""
    with open(path, "rb") as f:
        return sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)


def positions_outside(chunks: list[ChunkIndex]) -> list[float]:
    """Positions of the written messages whose log time none of ``chunks`` covers."""
    times = T0_NS + DT_NS * np.arange(COUNT)
    lost = np.zeros(COUNT, bool)
    for c in chunks:
        lost |= (times >= c.message_start_time) & (times <= c.message_end_time)
    return [float(i) for i in np.flatnonzero(~lost)]


def test_missing_folder_is_an_error(tmp_path, capsys) -> None:
    code, _, err = run_cli(capsys, str(tmp_path / "no_such_bag"))
    assert code == 2 and err.startswith("error: ") and "no such bag folder" in err
    assert not (tmp_path / "no_such_bag_recovered").exists()


def test_folder_without_mcap_files_is_an_error(tmp_path, capsys) -> None:
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "notes.txt").write_text("not a bag")
    code, _, err = run_cli(capsys, str(tmp_path / "bag"))
    assert code == 2 and err.startswith("error: ") and "no .mcap files" in err
    assert not (tmp_path / "bag_recovered").exists()


@pytest.mark.parametrize("given", ["folder", "file"])
def test_random_bytes_are_an_error(tmp_path, capsys, given) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    noise = bag / "bag_0.mcap"
    noise.write_bytes(np.random.default_rng(1).bytes(50_000))
    code, _, err = run_cli(capsys, str(bag if given == "folder" else noise))
    assert code == 2 and err.startswith("error: ")
    assert ("not an MCAP file" if given == "folder" else "not a folder") in err
    assert [p.name for p in tmp_path.iterdir()] == ["bag"]


@pytest.mark.parametrize("output", ["existing", ".", "input"])
def test_existing_output_is_refused_and_untouched(tmp_path, capsys, monkeypatch, output) -> None:
    path = closed_bag(tmp_path / "bag")
    before = {p: p.read_bytes() for p in (tmp_path / "bag").iterdir()}
    (tmp_path / "existing").mkdir()
    (tmp_path / "existing" / "keep.txt").write_text("mine")
    monkeypatch.chdir(tmp_path)
    target = {"existing": "existing", ".": ".", "input": "bag"}[output]
    code, _, err = run_cli(capsys, "bag", "-o", target)
    assert code == 2 and err.startswith("error: ") and "already exists" in err
    assert {p: p.read_bytes() for p in (tmp_path / "bag").iterdir()} == before
    assert (tmp_path / "existing" / "keep.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag", "existing"]
    with pytest.raises(RecoveryError, match="already exists"):
        recover_bag(tmp_path / "bag", tmp_path / target)
    assert path.read_bytes() == before[path]


def test_input_dot_recovers_next_to_it(tmp_path, capsys, monkeypatch) -> None:
    closed_bag(tmp_path / "bag")
    monkeypatch.chdir(tmp_path / "bag")
    code, out, _ = run_cli(capsys, ".")
    assert code == 0 and str(tmp_path / "bag_recovered") in out
    got = read_with_rosbags(tmp_path / "bag_recovered")["/j"]
    assert [m.position[0] for m in got] == [float(i) for i in range(COUNT)]


@pytest.mark.parametrize("killed", [False, True], ids=["closed", "killed"])
@pytest.mark.parametrize("where", ["records", "frame", "length"])
def test_a_damaged_chunk_costs_only_its_own_messages(tmp_path, capsys, where, killed) -> None:
    """Damage one chunk in the middle: its compressed records (the CRC fails), its zstd frame header (zstd
    refuses it), or its record length (the walk must find the next chunk by itself). With ``killed`` also
    cut the file inside its last chunk, as a SIGKILL does."""
    path = closed_bag(tmp_path / "bag")
    chunks = chunks_of(path)
    assert len(chunks) >= 8
    bad = chunks[len(chunks) // 2]
    data = bytearray(path.read_bytes())
    if where == "records":
        middle = bad.chunk_start_offset + bad.chunk_length // 2
        data[middle:middle + 16] = bytes(b ^ 0xFF for b in data[middle:middle + 16])
    elif where == "frame":
        frame = bad.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4 + len(bad.compression) + 8
        assert data[frame:frame + 4] == b"\x28\xb5\x2f\xfd"                           # the zstd magic
        data[frame:frame + 4] = b"\0\0\0\0"
    else:
        data[bad.chunk_start_offset + 1:bad.chunk_start_offset + 9] = (1 << 60).to_bytes(8, "little")
    lost = [bad]
    if killed:
        last = chunks[-1]
        del data[last.chunk_start_offset + last.chunk_length // 2:]
        lost.append(last)
    path.write_bytes(bytes(data))
    expected = positions_outside(lost)
    stamps = T0_NS + DT_NS * np.array(expected)
    assert (stamps < bad.message_start_time).sum() > 50 and (stamps > bad.message_end_time).sum() > 50

    code, out, err = run_cli(capsys, str(tmp_path / "bag"))
    assert code == 1, out + err
    assert f"skipped {path.name} bytes {bad.chunk_start_offset}-" in err
    assert err.count("warning: skipped") == 1
    assert ("ZstdError" in err) == (where == "frame")
    assert ("dropped its incomplete last record" in out) == killed
    recovered = tmp_path / "bag_recovered"
    for read in (read_with_rosbags, read_with_mcap_ros2):
        got = read(recovered)["/j"]
        assert [m.position[0] for m in got] == expected, read.__name__


@pytest.mark.parametrize("compression", ["lz4", "none"])
def test_a_damaged_chunk_is_found_whatever_the_compression(tmp_path, compression) -> None:
    path = closed_bag(tmp_path / "bag", compression)
    chunks = chunks_of(path)
    bad = chunks[len(chunks) // 2]
    data = bytearray(path.read_bytes())
    middle = bad.chunk_start_offset + bad.chunk_length // 2
    data[middle:middle + 16] = bytes(b ^ 0xFF for b in data[middle:middle + 16])
    path.write_bytes(bytes(data))
    recovery = recover_bag(tmp_path / "bag")
    assert [d.offset for d in recovery.damage] == [bad.chunk_start_offset]
    for read in (read_with_rosbags, read_with_mcap_ros2):
        assert [m.position[0] for m in read(recovery.output)["/j"]] == positions_outside([bad]), read.__name__


def test_recovery_keeps_the_schemas_the_bag_carries(tmp_path) -> None:
    """A type this machine has no .msg file for (recorded elsewhere) is recovered with the bag's own schema."""
    definition = "float64 x\nstring label\n"
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(definition, "field_msgs/msg/Probe"))
    probe = store.types["field_msgs/msg/Probe"]
    writer = BagWriter(tmp_path / "bag", StorageOptions(chunk_size=2048))
    writer.add_topic("/probe", "field_msgs/msg/Probe", schema=("ros2msg", definition.encode()))
    for i in range(200):
        writer.write("/probe", bytes(store.serialize_cdr(probe(x=0.5 * i, label=f"p{i}"), probe.__msgtype__)),
                     T0_NS + i * DT_NS)
    writer.flush()
    killed = tmp_path / "killed"
    killed.mkdir()
    shutil.copy(tmp_path / "bag" / "bag_0.mcap", killed)         # as a SIGKILL leaves it: no summary, no metadata
    writer.close()

    recovery = recover_bag(killed, tmp_path / "out")
    assert not recovery.lost_data
    with Reader(recovery.output) as reader:
        by_rosbags = [store.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages()]
    for got in (by_rosbags, read_with_mcap_ros2(recovery.output)["/probe"]):
        assert [(m.x, m.label) for m in got] == [(0.5 * i, f"p{i}") for i in range(200)]


def test_a_recovered_bag_keeps_each_topics_qos_and_type_hash_in_rosbag2_jazzys_form(tmp_path) -> None:
    writer = BagWriter(tmp_path / "bag", StorageOptions(chunk_size=1024))
    for topic, kind in TYPES.items():
        writer.add_topic(topic, kind, [PROFILES[topic]])
    for i in range(30):
        for topic, kind in TYPES.items():
            writer.write(topic, serialize_message(message_class(kind)()), T0_NS + i * DT_NS)
    writer.flush()
    killed = tmp_path / "killed"
    killed.mkdir()
    shutil.copy(tmp_path / "bag" / "bag_0.mcap", killed)         # no summary, no metadata record, no yaml
    writer.close()
    recovery = recover_bag(killed, tmp_path / "out")
    recovered = check_metadata(yaml.safe_load((recovery.output / "metadata.yaml").read_text()))
    original = check_metadata(yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text()))
    assert recovered["topics_with_message_count"] == original["topics_with_message_count"]
