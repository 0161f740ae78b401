"""The bag writer, reader and recovery, checked with independent readers."""
from __future__ import annotations

import shutil
import struct
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import yaml
from bags import foxglove_unresolved, mcap_messages, rosbags_messages
from mcap.reader import make_reader
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterValue
from rclpy.serialization import serialize_message

from piezo_ros.core.bag import (BackgroundWriter, BagError, BagWriter, bag_files,
                                message_definition, read_topic, recover_bag)
from piezo_ros.core.bag.metadata import qos_yaml

INFINITE = {'sec': 9223372036, 'nsec': 854775807}
RELIABLE_VOLATILE = qos_yaml([{
    'history': 1, 'depth': 10, 'reliability': 1, 'durability': 2, 'deadline': INFINITE,
    'lifespan': INFINITE, 'liveliness': 1, 'liveliness_lease_duration': INFINITE,
    'avoid_ros_namespace_conventions': False}])

FLOAT64 = 'std_msgs/msg/Float64'
T0 = 1_700_000_000_000_000_000


def cdr_float64(value: float) -> bytes:
    return b'\x00\x01\x00\x00' + struct.pack('<d', value)


def write_numbers(writer: BagWriter, topic: str, values, t0: int = T0, step: int = 1_000_000):
    for i, v in enumerate(values):
        writer.write(topic, cdr_float64(v), t0 + i * step)


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_round_trip_through_both_readers(tmp_path, compression):
    bag = tmp_path / 'run'
    values = np.linspace(-1e-5, 8e-5, 2500)
    with BagWriter(bag, compression=compression, chunk_size_bytes=4096) as w:
        for topic in ('/displacement', '/voltage'):
            w.add_topic(topic, FLOAT64, message_definition(FLOAT64), RELIABLE_VOLATILE,
                        'RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a')
        write_numbers(w, '/displacement', values)
        write_numbers(w, '/voltage', values * 1e6, t0=T0 + 500)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['storage_identifier'] == 'mcap' and meta['ros_distro'] == 'jazzy'
    assert meta['message_count'] == 5000 and meta['relative_file_paths'] == ['run_0.mcap']
    assert {t['topic_metadata']['name']: t['message_count']
            for t in meta['topics_with_message_count']} == {'/displacement': 2500,
                                                            '/voltage': 2500}
    via_rosbags = rosbags_messages(bag)
    assert [m.data for _, m in via_rosbags['/displacement']] == values.tolist()
    via_mcap = mcap_messages(bag / 'run_0.mcap')
    assert [m.data for _, m in via_mcap['/voltage']] == (values * 1e6).tolist()
    with open(bag / 'run_0.mcap', 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 5000
        assert len(summary.chunk_indexes) > 5  # chunked and indexed
        assert {c.compression for c in summary.chunk_indexes} == {
            '' if compression == 'none' else compression}
        channel = next(iter(summary.channels.values()))
        assert channel.message_encoding == 'cdr' and channel.metadata['topic_type_hash']
        schema = next(iter(summary.schemas.values()))
        assert (schema.name, schema.encoding) == (FLOAT64, 'ros2msg')
    data = read_topic(bag, 'displacement')
    np.testing.assert_array_equal(data.values, values)
    assert data.times_ns[1] - data.times_ns[0] == 1_000_000


def test_nested_definitions_decode(tmp_path):
    bag = tmp_path / 'events'
    msgtype = 'rcl_interfaces/msg/ParameterEvent'
    event = ParameterEvent(node='/piezo_stage', changed_parameters=[
        Parameter(name='alpha', value=ParameterValue(type=3, double_value=0.4))])
    definition = message_definition(msgtype)
    assert '=' * 80 + '\nMSG: rcl_interfaces/ParameterValue\n' in definition
    with BagWriter(bag) as w:
        w.add_topic('/parameter_events', msgtype, definition)
        w.write('/parameter_events', serialize_message(event), T0)
    [(_, decoded)] = mcap_messages(bag / 'events_0.mcap')['/parameter_events']
    assert decoded.changed_parameters[0].value.double_value == 0.4
    # rosbags stumbles over Fast-CDR's padding of empty int64[] (ros2/rosbag2#1025), so it
    # checks the nested definitions on a type without them
    diag_type = 'diagnostic_msgs/msg/DiagnosticArray'
    array = DiagnosticArray(status=[DiagnosticStatus(name='stage', values=[
        KeyValue(key='ticks', value='7')])])
    with BagWriter(tmp_path / 'diag') as w:
        w.add_topic('/diagnostics', diag_type, message_definition(diag_type))
        w.write('/diagnostics', serialize_message(array), T0)
    [(_, decoded)] = rosbags_messages(tmp_path / 'diag')['/diagnostics']
    assert decoded.status[0].values[0].value == '7'


RECORDED_TYPES = ('sensor_msgs/msg/JointState', 'std_msgs/msg/Float64MultiArray',
                  'diagnostic_msgs/msg/DiagnosticArray', 'rcl_interfaces/msg/ParameterEvent',
                  'rosgraph_msgs/msg/Clock', 'std_msgs/msg/Float64', 'std_msgs/msg/Bool')
ROSMSG = Path(sys.prefix) / 'node' / 'node_modules' / '@foxglove' / 'rosmsg'
PARSE_JS = """
const {parse} = require(process.argv[1]);
let text = '';
process.stdin.on('data', (d) => { text += d; });
process.stdin.on('end', () => { parse(text, {ros2: true}); console.log('parsed'); });
"""


@pytest.mark.parametrize('msgtype', RECORDED_TYPES)
def test_schemas_name_nested_types_as_their_fields_spell_them(msgtype):
    """As rosbag2 writes them ('MSG: std_msgs/Header'): Foxglove looks a field's type up by
    the name the field spells, and found none under 'std_msgs/msg/Header'."""
    definition = message_definition(msgtype)
    assert foxglove_unresolved(definition) == []
    nested = [line[5:] for line in definition.splitlines() if line.startswith('MSG: ')]
    assert len(nested) == len(set(nested)) and all(n.count('/') == 1 for n in nested)


@pytest.mark.skipif(shutil.which('node') is None or not ROSMSG.is_dir(),
                    reason='node or @foxglove/rosmsg (make venv installs it where npm is) absent')
@pytest.mark.parametrize('msgtype', RECORDED_TYPES)
def test_foxglove_s_own_parser_reads_every_schema(msgtype):
    proc = subprocess.run(['node', '-e', PARSE_JS, str(ROSMSG)], input=message_definition(
        msgtype), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == 'parsed', proc.stderr


def test_existing_path_refused_and_untouched(tmp_path):
    bag = tmp_path / 'taken'
    bag.mkdir()
    (bag / 'keep.txt').write_text('precious')
    with pytest.raises(BagError, match='exists already, not overwriting'):
        BagWriter(bag).open()
    assert (bag / 'keep.txt').read_text() == 'precious' and len(list(bag.iterdir())) == 1
    blocker = tmp_path / 'file'
    blocker.write_text('')
    with pytest.raises(BagError, match='cannot create bag directory'):
        BagWriter(blocker / 'bag').open()


@pytest.mark.parametrize('split', [{'max_bag_size_bytes': 20_000},
                                   {'max_bag_duration_s': 0.7}])
def test_split_loses_nothing(tmp_path, split):
    bag = tmp_path / 'split'
    n = 5000
    with BagWriter(bag, chunk_size_bytes=2048, **split) as w:
        w.add_topic('/voltage', FLOAT64, message_definition(FLOAT64))
        w.add_metadata('provenance', {'who': 'test'})
        write_numbers(w, '/voltage', np.arange(n, dtype=float))
    files = sorted(bag.glob('*.mcap'))
    assert len(files) >= 3
    per_file = [[m.data for _, m in mcap_messages(f)['/voltage']] for f in files]
    assert sum(per_file, []) == list(range(n))  # each once, in order, across the splits
    if 'max_bag_size_bytes' in split:
        assert all(f.stat().st_size <= 20_000 + 4096 for f in files[:-1])
    assert [m.data for _, m in rosbags_messages(bag)['/voltage']] == list(range(n))
    for f in files:
        with open(f, 'rb') as stream:
            assert 'provenance' in {r.name for r in make_reader(stream).iter_metadata()}


def test_killed_writer_leaves_recoverable_chunks(tmp_path):
    bag = tmp_path / 'killed'
    w = BagWriter(bag, chunk_size_bytes=1 << 30)
    w.open()
    w.add_topic('/voltage', FLOAT64, message_definition(FLOAT64))
    write_numbers(w, '/voltage', range(300))
    w.flush()  # what a flush interval guarantees
    write_numbers(w, '/voltage', range(300, 350), t0=T0 + 300_000_000)
    snapshot = tmp_path / 'snapshot'  # the directory as a SIGKILL would leave it
    shutil.copytree(bag, snapshot)
    w.close()
    meta = yaml.safe_load((snapshot / 'metadata.yaml').read_text())
    assert meta['rosbag2_bagfile_information']['message_count'] == 300
    counts = recover_bag(snapshot, tmp_path / 'recovered').counts
    assert counts == {'/voltage': 300}
    values = [m.data for _, m in rosbags_messages(tmp_path / 'recovered')['/voltage']]
    assert values == list(range(300))
    with pytest.raises(BagError, match='exists already'):
        recover_bag(snapshot, tmp_path / 'recovered')


@pytest.mark.parametrize('cut', range(1, 40, 3))
def test_recovery_of_a_file_cut_anywhere_in_its_last_record(tmp_path, cut):
    """A full disk stops a write at any byte: every complete chunk before it comes back."""
    bag = tmp_path / 'cut'
    with BagWriter(bag, chunk_size_bytes=2000, compression='none') as w:
        w.add_topic('/voltage', FLOAT64, message_definition(FLOAT64))
        write_numbers(w, '/voltage', range(400))
    data = (bag / 'cut_0.mcap').read_bytes()
    with open(bag / 'cut_0.mcap', 'rb') as f:
        last_chunk = max(c.chunk_start_offset for c in make_reader(f).get_summary().chunk_indexes)
    (bag / 'cut_0.mcap').write_bytes(data[:last_chunk + cut])  # cut inside the last chunk
    counts = recover_bag(bag, tmp_path / 'recovered').counts
    values = [m.data for _, m in rosbags_messages(tmp_path / 'recovered')['/voltage']]
    assert values == [float(i) for i in range(counts['/voltage'])] and len(values) > 300


def test_read_topic_errors(tmp_path):
    bag = tmp_path / 'b'
    with BagWriter(bag) as w:
        w.add_topic('/v', FLOAT64, message_definition(FLOAT64))
        write_numbers(w, '/v', [1.0])
        with pytest.raises(BagError, match='was not added'):
            w.write('/other', cdr_float64(1.0), T0)
    with pytest.raises(BagError, match='no messages on /missing'):
        read_topic(bag, 'missing')
    with pytest.raises(BagError, match='compression must be one of'):
        BagWriter(tmp_path / 'c', compression='gzip')


class StalledDisk(BagWriter):
    """A BagWriter whose flushes wait until released, like a slow disk."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.release = threading.Event()
        self.flushing = threading.Event()

    def flush(self) -> None:
        self.flushing.set()
        assert self.release.wait(timeout=30.0)
        super().flush()


def test_background_writer_keeps_taking_messages_while_the_disk_stalls(tmp_path):
    writer = StalledDisk(tmp_path / 'stalled')
    writer.open()
    bag = BackgroundWriter(writer, flush_interval_s=1e-6)
    bag.add_topic('/voltage', FLOAT64, message_definition(FLOAT64), RELIABLE_VOLATILE)
    bag.write('/voltage', cdr_float64(-1.0), T0)
    assert writer.flushing.wait(timeout=30.0)  # the writing thread is stuck in a flush
    write_numbers(bag, '/voltage', range(5000), t0=T0 + 1)  # the caller is not held up
    assert writer.counts == {'/voltage': 1}
    writer.release.set()
    bag.close()
    assert bag.error is None
    values = [m.data for _, m in rosbags_messages(tmp_path / 'stalled')['/voltage']]
    assert values == [-1.0] + list(range(5000))


def test_background_writer_stops_at_the_first_error_and_keeps_what_came_before(tmp_path):
    writer = BagWriter(tmp_path / 'error')
    writer.open()
    bag = BackgroundWriter(writer)
    bag.add_topic('/voltage', FLOAT64, message_definition(FLOAT64))
    write_numbers(bag, '/voltage', range(100))
    bag.write('/unknown', cdr_float64(0.0), T0 + 10**9)  # never added: BagError
    write_numbers(bag, '/voltage', range(100, 200), t0=T0 + 2 * 10**9)
    bag.close()
    assert isinstance(bag.error, BagError) and 'was not added' in str(bag.error)
    values = [m.data for _, m in rosbags_messages(tmp_path / 'error')['/voltage']]
    assert values == list(range(100))


def recover_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'piezo_ros.cli.bag_recover', *map(str, args)],
                          capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize('source, reason', [
    ('missing', 'does not exist'), ('not_mcap', 'is not an MCAP file'),
    ('empty_dir', 'holds no MCAP file to recover'), ('empty_file', 'no MCAP file'),
    ('dir_of_garbage', 'holds no MCAP file to recover (b_0.mcap: not MCAP, not even its '
                       'first bytes)')])
def test_recover_refuses_a_source_with_nothing_to_recover_and_creates_nothing(tmp_path, source,
                                                                              reason):
    src = tmp_path / source
    if source == 'not_mcap':
        src.write_text('timestamp,voltage\n0,1\n')
    elif source in ('empty_dir', 'dir_of_garbage'):
        src.mkdir()
        if source == 'dir_of_garbage':  # piezo_report sends its user here
            (src / 'b_0.mcap').write_bytes(bytes(range(200)))
    elif source == 'empty_file':
        src.write_bytes(b'')
    proc = recover_cli(src, tmp_path / 'out')
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert proc.stderr.count('\n') == 1 and str(src) in proc.stderr and reason in proc.stderr
    assert 'Traceback' not in proc.stderr
    assert not (tmp_path / 'out').exists()


def chunked_bag(path: Path, compression: str) -> list[int]:
    """400 numbers in chunks of about 20 messages; returns the chunks' start offsets."""
    with BagWriter(path, chunk_size_bytes=600, compression=compression) as w:
        w.add_topic('/voltage', FLOAT64, message_definition(FLOAT64))
        write_numbers(w, '/voltage', [1234.0 + i for i in range(400)])
    with open(path / f'{path.name}_0.mcap', 'rb') as f:
        return sorted(c.chunk_start_offset for c in make_reader(f).get_summary().chunk_indexes)


@pytest.mark.parametrize('compression', ['none', 'zstd'])
def test_a_flipped_byte_is_caught_by_crc_and_recovery_skips_only_that_chunk(tmp_path,
                                                                            compression):
    bag = tmp_path / 'flip'
    chunks = chunked_bag(bag, compression)
    file = bag / 'flip_0.mcap'
    data = bytearray(file.read_bytes())
    data[chunks[5] + 120] ^= 0x40  # inside the sixth chunk's records
    file.write_bytes(bytes(data))
    with pytest.raises(BagError, match=f'run piezo_bag_recover {bag} <new bag> to keep'):
        read_topic(bag, 'voltage')  # never a silently wrong value
    proc = recover_cli(bag, tmp_path / 'recovered')
    assert proc.returncode == 0, proc.stderr
    assert 'damaged chunk(s) skipped' in proc.stdout and 'left out' in proc.stderr
    values = [m.data for _, m in rosbags_messages(tmp_path / 'recovered')['/voltage']]
    assert 300 < len(values) < 400
    assert set(values) <= {1234.0 + i for i in range(400)}  # only true values
    assert values == sorted(values)


def test_a_file_that_is_no_mcap_is_not_sent_to_recovery(tmp_path):
    """Recovery finds nothing in it (the test above), so the readers do not send the user
    there."""
    bag = tmp_path / 'odd'
    chunked_bag(bag, 'none')
    (bag / 'odd_0.mcap').write_bytes(b'timestamp,voltage\n0,1\n')
    with pytest.raises(BagError, match=r'odd_0.mcap is not an MCAP file \(not even its first '
                                       r'bytes\): nothing in it to read or recover') as caught:
        read_topic(bag, 'voltage')
    assert 'piezo_bag_recover' not in str(caught.value)


@pytest.mark.parametrize('damage', ['garbage', 'scalar', 'missing', 'outside'])
def test_damaged_metadata_does_not_block_recovery(tmp_path, damage):
    bag = tmp_path / 'meta'
    chunked_bag(bag, 'zstd')
    meta = bag / 'metadata.yaml'
    if damage == 'garbage':
        meta.write_bytes(b'\x00\xff{[: not yaml')
    elif damage == 'scalar':
        meta.write_text('42\n')
    elif damage == 'missing':
        meta.unlink()
    else:
        info = yaml.safe_load(meta.read_text())
        info['rosbag2_bagfile_information']['relative_file_paths'] = ['../../etc/passwd']
        meta.write_text(yaml.safe_dump(info))
        with pytest.raises(BagError, match='outside'):
            bag_files(bag)
    assert recover_bag(bag, tmp_path / 'recovered').counts == {'/voltage': 400}


def test_copy_filter_admits_the_first_copy_from_either_reader_and_forgets_old_keys():
    from piezo_ros.core.bag.copies import CopyFilter
    f = CopyFilter(window=3)
    assert f.admit('reliable', 1) and not f.admit('best effort', 1)  # reliable first
    assert f.admit('best effort', 2) and not f.admit('reliable', 2)  # or the other way
    assert f.admit('reliable', 3) and f.admit('reliable', 3)  # one reader's: two messages
    for key in (4, 5, 6, 7):  # a best-effort publisher's only copies
        assert f.admit('best effort', key)
    assert f.admit('reliable', 4)  # left the window: taken as new, memory stays bounded
    assert f.refused == 2
