"""``wpmec node list|info`` and ``wpmec topic list|info|echo|hz|bw``: ros2cli's introspection on rclpy.

These machines have rclpy but no ``ros2`` command, so this module gives the same views on the
rclpy graph API (``get_node_names_and_namespaces``, ``get_topic_names_and_types``,
``get_publishers_info_by_topic`` ...), with the output shape of their ``ros2`` counterparts. They
work against any ROS 2 graph on the domain (``ROS_DOMAIN_ID``): message classes are imported from
the type name the graph reports, and messages are printed from their own field list
(``get_fields_and_field_types()``), so nothing here knows the wpmec topics. ``echo`` prints a
``sensor_msgs/msg/PointCloud2`` as a table, one row per point and one column per field, decoded
from the message's own ``PointField`` list (any cloud: any datatypes, counts, offsets, padding,
endianness); every other type prints as YAML like ``ros2 topic echo``.

There is no ros2 daemon here: every command starts a node (hidden, ``_wpmec_cli_<pid>``); list
and info wait ``--spin-time`` seconds for discovery (and while the graph still changes) before
they answer; echo, hz and bw start as soon as the topic is known.
"""
from __future__ import annotations

import array
import math
import os
import sys
import time
from typing import Any, Callable, TextIO

import numpy as np
import yaml
from wpmec_msgs_py import topics

#: s of discovery before answering. Measured here (Fast DDS, 2 loaded cores): a new process sees
#: the whole graph within 0.05 to 2.5 s. ros2cli has its daemon; without one it waits 0.5 s.
DEFAULT_SPIN_TIME = 3.0
SETTLE = 0.3  # s the graph must stay unchanged at the end of --spin-time
DEFAULT_TRUNCATE_LENGTH = 128  # as ros2 topic echo
HZ_WINDOW = 10000  # as ros2 topic hz
BW_WINDOW = 100  # as ros2 topic bw


class IntrospectionError(RuntimeError):
    """A command cannot answer (unknown node or topic, unusable type, bad field): exit 1."""


# ---------------------------------------------------------------------------------------------
# Names


def expand_name(name: str) -> str:
    """A node or topic name as the graph reports it: relative names are under '/'."""
    name = name.strip()
    return name if name.startswith("/") else "/" + name


def is_hidden(name: str) -> bool:
    """ROS convention: a name with a component starting with '_' is hidden."""
    return any(part.startswith("_") for part in name.split("/"))


def full_node_name(name: str, namespace: str) -> str:
    return (namespace.rstrip("/") + "/" + name) if namespace else "/" + name


# ---------------------------------------------------------------------------------------------
# Message classes from type names


def message_class(type_name: str) -> type:
    """``topics.message_class`` with its error as an IntrospectionError (one line, exit 1)."""
    try:
        return topics.message_class(type_name)
    except ValueError as exc:
        raise IntrospectionError(str(exc)) from None


# ---------------------------------------------------------------------------------------------
# Message -> plain data (what rosidl_runtime_py.message_to_ordereddict gives, without it)


def _is_message(value: Any) -> bool:
    return hasattr(value, "get_fields_and_field_types")


def _element_type(field_type: str) -> tuple[str, str, str]:
    """('sequence'|'bounded'|'array'|'', element type, bound) of a field type string such as
    'sequence<uint8>', 'sequence<int32, 5>', 'double[9]', 'std_msgs/Header'."""
    if field_type.startswith("sequence<") and field_type.endswith(">"):
        inner = field_type[len("sequence<"):-1]
        if "," in inner:
            element, bound = (s.strip() for s in inner.rsplit(",", 1))
            return "bounded", element, bound
        return "sequence", inner, ""
    if field_type.endswith("]") and "[" in field_type:
        element, _, size = field_type[:-1].rpartition("[")
        return "array", element, size.lstrip("<=")
    return "", field_type, ""


def _ros_type_name(element: str) -> str:
    """'sensor_msgs/PointField' -> 'sensor_msgs/msg/PointField' (as ros2 topic echo names it)."""
    parts = element.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else element


