"""Message definitions (MCAP ``ros2msg`` schemas) and RIHS01 type hashes, without a ROS graph.

The schema text is built exactly as rosbag2 Jazzy's
``rosbag2_cpp/src/rosbag2_cpp/message_definitions/local_message_definition_source.cpp`` builds it:

* the root type's ``.msg`` file, verbatim (comments, constants, bounds and all);
* then for each dependency, depth first, each type once: ``"\\n"``, a line of 80 ``=``, a line
  ``MSG: <name>`` and that type's ``.msg`` text (again followed by its own dependencies);
* dependencies are found with rosbag2's regex ``(?:^|\\n)\\s*([a-zA-Z0-9_/]+)(?:\\[[^\\]]*\\])?\\s+``
  (the first word of each line, array suffix dropped), primitives skipped, a name without a
  package prefixed with the current package; they are visited in ``std::set`` order (sorted);
* ``<name>`` is the dependency as spelled in the .msg file: ``std_msgs/Header``,
  ``builtin_interfaces/Time``, ``sensor_msgs/PointField`` (no ``/msg/``), as rosbag2 writes it.
  (rosbag2's docs/message_definition_encoding.md shows ``MSG: pkg/msg/Type``; the code writes the
  spelling from the .msg file. Both rosbags and mcap_ros2 accept either.)
* when the root has no ``.msg`` (e.g. only ``.idl``), rosbag2 falls back to ``ros2idl``: every
  definition, root included, preceded by the delimiter with ``IDL: pkg/msg/Type``.

.msg files are looked up in ``<prefix>/share/<pkg>/msg/<Type>.msg`` for each prefix of
``AMENT_PREFIX_PATH`` (what ament_index_cpp searches), then ``sys.prefix`` (the venv the ROS wheels
install into, found even when AMENT_PREFIX_PATH is unset).
"""
from __future__ import annotations

import ctypes
import functools
import importlib
import json
import os
import re
import sys
from pathlib import Path
from typing import Any, NamedTuple

from .metadata import BagError

__all__ = ['MessageDefinition', 'message_definition', 'schema_text', 'type_hash',
           'normalize_type_name', 'find_share_dir', 'parse_dependencies']

DELIMITER = '=' * 80 + '\n'
_MSG_FIELD_TYPE_RE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_IDL_INCLUDE_RE = re.compile(r'(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)')
_PRIMITIVES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                         'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string'})
_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_RE = re.compile(rf'^({_NAME})/(?:({_NAME})/)?({_NAME})$')
_MAX_DEPTH = 50
_HASH_RE = re.compile(r'^RIHS01_[0-9a-f]{64}$')


class MessageDefinition(NamedTuple):
    encoding: str   # 'ros2msg' or 'ros2idl'
    text: str


def normalize_type_name(type_name: str) -> str:
    """'sensor_msgs/PointCloud2' or 'sensor_msgs/msg/PointCloud2' -> 'sensor_msgs/msg/...'."""
    m = _TYPE_RE.match(type_name or '')
    if not m:
        raise BagError(f'{type_name!r} is not a ROS type name like "pkg/msg/Type"')
    pkg, ns, name = m.groups()
    return f'{pkg}/{ns or "msg"}/{name}'


def _prefixes() -> list[Path]:
    out: list[Path] = []
    for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if p:
            out.append(Path(p))
    for p in (sys.prefix, sys.base_prefix):
        if Path(p) not in out:
            out.append(Path(p))
    return out


def find_share_dir(package: str) -> Path:
    """``<prefix>/share/<package>`` from AMENT_PREFIX_PATH, then sys.prefix. Raises BagError."""
    for prefix in _prefixes():
        d = prefix / 'share' / package
        if d.is_dir():
            return d
    raise BagError(f'package {package!r} not found under share/ of AMENT_PREFIX_PATH or '
                   f'{sys.prefix}')


