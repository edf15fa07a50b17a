"""Continuing the bag of a killed writer as a rosbag2 split (resume_bag): the unfinished file is
rebuilt in place, the next file is written next to it, metadata.yaml lists every file with summed
counts, and open_bag, rosbags and mcap_ros2 read it all; finished and foreign bags are refused."""
import os

import pytest
from mcap_ros2.reader import read_ros2_messages
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as RosbagsReader
from std_msgs.msg import String

from wpmec_sim.bag import BagError, BagWriter, default_qos_profile, open_bag
from wpmec_sim.bag.resume import digest, resume_bag

T0 = 1_700_000_000_000_000_000
TOPICS = ('/a', '/b')


def msg(i: int) -> bytes:
    return serialize_message(String(data=f'message {i:05d} ' + 'x' * 40))


def killed_writer(bag, first: int, n: int, *, writer=None) -> BagWriter:
    """Write messages first..first+n-1 (alternating topics), then abandon the writer as a
    SIGKILL would: completed chunks are in the file, the chunk in progress is not."""
    w = writer or BagWriter(bag, chunk_size=1024, custom_data={'run': 'x'})
    for t in TOPICS:
        w.add_topic(t, 'std_msgs/msg/String', [default_qos_profile(durability='transient_local')])
    for i in range(first, first + n):
        w.write(TOPICS[i % 2], msg(i), T0 + i)
    return w


def on_disk(w: BagWriter) -> int:
    return w.flushed_message_count


def test_resume_after_kill_is_one_split_bag_for_every_reader(tmp_path):
    bag = tmp_path / 'bag'
    w0 = killed_writer(bag, 0, 200)
    kept0 = on_disk(w0)
    assert 0 < kept0 < 200 and w0.pending_message_count > 0
    r = resume_bag(bag, chunk_size=1024, history={'/a': 30, '/b': 30})
    assert r.resumed and [n for n, _ in r.recovered] == ['bag_0.mcap']
    assert r.recovered[0][1].message_count == kept0
    assert r.writer.file_name == 'bag_1.mcap' and r.writer.custom_data == {'run': 'x'}
    # The digests of the last 30 messages per topic in the earlier file, no more.
    assert sum(r.seen['/a'].values()) == 30 and sum(r.seen['/b'].values()) == 30
    assert digest(msg(kept0 - 1)) in r.seen[TOPICS[(kept0 - 1) % 2]]
    assert digest(msg(0)) not in r.seen['/a']
    # The second writer records the rest (what the first lost included).
    w1 = killed_writer(bag, kept0, 300 - kept0, writer=r.writer)
    w1.close()
    assert not (bag / 'bag_0.mcap.orig').exists()

    b = open_bag(bag)
    assert [p.name for p in b.files] == ['bag_0.mcap', 'bag_1.mcap']
    assert b.message_count == 300 and {t.name: t.count for t in b.topics} == {'/a': 150, '/b': 150}
    got = sorted(m.data for m in b.messages())
    assert got == sorted(msg(i) for i in range(300))
    md = b.metadata
    assert md['relative_file_paths'] == ['bag_0.mcap', 'bag_1.mcap']
    assert [f['message_count'] for f in md['files']] == [kept0, 300 - kept0]
    assert md['starting_time']['nanoseconds_since_epoch'] == T0
    assert md['duration']['nanoseconds'] == 299
    with RosbagsReader(bag) as rr:
        assert rr.message_count == 300
        assert {c.topic: c.msgcount for c in rr.connections} == {'/a': 150, '/b': 150}
        assert sorted(bytes(d) for _, _, d in rr.messages()) == got
    with AnyReader([bag]) as ar:
        texts = [ar.deserialize(d, c.msgtype).data for c, _, d in ar.messages()]
    assert len(texts) == 300
    n = sum(len(list(read_ros2_messages(str(bag / f)))) for f in ('bag_0.mcap', 'bag_1.mcap'))
    assert n == 300