def abbreviate_array(value: Any, field_type: str) -> str:
    """ros2 topic echo --no-arr's placeholder for an array or sequence field."""
    kind, element, bound = _element_type(field_type)
    element = _ros_type_name(element)
    if kind == "array":
        return f"<array type: {element}[{bound}]>"
    if kind == "bounded":
        return f"<sequence type: {element}[{bound}], length: {len(value)}>"
    return f"<sequence type: {element}, length: {len(value)}>"


def _plain(value: Any, field_type: str | None, truncate_length: int | None, no_arr: bool,
           no_str: bool) -> Any:
    if _is_message(value):
        return message_to_dict(value, truncate_length=truncate_length, no_arr=no_arr,
                               no_str=no_str)
    if isinstance(value, bytes):  # one octet
        return value[0] if len(value) == 1 else list(value)
    if isinstance(value, str):
        if no_str:
            return f"<string length: <{len(value)}>>"
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + "..."
        return value
    if isinstance(value, bool) or value is None:
        return value
    if isinstance(value, (int, float)):
        return value
    item = getattr(value, "item", None)
    if item is not None and getattr(value, "ndim", 1) == 0:  # numpy scalar
        return item()
    if isinstance(value, (list, tuple, array.array)) or hasattr(value, "tolist"):
        if no_arr and field_type is not None:
            return abbreviate_array(value, field_type)
        element = _element_type(field_type)[1] if field_type else None
        seq = list(value.tolist() if hasattr(value, "tolist") and not isinstance(value, list)
                   else value)
        cut = truncate_length is not None and len(seq) > truncate_length
        if cut:
            seq = seq[:truncate_length]
        out = [_plain(v, element, truncate_length, no_arr, no_str) for v in seq]
        return out + ["..."] if cut else out
    return str(value)


def message_to_dict(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False,
                    no_str: bool = False) -> dict[str, Any]:
    """A message as nested dicts/lists/scalars in field order, from its own field list."""
    return {name: _plain(getattr(msg, name), ftype, truncate_length, no_arr, no_str)
            for name, ftype in msg.get_fields_and_field_types().items()}


def _yaml_dumper():

    class Dumper(yaml.SafeDumper):
        def ignore_aliases(self, data):
            return True
    return Dumper


def to_yaml(data: Any, *, flow_style: bool = False) -> str:
    return yaml.dump(data, Dumper=_yaml_dumper(), sort_keys=False, allow_unicode=True,
                     width=sys.maxsize, default_flow_style=flow_style)


def message_to_yaml(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False,
                    no_str: bool = False, flow_style: bool = False) -> str:
    """The YAML ``ros2 topic echo`` prints for a message."""
    return to_yaml(message_to_dict(msg, truncate_length=truncate_length, no_arr=no_arr,
                                   no_str=no_str), flow_style=flow_style)


def message_to_csv(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False,
                   no_str: bool = False) -> str:
    """All fields, recursively, comma separated (``ros2 topic echo --csv``)."""
    def flat(value: Any, field_type: str | None) -> str:
        if _is_message(value):
            return message_to_csv(value, truncate_length=truncate_length, no_arr=no_arr,
                                  no_str=no_str)
        plain = _plain(value, field_type, None, no_arr, no_str)
        if isinstance(plain, list):
            element = _element_type(field_type)[1] if field_type else None
            items = list(value)
            cut = truncate_length is not None and len(items) > truncate_length
            parts = [flat(v, element) for v in items[:truncate_length if cut else None]]
            return ",".join(parts + (["..."] if cut else []))
        if isinstance(plain, str) and truncate_length is not None and len(plain) > truncate_length:
            return plain[:truncate_length] + "..."
        return str(plain)
    result = ""
    for n, t in msg.get_fields_and_field_types().items():  # as ros2: no comma after an empty start
        result += ("," if result else "") + flat(getattr(msg, n), t)
    return result


# ---------------------------------------------------------------------------------------------
# sensor_msgs/PointCloud2 -> rows, from the message's own PointField list

