"""Continue the bag of a killed recorder as a rosbag2 split (``<bag>_<k+1>.mcap`` next to it).

A recorder killed with SIGKILL leaves ``<bag>_<k>.mcap`` unfinished (no summary; the chunk in
progress lost) and no ``metadata.yaml`` (written at close only). :func:`resume_bag` makes such a
directory a valid bag again and opens the next file of it, so that a restarted recorder records
on into the *same* bag:

1. each unfinished or damaged file is rebuilt in place under its own name
   (:func:`.recover.recover_file`: every complete chunk); a file with no message left is removed;
2. a stale ``metadata.yaml`` (one that does not describe every file, e.g. written before a later
   split was killed) is removed: the new writer writes the right one at close;
3. the new :class:`.writer.BagWriter` writes ``<bag>_<k+1>.mcap`` and, at close, metadata.yaml
   listing every file with per-topic counts summed over all of them.

A directory whose metadata.yaml opens (:func:`.reader.open_bag`) and lists every .mcap in it is a
*finished* bag (closed cleanly) and is refused as an existing bag always was. Anything that is not
a bag this library could have written (a file not named ``<bag>_<k>.mcap``, a file that is not
MCAP at all, other content) is refused with a :class:`BagError` naming it, and nothing is changed.

Duplicates: the publishers' transient-local history (``wpmec_msgs_py.topics``) hands a late
joiner the last ``depth`` messages of every topic again, and part of them is already in the
earlier files. :attr:`ResumedBag.seen` holds, per topic, the digests of the last ``depth``
messages of the earlier files (a multiset: a message sent twice is recorded twice); the recorder
drops a message whose (topic, digest of its CDR bytes) is there, once per entry.
"""
from __future__ import annotations

import hashlib
import os
import re
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

from .metadata import BagError, parse_qos_profiles
from .reader import _open_mcap, open_bag
from .recover import RecoverReport, recover_file
from .writer import DEFAULT_CHUNK_SIZE, BagWriter, PriorFile

__all__ = ['resume_bag', 'ResumedBag', 'digest']


def digest(data: bytes) -> bytes:
    """The key of a message for duplicate detection: 128-bit BLAKE2b of its CDR bytes."""
    return hashlib.blake2b(data, digest_size=16).digest()


@dataclass
class ResumedBag:
    """What :func:`resume_bag` opened: the writer (of the new file or of a new bag), the files
    rebuilt, the earlier files and the digests to drop once."""

    writer: BagWriter
    resumed: bool                                    # False: a new bag (no directory before)
    prior_files: list[PriorFile] = field(default_factory=list)
    recovered: list[tuple[str, RecoverReport]] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)
    seen: dict[str, Counter] = field(default_factory=dict)
    seconds: float = 0.0

    def summary(self) -> str:
        if not self.resumed:
            return f'new bag {self.writer.bag_dir}'
        parts = [f'continuing {self.writer.bag_dir} in {self.writer.file_name} after '
                 f'{len(self.prior_files)} earlier file(s) with '
                 f'{sum(p.message_count for p in self.prior_files)} messages']
        for name, rep in self.recovered:
            damaged = f', {rep.chunks_damaged} damaged chunks skipped' if rep.chunks_damaged else ''
            parts.append(f'recovered {name}: {rep.message_count} messages, '
                         f'{rep.chunks_recovered} chunks{damaged}, {rep.bytes_discarded} bytes '
                         f'discarded')
        for name in self.removed:
            parts.append(f'removed {name}')
        parts.append(f'{sum(sum(c.values()) for c in self.seen.values())} recent messages '
                     f'known ({self.seconds:.2f} s)')
        return '; '.join(parts)


def _file_index(bag_dir: Path, path: Path) -> int:
    m = re.fullmatch(re.escape(bag_dir.resolve().name) + r'_(\d+)\.mcap', path.name)
    if m is None:
        raise BagError(f'{bag_dir}: cannot continue this bag: {path.name} is not a file of it '
                       f'(expected {bag_dir.resolve().name}_<k>.mcap)')
    return int(m.group(1))


def _prior(path: Path) -> PriorFile:
    m = _open_mcap(path, want_rosbag2_record=False)
    st = m.summary.statistics
    topics: dict[str, dict] = {}
    for cid, ch in m.summary.channels.items():
        schema = m.summary.schemas.get(ch.schema_id)
        t = topics.setdefault(ch.topic, {
            'type': schema.name if schema else '',
            'qos': parse_qos_profiles(ch.metadata.get('offered_qos_profiles', '')),
            'hash': ch.metadata.get('topic_type_hash', ''), 'count': 0})
        t['count'] += st.channel_message_counts.get(cid, 0)
    n = st.message_count
    return PriorFile(path.name, st.message_start_time if n else None,
                     st.message_end_time if n else None, n, topics)


