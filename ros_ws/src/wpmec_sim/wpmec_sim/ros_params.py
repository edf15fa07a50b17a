"""Config dataclasses <-> ROS 2 parameters: one declaration per field, with descriptor and range.

A node declares every field of ``WpmecConfig`` (and of its own node-parameter dataclass) as a
parameter named ``section.field`` (nested YAML in a params file), with the field's doc as the
description and its bounds as an Integer/FloatingPointRange where ROS can express them. After
declaring, ``read_config`` rebuilds the dataclass and runs the project's validator, so an
invalid value stops the node at start with the field, the value and the allowed range.
"""
from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from .config import ConfigError, from_dict, to_dict, validate


def _descriptor(f: dataclasses.Field, kind) -> ParameterDescriptor:
    meta = f.metadata
    d = ParameterDescriptor(description=meta.get("doc", "") + (
        f" [{meta['unit']}]" if meta.get("unit") else ""))
    lo = meta.get("ge") if meta.get("ge") is not None else meta.get("gt")
    hi = meta.get("le") if meta.get("le") is not None else meta.get("lt")
    if meta.get("choices"):
        d.additional_constraints = "one of: " + ", ".join(map(str, meta["choices"]))
    # ROS ranges are inclusive; strict bounds are enforced by the validator after reading.
    if kind is int and lo is not None and hi is not None:
        d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(min(hi, 2**63 - 1)),
                                        step=0)]
    elif kind is float and lo is not None and hi is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                     step=0.0)]
    elif lo is not None or hi is not None:
        d.additional_constraints = (d.additional_constraints + " " if d.additional_constraints
                                    else "") + f"range {lo} .. {hi}"
    return d


def declare_dataclass(node, cls, prefix: str = "") -> None:
    """Declare one parameter per (nested) field of ``cls``, defaulting to the field's default."""
    hints = typing.get_type_hints(cls)
    default = cls()
    for f in dataclasses.fields(cls):
        kind = hints[f.name]
        name = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(kind):
            declare_dataclass(node, kind, name + ".")
            continue
        value = getattr(default, f.name)
        if isinstance(value, tuple):
            value = [float(v) for v in value]
        # dynamic typing: a params file may write 60 for a float; the validator coerces and
        # checks it. rclpy checks the inclusive range; strict bounds are the validator's.
        desc = _descriptor(f, kind)
        desc.dynamic_typing = True
        try:
            node.declare_parameter(name, value, desc)
        except Exception as exc:  # rclpy's InvalidParameterValueException and friends
            raise ConfigError(f"{name}: {exc}") from None


def read_dataclass(node, cls, prefix: str = ""):
    """Rebuild and validate ``cls`` from the node's parameters (ConfigError when invalid)."""
    hints = typing.get_type_hints(cls)
    data: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        kind = hints[f.name]
        name = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(kind):
            data[f.name] = to_dict(read_dataclass(node, kind, name + "."))
            continue
        data[f.name] = node.get_parameter(name).value
    obj = from_dict(cls, data)
    if not prefix:
        validate(obj)
    return obj


def node_params_yaml(node_name: str, *sections: dict[str, Any]) -> dict[str, Any]:
    """The ``<node>: {ros__parameters: {...}}`` mapping of a ROS 2 params file."""
    merged: dict[str, Any] = {}
    for s in sections:
        merged.update(s)
    return {node_name: {"ros__parameters": merged}}


def nest(flat: dict[str, Any]) -> dict[str, Any]:
    """{'a.b': 1} -> {'a': {'b': 1}}: the nested form ROS 2 params files use."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        node = out
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return out


def write_params_file(path: Path, nodes: dict[str, dict[str, Any]]) -> Path:
    """Write a ROS 2 params file for several nodes (``{name: flat-or-nested params}``)."""
    import yaml
    doc = {}
    for name, params in nodes.items():
        doc.update(node_params_yaml(name, nest(params)))
    class NoAliases(yaml.SafeDumper):  # rcl's params parser refuses YAML anchors/aliases
        def ignore_aliases(self, data):
            return True
    path.write_text(yaml.dump(doc, Dumper=NoAliases, sort_keys=False))
    return path


def fail_start(node, exc: Exception) -> None:
    """Log why the node cannot start, in one line, and raise SystemExit(2)."""
    node.get_logger().fatal(f"invalid parameter: {exc}")
    raise SystemExit(2)


__all__ = ["declare_dataclass", "read_dataclass", "write_params_file", "fail_start",
           "ConfigError"]
