"""Write rosbag2 (Jazzy, metadata version 9, MCAP storage) bag directories without a ROS node.

Layout and content follow rosbag2 Jazzy (``rosbag2_cpp/src/rosbag2_cpp/writers/
sequential_writer.cpp`` and ``rosbag2_storage_mcap/src/mcap_storage.cpp``):

* ``<bag_dir>/<bag_name>_0.mcap`` where ``bag_name`` is the directory's base name; the directory
  must not exist yet (rosbag2: "Bag directory already exists, can't overwrite existing bag").
* MCAP profile ``ros2``; one schema per type (name ``pkg/msg/Type``, encoding ``ros2msg``, data
  from :mod:`.schema`); one channel per topic, message encoding ``cdr``, metadata
  ``offered_qos_profiles`` (the YAML of ``serialize_rclcpp_qos_vector``) and ``topic_type_hash``.
* a metadata record ``rosbag2`` with ``serialized_metadata`` (``YAML::Dump`` of the BagMetadata,
  no top-level key) written at open and again at close, as SequentialWriter::open/close call
  ``storage_->update_metadata``; readers use the last one.
* message ``log_time`` = receive time, ``publish_time`` = send time (log time when not given),
  ``sequence`` 0 (Jazzy's plugin writes 0).
* chunked, with message indexes, chunk indexes, statistics, repeated schemas/channels, metadata
  index and summary offsets (libmcap defaults). Differences from ``ros2 bag record`` defaults,
  all expressible with a rosbag2 storage config: chunks are zstd-compressed by default (rosbag2's
  plugin default is no compression) and carry chunk CRCs (rosbag2 sets ``noChunkCRC``), so that
  damage is detected. The header's ``library`` names this writer, not libmcap.
* ``metadata.yaml`` (``rosbag2_bagfile_information``) is written at close only, as rosbag2 does;
  here after the MCAP is complete, atomically (temp file + rename), so its presence means the
  bag was closed. ``compression_format``/``compression_mode`` are ``""``: MCAP chunk compression
  is internal to the storage file, rosbag2 only fills these for its own file/message compression.

Split bags (a recorder that continues the bag of a killed one, :mod:`.resume`): the new file is
``<bag_name>_<k>.mcap`` in the existing directory, ``prior_files`` describe the complete files
before it, and ``metadata.yaml`` lists them all (``relative_file_paths``, ``files``) with the
per-topic counts summed over every file, as rosbag2's SequentialWriter does after a split. A
topic already in a prior file keeps that file's QoS profiles and type hash in the new channel,
so that every channel of a topic and metadata.yaml agree (rosbag2 readers require it).

Crash safety: the file is unbuffered at the Python level; every completed chunk (and its message
indexes) is handed to the OS as soon as it is complete, and, with ``fsync=True``, fsync'ed. A
SIGKILL loses at most the messages of the chunk in progress (``pending_message_count``);
:func:`wpmec_sim.bag.recover.recover_bag` rebuilds the bag from the rest.
"""
from __future__ import annotations

import os
import threading
from importlib.metadata import PackageNotFoundError, version as _pkg_version
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from mcap.writer import CompressionType, Writer as _McapWriter

from .metadata import (BagError, ROS_DISTRO, bag_metadata, dump_yaml, file_entry,
                       metadata_yaml_text, normalize_qos_list, serialize_qos_profiles,
                       topic_entry)
from .schema import check_type_hash, message_definition, normalize_type_name, type_hash as _th

__all__ = ['BagWriter', 'PriorFile', 'DEFAULT_CHUNK_SIZE', 'LIBRARY']

DEFAULT_CHUNK_SIZE = 768 * 1024  # libmcap's McapWriterOptions::chunkSize default (rosbag2's)
try:
    _MCAP_VERSION = _pkg_version('mcap')
except PackageNotFoundError:  # pragma: no cover
    _MCAP_VERSION = 'unknown'
LIBRARY = f'wpmec_sim.bag 0.1 (rosbag2 jazzy layout); mcap-python/{_MCAP_VERSION}'

_COMPRESSION = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE, '': CompressionType.NONE,
                None: CompressionType.NONE}