def _seen(bag_dir: Path, priors: list[PriorFile], history: Mapping[str, int],
          default_depth: int) -> dict[str, Counter]:
    """Digests of the last ``history[topic]`` messages per topic over the earlier files, read
    newest file first and only as far back as needed."""
    tails: dict[str, list[bytes]] = {}
    for pf in reversed(priors):
        if pf.message_count == 0:
            continue
        per: dict[str, list[bytes]] = {}
        for msg in open_bag(bag_dir / pf.name).messages():
            per.setdefault(msg.topic, []).append(digest(msg.data))
        for topic, ds in per.items():
            want = history.get(topic, default_depth) - len(tails.get(topic, ()))
            if want > 0:
                tails[topic] = ds[-want:] + tails.get(topic, [])
        if all(len(tails.get(t, ())) >= history.get(t, default_depth)
               for t in set(tails) | set(pf.topics)):
            break
    return {t: Counter(ds) for t, ds in tails.items() if ds}


def resume_bag(bag_dir: str | os.PathLike, *, compression: str = 'zstd',
               chunk_size: int = DEFAULT_CHUNK_SIZE, custom_data: Mapping[str, str] | None = None,
               fsync: bool = False, history: Mapping[str, int] | None = None,
               default_depth: int = 1000) -> ResumedBag:
    """A writer for ``bag_dir``: a new bag when it does not exist, else the next file of the bag
    a killed recorder left there (see the module docstring). ``history``: per topic, how many
    of the latest messages the publishers may send again (their keep_last depth). Raises
    BagError for a finished bag and for a directory that cannot be continued."""
    t0 = time.monotonic()
    p = Path(bag_dir)
    opts = dict(compression=compression, chunk_size=chunk_size, custom_data=custom_data,
                fsync=fsync)
    if not p.exists():
        return ResumedBag(BagWriter(p, **opts), resumed=False, seconds=time.monotonic() - t0)
    if not p.is_dir():
        raise BagError(f"bag directory already exists ({p}) and is not a directory, can't "
                       f"overwrite it")
    # A resume killed in the middle of rebuilding a file leaves <file>.orig: the original when
    # the rebuilt one is not in place yet (put it back), else a copy to drop.
    for orig in p.glob('*.mcap.orig'):
        if orig.with_suffix('').exists():
            orig.unlink()
        else:
            os.replace(orig, orig.with_suffix(''))
    mcaps = sorted(p.glob('*.mcap'))
    others = [x.name for x in p.iterdir()
              if x.suffix != '.mcap' and x.name != 'metadata.yaml' and not x.name.startswith('.')]
    if not mcaps:
        raise BagError(f"bag directory already exists ({p}), can't overwrite an existing bag "
                       f"(it holds no .mcap file to continue)")
    indexed = sorted(((_file_index(p, x), x) for x in mcaps), key=lambda ix: ix[0])
    if others:
        raise BagError(f'{p}: cannot continue this bag: it also holds {", ".join(others)}')
    md = p / 'metadata.yaml'
    if md.exists():
        try:
            bag = open_bag(p)
        except BagError:
            bag = None       # stale or damaged: rebuilt below
        if bag is not None and {f.name for f in bag.files} == {x.name for x in mcaps}:
            raise BagError(f"bag directory already exists ({p}), can't overwrite an existing "
                           f"bag (it was closed cleanly; record into a new directory)")
    # Check every file before changing anything: all must at least be MCAP.
    for _, x in indexed:
        with open(x, 'rb') as f:
            if f.read(8) != b'\x89MCAP0\r\n':
                raise BagError(f'{x}: not an MCAP file (bad magic); cannot continue the bag '
                               f'in {p}')
    out = ResumedBag(writer=None, resumed=True)  # type: ignore[arg-type]
    priors: list[PriorFile] = []
    for _, x in indexed:
        try:
            pf = _prior(x)
        except BagError:
            rep = recover_file(x, chunk_size=chunk_size, keep_original=True)
            orig = x.with_name(x.name + '.orig')
            if rep.chunks_recovered == 0 and rep.bytes_discarded > 0:
                # Not a killed writer's file (that one ends after its last complete chunk, or
                # has only its header): bytes but no readable chunk. Put it back untouched.
                os.replace(orig, x)
                why = rep.problems[0] if rep.problems else 'no readable chunk'
                raise BagError(f'{x}: damaged beyond recovery ({why}); cannot continue the bag '
                               f'in {p}: move it away or record into a new directory')
            orig.unlink()
            out.recovered.append((x.name, rep))
            pf = _prior(x)
        if pf.message_count == 0:
            x.unlink()
            out.removed.append(x.name)
            continue
        priors.append(pf)
    if md.exists():
        md.unlink()
        out.removed.append(md.name)
    custom = dict(custom_data or {})
    if not custom:
        for _, x in reversed(indexed):
            if x.exists():
                custom = dict(((_open_mcap(x).rosbag2_metadata or {}).get('custom_data')) or {})
                break
    k = indexed[-1][0] + 1
    out.writer = BagWriter(p, compression=compression, chunk_size=chunk_size,
                           custom_data=custom, fsync=fsync,
                           file_name=f'{p.resolve().name}_{k}.mcap', prior_files=priors)
    out.prior_files = priors
    out.seen = _seen(p, priors, dict(history or {}), default_depth)
    out.seconds = time.monotonic() - t0
    return out
