"""Rebuild a readable bag from a truncated / killed / partly damaged MCAP.

The MCAP is read sequentially from its start (no summary needed): schema and channel records
(inside chunks or not), messages, and the ``rosbag2`` metadata record (for ``custom_data``).
Each chunk is used only when it is complete, decompresses, and matches its CRC; a chunk whose
framing is intact but whose content is damaged is skipped and reading goes on; reading stops at
the first record that runs past the end of the file (the unfinished tail of a killed writer) or
at the DataEnd record (after which a complete file has only its summary).

Every message read is written, in file order and with its original log/publish times, to a new
bag with :class:`~wpmec_sim.bag.writer.BagWriter` (new ``<bag>_0.mcap`` + ``metadata.yaml``).
:func:`recover_file` does the same for one file of a split bag, in place and under its own name
(what a recorder continuing a killed one's bag does with the unfinished file, :mod:`.resume`).
"""
from __future__ import annotations

import io
import os
import shutil
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import yaml
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Chunk, Metadata, Schema

from .metadata import BagError, load_yaml, parse_qos_profiles
from .reader import MCAP_MAGIC, _decompress
from .writer import DEFAULT_CHUNK_SIZE, BagWriter

__all__ = ['recover_bag', 'recover_file', 'RecoverReport']

_REC = struct.Struct('<BQ')
_MSG = struct.Struct('<HIQQ')
_OP = {'header': 0x01, 'footer': 0x02, 'schema': 0x03, 'channel': 0x04, 'message': 0x05,
       'chunk': 0x06, 'metadata': 0x0C, 'data_end': 0x0F}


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
    source_complete: bool = True     # every source had its data section end (DataEnd) intact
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


class _Recovery:
    def __init__(self, out_dir: Path, compression: str | None, chunk_size: int,
                 report: RecoverReport, file_name: str | None = None):
        self.out_dir = out_dir
        self.file_name = file_name
        self.compression = compression
        self.chunk_size = chunk_size
        self.report = report
        self.writer: BagWriter | None = None
        self.custom_data: dict[str, str] = {}
        self.ros_distro: str | None = None
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.topic_of: dict[int, str | None] = {}   # channel id -> topic registered (or None)
        self.unknown_channel_msgs = 0

    def _writer(self) -> BagWriter:
        if self.writer is None:
            self.writer = BagWriter(self.out_dir, compression=self.compression or 'zstd',
                                    chunk_size=self.chunk_size, file_name=self.file_name)
        return self.writer

    # -- records ------------------------------------------------------------------------------
    def schema(self, body: bytes | memoryview) -> None:
        s = Schema.read(ReadDataStream(io.BytesIO(bytes(body))))
        self.schemas[s.id] = s

    def channel(self, body: bytes | memoryview) -> None:
        ch = Channel.read(ReadDataStream(io.BytesIO(bytes(body))))
        self.channels[ch.id] = ch
        self.topic_of.pop(ch.id, None)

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

    def _topic(self, cid: int) -> str | None:
        if cid in self.topic_of:
            return self.topic_of[cid]
        ch = self.channels.get(cid)
        topic = None
        if ch is None:
            pass
        elif ch.message_encoding != 'cdr':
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

    def message(self, body: bytes | memoryview) -> None:
        cid, seq, log_time, pub = _MSG.unpack_from(body, 0)
        topic = self._topic(cid)
        if topic is None:
            self.unknown_channel_msgs += 1
            return
        self._writer().write(topic, bytes(body[_MSG.size:]), log_time, pub, sequence=seq)
        self.report.messages_per_topic[topic] += 1
        self.report.message_count += 1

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

    def chunk(self, path: Path, offset: int, body: bytes) -> bool:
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
            self.report.problems.append(f'{path.name}: chunk at byte offset {offset} is damaged '
                                        f'({exc}); skipped')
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

    # -- one file -----------------------------------------------------------------------------
    def scan(self, path: Path) -> None:
        rep = self.report
        size = path.stat().st_size
        rep.bytes_total += size
        with open(path, 'rb') as f:
            if f.read(8) != MCAP_MAGIC:
                raise BagError(f'{path}: not an MCAP file (bad magic); nothing to recover')
            pos = 8
            ended = False
            while True:
                if pos == size:
                    break
                head = f.read(9)
                if len(head) < 9:
                    rep.problems.append(f'{path.name}: record header cut off at byte {pos}')
                    break
                op, length = _REC.unpack(head)
                if pos + 9 + length > size:
                    rep.problems.append(f'{path.name}: record at byte {pos} (opcode {op:#x}) is '
                                        f'cut off: {size - pos} bytes discarded')
                    break
                body = f.read(length)
                try:
                    if op == _OP['chunk']:
                        if self.chunk(path, pos, body):
                            rep.chunks_recovered += 1
                        else:
                            rep.chunks_damaged += 1
                            rep.bytes_discarded += 9 + length
                    elif op == _OP['schema']:
                        self.schema(body)
                    elif op == _OP['channel']:
                        self.channel(body)
                    elif op == _OP['message']:
                        self.message(body)
                    elif op == _OP['metadata']:
                        self.metadata(body)
                    elif op == _OP['header']:
                        profile = body[4:4 + struct.unpack_from('<I', body)[0]].decode()
                        if profile != 'ros2':
                            rep.problems.append(f'{path.name}: MCAP profile {profile!r}, '
                                                f'not ros2')
                except BagError:
                    raise
                except Exception as exc:  # noqa: BLE001 - damaged non-chunk record
                    rep.problems.append(f'{path.name}: record at byte {pos} (opcode {op:#x}) '
                                        f'is damaged ({exc}); skipped')
                    rep.bytes_discarded += 9 + length
                pos += 9 + length
                if op == _OP['data_end']:
                    ended = True
                    break
            if not ended:
                rep.source_complete = False
                rep.bytes_discarded += size - pos

    def finish(self) -> None:
        w = self._writer()  # an empty but valid bag when nothing was readable
        w.custom_data = dict(self.custom_data)
        if self.ros_distro:
            w.ros_distro = self.ros_distro
        if self.unknown_channel_msgs:
            self.report.problems.append(f'{self.unknown_channel_msgs} messages on channels '
                                        f'whose definition was lost were dropped')
        w.close()