def parse_dependencies(text: str, package: str, encoding: str = 'ros2msg') -> list[str]:
    """Dependencies of one definition, sorted as rosbag2's std::set<std::string> iterates."""
    deps: set[str] = set()
    if encoding == 'ros2idl':
        deps.update(_IDL_INCLUDE_RE.findall(text))
    else:
        for t in _MSG_FIELD_TYPE_RE.findall(text):
            if t in _PRIMITIVES:
                continue
            deps.add(t if '/' in t else f'{package}/{t}')
    return sorted(deps, key=lambda s: s.encode())  # std::string compares bytes


@functools.lru_cache(maxsize=None)
def _load(type_name: str, ext: str) -> tuple[str, str] | None:
    """(text, package) of a .msg/.idl, or None when that file does not exist."""
    m = _TYPE_RE.match(type_name)
    if not m:
        raise BagError(f'cannot resolve the definition of {type_name!r}: not "pkg/[msg/]Type"')
    pkg, ns, name = m.groups()
    path = find_share_dir(pkg) / (ns or 'msg') / f'{name}{ext}'
    try:
        data = path.read_bytes()
    except OSError:
        return None
    return data.decode('utf-8'), pkg


def _full_text(root: str, encoding: str) -> str:
    ext = '.idl' if encoding == 'ros2idl' else '.msg'
    seen: set[str] = set()

    def rec(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f'reached max recursion depth resolving definition of {root}')
        loaded = _load(name, ext)
        if loaded is None:
            raise FileNotFoundError(name)
        text, pkg = loaded
        out = [text]
        for dep in parse_dependencies(text, pkg, encoding):
            if dep not in seen:
                seen.add(dep)
                out.append('\n' + _delimiter(dep, encoding) + rec(dep, depth - 1))
        return ''.join(out)

    if encoding == 'ros2idl':
        return _delimiter(root, encoding) + rec(root, _MAX_DEPTH)
    return rec(root, _MAX_DEPTH)


def _delimiter(name: str, encoding: str) -> str:
    return DELIMITER + ('IDL: ' if encoding == 'ros2idl' else 'MSG: ') + name + '\n'


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> MessageDefinition:
    """The complete definition of ``type_name`` as rosbag2 stores it in an MCAP schema.

    ``type_name`` is kept as given for the root (rosbag2 passes the topic type,
    ``pkg/msg/Type``). Raises BagError when the definition files cannot be found.
    """
    normalize_type_name(type_name)
    try:
        return MessageDefinition('ros2msg', _full_text(type_name, 'ros2msg'))
    except FileNotFoundError as first:
        try:
            return MessageDefinition('ros2idl', _full_text(type_name, 'ros2idl'))
        except FileNotFoundError as exc:
            raise BagError(f'no .msg or .idl definition found for {exc.args[0]} (needed by '
                           f'{type_name}; missing .msg: {first.args[0]})') from None


def schema_text(type_name: str) -> str:
    """Just the text of :func:`message_definition`."""
    return message_definition(type_name).text


# ----------------------------------------------------------------------------------------------
# Type hashes.

class _TypeHashStruct(ctypes.Structure):  # rosidl_type_hash_t
    _fields_ = [('version', ctypes.c_uint8), ('value', ctypes.c_uint8 * 32)]


class _MessageTypeSupport(ctypes.Structure):  # rosidl_message_type_support_t (Jazzy)
    _fields_ = [('typesupport_identifier', ctypes.c_char_p), ('data', ctypes.c_void_p),
                ('func', ctypes.c_void_p), ('get_type_hash_func', ctypes.c_void_p),
                ('get_type_description_func', ctypes.c_void_p),
                ('get_type_description_sources_func', ctypes.c_void_p)]


_GET_HASH = ctypes.CFUNCTYPE(ctypes.POINTER(_TypeHashStruct), ctypes.c_void_p)


@functools.lru_cache(maxsize=1)
def _capsule_api() -> tuple[Any, Any]:
    get_name = ctypes.PyDLL(None).PyCapsule_GetName
    get_name.restype, get_name.argtypes = ctypes.c_char_p, [ctypes.py_object]
    get_ptr = ctypes.PyDLL(None).PyCapsule_GetPointer
    get_ptr.restype, get_ptr.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
    return get_name, get_ptr