#: PointField datatype -> (name, numpy type code)
POINTFIELD_TYPES = {1: ("int8", "i1"), 2: ("uint8", "u1"), 3: ("int16", "i2"),
                    4: ("uint16", "u2"), 5: ("int32", "i4"), 6: ("uint32", "u4"),
                    7: ("float32", "f4"), 8: ("float64", "f8")}
POINTFIELD_CODES = {name: code for name, code in POINTFIELD_TYPES.values()}


def cloud_columns(msg: Any) -> list[tuple[str, str, int, int]]:
    """(column name, datatype name, offset, count) per decodable PointField, in offset order.
    Empty or repeated names get a suffix; unknown datatypes are left out (the caller says so)."""
    seen: dict[str, int] = {}
    cols = []
    for i, f in enumerate(msg.fields):
        if f.datatype not in POINTFIELD_TYPES:
            continue
        name = f.name or f"field_{i}"
        if name in seen:
            seen[name] += 1
            name = f"{name}_{seen[name]}"
        else:
            seen[name] = 0
        cols.append((name, POINTFIELD_TYPES[f.datatype][0], int(f.offset), max(1, int(f.count))))
    return sorted(cols, key=lambda c: c[2])


def cloud_rows(msg: Any):
    """The points of a PointCloud2 as a numpy structured array (native byte order), one field per
    decodable PointField (count > 1 as a sub-array), rows in order (height x width flattened)."""
    cols = cloud_columns(msg)
    order = ">" if msg.is_bigendian else "<"
    height, width, step = int(msg.height), int(msg.width), int(msg.point_step)
    for name, dtype, offset, count in cols:
        if offset + np.dtype(POINTFIELD_CODES[dtype]).itemsize * count > step:
            raise IntrospectionError(f"PointField {name!r} (offset {offset}, {count} x {dtype}) "
                                     f"does not fit point_step {step}")
    native = np.dtype([(c[0], POINTFIELD_CODES[c[1]], (c[3],)) if c[3] > 1
                       else (c[0], POINTFIELD_CODES[c[1]]) for c in cols])
    out = np.empty(height * width, dtype=native)
    if not len(out) or not cols:
        return out
    wire = np.dtype({"names": [c[0] for c in cols],
                     "formats": [(order + POINTFIELD_CODES[c[1]], (c[3],)) if c[3] > 1
                                 else order + POINTFIELD_CODES[c[1]] for c in cols],
                     "offsets": [c[2] for c in cols], "itemsize": step})
    row_step = int(msg.row_step) or width * step
    data = msg.data if isinstance(msg.data, (bytes, bytearray)) else memoryview(msg.data).cast("B")
    need = (height - 1) * row_step + width * step
    if row_step < width * step or len(data) < need:
        raise IntrospectionError(f"data holds {len(data)} bytes, too few for {height} x {width} "
                                 f"points of {step} bytes (row_step {msg.row_step})")
    # rows may be padded (row_step > width * point_step): a strided view takes each row's points
    points = np.ndarray((height, width), dtype=wire, buffer=data, strides=(row_step, step))
    for c in cols:
        out[c[0]] = points[c[0]].reshape((height * width,) + points[c[0]].shape[2:])
    return out


def _table_columns(rows) -> list[tuple[str, Any]]:
    """(header, 1-D column) pairs; count > 1 fields become name[0], name[1], ..."""
    out = []
    for name in rows.dtype.names:
        col = rows[name]
        if col.ndim == 1:
            out.append((name, col))
        else:
            out.extend((f"{name}[{k}]", col[:, k]) for k in range(col.shape[1]))
    return out


def format_number(v: Any, precise: bool = False) -> str:
    """Integers as they are; floats at full precision (repr) or 10 significant digits, always
    with a '.' or an exponent so that they read as floats."""
    if isinstance(v, float):
        if precise or not math.isfinite(v):
            return repr(v)
        text = format(v, ".10g")
        return text if any(c in text for c in ".en") else text + ".0"
    return str(v)