@dataclass
class PriorFile:
    """A complete file of a split bag, before the one being written: its name (relative to
    the bag directory), first/last log time (None: no message), message count, and per topic
    ``{'type', 'qos', 'hash', 'count'}`` as in :attr:`BagWriter.topics`."""

    name: str
    start_ns: int | None
    end_ns: int | None
    message_count: int
    topics: dict[str, dict] = field(default_factory=dict)


class _ChunkSyncStream:
    """The file under the MCAP writer: unbuffered writes; remembers whether anything was written
    since the last :meth:`sync` so the writer can fsync once per completed chunk."""

    def __init__(self, path: Path, fsync: bool):
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._pos = 0
        self._fsync = fsync
        self.dirty = False

    def write(self, data: Any) -> int:
        view = memoryview(data).cast('B')
        n = len(view)
        while view:
            written = os.write(self._fd, view)
            view = view[written:]
        self._pos += n
        if n:
            self.dirty = True
        return n

    def tell(self) -> int:
        return self._pos

    def seekable(self) -> bool:
        return False

    def flush(self) -> None:
        self.sync()

    def sync(self) -> None:
        if self.dirty and self._fsync:
            os.fsync(self._fd)
        self.dirty = False

    def close(self) -> None:
        if self._fd >= 0:
            if self._fsync:
                os.fsync(self._fd)
            os.close(self._fd)
            self._fd = -1


