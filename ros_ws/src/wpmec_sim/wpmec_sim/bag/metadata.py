"""rosbag2 metadata (version 9) as ROS 2 Jazzy writes it: QoS profiles, the YAML text, checks.

What this mirrors (ros2/rosbag2, Jazzy):

* ``rosbag2_storage/include/rosbag2_storage/yaml.hpp``: key order of ``BagMetadata``,
  ``TopicInformation``, ``TopicMetadata`` and ``FileInformation``; version 9 writes a topic's
  ``offered_qos_profiles`` as a YAML *list* in metadata.yaml.
* ``rosbag2_storage/src/rosbag2_storage/qos.cpp``: a profile is ``history, depth, reliability,
  durability, deadline{sec,nsec}, lifespan, liveliness, liveliness_lease_duration,
  avoid_ros_namespace_conventions`` with lower-case policy names (``rmw_qos_*_policy_to_str``,
  ``unknown`` for the unknown value); ``serialize_rclcpp_qos_vector`` is ``YAML::Dump`` of that
  list, which is what the MCAP channel metadata ``offered_qos_profiles`` holds.
* yaml-cpp's emitter style: block maps and sequences, two-space indent, sequences inside a map
  indented under their key, ``~`` for an empty map (``custom_data``), ``[]`` for an empty
  sequence, ``""`` for an empty string, no trailing newline and never anchors/aliases.
"""
from __future__ import annotations

import json
import re
from typing import Any, Iterable, Mapping

import yaml

__all__ = [
    'BagError', 'ROSBAG2_VERSION', 'STORAGE_ID', 'ROS_DISTRO', 'INT64_MAX', 'QOS_KEYS',
    'normalize_qos', 'normalize_qos_list', 'default_qos_profile', 'qos_from_endpoints',
    'dump_yaml', 'load_yaml', 'serialize_qos_profiles', 'parse_qos_profiles',
]

ROSBAG2_VERSION = 9
STORAGE_ID = 'mcap'
ROS_DISTRO = 'jazzy'
INT64_MAX = 2**63 - 1  # std::chrono::nanoseconds::max(): rosbag2's starting_time of an empty bag
_NS = 1_000_000_000
_Loader = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def load_yaml(text: str):
    """yaml.safe_load, with libyaml when available (the pure-Python parser is ~20x slower)."""
    return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader


class BagError(ValueError):
    """A bag (directory, metadata.yaml or .mcap) is missing, foreign, damaged or inconsistent."""


# rmw enum value -> rmw_qos_*_policy_to_str() (rmw/src/qos_string_conversions.c); values that
# function does not name are written as "unknown" by rosbag2 (qos.cpp).
_HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}
_RELIABILITY = {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                4: 'best_available'}
_DURABILITY = {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
               4: 'best_available'}
_LIVELINESS = {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown',
               5: 'best_available'}
_POLICIES = {'history': _HISTORY, 'reliability': _RELIABILITY, 'durability': _DURABILITY,
             'liveliness': _LIVELINESS}
_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')
QOS_KEYS = ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions')


def _policy(kind: str, value: Any) -> str:
    names = _POLICIES[kind]
    if hasattr(value, 'value') and not isinstance(value, (str, int)):  # rclpy enum
        value = value.value
    if isinstance(value, bool):
        raise BagError(f'QoS {kind}: {value!r} is not a policy')
    if isinstance(value, int):
        return names.get(value, 'unknown')
    if isinstance(value, str):
        v = value.strip().lower()
        if v.startswith('rmw_qos_policy_'):
            v = v[len('rmw_qos_policy_'):]
            v = v[len(kind) + 1:] if v.startswith(kind + '_') else v
        if v in names.values():
            return v
        raise BagError(f'QoS {kind}: {value!r} is not one of {sorted(set(names.values()))}')
    raise BagError(f'QoS {kind}: {value!r} is not a policy')