def format_table(rows, *, max_rows: int | None = None, indent: str = "  ") -> str:
    """Aligned text: a header of column names, then one line per row (numbers right-aligned)."""
    cols = _table_columns(rows)
    shown = len(rows) if max_rows is None else min(len(rows), max_rows)
    cells = [[h for h, _ in cols]] + [[format_number(c[i].item()) for _, c in cols]
                                      for i in range(shown)]
    widths = [max(len(r[j]) for r in cells) for j in range(len(cols))]
    lines = [indent + "  ".join(cell.rjust(w) for cell, w in zip(r, widths)) for r in cells]
    if shown < len(rows):
        lines.append(f"{indent}... ({len(rows) - shown} more rows; --full-length shows all)")
    return "\n".join(lines) + "\n"


def cloud_to_text(msg: Any, *, truncate_length: int | None = DEFAULT_TRUNCATE_LENGTH,
                  no_str: bool = False) -> str:
    """A PointCloud2 as ``ros2 topic echo`` would print it, but with ``fields`` one line each and
    ``data`` decoded into ``rows``: a table with one column per field."""
    out = []
    skipped = [f for f in msg.fields if f.datatype not in POINTFIELD_TYPES]
    for name, ftype in msg.get_fields_and_field_types().items():
        value = getattr(msg, name)
        if name == "fields":
            out.append("fields:\n" if value else "fields: []\n")
            for f in value:
                kind = POINTFIELD_TYPES.get(f.datatype, (f"unknown datatype {f.datatype}",))[0]
                out.append(f"- {{name: {f.name}, offset: {f.offset}, datatype: {f.datatype}, "
                           f"count: {f.count}}}  # {kind}\n")
        elif name == "data":
            out.append(f"data: '<{len(value)} bytes: {msg.height * msg.width} points, "
                       "decoded in rows>'\n")
        else:
            out.append(to_yaml({name: _plain(value, ftype, truncate_length, False, no_str)}))
    rows = cloud_rows(msg)
    note = f"  # {', '.join(repr(f.name) for f in skipped)}: unknown datatype, not shown" \
        if skipped else ""
    if not len(rows) or not rows.dtype.names:
        out.append(f"rows: []{note}\n")
    else:
        out.append(f"rows:{note}\n")
        out.append(format_table(rows, max_rows=truncate_length))
    return "".join(out)


def cloud_to_csv(msg: Any, *, header: bool) -> str:
    """One line per point: the message stamp (s), then every column at full precision."""
    rows = cloud_rows(msg)
    cols = _table_columns(rows)
    stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    lines = [",".join(["stamp"] + [h for h, _ in cols])] if header else []
    for i in range(len(rows)):
        lines.append(",".join([repr(stamp)] + [format_number(c[i].item(), precise=True)
                                                for _, c in cols]))
    return "\n".join(lines) + ("\n" if lines else "")


# ---------------------------------------------------------------------------------------------
# A short-lived node on the graph


_shared: list = []  # the context of shared_context(), when one is open
_nodes_made = 0


class shared_context:
    """Run several commands in one process on one rclpy context (one DDS participant).

    A command normally brings up its own context and shuts it down. When a process deletes its
    participant and makes a new one right away, Fast DDS can take seconds to rediscover the
    graph (measured: 0.3 to over 3 s), so in-process callers that run many commands (tests,
    tools) open one context for all of them::

        with introspect.shared_context():
            ...  # every GraphNode (every command) made here uses it

    It holds a node of its own: rmw_fastrtps deletes a context's participant with its last node.
    """

    def __enter__(self):
        import rclpy
        from rclpy.signals import SignalHandlerOptions
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.keeper = rclpy.create_node(f"_wpmec_cli_{os.getpid()}", context=self.context,
                                        enable_rosout=False, start_parameter_services=False)
        _shared.append(self.context)
        return self.context

    def __exit__(self, *exc):
        import rclpy
        _shared.remove(self.context)
        self.keeper.destroy_node()
        rclpy.try_shutdown(context=self.context)