class BagWriter:
    """Write one rosbag2 bag directory (MCAP storage), as ROS 2 Jazzy's ``ros2 bag record``.

    >>> with BagWriter('runs/x/bag') as w:
    ...     w.add_topic('/chatter', 'std_msgs/msg/String', [default_qos_profile()])
    ...     w.write('/chatter', serialize_message(String(data='hi')), 1_000)

    Not for concurrent use from several processes; writes from several threads are serialised.
    """

    def __init__(self, bag_dir: str | os.PathLike, *, compression: str = 'zstd',
                 chunk_size: int = DEFAULT_CHUNK_SIZE,
                 custom_data: Mapping[str, str] | None = None, fsync: bool = False,
                 ros_distro: str = ROS_DISTRO, file_name: str | None = None,
                 prior_files: Sequence[PriorFile] = ()):
        """``file_name`` / ``prior_files`` (a split, see the module docstring): the directory
        may exist (the file may not); otherwise the directory must not exist yet."""
        if compression not in _COMPRESSION:
            raise BagError(f"compression must be 'zstd', 'lz4' or 'none', not {compression!r}")
        if not isinstance(chunk_size, int) or chunk_size <= 0:
            raise BagError(f'chunk_size must be a positive integer, not {chunk_size!r}')
        custom = dict(custom_data or {})
        for k, v in custom.items():
            if not isinstance(k, str) or not isinstance(v, str):
                raise BagError(f'custom_data must map str to str; got {k!r}: {v!r}')
        self.bag_dir = Path(bag_dir)
        split = file_name is not None or bool(prior_files)
        if self.bag_dir.exists() and not (split and self.bag_dir.is_dir()):
            raise BagError(f"bag directory already exists ({self.bag_dir}), can't overwrite "
                           f"an existing bag")
        name = self.bag_dir.resolve().name
        self.file_name = file_name or f'{name}_0.mcap'
        self.prior_files: list[PriorFile] = list(prior_files)
        self._prior_topics: dict[str, dict] = {}
        for pf in self.prior_files:
            for tname, t in pf.topics.items():
                e = self._prior_topics.setdefault(tname, {**t, 'count': 0})
                e['count'] += int(t['count'])
        self._prior_count = sum(int(pf.message_count) for pf in self.prior_files)
        self.mcap_path = self.bag_dir / self.file_name
        self.metadata_path = self.bag_dir / 'metadata.yaml'
        self.compression = compression or 'none'
        self.custom_data = custom
        self.ros_distro = ros_distro
        self._lock = threading.Lock()
        self._topics: dict[str, dict] = {}     # name -> {type, qos, hash, channel_id, count}
        self._schemas: dict[str, int] = {}     # type -> schema id
        self._start: int | None = None
        self._end: int | None = None
        self._count = 0
        self._flushed = 0
        self._closed = False
        self.bag_dir.mkdir(parents=True, exist_ok=split)
        try:
            self._stream = _ChunkSyncStream(self.mcap_path, fsync)
        except OSError as exc:
            raise BagError(f'cannot create {self.mcap_path}: {exc}') from None
        self._mcap = _McapWriter(self._stream, chunk_size=chunk_size,
                                 compression=_COMPRESSION[compression], enable_crcs=True)
        self._mcap.start(profile='ros2', library=LIBRARY)
        self._write_rosbag2_record()
        self._stream.sync()

    # -- topics -------------------------------------------------------------------------------
    def add_topic(self, name: str, type_name: str, offered_qos_profiles: list | None = None,
                  type_hash: str | None = None, *, schema_text: str | None = None,
                  schema_encoding: str = 'ros2msg') -> int:
        """Register a topic (rosbag2 ``create_topic``); returns its MCAP channel id.

        ``offered_qos_profiles``: list of QoS (dicts in rosbag2 v9 form, rclpy ``QoSProfile`` or
        ``TopicEndpointInfo``; see :func:`.metadata.normalize_qos`). ``type_hash``: RIHS01 string;
        None looks it up (:func:`.schema.type_hash`), '' stores none. ``schema_text``: the
        complete definition; None builds it from the installed .msg files.
        Registering the same topic again with the same type is a no-op (as in rosbag2). A topic
        of a prior file keeps that file's QoS profiles and type hash (the given ones are unused).
        """
        if not isinstance(name, str) or not name.startswith('/'):
            raise BagError(f'topic name must be an absolute ROS name like "/chatter", '
                           f'not {name!r}')
        normalize_type_name(type_name)
        prior = self._prior_topics.get(name)
        if prior is not None:
            if prior['type'] != type_name:
                raise BagError(f'topic {name} has type {prior["type"]} in the earlier files of '
                               f'{self.bag_dir}, not {type_name}')
            offered_qos_profiles, type_hash = prior['qos'], prior['hash']
        qos = normalize_qos_list(offered_qos_profiles)
        if type_hash is None:
            type_hash = _th(type_name)
        type_hash = check_type_hash(str(type_hash))
        with self._lock:
            self._check_open()
            if name in self._topics:
                if self._topics[name]['type'] != type_name:
                    raise BagError(f'topic {name} already added with type '
                                   f'{self._topics[name]["type"]}, not {type_name}')
                return self._topics[name]['channel_id']
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                if schema_text is None:
                    schema_encoding, schema_text = message_definition(type_name)
                schema_id = self._mcap.register_schema(type_name, schema_encoding,
                                                       schema_text.encode('utf-8'))
                self._schemas[type_name] = schema_id
            channel_id = self._mcap.register_channel(
                name, 'cdr', schema_id,
                {'offered_qos_profiles': serialize_qos_profiles(qos),
                 'topic_type_hash': type_hash})
            self._topics[name] = {'type': type_name, 'qos': qos, 'hash': type_hash,
                                  'channel_id': channel_id, 'count': 0}
            self._after_mcap_call()
            return channel_id

    # -- messages -----------------------------------------------------------------------------
    def write(self, topic: str, cdr_bytes: bytes | bytearray | memoryview, log_time_ns: int,
              publish_time_ns: int | None = None, *, sequence: int = 0) -> None:
        """Append one serialized (CDR) message received at ``log_time_ns``."""
        t = self._topics.get(topic)
        if t is None:
            raise BagError(f"failed to write on topic '{topic}': call add_topic() first")
        if isinstance(log_time_ns, bool) or not isinstance(log_time_ns, int) \
                or not 0 <= log_time_ns < 2**64:
            raise BagError(f'log_time_ns must be a non-negative integer, not {log_time_ns!r}')
        pub = log_time_ns if publish_time_ns is None else publish_time_ns
        if isinstance(pub, bool) or not isinstance(pub, int) or not 0 <= pub < 2**64:
            raise BagError(f'publish_time_ns must be a non-negative integer, not {pub!r}')
        if not isinstance(cdr_bytes, bytes):
            if isinstance(cdr_bytes, (bytearray, memoryview)):
                cdr_bytes = bytes(cdr_bytes)
            else:
                raise BagError(f'message data must be bytes (serialized CDR), not '
                               f'{type(cdr_bytes).__name__}')
        with self._lock:
            self._check_open()
            self._mcap.add_message(t['channel_id'], log_time_ns, cdr_bytes, pub, sequence)
            t['count'] += 1
            self._count += 1
            if self._start is None or log_time_ns < self._start:
                self._start = log_time_ns
            if self._end is None or log_time_ns > self._end:
                self._end = log_time_ns
            self._after_mcap_call()

    def flush(self) -> None:
        """End the chunk in progress now (smaller chunks, less compression) and sync it."""
        with self._lock:
            self._check_open()
            self._mcap.flush()
            self._flushed = self._count
            self._stream.sync()

    # -- state --------------------------------------------------------------------------------
    @property
    def message_count(self) -> int:
        """Messages in the bag: prior files included."""
        return self._prior_count + self._count

    @property
    def file_message_count(self) -> int:
        """Messages written to this writer's own file."""
        return self._count

    @property
    def flushed_message_count(self) -> int:
        """Messages in completed chunks, i.e. on disk (in the OS) and recoverable after a kill
        (prior files included)."""
        return self._prior_count + self._flushed

    @property
    def pending_message_count(self) -> int:
        """Messages in the chunk in progress, lost if the process dies now."""
        return self._count - self._flushed

    @property
    def topics(self) -> dict[str, dict]:
        """name -> {type, qos, hash, count}: every topic of the bag, counts over all files."""
        out = {k: dict(v) for k, v in self._prior_topics.items()}
        for k, v in self._topics.items():
            e = out.setdefault(k, {kk: vv for kk, vv in v.items()
                                   if kk not in ('channel_id', 'count')} | {'count': 0})
            e['count'] += v['count']
        return out

    @property
    def closed(self) -> bool:
        return self._closed

    def metadata(self) -> dict:
        """The BagMetadata (rosbag2_bagfile_information) for what was written so far."""
        topics = [topic_entry(n, t['type'], t['qos'], t['hash'], t['count'])
                  for n, t in self.topics.items()]
        files = [file_entry(pf.name, pf.start_ns, pf.end_ns, pf.message_count)
                 for pf in self.prior_files]
        files.append(file_entry(self.file_name, self._start, self._end, self._count))
        starts = [t for t in [pf.start_ns for pf in self.prior_files] + [self._start]
                  if t is not None]
        ends = [t for t in [pf.end_ns for pf in self.prior_files] + [self._end] if t is not None]
        return bag_metadata(file_name=self.file_name, start_ns=min(starts, default=None),
                            end_ns=max(ends, default=None), message_count=self.message_count,
                            topics=topics, custom_data=self.custom_data,
                            ros_distro=self.ros_distro, files=files)

    # -- closing ------------------------------------------------------------------------------
    def close(self) -> None:
        """Finish the MCAP (last chunk, final rosbag2 record, summary), then metadata.yaml."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._write_rosbag2_record()
                self._mcap.finish()
                self._flushed = self._count
            finally:
                self._stream.close()
            text = metadata_yaml_text(self.metadata())
            tmp = self.metadata_path.with_name('.metadata.yaml.tmp')
            with open(tmp, 'w', encoding='utf-8') as f:
                f.write(text)
                f.flush()
                if self._stream._fsync:
                    os.fsync(f.fileno())
            os.replace(tmp, self.metadata_path)

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f'bag {self.bag_dir} is closed')

    def _after_mcap_call(self) -> None:
        # In chunked mode the MCAP writer writes to the file only when a chunk is complete
        # (chunk record + its message indexes, all within the call that completed it).
        if self._stream.dirty:
            self._flushed = self._count
            self._stream.sync()

    def _write_rosbag2_record(self) -> None:
        self._mcap.add_metadata('rosbag2', {'serialized_metadata': dump_yaml(self.metadata())})