def _sources(bag: Path) -> tuple[Path, list[Path]]:
    if bag.is_file():
        return bag.parent, [bag]
    if not bag.is_dir():
        raise BagError(f'{bag}: no such bag directory or file')
    md_path = bag / 'metadata.yaml'
    listed: list[Path] = []
    if md_path.is_file():
        try:
            info = (load_yaml(md_path.read_text()) or {}).get('rosbag2_bagfile_information')
            listed = [bag / Path(str(r)).name for r in (info or {}).get('relative_file_paths', [])]
        except (yaml.YAMLError, AttributeError, OSError, UnicodeDecodeError):
            listed = []
    listed = [p for p in listed if p.is_file()]
    if not listed:
        listed = sorted(bag.glob('*.mcap'), key=lambda p: (len(p.name), p.name))
    if not listed:
        raise BagError(f'{bag}: no .mcap file to recover')
    return bag, listed


def recover_bag(bag_dir: str | os.PathLike, out_dir: str | os.PathLike | None = None, *,
                compression: str | None = None, chunk_size: int = DEFAULT_CHUNK_SIZE,
                keep_original: bool = True) -> RecoverReport:
    """Recover every readable message of a bag (directory or .mcap) into a valid bag.

    ``out_dir``: a new bag directory (must not exist). None: repair in place: the source .mcap
    files are renamed to ``*.mcap.orig`` (deleted with ``keep_original=False``) and the new
    ``<bag>_0.mcap`` and ``metadata.yaml`` take their place. ``compression``: of the new bag;
    None keeps the source's chunk compression. Raises BagError when the input is not an MCAP.
    """
    src_dir, sources = _sources(Path(bag_dir))
    in_place = out_dir is None
    if in_place:
        target = src_dir / '.recover-tmp' / src_dir.resolve().name
        if target.parent.exists():
            shutil.rmtree(target.parent)
    else:
        target = Path(out_dir)
        if target.exists():
            raise BagError(f'{target} already exists; give a new directory for the recovered bag')
    report = RecoverReport(sources=list(sources), out_dir=src_dir if in_place else target)
    rec = _Recovery(target, compression, chunk_size, report)
    try:
        for p in sources:
            rec.scan(p)
        rec.finish()
    except BaseException:
        if rec.writer is not None and not rec.writer.closed:
            try:
                rec.writer.close()
            except Exception:  # noqa: BLE001
                pass
        if in_place:
            shutil.rmtree(target.parent, ignore_errors=True)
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
    files are not touched. Raises BagError when the file is not an MCAP (nothing to recover)."""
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
