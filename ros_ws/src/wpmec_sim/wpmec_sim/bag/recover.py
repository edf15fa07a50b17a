"""Rebuild a readable bag from a truncated / killed / partly damaged MCAP.

Each .mcap is read sequentially from its start: schema and channel records (inside chunks or
not), messages, and the ``rosbag2`` metadata record (``custom_data``, topics). Each chunk is
used only when it is complete, decompresses and matches its CRC; a damaged chunk is skipped and
reading goes on.

Where the file's footer and summary section are intact (its CRC holds), they serve twice:

* the summary's schemas and channels define every channel, so that messages are not lost with
  the one chunk that held their channel record;
* the summary's chunk index says where every chunk starts and how long it is: a chunk is read
  with the index's length even when its own length field is damaged, and a record whose framing
  is damaged (it would run into the next chunk, or has no valid opcode) is skipped up to the
  next indexed chunk instead of ending the scan.

Without an intact summary, reading stops at the first record that runs past the end of the file
(the unfinished tail of a killed writer) or at the DataEnd record. Channels whose definition
record was lost everywhere take it from the bag's topics (``metadata.yaml``, else the file's
last ``rosbag2`` record), matched to channel ids as described at :meth:`_Recovery.lost_channels`;
their schema is the installed message definition.

Every message read is written, in file order and with its original log/publish times, to a new
bag with :class:`~wpmec_sim.bag.writer.BagWriter` (new ``<bag>_0.mcap`` + ``metadata.yaml``).
:func:`recover_bag` raises :class:`BagError` naming the reasons when no message at all could
be recovered (a foreign JSON MCAP, every chunk damaged, every channel definition lost).
:func:`recover_file` does the same for one file of a split bag, in place and under its own name
(what a recorder continuing a killed one's bag does with the unfinished file, :mod:`.resume`);
it keeps a file with no message (resume removes it).
"""
from __future__ import annotations

import io
import os
import shutil
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Iterator

import yaml
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Chunk, ChunkIndex, Header, Metadata, Schema

from .metadata import BagError, load_yaml, parse_qos_profiles
from .reader import MCAP_MAGIC, _decompress
from .writer import DEFAULT_CHUNK_SIZE, LIBRARY, BagWriter

__all__ = ['recover_bag', 'recover_file', 'RecoverReport']

_REC = struct.Struct('<BQ')
_MSG = struct.Struct('<HIQQ')
_FOOTER = struct.Struct('<BQQQI')    # opcode, length (20), summary_start, offset_start, crc
_OP = {'header': 0x01, 'footer': 0x02, 'schema': 0x03, 'channel': 0x04, 'message': 0x05,
       'chunk': 0x06, 'chunk_index': 0x08, 'metadata': 0x0C, 'data_end': 0x0F}
_LIBRARY_NAME = LIBRARY.split(' ')[0]    # 'wpmec_sim.bag': files this module's writer wrote
# Messages whose channel is not defined (yet) are held until the file's end, where a late
# definition (the closing rosbag2 record) may name their topic; beyond this much they are dropped.
_PENDING_LIMIT_BYTES = 256 * 1024 * 1024


def _valid_opcode(op: int) -> bool:
    """MCAP opcodes 0x01..0x0F; 0x80..0xFF are private records; the rest is damage."""
    return 0x01 <= op <= 0x0F or op >= 0x80


@dataclass
class RecoverReport:
    """What :func:`recover_bag` read, kept and threw away."""

    sources: list[Path]
    out_dir: Path
    messages_per_topic: dict[str, int] = field(default_factory=dict)
    message_count: int = 0
    chunks_recovered: int = 0
    chunks_damaged: int = 0
    bytes_total: int = 0
    bytes_discarded: int = 0
    source_complete: bool = True     # every source was closed (footer + summary, or DataEnd)
    problems: list[str] = field(default_factory=list)

    def __str__(self) -> str:
        lines = [f'recovered {self.message_count} messages on {len(self.messages_per_topic)} '
                 f'topics into {self.out_dir}',
                 f'  chunks: {self.chunks_recovered} read, {self.chunks_damaged} damaged',
                 f'  bytes: {self.bytes_total} in source, {self.bytes_discarded} discarded']
        for name, n in sorted(self.messages_per_topic.items()):
            lines.append(f'  {name}: {n}')
        for p in self.problems:
            lines.append(f'  problem: {p}')
        return '\n'.join(lines)