class GraphNode:
    """rclpy context + hidden node + executor; a context manager that always shuts down what it
    started (the node, and the context unless it is a ``shared_context``)."""

    def __init__(self, spin_time: float = DEFAULT_SPIN_TIME):
        global _nodes_made
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        self.spin_time = spin_time
        self.own_context = not _shared
        if self.own_context:
            self.context = rclpy.Context()
            # Python's own SIGINT handling (KeyboardInterrupt) ends a command; rclpy's would not.
            rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        else:
            self.context = _shared[-1]
        _nodes_made += 1
        suffix = "" if self.own_context else f"_{_nodes_made}"
        self.node = rclpy.create_node(f"_wpmec_cli_{os.getpid()}{suffix}", context=self.context,
                                      enable_rosout=False, start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._born = time.monotonic()

    def snapshot(self):
        return (tuple(self.node.get_node_names_and_namespaces()),
                tuple((n, tuple(t)) for n, t in self.node.get_topic_names_and_types()))

    def discover(self) -> None:
        """Wait until the node has existed ``spin_time`` seconds (discovery runs meanwhile), and
        then while the graph still changes (until it has been still for SETTLE s, at most
        another ``spin_time``)."""
        self.spin(max(0.0, self.spin_time - (time.monotonic() - self._born)))
        if not self.spin_time:
            return
        end = time.monotonic() + self.spin_time
        last, still_since = self.snapshot(), time.monotonic()
        while time.monotonic() < end and time.monotonic() - still_since < SETTLE:
            self.spin(0.05)
            now = self.snapshot()
            if now != last:
                last, still_since = now, time.monotonic()

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return
            self.executor.spin_once(timeout_sec=min(left, 0.1))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        import rclpy
        try:
            self.executor.shutdown()
            self.node.destroy_node()
        finally:
            if self.own_context:
                rclpy.try_shutdown(context=self.context)

    # -- graph queries ---------------------------------------------------------------------------
    def nodes(self, include_hidden: bool = False) -> list[str]:
        names = [full_node_name(n, ns) for n, ns in self.node.get_node_names_and_namespaces()]
        return sorted(n for n in names if include_hidden or not is_hidden(n))

    def topics(self, include_hidden: bool = False) -> list[tuple[str, list[str]]]:
        return sorted((n, t) for n, t in self.node.get_topic_names_and_types()
                      if include_hidden or not is_hidden(n))

    def topic_types(self, topic: str) -> list[str]:
        return dict(self.node.get_topic_names_and_types()).get(topic, [])

    def wait_for_type(self, topic: str, timeout: float | None, err: TextIO) -> str:
        """The type of ``topic`` as soon as the graph knows it, waiting for it to appear (ros2
        topic echo/hz/bw do too); warns once ``spin_time`` has passed without it."""
        warned = False
        start = time.monotonic()
        while True:
            types = self.topic_types(topic)
            if len(types) > 1:
                raise IntrospectionError(f"cannot subscribe to {topic!r}: it has more than one "
                                         f"type: [{', '.join(types)}]")
            if types:
                return types[0]
            waited = time.monotonic() - start
            if not warned and waited >= self.spin_time:
                print(f"WARNING: topic [{topic}] does not appear to be published yet", file=err,
                      flush=True)
                warned = True
            if timeout is not None and waited > timeout:
                raise IntrospectionError(f"topic {topic!r} did not appear within {timeout} s")
            self.spin(0.05)

    def subscription_qos(self, topic: str, args, *, live: bool = False) -> Any:
        """ros2cli's choice: sensor-data depth, reliability/durability of the publishers when
        they all agree (so a reliable or transient-local publisher is matched in kind), unless
        given on the command line. ``live`` (hz, bw): volatile unless given, since the history
        a transient-local publisher sends at matching arrives as a burst, not at its rate."""
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        pubs = self.node.get_publishers_info_by_topic(topic)
        rel = {p.qos_profile.reliability for p in pubs}
        dur = {p.qos_profile.durability for p in pubs}
        reliability = (ReliabilityPolicy.RELIABLE if rel == {ReliabilityPolicy.RELIABLE}
                       else ReliabilityPolicy.BEST_EFFORT)
        durability = (DurabilityPolicy.TRANSIENT_LOCAL
                      if dur == {DurabilityPolicy.TRANSIENT_LOCAL} and not live
                      else DurabilityPolicy.VOLATILE)
        if getattr(args, "qos_reliability", None):
            reliability = ReliabilityPolicy[args.qos_reliability.upper()]
        if getattr(args, "qos_durability", None):
            durability = DurabilityPolicy[args.qos_durability.upper()]
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=getattr(args, "qos_depth", 10),
                          reliability=reliability, durability=durability)


