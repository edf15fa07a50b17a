"""A writer killed with SIGKILL, truncated files, damaged chunks: recover_bag keeps every message
of every complete, intact chunk, and the result is a valid bag for rosbags and for open_bag."""
import os
import shutil
import signal
import subprocess
import sys
import textwrap

import pytest
from mcap.reader import make_reader
from mcap.stream_reader import breakup_chunk
from mcap.records import Chunk, Message
from mcap.data_stream import ReadDataStream
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as RosbagsReader
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

from wpmec_sim.bag import (BagError, BagWriter, default_qos_profile, open_bag, recover_bag,
                           type_hash)

T0 = 1_700_000_000_000_000_000

CHILD = textwrap.dedent('''
    import sys, time
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String
    from sensor_msgs.msg import PointCloud2
    from wpmec_sim.bag import BagWriter, default_qos_profile
    bag, chunks = sys.argv[1], int(sys.argv[2])
    T0 = T0_VALUE
    w = BagWriter(bag, chunk_size=2048, fsync=True, custom_data={"run": "killed"})
    w.add_topic("/chatter", "std_msgs/msg/String", [default_qos_profile()])
    w.add_topic("/cloud", "sensor_msgs/msg/PointCloud2", [default_qos_profile()])
    i, done = 0, 0
    def put(i):
        w.write("/chatter", serialize_message(String(data=f"msg {i}")), T0 + 2 * i)
        w.write("/cloud", serialize_message(PointCloud2(width=i, data=bytes(i % 50))),
                T0 + 2 * i + 1)
    while True:
        before = w.flushed_message_count
        put(i); i += 1
        if w.flushed_message_count != before:
            done += 1
            if done == chunks:
                break
    # a few more that stay in the unfinished chunk
    for _ in range(3):
        put(i); i += 1
    assert w.pending_message_count > 0
    print("READY", w.flushed_message_count, w.message_count, flush=True)
    time.sleep(60)
'''.replace('T0_VALUE', str(T0)))


def expected(k):
    """The k-th message the child writes (chatter and cloud alternate)."""
    i, cloud = divmod(k, 2)
    if cloud:
        return '/cloud', PointCloud2(width=i, data=bytes(i % 50)), T0 + 2 * i + 1
    return '/chatter', String(data=f'msg {i}'), T0 + 2 * i