@dataclass
class _Summary:
    """What an intact summary section says about one file."""

    data_end: int                                  # summary_start: the data section ends here
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    chunks: dict[int, ChunkIndex] = field(default_factory=dict)   # start offset -> index


def _read_summary(f: BinaryIO, size: int) -> tuple[_Summary | None, str]:
    """The file's summary section when footer and summary are intact, else (None, why not)."""
    if size < 8 + _FOOTER.size + 8:
        return None, 'no footer'
    f.seek(size - 8)
    if f.read(8) != MCAP_MAGIC:
        return None, 'no footer (the writer did not finish the file)'
    f.seek(size - 8 - _FOOTER.size)
    op, length, start, _offsets, crc = _FOOTER.unpack(f.read(_FOOTER.size))
    end = size - 8 - _FOOTER.size
    if op != _OP['footer'] or length != 20:
        return None, 'damaged footer'
    if start == 0:
        return None, 'no summary section'
    if not 8 < start < end:
        return None, f'damaged footer (summary_start {start})'
    f.seek(start)
    section = f.read(end - start)
    if crc and zlib.crc32(section + _FOOTER.pack(op, length, start, _offsets, 0)[:-4]) != crc:
        return None, 'summary section damaged (CRC mismatch)'
    summary = _Summary(data_end=start)
    view, pos = memoryview(section), 0
    try:
        while pos < len(section):
            rop, rlen = _REC.unpack_from(view, pos)
            body = bytes(view[pos + 9:pos + 9 + rlen])
            if len(body) != rlen:
                raise ValueError(f'record at byte {start + pos} overruns the summary')
            stream = ReadDataStream(io.BytesIO(body))
            if rop == _OP['schema']:
                s = Schema.read(stream)
                summary.schemas[s.id] = s
            elif rop == _OP['channel']:
                ch = Channel.read(stream)
                summary.channels[ch.id] = ch
            elif rop == _OP['chunk_index']:
                ci = ChunkIndex.read(stream)
                if 8 <= ci.chunk_start_offset and ci.chunk_length > 9 and \
                        ci.chunk_start_offset + ci.chunk_length <= start:
                    summary.chunks[ci.chunk_start_offset] = ci
            pos += 9 + rlen
    except (ValueError, struct.error, UnicodeDecodeError, KeyError) as exc:
        return None, f'summary section unreadable ({exc})'
    return summary, ''


def _topics_of(info: Any) -> list[dict]:
    """[{name, type, qos, hash}] from a BagMetadata dict (metadata.yaml or a rosbag2 record),
    in listed order; entries that do not parse are left out."""
    out = []
    entries = info.get('topics_with_message_count') if isinstance(info, dict) else None
    for e in entries or []:
        try:
            tm = e['topic_metadata']
            qos = tm.get('offered_qos_profiles') or []
            out.append({'name': str(tm['name']), 'type': str(tm['type']),
                        'qos': parse_qos_profiles(qos) if isinstance(qos, str) else list(qos),
                        'hash': str(tm.get('type_description_hash') or '')})
        except (KeyError, TypeError, AttributeError, BagError):
            continue
    return out