# ---------------------------------------------------------------------------------------------
# node list | info


def node_list(args, out: TextIO, err: TextIO) -> int:
    with GraphNode(args.spin_time) as g:
        g.discover()
        names = g.nodes(include_hidden=args.all)
    if args.count_nodes:
        print(len(names), file=out)
        return 0
    if len(set(names)) != len(names):
        print("WARNING: Be aware that there are nodes in the graph that share an exact name, "
              "which can have unintended side effects.", file=err)
    for n in names:
        print(n, file=out)
    return 0


def _print_names_and_types(items, out: TextIO) -> None:
    print(*[f"    {name}: {', '.join(types)}" for name, types in items], sep="\n", file=out)


def node_info(args, out: TextIO, err: TextIO) -> int:
    from rclpy.action.graph import (get_action_client_names_and_types_by_node,
                                    get_action_server_names_and_types_by_node)
    wanted = expand_name(args.node_name)
    with GraphNode(args.spin_time) as g:
        g.discover()
        matches = [(n, ns) for n, ns in g.node.get_node_names_and_namespaces()
                   if full_node_name(n, ns) == wanted]
        if not matches:
            raise IntrospectionError(f"Unable to find node '{wanted}'")
        if len(matches) > 1:
            print(f"There are {len(matches)} nodes in the graph with the exact name "
                  f"\"{wanted}\". You are seeing information about only one of them.", file=err)
        name, ns = matches[0]

        def visible(items):
            return sorted((n, t) for n, t in items if args.include_hidden or not is_hidden(n))
        n = g.node
        sections = [
            ("Subscribers", n.get_subscriber_names_and_types_by_node(name, ns)),
            ("Publishers", n.get_publisher_names_and_types_by_node(name, ns)),
            ("Service Servers", n.get_service_names_and_types_by_node(name, ns)),
            ("Service Clients", n.get_client_names_and_types_by_node(name, ns)),
            ("Action Servers", get_action_server_names_and_types_by_node(n, name, ns)),
            ("Action Clients", get_action_client_names_and_types_by_node(n, name, ns)),
        ]
    print(wanted, file=out)
    for title, items in sections:
        print(f"  {title}:", file=out)
        _print_names_and_types(visible(items), out)
    return 0


# ---------------------------------------------------------------------------------------------
# topic list | info


def topic_list(args, out: TextIO, err: TextIO) -> int:
    with GraphNode(args.spin_time) as g:
        g.discover()
        topics = g.topics(include_hidden=args.include_hidden_topics)
        if args.verbose:
            counts = {name: (g.node.count_publishers(name), g.node.count_subscribers(name))
                      for name, _ in topics}
    if args.count_topics:
        print(len(topics), file=out)
        return 0
    if args.verbose:
        for title, k, what in (("Published topics", 0, "publisher"),
                               ("Subscribed topics", 1, "subscriber")):
            print(f"{title}:", file=out)
            for name, types in topics:
                c = counts[name][k]
                if c:
                    print(f" * {name} [{', '.join(types)}] {c} {what}{'s' if c > 1 else ''}",
                          file=out)
            print(file=out)
        return 0
    for name, types in topics:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name, file=out)
    return 0


def topic_info(args, out: TextIO, err: TextIO) -> int:
    topic = expand_name(args.topic_name)
    end = "\n\n" if args.verbose else "\n"
    with GraphNode(args.spin_time) as g:
        g.discover()
        types = g.topic_types(topic)
        if not types:
            raise IntrospectionError(f"Unknown topic '{topic}'")
        pubs = g.node.get_publishers_info_by_topic(topic)
        subs = g.node.get_subscriptions_info_by_topic(topic)
    print(f"Type: {'; '.join(types)}", end=end, file=out)
    for title, infos in (("Publisher count", pubs), ("Subscription count", subs)):
        print(f"{title}: {len(infos)}", end=end, file=out)
        if args.verbose:
            for info in sorted(infos, key=lambda i: (i.node_namespace, i.node_name)):
                print(info, end=end, file=out)
    return 0


