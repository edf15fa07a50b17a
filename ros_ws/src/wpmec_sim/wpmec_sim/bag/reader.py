"""Read rosbag2 (Jazzy, version 9, MCAP storage) bags, or a lone .mcap, with checks.

``open_bag`` validates up front (metadata.yaml, every .mcap's magic, footer, summary CRC, counts
and topics against the MCAP summary) and raises :class:`BagError` with a message naming the
problem; ``Bag.messages`` checks each chunk as it reads it (record framing, decompression,
CRC) and raises BagError naming the file and the chunk's byte offset.
"""
from __future__ import annotations

import heapq
import io
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, NamedTuple

import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Channel, Chunk, ChunkIndex, Footer, Header, Metadata, Schema, Statistics
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader
from mcap.summary import Summary

from .metadata import (BagError, bag_metadata, check_metadata, load_yaml, normalize_qos,
                       parse_qos_profiles, topic_entry)

__all__ = ['open_bag', 'Bag', 'TopicInfo', 'BagMessage', 'BagError', 'MCAP_MAGIC']

MCAP_MAGIC = b'\x89MCAP0\r\n'
_FOOTER_LEN = 1 + 8 + 8 + 8 + 4          # opcode, length, summary_start, offset_start, crc
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_METADATA = 0x0C
_REC = struct.Struct('<BQ')
_MSG = struct.Struct('<HIQQ')
_RECOVER_HINT = 'run `wpmec bag recover <bag_dir>` to rebuild a readable bag from it'


class TopicInfo(NamedTuple):
    name: str
    type: str
    count: int
    qos: list          # rosbag2 v9 dicts (see metadata.normalize_qos)
    hash: str          # RIHS01_... or ''


class BagMessage(NamedTuple):
    topic: str
    type_name: str
    data: bytes
    log_time_ns: int


@dataclass
class _McapFile:
    path: Path
    size: int
    header: Header
    summary: Summary
    rosbag2_metadata: dict | None
    chunk_indexes: list = field(default_factory=list)


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(data)
    raise BagError(f'unsupported chunk compression {compression!r}')


def _read_record_at(f: Any, offset: int, size: int) -> tuple[int, bytes]:
    f.seek(offset)
    head = f.read(9)
    if len(head) < 9:
        raise BagError(f'record at byte {offset} is cut off')
    op, length = _REC.unpack(head)
    if offset + 9 + length > size:
        raise BagError(f'record at byte {offset} (opcode {op:#x}, {length} bytes) runs past the '
                       f'end of the file')
    return op, f.read(length)


def _parse_rosbag2_record(body: bytes) -> dict | None:
    md = Metadata.read(ReadDataStream(io.BytesIO(body)))
    text = md.metadata.get('serialized_metadata')
    if not text:
        return None
    try:
        value = load_yaml(text)
    except yaml.YAMLError:
        return None
    return value if isinstance(value, dict) else None