class _Recovery:
    def __init__(self, out_dir: Path, compression: str | None, chunk_size: int,
                 report: RecoverReport, file_name: str | None = None,
                 bag_topics: list[dict] | None = None, bag_files: int = 0):
        self.out_dir = out_dir
        self.file_name = file_name
        self.compression = compression
        self.chunk_size = chunk_size
        self.report = report
        self.bag_topics = bag_topics or []     # from metadata.yaml (every file of the bag)
        self.bag_files = bag_files             # files metadata.yaml lists (0: no metadata.yaml)
        self.writer: BagWriter | None = None
        self.custom_data: dict[str, str] = {}
        self.ros_distro: str | None = None
        self.unknown_channel_msgs = 0
        self._new_file(None, None)

    def _new_file(self, path: Path | None, summary: _Summary | None) -> None:
        # Schema and channel ids are those of one file (MCAP): definitions start over per file.
        self.path = path
        self.summary = summary
        self.schemas: dict[int, Schema] = dict(summary.schemas) if summary else {}
        self.channels: dict[int, Channel] = dict(summary.channels) if summary else {}
        self.topic_of: dict[int, str | None] = {}   # channel id -> topic registered (or None)
        self.pending: list[tuple[int, int, int, int, bytes]] = []  # lost channel's messages
        self.pending_bytes = 0
        self.library = ''
        self.file_topics: list[dict] = []       # the file's last rosbag2 record
        self.file_files = 0

    def _writer(self) -> BagWriter:
        if self.writer is None:
            self.writer = BagWriter(self.out_dir, compression=self.compression or 'zstd',
                                    chunk_size=self.chunk_size, file_name=self.file_name)
        return self.writer

    # -- records ------------------------------------------------------------------------------
    def schema(self, body: bytes | memoryview) -> None:
        s = Schema.read(ReadDataStream(io.BytesIO(bytes(body))))
        if self.summary is not None and s.id in self.summary.schemas:
            return  # the summary's (CRC-checked) definition stands
        self.schemas[s.id] = s

    def channel(self, body: bytes | memoryview) -> None:
        ch = Channel.read(ReadDataStream(io.BytesIO(bytes(body))))
        if self.summary is not None and ch.id in self.summary.channels:
            return
        self.channels[ch.id] = ch
        self.topic_of.pop(ch.id, None)

    def header(self, body: bytes | memoryview) -> None:
        h = Header.read(ReadDataStream(io.BytesIO(bytes(body))))
        self.library = h.library
        if h.profile != 'ros2':
            self.report.problems.append(f'{self.path.name}: MCAP profile {h.profile!r}, '
                                        f'not ros2')

    def metadata(self, body: bytes | memoryview) -> None:
        md = Metadata.read(ReadDataStream(io.BytesIO(bytes(body))))
        if md.name != 'rosbag2':
            return
        try:
            info = load_yaml(md.metadata.get('serialized_metadata', '') or '') or {}
        except yaml.YAMLError:
            self.report.problems.append('rosbag2 metadata record is not YAML; custom_data lost')
            return
        if isinstance(info, dict):
            if isinstance(info.get('custom_data'), dict):
                self.custom_data = {str(k): str(v) for k, v in info['custom_data'].items()}
            if info.get('ros_distro'):
                self.ros_distro = str(info['ros_distro'])
            topics = _topics_of(info)
            if topics:
                self.file_topics = topics
                self.file_files = len(info.get('relative_file_paths') or [])

    def _topic(self, cid: int) -> str | None:
        if cid in self.topic_of:
            return self.topic_of[cid]
        ch = self.channels.get(cid)
        if ch is None:
            return None            # not cached: a definition may still turn up
        topic = None
        if ch.message_encoding != 'cdr':
            self.report.problems.append(f'channel {ch.topic}: encoding {ch.message_encoding!r} '
                                        f'is not cdr; its messages are dropped')
        elif ch.schema_id not in self.schemas:
            self.report.problems.append(f'channel {ch.topic}: schema {ch.schema_id} not found; '
                                        f'its messages are dropped')
        else:
            s = self.schemas[ch.schema_id]
            try:
                qos = parse_qos_profiles(ch.metadata.get('offered_qos_profiles', ''))
                self._writer().add_topic(ch.topic, s.name, qos,
                                         ch.metadata.get('topic_type_hash', ''),
                                         schema_text=bytes(s.data).decode('utf-8'),
                                         schema_encoding=s.encoding or 'ros2msg')
                topic = ch.topic
                self.report.messages_per_topic.setdefault(topic, 0)
            except (BagError, UnicodeDecodeError) as exc:
                self.report.problems.append(f'channel {ch.topic}: {exc}; its messages are '
                                            f'dropped')
        self.topic_of[cid] = topic
        return topic

    def _put(self, topic: str, seq: int, log_time: int, pub: int, data: bytes) -> None:
        self._writer().write(topic, data, log_time, pub, sequence=seq)
        self.report.messages_per_topic[topic] += 1
        self.report.message_count += 1

    def message(self, body: bytes | memoryview) -> None:
        cid, seq, log_time, pub = _MSG.unpack_from(body, 0)
        topic = self._topic(cid)
        if topic is not None:
            self._put(topic, seq, log_time, pub, bytes(body[_MSG.size:]))
        elif cid not in self.channels and self.pending_bytes < _PENDING_LIMIT_BYTES:
            self.pending.append((cid, seq, log_time, pub, bytes(body[_MSG.size:])))
            self.pending_bytes += len(body)
        else:
            self.unknown_channel_msgs += 1   # a channel whose messages cannot be kept

    def chunk_records(self, data: bytes) -> Iterator[tuple[int, memoryview]]:
        view = memoryview(data)
        pos, n = 0, len(data)
        while pos < n:
            if pos + 9 > n:
                raise ValueError(f'record header cut off at chunk byte {pos}')
            op, length = _REC.unpack_from(view, pos)
            if pos + 9 + length > n:
                raise ValueError(f'record at chunk byte {pos} overruns the chunk')
            yield op, view[pos + 9:pos + 9 + length]
            pos += 9 + length

    def chunk(self, offset: int, body: bytes) -> bool:
        """Validate fully, then apply. False (and nothing applied) when damaged."""
        try:
            ck = Chunk.read(ReadDataStream(io.BytesIO(body)))
            data = _decompress(ck.compression, ck.data, ck.uncompressed_size)
            if len(data) != ck.uncompressed_size:
                raise ValueError(f'decompressed to {len(data)} bytes, expected '
                                 f'{ck.uncompressed_size}')
            if ck.uncompressed_crc and zlib.crc32(data) != ck.uncompressed_crc:
                raise ValueError('CRC mismatch')
            records = list(self.chunk_records(data))
            for op, rec in records:
                if op == _OP['message'] and len(rec) < _MSG.size:
                    raise ValueError('message record too short')
        except Exception as exc:  # noqa: BLE001 - zstd/lz4/struct/parse errors alike
            self.report.problems.append(f'{self.path.name}: chunk at byte offset {offset} is '
                                        f'damaged ({exc}); skipped')
            return False
        if self.compression is None:
            self.compression = {'zstd': 'zstd', 'lz4': 'lz4'}.get(ck.compression, 'none')
        for op, rec in records:
            if op == _OP['schema']:
                self.schema(rec)
            elif op == _OP['channel']:
                self.channel(rec)
            elif op == _OP['message']:
                self.message(rec)
        return True

    def _count_chunk(self, ok: bool, nbytes: int) -> None:
        if ok:
            self.report.chunks_recovered += 1
        else:
            self.report.chunks_damaged += 1
            self.report.bytes_discarded += nbytes

    # -- one file -----------------------------------------------------------------------------
    def scan(self, path: Path) -> None:
        size = path.stat().st_size
        self.report.bytes_total += size
        with open(path, 'rb') as f:
            if f.read(8) != MCAP_MAGIC:
                raise BagError(f'{path}: not an MCAP file (bad magic); nothing to recover')
            summary, why_not = _read_summary(f, size)
            self._new_file(path, summary)   # the summary's definitions, if any
            if summary is not None and summary.chunks:
                self._scan_indexed(f, summary)
            else:   # no chunk index to go by (unchunked with a summary: its definitions only)
                if why_not.startswith(('summary section', 'damaged footer')):
                    self.report.problems.append(f'{path.name}: {why_not}; read without it')
                self._scan_linear(f, size)
        self._end_file()

    def _scan_linear(self, f: BinaryIO, size: int) -> None:
        """Record after record from the start, to the DataEnd record or the first record that
        runs past the end of the file (no summary to say where records are)."""
        rep = self.report
        pos = 8
        ended = False
        while pos < size:
            f.seek(pos)
            head = f.read(9)
            if len(head) < 9:
                rep.problems.append(f'{self.path.name}: record header cut off at byte {pos}')
                break
            op, length = _REC.unpack(head)
            if pos + 9 + length > size:
                rep.problems.append(f'{self.path.name}: record at byte {pos} (opcode {op:#x}) is '
                                    f'cut off: {size - pos} bytes discarded')
                break
            self._record(op, pos, f.read(length))
            pos += 9 + length
            if op == _OP['data_end']:
                ended = True
                break
        if not ended:
            rep.source_complete = False
            rep.bytes_discarded += size - pos

    def _scan_indexed(self, f: BinaryIO, summary: _Summary) -> None:
        """With an intact summary: every chunk where the chunk index puts it, read with the
        index's length (its own length field may be what is damaged), the message index records
        after it skipped by the index's length, and the records in between (header, metadata,
        DataEnd) used only where their framing exactly fills the gap: a damaged one never
        ends the scan and never makes up a message."""
        regions = []
        for ci in summary.chunks.values():
            regions.append((ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length, ci))
            if ci.message_index_length:
                after = ci.chunk_start_offset + ci.chunk_length
                regions.append((after, min(after + ci.message_index_length, summary.data_end),
                                None))
        regions.sort(key=lambda r: r[0])
        pos = 8
        for start, end, ci in regions:
            if start < pos:      # overlapping entries (a foreign writer's?): keep the first
                continue
            if pos < start:
                self._gap(f, pos, start)
            if ci is not None:
                self._indexed_chunk(f, start, ci)
            pos = end
        if pos < summary.data_end:
            self._gap(f, pos, summary.data_end)

    def _gap(self, f: BinaryIO, a: int, b: int) -> None:
        """The records in bytes a..b between indexed chunks, used only if they fill it."""
        f.seek(a)
        data = f.read(b - a)
        records, pos = [], 0
        while pos < len(data):
            op, length = _REC.unpack_from(data, pos) if pos + 9 <= len(data) else (0, 0)
            if not _valid_opcode(op) or pos + 9 + length > len(data) or \
                    (op == _OP['data_end'] and pos + 9 + length != len(data)):
                what = 'the next chunk' if b < self.summary.data_end else \
                    'the end of the data section'
                self.report.problems.append(
                    f'{self.path.name}: record at byte {a + pos} (opcode {op:#x}, {length} '
                    f'bytes) is damaged; bytes {a}..{b} skipped to {what} at byte {b} (chunk '
                    f'index)')
                self.report.bytes_discarded += b - a
                return
            records.append((op, a + pos, data[pos + 9:pos + 9 + length]))
            pos += 9 + length
        for op, at, body in records:
            self._record(op, at, body)

    def _record(self, op: int, pos: int, body: bytes) -> None:
        rep = self.report
        try:
            if op == _OP['chunk']:
                self._count_chunk(self.chunk(pos, body), 9 + len(body))
            elif op == _OP['schema']:
                self.schema(body)
            elif op == _OP['channel']:
                self.channel(body)
            elif op == _OP['message']:
                self.message(body)
            elif op == _OP['metadata']:
                self.metadata(body)
            elif op == _OP['header']:
                self.header(body)
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001 - damaged non-chunk record
            rep.problems.append(f'{self.path.name}: record at byte {pos} (opcode {op:#x}) is '
                                f'damaged ({exc}); skipped')
            rep.bytes_discarded += 9 + len(body)

    def _indexed_chunk(self, f: BinaryIO, pos: int, ci: ChunkIndex) -> None:
        """The chunk at ``pos``, ``ci.chunk_length`` bytes whatever its length field says."""
        f.seek(pos)
        op, length = _REC.unpack(f.read(9))
        if op != _OP['chunk'] or 9 + length != ci.chunk_length:
            self.report.problems.append(
                f'{self.path.name}: chunk at byte offset {pos}: record header damaged (opcode '
                f'{op:#x}, length {length}); read with the chunk index\'s length '
                f'{ci.chunk_length - 9}')
        body = f.read(ci.chunk_length - 9)
        self._count_chunk(self.chunk(pos, body), ci.chunk_length)

    # -- channels whose definition was lost ---------------------------------------------------
    def lost_channels(self) -> dict[int, dict]:
        """channel id -> topic {name, type, qos, hash} for the channels of this file whose
        schema/channel records were lost, from the bag's topics (metadata.yaml, else the file's
        last rosbag2 record), where the match is certain enough:

        * one lost channel and one topic without a channel: that one;
        * a file written by this module's writer, the only file of its bag: its channel ids are
          1, 2, ... in the order the topics were added, the order the topics are listed in; used
          only when every channel that is known sits at its place in that order.
        """
        lost = sorted({p[0] for p in self.pending})
        topics, files = (self.bag_topics, self.bag_files) if self.bag_topics else \
            (self.file_topics, self.file_files)
        known = {ch.topic for ch in self.channels.values()}
        free = [t for t in topics if t['name'] not in known]
        if len(lost) == 1 and len(free) == 1:
            return {lost[0]: free[0]}
        by_order = (self.library.startswith(_LIBRARY_NAME) and files == 1 and lost
                    and lost[-1] <= len(topics)
                    and all(cid <= len(topics) and topics[cid - 1]['name'] == ch.topic
                            for cid, ch in self.channels.items()))
        if by_order:
            return {cid: topics[cid - 1] for cid in lost}
        return {}

    def _end_file(self) -> None:
        if not self.pending:
            return
        source = 'metadata.yaml' if self.bag_topics else "the file's rosbag2 metadata record"
        mapping = self.lost_channels()
        for cid, t in mapping.items():
            topic = None
            try:
                self._writer().add_topic(t['name'], t['type'], t['qos'], t['hash'] or None)
                topic = t['name']
                self.report.messages_per_topic.setdefault(topic, 0)
                self.report.problems.append(
                    f'{self.path.name}: channel {cid} ({topic}, {t["type"]}): its channel and '
                    f'schema records were lost; taken from {source} and the installed '
                    f'message definition')
            except (BagError, LookupError, ValueError, ImportError) as exc:
                self.report.problems.append(f'{self.path.name}: channel {cid} ({t["name"]}) '
                                            f'cannot be rebuilt from {source}: {exc}')
            self.topic_of[cid] = topic
        for cid, seq, log_time, pub, data in self.pending:
            topic = self.topic_of.get(cid) if cid in mapping else None
            if topic is None:
                self.unknown_channel_msgs += 1
            else:
                self._put(topic, seq, log_time, pub, data)
        self.pending = []

    def finish(self) -> None:
        w = self._writer()  # an empty but valid bag when nothing was readable
        w.custom_data = dict(self.custom_data)
        if self.ros_distro:
            w.ros_distro = self.ros_distro
        if self.unknown_channel_msgs:
            self.report.problems.append(f'{self.unknown_channel_msgs} messages on channels '
                                        f'whose definition was lost were dropped')
        w.close()