def test_sigkilled_writer_is_recovered(tmp_path):
    bag = tmp_path / 'killed'
    proc = subprocess.Popen([sys.executable, '-c', CHILD, str(bag), '4'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline().split()
        assert line and line[0] == 'READY', proc.stderr.read()
        flushed, total = int(line[1]), int(line[2])
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert 0 < flushed < total

    # The killed bag: no metadata.yaml, MCAP without summary -> clear errors naming recover.
    with pytest.raises(BagError, match='recover'):
        open_bag(bag)
    with pytest.raises(BagError, match='truncated.*recover'):
        open_bag(bag / 'killed_0.mcap')

    report = recover_bag(bag)
    assert report.message_count == flushed
    assert report.chunks_recovered == 4 and report.chunks_damaged == 0
    assert report.messages_per_topic == {'/chatter': flushed // 2 + flushed % 2,
                                         '/cloud': flushed // 2}
    assert report.bytes_discarded == 0  # the unfinished chunk never reached the file
    assert not report.source_complete
    assert (bag / 'killed_0.mcap.orig').exists()

    b = open_bag(bag)
    assert b.custom_data == {'run': 'killed'}
    got = list(b.messages())
    assert len(got) == flushed
    types = {'/chatter': String, '/cloud': PointCloud2}
    for k, m in enumerate(got):
        topic, msg, t = expected(k)
        assert (m.topic, m.log_time_ns) == (topic, t)
        assert deserialize_message(m.data, types[topic]) == msg

    with RosbagsReader(bag) as r:
        assert r.message_count == flushed
        assert sum(1 for _ in r.messages()) == flushed
    with AnyReader([bag]) as r:
        assert sum(1 for c, _, d in r.messages() if r.deserialize(d, c.msgtype)) == flushed


def _write(bag, n=300, compression='zstd'):
    with BagWriter(bag, chunk_size=1500, compression=compression,
                   custom_data={'k': 'v'}) as w:
        w.add_topic('/chatter', 'std_msgs/msg/String', [default_qos_profile()])
        for i in range(n):
            w.write('/chatter', serialize_message(String(data=f'message number {i}')), T0 + i)


def _chunks(mcap_path):
    """[(start, end_offset, [log_times])] of every chunk, via the mcap library."""
    out = []
    with open(mcap_path, 'rb') as f:
        for ci in make_reader(f).get_summary().chunk_indexes:
            f.seek(ci.chunk_start_offset + 9)
            chunk = Chunk.read(ReadDataStream(f))
            times = [r.log_time for r in breakup_chunk(chunk) if isinstance(r, Message)]
            out.append((ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length, times))
    return out


@pytest.mark.parametrize('compression', ['zstd', 'none'])
def test_truncated_file_keeps_complete_chunks(tmp_path, compression):
    bag = tmp_path / 'trunc'
    _write(bag, compression=compression)
    mcap = bag / 'trunc_0.mcap'
    chunks = _chunks(mcap)
    assert len(chunks) >= 6
    size = mcap.stat().st_size
    for cut in (chunks[3][0] + 20, chunks[5][1] + 3, chunks[2][1]):
        src = tmp_path / f'src_{cut}'
        src.mkdir()
        (src / 'src_0.mcap').write_bytes(mcap.read_bytes()[:cut])
        with pytest.raises(BagError, match='truncated'):
            open_bag(src / 'src_0.mcap')
        out = tmp_path / f'out_{cut}'
        report = recover_bag(src, out)
        keep = [t for start, end, times in chunks if end <= cut for t in times]
        assert report.message_count == len(keep)
        assert [m.log_time_ns for m in open_bag(out).messages()] == keep
        assert open_bag(out).custom_data == {'k': 'v'}
        assert 0 <= report.bytes_discarded < size
        with RosbagsReader(out) as r:
            assert sum(1 for _ in r.messages()) == len(keep)


def test_damaged_chunk_is_named_and_skipped(tmp_path):
    bag = tmp_path / 'dmg'
    _write(bag)
    mcap = bag / 'dmg_0.mcap'
    chunks = _chunks(mcap)
    start, end, lost = chunks[2]
    data = bytearray(mcap.read_bytes())
    mid = (start + end) // 2
    data[mid:mid + 4] = bytes(b ^ 0xFF for b in data[mid:mid + 4])
    mcap.write_bytes(bytes(data))

    b = open_bag(bag)  # the summary is intact; the damage shows when the chunk is read
    with pytest.raises(BagError, match=f'chunk at byte offset {start} is damaged'):
        list(b.messages())
    # a time window before the damaged chunk still reads
    assert len(list(b.messages(end_ns=chunks[1][2][-1] + 1))) == \
        len(chunks[0][2]) + len(chunks[1][2])

    report = recover_bag(bag, tmp_path / 'fixed')
    assert report.chunks_damaged == 1
    assert report.message_count == 300 - len(lost)
    assert any(f'byte offset {start}' in p for p in report.problems)
    assert str(report).startswith(f'recovered {300 - len(lost)} messages')
    times = [m.log_time_ns for m in open_bag(tmp_path / 'fixed').messages()]
    assert times == [t for _, _, ts in chunks for t in ts if t not in set(lost)]


def test_recover_complete_bag_is_lossless_and_rejects_non_mcap(tmp_path):
    bag = tmp_path / 'ok'
    _write(bag, n=50)
    report = recover_bag(bag, tmp_path / 'copy')
    assert report.source_complete and report.bytes_discarded == 0 and report.message_count == 50
    assert [m[1:] for m in open_bag(tmp_path / 'copy').messages()] == \
        [m[1:] for m in open_bag(bag).messages()]
    junk = tmp_path / 'junk'
    junk.mkdir()
    (junk / 'junk_0.mcap').write_bytes(os.urandom(500))
    with pytest.raises(BagError, match='not an MCAP'):
        recover_bag(junk)
    with pytest.raises(BagError, match='already exists'):
        recover_bag(bag, tmp_path / 'copy')


def test_flush_makes_everything_recoverable(tmp_path):
    bag = tmp_path / 'fl'
    w = BagWriter(bag, chunk_size=1 << 20)  # large chunks: nothing reaches the file by itself
    w.add_topic('/chatter', 'std_msgs/msg/String', [default_qos_profile()])
    for i in range(25):
        w.write('/chatter', serialize_message(String(data=f'm{i}')), T0 + i)
    assert w.flushed_message_count == 0 and w.pending_message_count == 25
    w.flush()
    assert w.flushed_message_count == 25 and w.pending_message_count == 0
    w.write('/chatter', serialize_message(String(data='lost')), T0 + 99)
    snapshot = tmp_path / 'snap'
    snapshot.mkdir()
    (snapshot / 'snap_0.mcap').write_bytes((bag / 'fl_0.mcap').read_bytes())  # "crash" here
    w.close()
    report = recover_bag(snapshot)
    assert report.message_count == 25 and report.bytes_discarded == 0
    assert [deserialize_message(m.data, String).data for m in open_bag(snapshot).messages()] \
        == [f'm{i}' for i in range(25)]
    assert open_bag(bag).message_count == 26


# -- damage that used to lose everything (issue 15) -------------------------------------------

def _flip(path, pos, mask=0x01):
    data = bytearray(path.read_bytes())
    data[pos] ^= mask
    path.write_bytes(bytes(data))


def _summary_start(mcap_path):
    data = mcap_path.read_bytes()
    return int.from_bytes(data[-8 - 20:-8 - 12], 'little')  # footer: summary_start


def test_flipped_byte_in_first_chunk_data_keeps_every_other_chunk(tmp_path):
    """The only channel and schema records were in the first chunk: the CRC catches the flip,
    the definitions come from the intact summary section instead."""
    bag = tmp_path / 'first'
    _write(bag)
    mcap = bag / 'first_0.mcap'
    chunks = _chunks(mcap)
    start, end, lost = chunks[0]
    _flip(mcap, (start + end) // 2)
    report = recover_bag(bag, tmp_path / 'out')
    keep = [t for _, _, ts in chunks[1:] for t in ts]
    assert report.chunks_damaged == 1 and report.chunks_recovered == len(chunks) - 1
    assert report.message_count == 300 - len(lost) == len(keep)
    assert report.source_complete
    assert any(f'byte offset {start}' in p and 'CRC' in p for p in report.problems)
    assert [m.log_time_ns for m in open_bag(tmp_path / 'out').messages()] == keep
    assert open_bag(tmp_path / 'out').custom_data == {'k': 'v'}


def test_first_chunk_and_summary_damaged_definitions_from_metadata_yaml(tmp_path):
    """Summary section damaged too (its CRC fails): the topics of metadata.yaml (else of the
    file's last rosbag2 record), the schema from the installed message definition."""
    bag = tmp_path / 'both'
    _write(bag)
    mcap = bag / 'both_0.mcap'
    chunks = _chunks(mcap)
    start, end, lost = chunks[0]
    _flip(mcap, (start + end) // 2)
    _flip(mcap, _summary_start(mcap) + 30)
    with pytest.raises(BagError, match='damaged'):
        open_bag(bag)
    report = recover_bag(bag, tmp_path / 'out')
    assert report.message_count == 300 - len(lost)
    assert any('metadata.yaml' in p for p in report.problems)
    out = open_bag(tmp_path / 'out')
    assert [deserialize_message(m.data, String).data for m in out.messages()] == \
        [f'message number {t - T0}' for _, _, ts in chunks[1:] for t in ts]
    assert out.topic('/chatter').qos == [default_qos_profile()]
    assert out.topic('/chatter').hash == type_hash('std_msgs/msg/String') != ''

    # without metadata.yaml: the same topics from the file's last rosbag2 metadata record
    (bag / 'metadata.yaml').unlink()
    report = recover_bag(bag, tmp_path / 'out2')
    assert report.message_count == 300 - len(lost)
    assert any('rosbag2 metadata record' in p for p in report.problems)


@pytest.mark.parametrize('byte', [1, 2, 8])   # length field: low, second, high byte
def test_flipped_byte_in_first_chunk_length_read_by_chunk_index(tmp_path, byte):
    bag = tmp_path / 'len'
    _write(bag)
    mcap = bag / 'len_0.mcap'
    chunks = _chunks(mcap)
    start = chunks[0][0]
    _flip(mcap, start + byte, 0x10)
    report = recover_bag(bag, tmp_path / 'out')
    # the chunk's own content is intact (CRC): read with the chunk index's length
    assert report.message_count == 300 and report.chunks_recovered == len(chunks)
    assert report.source_complete
    assert any(f'byte offset {start}' in p and 'chunk index' in p for p in report.problems)
    assert [m.log_time_ns for m in open_bag(tmp_path / 'out').messages()] == \
        [t for _, _, ts in chunks for t in ts]


def test_damaged_record_between_chunks_resumes_at_the_next_chunk(tmp_path):
    """Without the chunk index a record with a damaged length ends the scan; with it, the
    message index records after a chunk are skipped by the index's length, and a damaged
    record elsewhere (here the rosbag2 record before the first chunk) up to the next chunk."""
    bag = tmp_path / 'mid'
    _write(bag)
    mcap = bag / 'mid_0.mcap'
    chunks = _chunks(mcap)
    _flip(mcap, chunks[1][1] + 8, 0x40)   # high length byte of the message index after chunk 1
    report = recover_bag(bag, tmp_path / 'out')
    assert report.message_count == 300 and report.chunks_recovered == len(chunks)

    bag2 = tmp_path / 'head'
    _write(bag2)
    mcap2 = bag2 / 'head_0.mcap'
    data = mcap2.read_bytes()
    first_chunk = _chunks(mcap2)[0][0]
    header_end = 8 + 9 + int.from_bytes(data[9:17], 'little')
    assert data[header_end] == 0x0C            # the rosbag2 metadata record written at open
    _flip(mcap2, header_end + 8, 0x40)
    report = recover_bag(bag2, tmp_path / 'out2')
    assert report.message_count == 300
    assert any(f'skipped to the next chunk at byte {first_chunk}' in p
               for p in report.problems)
    assert open_bag(tmp_path / 'out2').custom_data == {'k': 'v'}   # from the closing record


def test_nothing_recovered_is_an_error(tmp_path):
    """A foreign MCAP (JSON messages) or one whose every chunk is damaged: BagError naming why,
    no output bag, the source untouched."""
    from mcap.writer import Writer
    foreign = tmp_path / 'json'
    foreign.mkdir()
    with open(foreign / 'json_0.mcap', 'wb') as f:
        w = Writer(f)
        w.start(profile='', library='test')
        sid = w.register_schema('Point', 'jsonschema', b'{"type": "object"}')
        cid = w.register_channel('/points', 'json', sid)
        for i in range(20):
            w.add_message(cid, T0 + i, b'{"x": %d}' % i, T0 + i)
        w.finish()
    before = (foreign / 'json_0.mcap').read_bytes()
    with pytest.raises(BagError, match="no message recovered.*'json' is not cdr"):
        recover_bag(foreign)
    assert sorted(p.name for p in foreign.iterdir()) == ['json_0.mcap']
    assert (foreign / 'json_0.mcap').read_bytes() == before
    with pytest.raises(BagError, match='no message recovered'):
        recover_bag(foreign, tmp_path / 'json_out')
    assert not (tmp_path / 'json_out').exists()

    bag = tmp_path / 'all'
    _write(bag, n=40)
    mcap = bag / 'all_0.mcap'
    for start, end, _ in _chunks(mcap):
        _flip(mcap, (start + end) // 2)
    with pytest.raises(BagError, match='no message recovered.*damaged'):
        recover_bag(bag, tmp_path / 'all_out')


def test_one_flipped_byte_anywhere_loses_at_most_one_chunk(tmp_path):
    """Flip one byte anywhere in a closed bag: recover either says it is not an MCAP (the magic)
    or keeps every message of every chunk but at most one, each exactly as written."""
    import random
    bag = tmp_path / 'fz'
    _write(bag, n=200)
    mcap = bag / 'fz_0.mcap'
    data = mcap.read_bytes()
    chunks = _chunks(mcap)
    biggest = max(len(ts) for _, _, ts in chunks)
    good = {m.log_time_ns: bytes(m.data) for m in open_bag(bag).messages()}
    rng = random.Random(15)
    src = tmp_path / 'src'
    for k, pos in enumerate(sorted(rng.sample(range(len(data)), 100))):
        if src.exists():
            shutil.rmtree(src)
        shutil.copytree(bag, src)
        bad = bytearray(data)
        bad[pos] ^= 1 << rng.randrange(8)
        (src / 'fz_0.mcap').write_bytes(bytes(bad))
        out = tmp_path / f'out{k}'
        try:
            report = recover_bag(src, out)
        except BagError as exc:
            assert pos < 8 and 'not an MCAP' in str(exc), (pos, exc)
            continue
        got = [(m.log_time_ns, bytes(m.data)) for m in open_bag(out).messages()]
        assert all(good.get(t) == d for t, d in got), pos
        assert report.message_count == len(got) >= 200 - biggest, (pos, report)
        shutil.rmtree(out)
