"""Bad inputs give BagError (a ValueError) with a message naming the problem, never a traceback
from somewhere else."""
import os
import random
import shutil

import pytest
import yaml
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from wpmec_sim.bag import BagError, BagWriter, default_qos_profile, open_bag


@pytest.fixture(scope='module')
def good_bag(tmp_path_factory):
    bag = tmp_path_factory.mktemp('src') / 'good'
    with BagWriter(bag, chunk_size=600) as w:
        w.add_topic('/chatter', 'std_msgs/msg/String', [default_qos_profile()])
        w.add_topic('/other', 'std_msgs/msg/String', [default_qos_profile(depth=1)])
        for i in range(60):
            w.write('/chatter' if i % 3 else '/other',
                    serialize_message(String(data=f'payload {i}')), 1000 + i)
    return bag


def copy(good_bag, tmp_path, name='b'):
    dst = tmp_path / name
    shutil.copytree(good_bag, dst)
    (dst / 'good_0.mcap').rename(dst / f'{name}_0.mcap')
    md = (dst / 'metadata.yaml').read_text().replace('good_0.mcap', f'{name}_0.mcap')
    (dst / 'metadata.yaml').write_text(md)
    return dst


def edit_metadata(bag, fn):
    doc = yaml.safe_load((bag / 'metadata.yaml').read_text())
    fn(doc['rosbag2_bagfile_information'])
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(doc))


def test_bag_error_is_value_error():
    assert issubclass(BagError, ValueError)


def test_paths(tmp_path, good_bag):
    with pytest.raises(BagError, match='no such bag'):
        open_bag(tmp_path / 'missing')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match='not a rosbag2 bag directory'):
        open_bag(tmp_path / 'empty')
    b = copy(good_bag, tmp_path)
    (b / 'metadata.yaml').unlink()
    with pytest.raises(BagError, match='no metadata.yaml.*recover'):
        open_bag(b)