def _duration(kind: str, value: Any) -> dict:
    if hasattr(value, 'nanoseconds'):  # rclpy.duration.Duration
        value = int(value.nanoseconds)
    if isinstance(value, Mapping):
        try:
            return {'sec': int(value['sec']), 'nsec': int(value['nsec'])}
        except (KeyError, TypeError, ValueError) as exc:
            raise BagError(f'QoS {kind}: {value!r} is not {{sec, nsec}}') from exc
    if isinstance(value, int) and not isinstance(value, bool) and value >= 0:
        return {'sec': value // _NS, 'nsec': value % _NS}
    raise BagError(f'QoS {kind}: {value!r} is not a duration')


def default_qos_profile(depth: int = 10, reliability: str = 'reliable',
                        durability: str = 'volatile') -> dict:
    """rmw_qos_profile_default (rclpy ``QoSProfile(depth=10)``) as rosbag2 writes it."""
    return normalize_qos({'history': 'keep_last', 'depth': depth, 'reliability': reliability,
                          'durability': durability})


def normalize_qos(profile: Any) -> dict:
    """One QoS profile in rosbag2 v9 form (a dict with QOS_KEYS, in that order).

    Accepts such a dict (policy names or rmw integers, durations as {sec, nsec} or integer
    nanoseconds; missing keys take rmw_qos_profile_default's values), an ``rclpy.qos.QoSProfile``,
    or an ``rclpy.topic_endpoint_info.TopicEndpointInfo`` (its ``qos_profile``; this is what
    ``ros2 bag record`` stores: the offered profile as discovered, e.g. history ``unknown``,
    depth 0 and infinite durations for a Fast DDS publisher).
    """
    if hasattr(profile, 'qos_profile'):
        profile = profile.qos_profile
    if not isinstance(profile, Mapping):
        try:
            profile = {k: getattr(profile, k) for k in QOS_KEYS}
        except AttributeError as exc:
            raise BagError(f'not a QoS profile: {profile!r}') from exc
    unknown = set(profile) - set(QOS_KEYS)
    if unknown:
        raise BagError(f'QoS profile has unknown keys {sorted(unknown)}')
    src = {'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
           'durability': 'volatile', 'deadline': 0, 'lifespan': 0,
           'liveliness': 'system_default', 'liveliness_lease_duration': 0,
           'avoid_ros_namespace_conventions': False}
    src.update(profile)
    out: dict = {}
    for k in QOS_KEYS:
        v = src[k]
        if k in _POLICIES:
            out[k] = _policy(k, v)
        elif k in _DURATIONS:
            out[k] = _duration(k, v)
        elif k == 'depth':
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise BagError(f'QoS depth: {v!r} is not a non-negative integer')
            out[k] = int(v)
        else:
            out[k] = bool(v)
    return out


def normalize_qos_list(profiles: Iterable[Any] | None) -> list[dict]:
    if profiles is None:
        return []
    if isinstance(profiles, str):
        return parse_qos_profiles(profiles)
    if isinstance(profiles, Mapping) or hasattr(profiles, 'qos_profile') or \
            hasattr(profiles, 'reliability'):
        profiles = [profiles]
    return [normalize_qos(p) for p in profiles]


def qos_from_endpoints(endpoint_infos: Iterable[Any]) -> list[dict]:
    """QoS list as ``ros2 bag record`` stores it, from ``node.get_publishers_info_by_topic()``."""
    return [normalize_qos(info) for info in endpoint_infos]


def serialize_qos_profiles(profiles: list[dict]) -> str:
    """rosbag2_storage::serialize_rclcpp_qos_vector: the MCAP channel's offered_qos_profiles."""
    return dump_yaml(normalize_qos_list(profiles))


def parse_qos_profiles(text: str) -> list[dict]:
    """Inverse of serialize_qos_profiles; also reads version <= 8 integer policies."""
    if text is None or text == '':
        return []
    try:
        items = load_yaml(text)
    except yaml.YAMLError as exc:
        raise BagError(f'offered_qos_profiles is not YAML: {exc}') from None
    if items is None:
        return []
    if not isinstance(items, list):
        raise BagError(f'offered_qos_profiles is not a list: {text[:80]!r}')
    return [normalize_qos(p) for p in items]


# ----------------------------------------------------------------------------------------------
# A small emitter producing yaml-cpp's block style (no anchors, ever).

_PLAIN_RE = re.compile(r'[A-Za-z0-9_/.][A-Za-z0-9_/.\-+]*\Z')


def _scalar(value: Any) -> str:
    if value is None:
        return '~'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if not isinstance(value, str):
        raise TypeError(f'cannot write {type(value).__name__} to metadata YAML')
    if value and _PLAIN_RE.match(value):
        try:
            if load_yaml(value) == value:
                return value
        except yaml.YAMLError:
            pass
    # A JSON string is a valid YAML double-quoted scalar.
    return json.dumps(value, ensure_ascii=False)


def _is_collection(value: Any) -> bool:
    return isinstance(value, (Mapping, list, tuple)) and len(value) > 0


def _emit(value: Any, indent: int, lines: list[str]) -> None:
    """Emit a non-empty map or list, each line starting at column ``indent``."""
    pad = ' ' * indent
    if isinstance(value, Mapping):
        for k, v in value.items():
            key = _scalar(str(k))
            if isinstance(v, Mapping) and v:
                lines.append(f'{pad}{key}:')
                _emit(v, indent + 2, lines)
            elif isinstance(v, (list, tuple)) and v:
                lines.append(f'{pad}{key}:')
                _emit(v, indent + 2, lines)
            else:
                lines.append(f'{pad}{key}: {_empty_or_scalar(v)}')
        return
    for item in value:
        if _is_collection(item):
            sub: list[str] = []
            _emit(item, indent + 2, sub)
            sub[0] = f'{pad}- ' + sub[0][indent + 2:]
            lines.extend(sub)
        else:
            lines.append(f'{pad}- {_empty_or_scalar(item)}')


def _empty_or_scalar(v: Any) -> str:
    if isinstance(v, Mapping):
        return '~' if not v else '{}'
    if isinstance(v, (list, tuple)):
        return '[]'
    return _scalar(v)


def dump_yaml(value: Any) -> str:
    """YAML text of ``value`` in yaml-cpp's ``YAML::Dump`` style (no trailing newline)."""
    if not _is_collection(value):
        return _empty_or_scalar(value)
    lines: list[str] = []
    _emit(value, 0, lines)
    return '\n'.join(lines)


# ----------------------------------------------------------------------------------------------
# BagMetadata as a plain dict (the value of rosbag2_bagfile_information).

def topic_entry(name: str, type_name: str, qos: list[dict], type_hash: str,
                count: int) -> dict:
    return {'topic_metadata': {'name': name, 'type': type_name, 'serialization_format': 'cdr',
                               'offered_qos_profiles': [dict(q) for q in qos],
                               'type_description_hash': type_hash},
            'message_count': int(count)}


def _span(start_ns: int | None, end_ns: int | None) -> tuple[int, int]:
    if start_ns is None:
        return INT64_MAX, 0
    return int(start_ns), int(end_ns) - int(start_ns)


def file_entry(path: str, start_ns: int | None, end_ns: int | None, message_count: int) -> dict:
    """One ``files`` entry (rosbag2 FileInformation); ``start_ns`` None: no message."""
    start, duration = _span(start_ns, end_ns)
    return {'path': path, 'starting_time': {'nanoseconds_since_epoch': start},
            'duration': {'nanoseconds': duration}, 'message_count': int(message_count)}


def bag_metadata(*, file_name: str, start_ns: int | None, end_ns: int | None,
                 message_count: int, topics: list[dict], custom_data: Mapping[str, str],
                 ros_distro: str = ROS_DISTRO, files: list[dict] | None = None) -> dict:
    """BagMetadata in yaml.hpp's key order. ``start_ns`` None: no message (INT64_MAX, 0).

    ``files``: the :func:`file_entry` of every file of a split bag, in order (rosbag2's
    ``relative_file_paths`` and ``files``); None: one file, ``file_name``, holding everything."""
    start, duration = _span(start_ns, end_ns)
    if files is None:
        files = [file_entry(file_name, start_ns, end_ns, message_count)]
    return {
        'version': ROSBAG2_VERSION,
        'storage_identifier': STORAGE_ID,
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': int(message_count),
        'topics_with_message_count': topics,
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f['path'] for f in files],
        'files': [dict(f) for f in files],
        'custom_data': dict(custom_data),
        'ros_distro': ros_distro,
    }


