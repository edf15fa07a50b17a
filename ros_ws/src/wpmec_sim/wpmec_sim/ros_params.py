"""Config dataclasses <-> ROS 2 parameters: one declaration per field, with descriptor and range.

A node declares every field of ``WpmecConfig`` (and of its own node-parameter dataclass) as a
parameter named ``section.field`` (nested YAML in a params file), with the field's doc as the
description and its bounds as an Integer/FloatingPointRange where ROS can express them. After
declaring, ``read_config`` rebuilds the dataclass and runs the project's validator, so an
invalid value stops the node at start with the field, the value and the allowed range.

Every parameter has a fixed type (the field's: ``ros2 param set sim.rate fast`` is refused with
"Wrong parameter type") and is ``read_only`` unless the node names it among its ``dynamic``
fields: those it applies on the running node. ``watch_parameters`` registers the node's
set-parameters callback for them: the new value is checked by the same validator as at start
(a refusal's reason names the field and the allowed range, and the value stays as it was), then
handed to the node, which applies it at once. A params file may write ``60`` for a float field
(or a list of integers for a list of floats): the override is converted before it is declared,
as the value means the same.
"""
from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.parameter import Parameter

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


def _convert_override(node, name: str, kind) -> None:
    """A params file's integer for a float field (or integers for a list of floats) becomes the
    float it means, before the typed declaration would refuse it. (``_parameter_overrides`` is
    rclpy's: the values of --params-file and -p, by name.)"""
    over = node._parameter_overrides.get(name)
    if over is None:
        return
    if kind is float and over.type_ == Parameter.Type.INTEGER:
        node._parameter_overrides[name] = Parameter(name, value=float(over.value))
    elif typing.get_origin(kind) is tuple and over.type_ == Parameter.Type.INTEGER_ARRAY:
        node._parameter_overrides[name] = Parameter(name, value=[float(v) for v in over.value])


def declare_dataclass(node, cls, prefix: str = "", dynamic: frozenset[str] = frozenset()) -> None:
    """Declare one parameter per (nested) field of ``cls``, defaulting to the field's default,
    typed as the field, read-only unless its name (``prefix`` + field) is in ``dynamic``."""
    hints = typing.get_type_hints(cls)
    default = cls()
    for f in dataclasses.fields(cls):
        kind = hints[f.name]
        name = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(kind):
            declare_dataclass(node, kind, name + ".", dynamic)
            continue
        value = getattr(default, f.name)
        if isinstance(value, tuple):
            value = [float(v) for v in value]
        # rclpy checks the type and the inclusive range; strict bounds are the validator's.
        desc = _descriptor(f, kind)
        desc.read_only = name not in dynamic
        _convert_override(node, name, kind)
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


def watch_parameters(node, cls, prefix: str, current, apply) -> None:
    """Take sets of the runtime fields of ``cls`` (the ones declared dynamic; rclpy refuses the
    read-only ones and wrong types before this is asked): ``current()`` is the node's dataclass
    now; the changed one is validated (the whole object, so a cross-field rule holds too) and,
    when valid, given to ``apply`` before the parameter takes the value; when not, the set is
    refused with the validator's reason (field, value, allowed range)."""
    names = {f.name for f in dataclasses.fields(cls)}

    def on_set(params) -> SetParametersResult:
        changes = {p.name[len(prefix):]: p.value for p in params
                   if p.name.startswith(prefix) and p.name[len(prefix):] in names}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            new = dataclasses.replace(current(), **changes)
            validate(new, prefix)
            apply(new)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)
    node.add_on_set_parameters_callback(on_set)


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


__all__ = ["declare_dataclass", "read_dataclass", "watch_parameters", "write_params_file", "fail_start",
           "ConfigError"]