def test_metadata_not_yaml_or_foreign(tmp_path, good_bag):
    b = copy(good_bag, tmp_path)
    (b / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed\n  - : :')
    with pytest.raises(BagError, match='not valid YAML'):
        open_bag(b)
    (b / 'metadata.yaml').write_text('simulator:\n  ros__parameters:\n    n_ues: 8\n')
    with pytest.raises(BagError, match='not a rosbag2 metadata file.*simulator'):
        open_bag(b)
    (b / 'metadata.yaml').write_bytes(b'\xff\xfe\x00binary')
    with pytest.raises(BagError, match='metadata'):
        open_bag(b)


@pytest.mark.parametrize('edit, pattern', [
    (lambda m: m.update(version=8), 'version 8 is not supported'),
    (lambda m: m.update(storage_identifier='sqlite3'), "storage_identifier is 'sqlite3'"),
    (lambda m: m.update(compression_mode='FILE', compression_format='zstd'), 'compression'),
    (lambda m: m.update(message_count=61), 'counts in metadata do not match'),
    (lambda m: m['topics_with_message_count'][0].update(message_count=3), 'do not match'),
    (lambda m: m['files'][0].update(message_count=59), 'counts do not match'),
    (lambda m: m['topics_with_message_count'][0]['topic_metadata'].update(
        type='std_msgs/msg/Int32'), 'MCAP schema'),
    (lambda m: m['topics_with_message_count'][0]['topic_metadata'][
        'offered_qos_profiles'][0].update(durability='transient_local'),
     'offered_qos_profiles differ'),
    (lambda m: m['topics_with_message_count'].pop(0), 'not in metadata.yaml|do not match'),
    (lambda m: m.pop('relative_file_paths'), 'missing key'),
    (lambda m: m.update(relative_file_paths=['gone_0.mcap']), "'gone_0.mcap'.*missing"),
])
def test_metadata_inconsistent(tmp_path, good_bag, edit, pattern):
    b = copy(good_bag, tmp_path)
    edit_metadata(b, edit)
    with pytest.raises(BagError, match=pattern):
        open_bag(b)


def test_not_mcap_truncated_damaged(tmp_path, good_bag):
    b = copy(good_bag, tmp_path)
    mcap = b / 'b_0.mcap'
    data = mcap.read_bytes()
    mcap.write_bytes(os.urandom(len(data)))
    with pytest.raises(BagError, match='not an MCAP file'):
        open_bag(b)
    mcap.write_bytes(b'')
    with pytest.raises(BagError, match='not an MCAP file'):
        open_bag(b)
    mcap.write_bytes(data[:len(data) // 2])
    with pytest.raises(BagError, match=r'truncated.*wpmec bag recover'):
        open_bag(b)
    # the summary section (schemas, channels, indexes) damaged: caught by the footer CRC
    bad = bytearray(data)
    bad[-60] ^= 0x55
    mcap.write_bytes(bytes(bad))
    with pytest.raises(BagError, match='damaged'):
        open_bag(b)
    random_file = tmp_path / 'random.mcap'
    random_file.write_bytes(os.urandom(4096))
    with pytest.raises(BagError, match='not an MCAP file'):
        open_bag(random_file)
    text_file = tmp_path / 'notes.txt'
    text_file.write_text('hello')
    with pytest.raises(BagError, match='not an MCAP file'):
        open_bag(text_file)


def test_metadata_with_a_python_tag_runs_nothing(tmp_path, good_bag):
    """A metadata.yaml that would run code if loaded unsafely: refused, the code not run."""
    b = copy(good_bag, tmp_path)
    marker = tmp_path / 'pwned'
    text = (b / 'metadata.yaml').read_text()
    for evil in (f'!!python/object/apply:os.system ["touch {marker}"]',
                 f'!!python/object/apply:pathlib.Path.touch [!!python/object/apply:pathlib.Path '
                 f'["{marker}"]]'):
        (b / 'metadata.yaml').write_text(text.replace('version: 9', f'version: {evil}', 1))
        with pytest.raises(BagError, match='metadata.yaml.*not valid YAML'):
            open_bag(b)
        assert not marker.exists()


def _contents(bag):
    return [(m.topic, bytes(m.data), m.log_time_ns) for m in open_bag(bag).messages()]


def test_fuzz_only_bag_errors(tmp_path, good_bag):
    """Flip bytes anywhere / cut anywhere: either it reads, exactly what was written, or
    BagError; nothing else (no silently damaged message)."""
    b = copy(good_bag, tmp_path)
    mcap = b / 'b_0.mcap'
    data = mcap.read_bytes()
    good = _contents(b)
    rng = random.Random(7)
    outcomes = {'ok': 0, 'error': 0}
    positions = [rng.randrange(len(data)) for _ in range(250)]
    for pos in positions:
        bad = bytearray(data)
        bad[pos] ^= 1 << rng.randrange(8)
        mcap.write_bytes(bytes(bad))
        try:
            got = _contents(b)
            outcomes['ok'] += 1
            assert got == good, pos
        except BagError as exc:
            assert str(exc)
            outcomes['error'] += 1
    for cut in [rng.randrange(len(data)) for _ in range(60)]:
        mcap.write_bytes(data[:cut])
        with pytest.raises(BagError):
            list(open_bag(b).messages())
    assert outcomes['error'] > 0 and outcomes['ok'] > 0


def test_a_damaged_chunk_is_refused_whichever_topics_are_read(tmp_path):
    from mcap.reader import make_reader
    bag = tmp_path / 'split'
    with BagWriter(bag, chunk_size=300, compression='none') as w:
        w.add_topic('/chatter', 'std_msgs/msg/String', [default_qos_profile()])
        w.add_topic('/other', 'std_msgs/msg/String', [default_qos_profile()])
        for i in range(90):   # /chatter, then /other alone, then /chatter: chunks of one topic
            topic = '/other' if 30 <= i < 60 else '/chatter'
            w.write(topic, serialize_message(String(data=f'payload {i:04d}' * 4)), 1000 + i)
    mcap = bag / 'split_0.mcap'
    with mcap.open('rb') as f:
        summary = make_reader(f).get_summary()
    other = next(c.id for c in summary.channels.values() if c.topic == '/other')
    only_other = [c for c in summary.chunk_indexes if set(c.message_index_offsets) == {other}]
    assert only_other, 'the writer put /other into chunks of its own'
    data = bytearray(mcap.read_bytes())
    c = only_other[len(only_other) // 2]
    data[c.chunk_start_offset + c.chunk_length // 2] ^= 0xFF
    mcap.write_bytes(bytes(data))
    # reading /chatter alone never needs that chunk: it is checked all the same
    with pytest.raises(BagError, match='damaged'):
        list(open_bag(bag).messages(topics=['/chatter']))