def _capsule_pointer(capsule: Any) -> int | None:
    get_name, get_ptr = _capsule_api()
    return get_ptr(capsule, get_name(capsule))


def _hash_from_typesupport(msg_class: Any) -> str | None:
    """Ask the generated C type support (what rmw publishes in discovery) for the hash."""
    try:
        ts = getattr(msg_class, '_TYPE_SUPPORT', None)
        if ts is None:
            type(msg_class).__import_type_support__()
            ts = msg_class._TYPE_SUPPORT
        ptr = _capsule_pointer(ts)
        if not ptr:
            return None
        support = _MessageTypeSupport.from_address(ptr)
        if not support.get_type_hash_func:
            return None
        h = _GET_HASH(support.get_type_hash_func)(ptr)
        if not h:
            return None
        h = h.contents
        if h.version != 1:
            return None
        return f'RIHS{h.version:02d}_' + bytes(h.value).hex()
    except Exception:  # noqa: BLE001 - any failure means "not available this way"
        return None


def _hash_from_json(type_name: str) -> str | None:
    """``share/<pkg>/msg/<Type>.json`` (rosidl_generator_type_description output)."""
    m = _TYPE_RE.match(type_name)
    if not m:
        return None
    pkg, ns, name = m.groups()
    full = f'{pkg}/{ns or "msg"}/{name}'
    try:
        data = json.loads((find_share_dir(pkg) / (ns or 'msg') / f'{name}.json').read_text())
    except (OSError, ValueError, BagError):
        return None
    for entry in data.get('type_hashes', []):
        if entry.get('type_name') == full:
            return entry.get('hash_string')
    return None


def _class_for(type_name: str) -> Any:
    pkg, ns, name = normalize_type_name(type_name).split('/')
    try:
        return getattr(importlib.import_module(f'{pkg}.{ns}'), name)
    except (ImportError, AttributeError):
        return None


def type_hash(type_or_class: Any) -> str:
    """RIHS01 hash of a message type: a name ('std_msgs/msg/String'), a message class or
    instance, or an ``rclpy.type_hash.TypeHash`` (``get_publishers_info_by_topic()[i]
    .topic_type_hash``).

    Sources, in order: the class's C type support (``_TYPE_SUPPORT`` -> ``get_type_hash_func``,
    the hash rmw announces), then the installed ``share/<pkg>/msg/<Type>.json``. Raises BagError
    when neither is available; pass the hash explicitly then.
    """
    if type(type_or_class).__name__ == 'TypeHash':
        text = str(type_or_class)
        if _HASH_RE.match(text):
            return text
        raise BagError(f'TypeHash {text!r} is not RIHS01')
    if isinstance(type_or_class, str):
        name = normalize_type_name(type_or_class)
        cls = _class_for(name)
    else:
        cls = type_or_class if isinstance(type_or_class, type) else type(type_or_class)
        name = type_name_of(cls)
    h = _hash_from_typesupport(cls) if cls is not None else None
    if h is None:
        h = _hash_from_json(name)
    if h is None:
        raise BagError(f'no type hash available for {name}: pass type_hash="RIHS01_..." '
                       f'(e.g. str(node.get_publishers_info_by_topic(topic)[0].topic_type_hash))')
    return h


def check_type_hash(value: str) -> str:
    if value == '' or _HASH_RE.match(value or ''):
        return value
    raise BagError(f'type hash {value!r} is not "RIHS01_" followed by 64 hex digits (or "")')


def type_name_of(msg_class: Any) -> str:
    """'pkg/msg/Type' of a generated message class or instance."""
    cls = msg_class if isinstance(msg_class, type) else type(msg_class)
    module = cls.__module__.split('.')
    return f'{module[0]}/{module[1] if len(module) > 1 else "msg"}/{cls.__name__}'