def test_killed_twice_then_closed(tmp_path):
    bag = tmp_path / 'bag'
    killed_writer(bag, 0, 100)
    r1 = resume_bag(bag, chunk_size=1024)
    killed_writer(bag, 1000, 100, writer=r1.writer)       # killed again, in bag_1.mcap
    r2 = resume_bag(bag, chunk_size=1024)
    assert [n for n, _ in r2.recovered] == ['bag_1.mcap'] and r2.writer.file_name == 'bag_2.mcap'
    r2.writer.close()
    b = open_bag(bag)
    assert [p.name for p in b.files] == ['bag_0.mcap', 'bag_1.mcap', 'bag_2.mcap']
    assert b.message_count == sum(f['message_count'] for f in b.metadata['files'])
    with RosbagsReader(bag) as rr:
        assert rr.message_count == b.message_count


def test_stale_metadata_is_replaced(tmp_path):
    bag = tmp_path / 'bag'
    killed_writer(bag, 0, 100)
    r1 = resume_bag(bag, chunk_size=1024)
    killed_writer(bag, 500, 10, writer=r1.writer).close()   # metadata.yaml: bag_0 + bag_1
    os.rename(bag / 'metadata.yaml', tmp_path / 'md.yaml')
    w = BagWriter(bag, file_name='bag_2.mcap', prior_files=r1.prior_files)  # killed at once
    w.add_topic('/a', 'std_msgs/msg/String')
    os.rename(tmp_path / 'md.yaml', bag / 'metadata.yaml')   # lists bag_0, bag_1 only: stale
    r2 = resume_bag(bag, chunk_size=1024)
    assert 'bag_2.mcap' in r2.removed and 'metadata.yaml' in r2.removed   # empty file dropped
    assert r2.writer.file_name == 'bag_3.mcap'
    r2.writer.close()
    assert [p.name for p in open_bag(bag).files] == ['bag_0.mcap', 'bag_1.mcap', 'bag_3.mcap']


def test_finished_bag_is_refused_unchanged(tmp_path):
    bag = tmp_path / 'bag'
    with BagWriter(bag) as w:
        w.add_topic('/a', 'std_msgs/msg/String')
        w.write('/a', msg(1), T0)
    before = sorted(p.name for p in bag.iterdir())
    with pytest.raises(BagError, match='already exists.*closed cleanly'):
        resume_bag(bag)
    assert sorted(p.name for p in bag.iterdir()) == before


def test_new_directory_is_a_new_bag(tmp_path):
    r = resume_bag(tmp_path / 'new')
    assert not r.resumed and r.writer.file_name == 'new_0.mcap'
    r.writer.close()


@pytest.mark.parametrize('content, match', [
    (b'not an mcap at all', 'not an MCAP file'),
    (b'\x89MCAP0\r\n' + bytes(range(256)) * 40, 'damaged beyond recovery'),
])
def test_damaged_beyond_recovery_is_refused_unchanged(tmp_path, content, match):
    bag = tmp_path / 'bag'
    bag.mkdir()
    (bag / 'bag_0.mcap').write_bytes(content)
    with pytest.raises(BagError, match=match) as e:
        resume_bag(bag)
    assert 'bag_0.mcap' in str(e.value)
    assert sorted(p.name for p in bag.iterdir()) == ['bag_0.mcap']
    assert (bag / 'bag_0.mcap').read_bytes() == content


def test_foreign_content_is_refused(tmp_path):
    bag = tmp_path / 'bag'
    killed_writer(bag, 0, 50)
    (bag / 'notes.txt').write_text('mine')
    with pytest.raises(BagError, match='notes.txt'):
        resume_bag(bag)
    (bag / 'notes.txt').unlink()
    (bag / 'other_0.mcap').write_bytes(b'')
    with pytest.raises(BagError, match='other_0.mcap is not a file of it'):
        resume_bag(bag)


def test_a_resume_killed_while_rebuilding_is_finished_by_the_next(tmp_path):
    bag = tmp_path / 'bag'
    w = killed_writer(bag, 0, 200)
    kept = on_disk(w)
    os.replace(bag / 'bag_0.mcap', bag / 'bag_0.mcap.orig')   # killed between the two renames
    r = resume_bag(bag, chunk_size=1024)
    assert r.prior_files[0].message_count == kept and not list(bag.glob('*.orig'))
    r.writer.close()
    assert open_bag(bag).message_count == kept