def metadata_yaml_text(metadata: dict) -> str:
    """metadata.yaml content: MetadataIO::write_metadata (``rosbag2_bagfile_information`` key)."""
    return dump_yaml({'rosbag2_bagfile_information': metadata})


def check_metadata(info: Any, where: str) -> dict:
    """Validate the rosbag2_bagfile_information mapping; returns it. Raises BagError."""
    if not isinstance(info, Mapping):
        raise BagError(f'{where}: rosbag2_bagfile_information is not a mapping')
    try:
        version = info['version']
    except KeyError:
        raise BagError(f'{where}: no "version" key') from None
    if version != ROSBAG2_VERSION:
        raise BagError(f'{where}: rosbag2 metadata version {version!r} is not supported '
                       f'(this reader handles version {ROSBAG2_VERSION}, ROS 2 Jazzy)')
    storage = info.get('storage_identifier')
    if storage != STORAGE_ID:
        raise BagError(f'{where}: storage_identifier is {storage!r}; only {STORAGE_ID!r} bags '
                       f'are supported')
    mode = (info.get('compression_mode') or '').lower()
    if mode not in ('', 'none'):
        raise BagError(f'{where}: rosbag2 {mode!r} compression ({info.get("compression_format")}) '
                       f'is not supported; MCAP chunk compression is')
    required = ('relative_file_paths', 'topics_with_message_count', 'message_count',
                'duration', 'starting_time')
    missing = [k for k in required if k not in info]
    if missing:
        raise BagError(f'{where}: missing key(s) {missing}')
    if not isinstance(info['relative_file_paths'], list) or not info['relative_file_paths']:
        raise BagError(f'{where}: relative_file_paths is empty or not a list')
    topics = info['topics_with_message_count']
    if topics is None:
        topics = []
    if not isinstance(topics, list):
        raise BagError(f'{where}: topics_with_message_count is not a list')
    for i, t in enumerate(topics):
        try:
            tm = t['topic_metadata']
            tm['name'], tm['type']  # noqa: B018 (presence check)
            int(t['message_count'])
        except (KeyError, TypeError, ValueError):
            raise BagError(f'{where}: topics_with_message_count[{i}] is malformed') from None
        fmt = tm.get('serialization_format', 'cdr')
        if fmt != 'cdr':
            raise BagError(f'{where}: topic {tm["name"]} has serialization_format {fmt!r}, '
                           f'not cdr')
    return dict(info)