def _sources(bag: Path) -> tuple[Path, list[Path], dict]:
    """(bag directory, its .mcap files in order, its metadata.yaml's BagMetadata or {})."""
    if bag.is_file():
        return bag.parent, [bag], {}
    if not bag.is_dir():
        raise BagError(f'{bag}: no such bag directory or file')
    md_path = bag / 'metadata.yaml'
    listed: list[Path] = []
    info: dict = {}
    if md_path.is_file():
        try:
            info = (load_yaml(md_path.read_text()) or {}).get('rosbag2_bagfile_information')
            info = info if isinstance(info, dict) else {}
            listed = [bag / Path(str(r)).name for r in info.get('relative_file_paths') or []]
        except (yaml.YAMLError, AttributeError, OSError, UnicodeDecodeError, TypeError):
            listed, info = [], {}
    listed = [p for p in listed if p.is_file()]
    if not listed:
        listed = sorted(bag.glob('*.mcap'), key=lambda p: (len(p.name), p.name))
    if not listed:
        raise BagError(f'{bag}: no .mcap file to recover')
    return bag, listed, info


def recover_bag(bag_dir: str | os.PathLike, out_dir: str | os.PathLike | None = None, *,
                compression: str | None = None, chunk_size: int = DEFAULT_CHUNK_SIZE,
                keep_original: bool = True) -> RecoverReport:
    """Recover every readable message of a bag (directory or .mcap) into a valid bag.

    ``out_dir``: a new bag directory (must not exist). None: repair in place: the source .mcap
    files are renamed to ``*.mcap.orig`` (deleted with ``keep_original=False``) and the new
    ``<bag>_0.mcap`` and ``metadata.yaml`` take their place. ``compression``: of the new bag;
    None keeps the source's chunk compression. Raises BagError when the input is not an MCAP,
    and when no message could be recovered (the reasons in the message; nothing written, the
    source untouched).
    """
    src_dir, sources, info = _sources(Path(bag_dir))
    in_place = out_dir is None
    if in_place:
        target = src_dir / '.recover-tmp' / src_dir.resolve().name
        if target.parent.exists():
            shutil.rmtree(target.parent)
        scratch = target.parent
    else:
        target = Path(out_dir)
        if target.exists():
            raise BagError(f'{target} already exists; give a new directory for the recovered bag')
        scratch = target
    report = RecoverReport(sources=list(sources), out_dir=src_dir if in_place else target)
    rec = _Recovery(target, compression, chunk_size, report, bag_topics=_topics_of(info),
                    bag_files=len(info.get('relative_file_paths') or []))
    try:
        for p in sources:
            rec.scan(p)
        rec.finish()
        if report.message_count == 0:
            why = '; '.join(report.problems) or 'the source holds no message'
            raise BagError(f'{bag_dir}: no message recovered: {why}')
    except BaseException:
        if rec.writer is not None and not rec.writer.closed:
            try:
                rec.writer.close()
            except Exception:  # noqa: BLE001
                pass
        shutil.rmtree(scratch, ignore_errors=True)
        raise
    if in_place:
        for p in sources:
            if keep_original:
                os.replace(p, p.with_name(p.name + '.orig'))
            else:
                p.unlink()
        old_md = src_dir / 'metadata.yaml'
        if old_md.exists() and keep_original:
            os.replace(old_md, src_dir / 'metadata.yaml.orig')
        for item in target.iterdir():
            os.replace(item, src_dir / item.name)
        shutil.rmtree(target.parent)
    return report