def _open_mcap(path: Path, want_rosbag2_record: bool = True) -> _McapFile:
    """Check magic, footer and summary of one .mcap; read its summary. Raises BagError."""
    try:
        size = path.stat().st_size
        f = open(path, 'rb')
    except OSError as exc:
        raise BagError(f'{path}: cannot open: {exc.strerror or exc}') from None
    with f:
        start = f.read(8)
        if start != MCAP_MAGIC:
            raise BagError(f'{path}: not an MCAP file (bad magic {start[:8]!r}, expected '
                           f'{MCAP_MAGIC!r})')
        if size < 8 + 9 + _FOOTER_LEN + 8:
            raise BagError(f'{path}: truncated ({size} bytes, no footer); {_RECOVER_HINT}')
        f.seek(size - 8)
        if f.read(8) != MCAP_MAGIC:
            raise BagError(f'{path}: truncated (no footer/summary at the end: the writer did '
                           f'not finish it, e.g. it was killed); {_RECOVER_HINT}')
        f.seek(size - 8 - _FOOTER_LEN)
        raw_footer = f.read(_FOOTER_LEN)
        op, length = _REC.unpack_from(raw_footer)
        if op != _OP_FOOTER or length != 20:
            raise BagError(f'{path}: damaged footer (opcode {op:#x}, length {length}); '
                           f'{_RECOVER_HINT}')
        footer = Footer.read(ReadDataStream(io.BytesIO(raw_footer[9:])))
        if footer.summary_start:
            if footer.summary_start >= size - 8 - _FOOTER_LEN:
                raise BagError(f'{path}: damaged footer (summary_start {footer.summary_start} '
                               f'beyond file); {_RECOVER_HINT}')
            if footer.summary_crc:
                f.seek(footer.summary_start)
                covered = f.read(size - 8 - 4 - footer.summary_start)
                if zlib.crc32(covered) != footer.summary_crc:
                    raise BagError(f'{path}: summary section is damaged (CRC mismatch); '
                                   f'{_RECOVER_HINT}')
        try:
            f.seek(0)
            reader = SeekingReader(f)
            header = reader.get_header()
            summary = reader.get_summary()
        except (McapError, struct.error, UnicodeDecodeError, ValueError, KeyError) as exc:
            raise BagError(f'{path}: damaged MCAP header/summary ({exc}); {_RECOVER_HINT}') \
                from None
        if header.profile != 'ros2':
            raise BagError(f'{path}: MCAP profile is {header.profile!r}, not a ROS 2 bag (ros2)')
        if summary is None or summary.statistics is None:
            summary = _scan_summary(path, f, size)
        rosbag2_md = None
        for idx in summary.metadata_indexes if want_rosbag2_record else ():
            if idx.name != 'rosbag2':
                continue
            try:
                op, body = _read_record_at(f, idx.offset, size)
                if op == _OP_METADATA:
                    rosbag2_md = _parse_rosbag2_record(body) or rosbag2_md
            except (BagError, McapError, struct.error, UnicodeDecodeError):
                raise BagError(f'{path}: rosbag2 metadata record at byte {idx.offset} is '
                               f'damaged') from None
        chunks = sorted(summary.chunk_indexes,
                        key=lambda c: (c.message_start_time, c.chunk_start_offset))
        return _McapFile(path, size, header, summary, rosbag2_md, chunks)


def _scan_summary(path: Path, f: Any, size: int) -> Summary:
    """A summary for an MCAP written without one (not ours): one linear pass."""
    summary = Summary()
    counts: dict[int, int] = {}
    t0, t1, n = None, None, 0
    f.seek(0)
    try:
        for rec in StreamReader(f, skip_magic=False, validate_crcs=True).records:
            if isinstance(rec, Schema):
                summary.schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                summary.channels[rec.id] = rec
            elif isinstance(rec, McapMessage):
                n += 1
                counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
                t0 = rec.log_time if t0 is None else min(t0, rec.log_time)
                t1 = rec.log_time if t1 is None else max(t1, rec.log_time)
            elif isinstance(rec, Metadata):
                pass
    except (McapError, struct.error, ValueError, UnicodeDecodeError) as exc:
        raise BagError(f'{path}: damaged ({exc}); {_RECOVER_HINT}') from None
    summary.statistics = Statistics(message_count=n, schema_count=len(summary.schemas),
                                    channel_count=len(summary.channels), attachment_count=0,
                                    metadata_count=0, chunk_count=0,
                                    message_start_time=t0 or 0, message_end_time=t1 or 0,
                                    channel_message_counts=counts)
    summary.chunk_indexes = []
    return summary


def _load_metadata_yaml(bag_dir: Path) -> dict:
    path = bag_dir / 'metadata.yaml'
    try:
        text = path.read_text(encoding='utf-8')
    except UnicodeDecodeError:
        raise BagError(f'{path}: not a rosbag2 metadata.yaml (not UTF-8 text)') from None
    except OSError as exc:
        raise BagError(f'{path}: cannot read: {exc.strerror or exc}') from None
    try:
        doc = load_yaml(text)
    except yaml.YAMLError as exc:
        raise BagError(f'{path}: not valid YAML ({str(exc).splitlines()[0]})') from None
    if not isinstance(doc, dict) or 'rosbag2_bagfile_information' not in doc:
        keys = list(doc)[:5] if isinstance(doc, dict) else type(doc).__name__
        raise BagError(f'{path}: not a rosbag2 metadata file (no rosbag2_bagfile_information '
                       f'key; found {keys})')
    return check_metadata(doc['rosbag2_bagfile_information'], str(path))


