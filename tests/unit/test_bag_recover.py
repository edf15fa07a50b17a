"""A writer killed with SIGKILL, truncated files, damaged chunks: recover_bag keeps every message
of every complete, intact chunk, and the result is a valid bag for rosbags and for open_bag."""
import os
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

from wpmec_sim.bag import BagError, BagWriter, default_qos_profile, open_bag, recover_bag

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