# ---------------------------------------------------------------------------------------------
# topic echo


def _select_field(msg: Any, path: str) -> Any:
    """msg.a.b, with [i] indexing allowed (e.g. 'data[3]', 'markers[0].pose')."""
    value = msg
    for part in path.split("."):
        name, _, index = part.partition("[")
        try:
            if name:
                if not _is_message(value) or name not in value.get_fields_and_field_types():
                    raise AttributeError(name)
                value = getattr(value, name)
            while index:
                i, _, index = index.partition("]")
                value = value[int(i)]
                index = index.lstrip("[")
        except (AttributeError, IndexError, ValueError, TypeError):
            raise IntrospectionError(f"Invalid field value '{path}'") from None
    return value


def is_pointcloud2(value: Any) -> bool:
    cls = type(value)
    return cls.__name__ == "PointCloud2" and cls.__module__.startswith("sensor_msgs.msg")


class EchoFormatter:
    """Turns each message (or the --field of it) into the text ``wpmec topic echo`` prints."""

    def __init__(self, args):
        self.args = args
        self.truncate = None if args.full_length else args.truncate_length
        self.csv_header_done = False

    def __call__(self, msg: Any) -> str:
        a = self.args
        value = _select_field(msg, a.field) if a.field else msg
        decode = is_pointcloud2(value) and not a.no_decode and not a.no_arr
        if a.csv:
            if decode:
                text = cloud_to_csv(value, header=not self.csv_header_done)
                self.csv_header_done = True
                return text
            if _is_message(value):
                return message_to_csv(value, truncate_length=self.truncate, no_arr=a.no_arr,
                                      no_str=a.no_str) + "\n"
            return str(_plain(value, None, self.truncate, a.no_arr, a.no_str)) + "\n"
        if decode:
            return cloud_to_text(value, truncate_length=self.truncate, no_str=a.no_str) + "---\n"
        if _is_message(value):
            return message_to_yaml(value, truncate_length=self.truncate, no_arr=a.no_arr,
                                   no_str=a.no_str, flow_style=a.flow_style) + "---\n"
        plain = _plain(value, None, self.truncate, a.no_arr, a.no_str)
        if isinstance(plain, list):
            return to_yaml(plain, flow_style=a.flow_style) + "---\n"
        if isinstance(plain, bool):
            return ("true" if plain else "false") + "\n---\n"
        return f"{plain}\n---\n"


def topic_echo(args, out: TextIO, err: TextIO, *, on_message: Callable | None = None) -> int:
    """Print each message; ``on_message(msg)`` sees each one too (tests, tools)."""
    from rclpy.serialization import deserialize_message
    topic = expand_name(args.topic_name)
    fmt = EchoFormatter(args)
    received = 0
    with GraphNode(args.spin_time) as g:
        type_name = args.message_type or g.wait_for_type(topic, args.timeout, err)
        cls = message_class(type_name)
        qos = g.subscription_qos(topic, args)
        done = []

        def callback(data):
            nonlocal received
            if args.raw:
                text = f"{data!r}\n---\n"
                msg = deserialize_message(data, cls) if on_message else None
            else:
                msg = data
                text = fmt(msg)
            out.write(text)
            out.flush()
            received += 1
            if on_message:
                on_message(msg)
            if args.once:
                done.append(True)

        g.node.create_subscription(cls, topic, callback, qos, raw=args.raw)
        start = time.monotonic()
        while not done:
            g.executor.spin_once(timeout_sec=0.1)
            if args.timeout is not None and time.monotonic() - start > args.timeout:
                break
    if args.once and not received:
        raise IntrospectionError(f"no message on {topic!r} within {args.timeout} s")
    return 0


# ---------------------------------------------------------------------------------------------
# topic hz | bw