class Bag:
    """An opened bag. Files are opened again for each :meth:`messages` iteration."""

    def __init__(self, path: Path, metadata: dict, files: list[_McapFile],
                 topics: list[TopicInfo], from_directory: bool):
        self.path = path
        self.metadata = metadata
        self.files = [m.path for m in files]
        self._files = files
        self.topics = topics
        self.from_directory = from_directory
        self._types = {t.name: t.type for t in topics}

    # -- summary ------------------------------------------------------------------------------
    @property
    def custom_data(self) -> dict:
        return dict(self.metadata.get('custom_data') or {})

    @property
    def message_count(self) -> int:
        return int(self.metadata.get('message_count', 0))

    @property
    def start_ns(self) -> int | None:
        if not self.message_count:
            return None
        return int(self.metadata['starting_time']['nanoseconds_since_epoch'])

    @property
    def end_ns(self) -> int | None:
        if not self.message_count:
            return None
        return self.start_ns + int(self.metadata['duration']['nanoseconds'])

    @property
    def ros_distro(self) -> str | None:
        return self.metadata.get('ros_distro')

    def topic(self, name: str) -> TopicInfo:
        for t in self.topics:
            if t.name == name:
                return t
        raise KeyError(name)

    def schemas(self) -> dict[str, tuple[str, str]]:
        """type name -> (schema encoding, definition text), from the MCAP schemas."""
        out: dict[str, tuple[str, str]] = {}
        for m in self._files:
            for s in m.summary.schemas.values():
                out.setdefault(s.name, (s.encoding, bytes(s.data).decode('utf-8', 'replace')))
        return out

    def __repr__(self) -> str:
        return (f'Bag({str(self.path)!r}, {len(self.topics)} topics, '
                f'{self.message_count} messages)')

    def __enter__(self) -> 'Bag':
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Nothing stays open between calls; present for symmetry."""

    # -- messages -----------------------------------------------------------------------------
    def messages(self, topics: Iterable[str] | str | None = None, start_ns: int | None = None,
                 end_ns: int | None = None) -> Iterator[BagMessage]:
        """Yield (topic, type_name, cdr_bytes, log_time_ns) in log-time order (ties: file
        order), for ``start_ns <= log_time < end_ns``. Raises BagError on a damaged chunk."""
        if isinstance(topics, str):
            topics = [topics]
        wanted = None if topics is None else set(topics)
        if wanted is not None:
            unknown = wanted - set(self._types)
            if unknown:
                raise BagError(f'{self.path}: no topic(s) {sorted(unknown)} in this bag '
                               f'(topics: {sorted(self._types)})')
        handles: list[Any] = []
        try:
            heap: list[tuple] = []
            for fi, m in enumerate(self._files):
                h = open(m.path, 'rb')
                handles.append(h)
                channels = {cid: ch for cid, ch in m.summary.channels.items()
                            if wanted is None or ch.topic in wanted}
                if not m.chunk_indexes:
                    yield from self._unchunked(m, h, channels, start_ns, end_ns)
                    continue
                for ci in m.chunk_indexes:
                    if start_ns is not None and ci.message_end_time < start_ns:
                        continue
                    if end_ns is not None and ci.message_start_time >= end_ns:
                        continue
                    # A chunk without a wanted channel is read (and its CRC checked) all the
                    # same: a damaged bag is refused whichever topics a command reads, not only
                    # when the damage lies in a chunk of those topics.
                    # kind 0: a chunk sorts before messages of the same time.
                    heap.append((ci.message_start_time, 0, fi, ci.chunk_start_offset, 0, ci))
            heapq.heapify(heap)
            while heap:
                item = heapq.heappop(heap)
                if item[1] == 1:
                    _, _, _, _, _, msg = item
                    yield msg
                    continue
                ci: ChunkIndex = item[5]
                fi = item[2]
                m = self._files[fi]
                for idx, (cid, log_time, data) in enumerate(
                        _chunk_messages(m, handles[fi], ci)):
                    ch = m.summary.channels.get(cid)
                    if ch is None:
                        raise BagError(f'{m.path}: chunk at byte offset {ci.chunk_start_offset} '
                                       f'has a message on unknown channel {cid}')
                    if wanted is not None and ch.topic not in wanted:
                        continue
                    if start_ns is not None and log_time < start_ns:
                        continue
                    if end_ns is not None and log_time >= end_ns:
                        continue
                    msg = BagMessage(ch.topic, self._types.get(ch.topic, ''), data, log_time)
                    heapq.heappush(heap, (log_time, 1, fi, ci.chunk_start_offset, idx, msg))
        finally:
            for h in handles:
                h.close()

    def _unchunked(self, m: _McapFile, h: Any, channels: dict, start_ns: int | None,
                   end_ns: int | None) -> Iterator[BagMessage]:
        h.seek(0)
        try:
            for _, ch, rec in NonSeekingReader(h, validate_crcs=True).iter_messages(
                    log_time_order=True, starting_at=start_ns, ending_before=end_ns):
                if ch.id in channels:
                    yield BagMessage(ch.topic, self._types.get(ch.topic, ''), rec.data,
                                     rec.log_time)
        except (McapError, struct.error, ValueError) as exc:
            raise BagError(f'{m.path}: damaged ({exc})') from None


def _chunk_messages(m: _McapFile, f: Any, ci: ChunkIndex) -> list[tuple[int, int, bytes]]:
    """(channel_id, log_time, data) of every message in a chunk; BagError if it is damaged."""
    where = f'{m.path}: chunk at byte offset {ci.chunk_start_offset}'
    try:
        op, body = _read_record_at(f, ci.chunk_start_offset, m.size)
    except BagError as exc:
        raise BagError(f'{where} is damaged: {exc}') from None
    if op != _OP_CHUNK or len(body) + 9 != ci.chunk_length:
        raise BagError(f'{where} is damaged: found opcode {op:#x} with {len(body) + 9} bytes, '
                       f'the index says a chunk of {ci.chunk_length} bytes')
    try:
        chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
    except (McapError, struct.error, UnicodeDecodeError) as exc:
        raise BagError(f'{where} is damaged: bad chunk header ({exc})') from None
    if (chunk.compression != ci.compression or chunk.uncompressed_size != ci.uncompressed_size
            or chunk.message_start_time != ci.message_start_time):
        raise BagError(f'{where} is damaged: its header does not match the chunk index')
    try:
        data = _decompress(chunk.compression, chunk.data, chunk.uncompressed_size)
    except BagError:
        raise
    except Exception as exc:  # noqa: BLE001 - zstd/lz4 raise their own error types
        raise BagError(f'{where} is damaged: {chunk.compression} decompression failed '
                       f'({exc})') from None
    if len(data) != chunk.uncompressed_size:
        raise BagError(f'{where} is damaged: decompressed to {len(data)} bytes, expected '
                       f'{chunk.uncompressed_size}')
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise BagError(f'{where} is damaged: CRC mismatch (expected '
                       f'{chunk.uncompressed_crc:#010x}, got {zlib.crc32(data):#010x})')
    try:
        return list(_iter_chunk_messages(data))
    except (struct.error, ValueError) as exc:
        raise BagError(f'{where} is damaged: {exc}') from None


def _iter_chunk_messages(data: bytes) -> Iterator[tuple[int, int, bytes]]:
    view = memoryview(data)
    pos, n = 0, len(data)
    while pos < n:
        if pos + 9 > n:
            raise ValueError(f'record header cut off at chunk byte {pos}')
        op, length = _REC.unpack_from(view, pos)
        pos += 9
        end = pos + length
        if end > n:
            raise ValueError(f'record at chunk byte {pos - 9} overruns the chunk')
        if op == _OP_MESSAGE:
            if length < _MSG.size:
                raise ValueError(f'message record at chunk byte {pos - 9} too short')
            cid, _seq, log_time, _pub = _MSG.unpack_from(view, pos)
            yield cid, log_time, bytes(view[pos + _MSG.size:end])
        pos = end


def _topics_from_mcap(files: list[_McapFile]) -> list[TopicInfo]:
    out: dict[str, TopicInfo] = {}
    for m in files:
        counts = m.summary.statistics.channel_message_counts
        for cid, ch in m.summary.channels.items():
            schema = m.summary.schemas.get(ch.schema_id)
            qos = parse_qos_profiles(ch.metadata.get('offered_qos_profiles', ''))
            prev = out.get(ch.topic)
            n = counts.get(cid, 0) + (prev.count if prev else 0)
            out[ch.topic] = TopicInfo(ch.topic, schema.name if schema else '', n, qos,
                                      ch.metadata.get('topic_type_hash', ''))
    return list(out.values())


def _metadata_from_mcap(m: _McapFile, topics: list[TopicInfo]) -> dict:
    """BagMetadata for a lone .mcap (rosbag2 MCAPStorage::read_metadata)."""
    st = m.summary.statistics
    md = bag_metadata(
        file_name=m.path.name,
        start_ns=st.message_start_time if st.message_count else None,
        end_ns=st.message_end_time if st.message_count else None,
        message_count=st.message_count,
        topics=[topic_entry(t.name, t.type, t.qos, t.hash, t.count) for t in topics],
        custom_data=(m.rosbag2_metadata or {}).get('custom_data') or {},
        ros_distro=(m.rosbag2_metadata or {}).get('ros_distro') or '')
    return md


def _check_against_mcap(bag_dir: Path, md: dict, files: list[_McapFile]) -> list[TopicInfo]:
    where = bag_dir / 'metadata.yaml'
    mcap_topics = {t.name: t for t in _topics_from_mcap(files)}
    topics: list[TopicInfo] = []
    total = 0
    for entry in md['topics_with_message_count'] or []:
        tm = entry['topic_metadata']
        name, type_name, count = tm['name'], tm['type'], int(entry['message_count'])
        total += count
        qos_raw = tm.get('offered_qos_profiles', [])
        try:
            qos = parse_qos_profiles(qos_raw) if isinstance(qos_raw, str) else \
                [normalize_qos(q) for q in (qos_raw or [])]
        except BagError as exc:
            raise BagError(f'{where}: topic {name}: {exc}') from None
        have = mcap_topics.get(name)
        if have is None:
            raise BagError(f'{where}: topic {name} is listed but has no channel in '
                           f'{", ".join(f.path.name for f in files)}')
        if have.type != type_name:
            raise BagError(f'{where}: topic {name} has type {type_name} but the MCAP schema '
                           f'is {have.type}')
        if have.count != count:
            raise BagError(f'{where}: topic {name} message_count is {count} but the MCAP '
                           f'statistics count {have.count} (counts in metadata do not match)')
        if have.qos != qos:
            raise BagError(f'{where}: topic {name} offered_qos_profiles differ from the MCAP '
                           f'channel\'s (rosbag2 readers would skip its messages)')
        topics.append(TopicInfo(name, type_name, count, qos,
                                tm.get('type_description_hash', '') or ''))
    mcap_total = sum(f.summary.statistics.message_count for f in files)
    if int(md['message_count']) != total or total != mcap_total:
        raise BagError(f'{where}: message_count {md["message_count"]}, topics sum to {total}, '
                       f'MCAP statistics {mcap_total} (counts in metadata do not match)')
    extra = set(mcap_topics) - {t.name for t in topics}
    extra_msgs = sum(mcap_topics[n].count for n in extra)
    if extra_msgs:
        raise BagError(f'{where}: MCAP has messages on topics not in metadata.yaml: '
                       f'{sorted(extra)}')
    for fi in md.get('files') or []:
        try:
            m = next(f for f in files if f.path.name == Path(fi['path']).name)
        except StopIteration:
            raise BagError(f'{where}: files lists {fi.get("path")!r}, which is not in '
                           f'relative_file_paths') from None
        if int(fi.get('message_count', -1)) != m.summary.statistics.message_count:
            raise BagError(f'{where}: files[{fi["path"]}].message_count is '
                           f'{fi.get("message_count")} but the MCAP holds '
                           f'{m.summary.statistics.message_count} (counts do not match)')
    return topics


def open_bag(path: str | os.PathLike) -> Bag:
    """Open a rosbag2 bag directory (metadata.yaml + .mcap files) or a single .mcap file.

    Raises :class:`BagError` (a ValueError) naming the problem: not a bag directory, missing or
    foreign metadata.yaml, unsupported version/storage, missing .mcap, not MCAP, truncated
    (suggests ``wpmec bag recover``), damaged summary, counts or topics that disagree.
    """
    p = Path(path)
    if not p.exists():
        raise BagError(f'{p}: no such bag directory or file')
    if p.is_file():
        m = _open_mcap(p)
        topics = _topics_from_mcap([m])
        return Bag(p, _metadata_from_mcap(m, topics), [m], topics, from_directory=False)
    if not p.is_dir():
        raise BagError(f'{p}: not a directory or file')
    if not (p / 'metadata.yaml').is_file():
        mcaps = sorted(x.name for x in p.glob('*.mcap'))
        if mcaps:
            raise BagError(f'{p}: no metadata.yaml next to {", ".join(mcaps)}: the writer did '
                           f'not close the bag (killed?); {_RECOVER_HINT}')
        raise BagError(f'{p}: not a rosbag2 bag directory (no metadata.yaml)')
    md = _load_metadata_yaml(p)
    files = []
    for rel in md['relative_file_paths']:
        fp = p / Path(str(rel)).name
        if not fp.is_file():
            raise BagError(f'{p / "metadata.yaml"}: lists {rel!r}, which is missing from {p}')
        files.append(_open_mcap(fp, want_rosbag2_record=False))
    topics = _check_against_mcap(p, md, files)
    return Bag(p, md, files, topics, from_directory=True)