def recover_file(path: str | os.PathLike, *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 keep_original: bool = False) -> RecoverReport:
    """Rebuild one unfinished .mcap of a bag directory in place, under the same name: every
    readable message (as :func:`recover_bag`) into a complete file that replaces it atomically
    (``keep_original``: the old one stays as ``<name>.orig``). The bag's metadata.yaml and other
    files are not touched. Raises BagError when the file is not an MCAP (nothing to recover);
    a file with no readable message becomes a valid empty one."""
    src = Path(path)
    if not src.is_file():
        raise BagError(f'{src}: no such file')
    tmp_root = src.parent / f'.recover-{src.name}.tmp'
    if tmp_root.exists():
        shutil.rmtree(tmp_root)
    target = tmp_root / 'bag'
    report = RecoverReport(sources=[src], out_dir=src.parent)
    rec = _Recovery(target, None, chunk_size, report, file_name=src.name)
    try:
        rec.scan(src)
        rec.finish()
        if keep_original:
            os.replace(src, src.with_name(src.name + '.orig'))
        os.replace(target / src.name, src)
    finally:
        if rec.writer is not None and not rec.writer.closed:
            try:
                rec.writer.close()
            except Exception:  # noqa: BLE001
                pass
        shutil.rmtree(tmp_root, ignore_errors=True)
    return report