class RateWindow:
    """Message arrival times in a sliding window: rate and interval statistics (ros2 topic hz)."""

    def __init__(self, window: int):
        self.window = window
        self.last: float | None = None
        self.deltas: list[float] = []

    def add(self, t: float) -> None:
        if self.last is not None:
            self.deltas.append(t - self.last)
            if len(self.deltas) > self.window:
                del self.deltas[0]
        self.last = t

    def stats(self) -> dict[str, float] | None:
        if not self.deltas:
            return None
        n = len(self.deltas)
        mean = sum(self.deltas) / n
        return {"rate": 1.0 / mean if mean > 0 else 0.0, "min": min(self.deltas),
                "max": max(self.deltas),
                "std_dev": math.sqrt(sum((d - mean) ** 2 for d in self.deltas) / n),
                "window": n}


def format_hz(s: dict[str, float]) -> str:
    return (f"average rate: {s['rate']:.3f}\n\tmin: {s['min']:.3f}s max: {s['max']:.3f}s "
            f"std dev: {s['std_dev']:.5f}s window: {s['window']}")


def _run_measure(args, out, err, *, on_data, report, announce: bool = False,
                 every: float = 1.0) -> None:
    """Subscribe raw to the topic, call ``report()`` every ``every`` s until --duration/Ctrl-C."""
    topic = expand_name(args.topic_name)
    with GraphNode(args.spin_time) as g:
        cls = message_class(g.wait_for_type(topic, args.timeout, err))
        g.node.create_subscription(cls, topic, on_data,
                                   g.subscription_qos(topic, args, live=True), raw=True)
        if announce:
            print(f"Subscribed to [{topic}]", file=out, flush=True)
        start = next_report = time.monotonic()
        while args.duration is None or time.monotonic() - start < args.duration:
            g.executor.spin_once(timeout_sec=0.05)
            if time.monotonic() >= next_report + every:
                next_report = time.monotonic()
                report()


def topic_hz(args, out: TextIO, err: TextIO) -> list[dict[str, float]]:
    """Print the rate every second (like ros2 topic hz); returns every printed statistic."""
    win = RateWindow(args.window)
    printed: list[dict[str, float]] = []

    def report():
        s = win.stats()
        if s is not None:
            printed.append(s)
            print(format_hz(s), file=out, flush=True)
    _run_measure(args, out, err, on_data=lambda _: win.add(time.monotonic()), report=report)
    return printed


def _size(num_bytes: float, unit: str) -> str:
    scale = {"B": 1, "KB": 1e3, "MB": 1e6}[unit]
    return f"{num_bytes / scale:.0f} B" if unit == "B" else f"{num_bytes / scale:.2f} {unit}"


def format_bw(s: dict[str, float]) -> str:
    unit = "B" if s["bytes_per_s"] < 1e3 else "KB" if s["bytes_per_s"] < 1e6 else "MB"
    return (f"{_size(s['bytes_per_s'], unit)}/s from {s['n']} messages\n\tMessage size mean: "
            f"{_size(s['mean'], unit)} min: {_size(s['min'], unit)} max: {_size(s['max'], unit)}")


def topic_bw(args, out: TextIO, err: TextIO) -> list[dict[str, float]]:
    """Print the bandwidth every second (like ros2 topic bw); returns every printed statistic."""
    times: list[float] = []
    sizes: list[int] = []
    printed: list[dict[str, float]] = []

    def on_data(data: bytes):
        times.append(time.monotonic())
        sizes.append(len(data))
        if len(times) > args.window:
            del times[0], sizes[0]

    def report():
        if len(times) < 2:
            return
        now = time.monotonic()
        total = sum(sizes)
        s = {"bytes_per_s": total / (now - times[0]), "n": len(sizes), "mean": total / len(sizes),
             "min": min(sizes), "max": max(sizes)}
        printed.append(s)
        print(format_bw(s), file=out, flush=True)
    _run_measure(args, out, err, on_data=on_data, report=report, announce=True)
    return printed


__all__ = ["message_class", "message_to_dict", "message_to_yaml",
           "message_to_csv", "cloud_rows", "cloud_to_text", "cloud_to_csv", "format_table",
           "GraphNode", "shared_context", "RateWindow", "IntrospectionError"]

