"""The one validated configuration of a WPMEC scenario (``shared/docs/model.md`` sections 1-7).

Every parameter lives here once, with its default, unit and allowed range. A configuration is
loaded from YAML (``load_config``), overridden from the command line (``key.sub=value``) or from
ROS parameters, and validated as a whole before anything runs: a bad value raises
``ConfigError`` naming the field, the value and the allowed range.

The validator (``validate``) works on any dataclass whose fields carry range metadata made by
``param()``, so the training configurations of ``wpmec_scheduler`` use the same machinery.
"""
from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml


class ConfigError(ValueError):
    """An invalid configuration value: the message names the field, the value and the range."""


def param(default: Any, doc: str, *, ge=None, gt=None, le=None, lt=None, choices=None,
          unit: str = "") -> Any:
    """A dataclass field with its documentation and allowed range.

    ge/gt/le/lt bound numbers (inclusive/exclusive), choices lists the allowed values.
    """
    meta = dict(doc=doc, ge=ge, gt=gt, le=le, lt=lt, choices=choices, unit=unit)
    if isinstance(default, (list, tuple)):
        return field(default_factory=lambda d=tuple(default): d, metadata=meta)
    return field(default=default, metadata=meta)


def _range_text(meta: Mapping[str, Any]) -> str:
    if meta.get("choices") is not None:
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    lo = ("[" + repr(meta["ge"])) if meta.get("ge") is not None else (
        ("(" + repr(meta["gt"])) if meta.get("gt") is not None else "(-inf")
    hi = (repr(meta["le"]) + "]") if meta.get("le") is not None else (
        (repr(meta["lt"]) + ")") if meta.get("lt") is not None else "inf)")
    return f"{lo}, {hi}"


def _check_number(path: str, value: Any, meta: Mapping[str, Any], want_int: bool) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{path} = {value!r}: expected {'an integer' if want_int else 'a number'}"
                          f" in {_range_text(meta)}")
    if want_int and not float(value).is_integer():
        raise ConfigError(f"{path} = {value!r}: expected an integer in {_range_text(meta)}")
    if not math.isfinite(value):
        raise ConfigError(f"{path} = {value!r}: must be finite, allowed range {_range_text(meta)}")
    ok = True
    if meta.get("ge") is not None and not value >= meta["ge"]:
        ok = False
    if meta.get("gt") is not None and not value > meta["gt"]:
        ok = False
    if meta.get("le") is not None and not value <= meta["le"]:
        ok = False
    if meta.get("lt") is not None and not value < meta["lt"]:
        ok = False
    if not ok:
        raise ConfigError(f"{path} = {value!r}: out of range, allowed {_range_text(meta)}")


def _field_types(cls) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def validate(obj: Any, prefix: str = "") -> None:
    """Check every field of a (nested) config dataclass against its metadata; raise ConfigError."""
    hints = _field_types(type(obj))
    for f in dataclasses.fields(obj):
        path = f"{prefix}{f.name}"
        value = getattr(obj, f.name)
        kind = hints[f.name]
        if dataclasses.is_dataclass(kind):
            validate(value, path + ".")
            continue
        meta = f.metadata
        if meta.get("choices") is not None:
            if value not in meta["choices"]:
                raise ConfigError(f"{path} = {value!r}: not allowed, expected {_range_text(meta)}")
            continue
        if kind in (int, float):
            _check_number(path, value, meta, want_int=kind is int)
        elif kind is bool:
            if not isinstance(value, bool):
                raise ConfigError(f"{path} = {value!r}: expected true or false")
        elif kind is str:
            if not isinstance(value, str):
                raise ConfigError(f"{path} = {value!r}: expected a string")
        elif typing.get_origin(kind) is tuple:
            n = len(typing.get_args(kind))
            if not isinstance(value, (tuple, list)) or len(value) != n:
                raise ConfigError(f"{path} = {value!r}: expected a list of {n} numbers")
            for i, v in enumerate(value):
                _check_number(f"{path}[{i}]", v, meta, want_int=False)
    check = getattr(obj, "_check", None)
    if check is not None:
        check(prefix)


def _coerce(path: str, kind: Any, value: Any) -> Any:
    """Coerce a YAML/CLI value to the field's type, refusing what does not fit."""
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if kind is float and isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            raise ConfigError(f"{path} = {value!r}: expected a number") from None
    if kind is int and isinstance(value, str):
        try:
            return int(value)
        except ValueError:
            raise ConfigError(f"{path} = {value!r}: expected an integer") from None
    if kind is int and isinstance(value, float) and value.is_integer():
        return int(value)
    if kind is bool and isinstance(value, str):
        low = value.lower()
        if low in ("true", "1", "yes", "on"):
            return True
        if low in ("false", "0", "no", "off"):
            return False
        raise ConfigError(f"{path} = {value!r}: expected true or false")
    if typing.get_origin(kind) is tuple and isinstance(value, list):
        return tuple(_coerce(path, float, v) for v in value)
    if typing.get_origin(kind) is tuple and isinstance(value, str):
        parts = value.strip("()[] ").split(",")
        return tuple(_coerce(path, float, v.strip()) for v in parts)
    return value


def from_dict(cls, data: Mapping[str, Any] | None, prefix: str = ""):
    """Build a config dataclass from nested mappings; unknown keys are refused by name."""
    data = dict(data or {})
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'configuration'}: expected a mapping")
    hints = _field_types(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"unknown key {prefix}{unknown[0]!s}: allowed keys here are "
                          + ", ".join(sorted(names)))
    kwargs = {}
    for name, value in data.items():
        kind = hints[name]
        if dataclasses.is_dataclass(kind):
            if not isinstance(value, Mapping):
                raise ConfigError(f"{prefix}{name} = {value!r}: expected a mapping of "
                                  f"{kind.__name__} fields")
            kwargs[name] = from_dict(kind, value, f"{prefix}{name}.")
        else:
            kwargs[name] = _coerce(prefix + name, kind, value)
    return cls(**kwargs)


def to_dict(obj: Any) -> dict[str, Any]:
    """Plain nested dict (tuples as lists) for YAML/JSON."""
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out[f.name] = to_dict(v)
        elif isinstance(v, tuple):
            out[f.name] = list(v)
        else:
            out[f.name] = v
    return out


def apply_overrides(obj: Any, overrides: list[str] | Mapping[str, Any]):
    """Return a copy of ``obj`` with ``section.key=value`` overrides applied and validated."""
    data = to_dict(obj)
    items = overrides.items() if isinstance(overrides, Mapping) else [
        _split_override(o) for o in overrides]
    for key, value in items:
        node = data
        parts = key.split(".")
        for p in parts[:-1]:
            if p not in node or not isinstance(node[p], dict):
                raise ConfigError(f"unknown key {key}: no section {p!r}")
            node = node[p]
        if parts[-1] not in node:
            raise ConfigError(f"unknown key {key}: allowed keys here are " + ", ".join(sorted(node)))
        node[parts[-1]] = _parse_scalar(value) if isinstance(value, str) else value
    new = from_dict(type(obj), data)
    validate(new)
    return new


def _split_override(text: str) -> tuple[str, str]:
    if "=" not in text:
        raise ConfigError(f"override {text!r}: expected key=value, e.g. world.num_devices=60")
    k, v = text.split("=", 1)
    return k.strip(), v.strip()


def _parse_scalar(text: str) -> Any:
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """Flat ``section.key -> value`` mapping (the shape of ROS parameters)."""
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out.update(flatten(v, f"{prefix}{f.name}."))
        else:
            out[f"{prefix}{f.name}"] = list(v) if isinstance(v, tuple) else v
    return out


def describe(cls, prefix: str = "") -> list[tuple[str, Any, str, str]]:
    """(name, default, range, doc) rows for --help texts and ROS parameter descriptors."""
    rows = []
    hints = _field_types(cls)
    default = cls()
    for f in dataclasses.fields(cls):
        kind = hints[f.name]
        if dataclasses.is_dataclass(kind):
            rows.extend(describe(kind, f"{prefix}{f.name}."))
        else:
            unit = f.metadata.get("unit", "")
            doc = f.metadata.get("doc", "") + (f" [{unit}]" if unit else "")
            rows.append((prefix + f.name, getattr(default, f.name), _range_text(f.metadata), doc))
    return rows


# --------------------------------------------------------------------------------------------
# The scenario (model.md sections 1-7)
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class WorldConfig:
    """The area, the street grid, the population and the slot (model.md section 1)."""
    area_side: float = param(1000.0, "side of the square area", gt=0, le=1e6, unit="m")
    street_spacing: float = param(100.0, "distance between parallel streets", gt=0, unit="m")
    num_devices: int = param(40, "mobile devices M", ge=1, le=1_000_000)
    num_uavs: int = param(4, "UAVs U", ge=1, le=64)
    num_aps: int = param(4, "access points N_AP", ge=1, le=1000)
    ap_height: float = param(5.0, "AP antenna height", ge=0, le=1000, unit="m")
    laser_position: tuple[float, float, float] = param(
        (500.0, 500.0, 0.0), "laser emitter position (x, y, z)", ge=-1e6, le=1e6, unit="m")
    slot_length: float = param(1.0, "slot length T", gt=0, le=3600, unit="s")
    uav_altitude: float = param(10.0, "UAV altitude H", gt=0, le=10000, unit="m")
    seed: int = param(0, "scenario seed (AP layout, initial state, mobility)", ge=0, le=2**63 - 1)

    def _check(self, prefix: str) -> None:
        ratio = self.area_side / self.street_spacing
        if abs(ratio - round(ratio)) > 1e-9:
            raise ConfigError(f"{prefix}street_spacing = {self.street_spacing!r}: must divide "
                              f"{prefix}area_side = {self.area_side!r} into whole blocks")


@dataclass(frozen=True)
class ChannelConfig:
    """Device-UAV links, AP wireless power and the laser (model.md section 2)."""
    reference_gain: float = param(1e-5, "xi0, channel power gain at 1 m", gt=0, le=1)
    bandwidth: float = param(1e6, "B, uplink bandwidth per device (OFDMA)", gt=0, unit="Hz")
    noise_power: float = param(1e-14, "delta^2, noise power", gt=0, unit="W")
    ap_gain: float = param(200.0, "g0, lumped AP antenna/beamforming gain (calibrated)", gt=0)
    ap_path_loss_exponent: float = param(2.0, "kappa, AP path-loss exponent", gt=0, le=10)
    ap_power: float = param(60.0, "P0, transmit power of each AP", ge=0, unit="W")
    laser_aperture: float = param(0.01, "G, laser receiver telescope area", gt=0, unit="m^2")
    laser_optical_efficiency: float = param(0.2, "theta, combined optical efficiency", gt=0, le=1)
    laser_beam_size: float = param(0.05, "F, initial laser beam size", gt=0, unit="m")
    laser_attenuation: float = param(1e-6, "phi, attenuation of the medium", ge=0, unit="1/m")
    laser_divergence: float = param(3.4e-5, "nu, angular diffraction", ge=0, unit="rad")
    laser_power: float = param(200.0, "P1, laser transmit power", ge=0, unit="W")


@dataclass(frozen=True)
class DeviceConfig:
    """Mobile devices: computing, radio, harvesting, battery, mobility (model.md sections 1, 3)."""
    cpu_frequency: float = param(5e8, "f_m, CPU frequency", gt=0, unit="Hz")
    cycles_per_bit: float = param(50.0, "C1, CPU cycles per bit", gt=0)
    energy_coefficient: float = param(1e-28, "k_m, effective switched capacitance", ge=0)
    tx_power: float = param(0.1, "P_m, uplink transmit power", ge=0, unit="W")
    harvest_efficiency: float = param(0.5, "epsilon, RF harvesting efficiency", gt=0, le=1)
    battery_capacity: float = param(0.5, "E_m_max, battery capacity", gt=0, unit="J")
    speed_min: float = param(0.5, "lowest walking speed", ge=0, unit="m/s")
    speed_max: float = param(20 / 3.6, "v_max, highest walking speed (20 km/h)", ge=0, unit="m/s")
    p_straight: float = param(0.5, "probability of going straight at an intersection", ge=0, le=1)

    def _check(self, prefix: str) -> None:
        if self.speed_min > self.speed_max:
            raise ConfigError(f"{prefix}speed_min = {self.speed_min!r}: must not exceed "
                              f"{prefix}speed_max = {self.speed_max!r}")


@dataclass(frozen=True)
class UavConfig:
    """Fixed-wing UAVs: computing, flight power, laser charging, battery (model.md section 4)."""
    cpu_frequency: float = param(2.5e9, "f_u, CPU frequency", gt=0, unit="Hz")
    energy_coefficient: float = param(1e-28, "k_u, effective switched capacitance", ge=0)
    laser_efficiency: float = param(0.8, "laser-to-battery conversion efficiency", gt=0, le=1)
    battery_capacity: float = param(400.0, "E_u_max, battery capacity", gt=0, unit="J")
    initial_energy_min: float = param(0.5, "initial energy, lowest fraction of capacity", ge=0, le=1)
    initial_energy_max: float = param(1.0, "initial energy, highest fraction of capacity", ge=0, le=1)
    max_speed: float = param(50.0, "maximum airspeed", gt=0, unit="m/s")
    zeta1: float = param(4.63e-5, "zeta1, parasitic flight-power coefficient", gt=0)
    zeta2: float = param(112.5, "zeta2, induced flight-power coefficient", gt=0)

    @property
    def min_power_speed(self) -> float:
        """v* = (zeta2 / (3 zeta1))^(1/4): the airspeed of least flight power (loiter speed)."""
        return (self.zeta2 / (3.0 * self.zeta1)) ** 0.25

    def _check(self, prefix: str) -> None:
        if self.initial_energy_min > self.initial_energy_max:
            raise ConfigError(f"{prefix}initial_energy_min = {self.initial_energy_min!r}: must not "
                              f"exceed {prefix}initial_energy_max = {self.initial_energy_max!r}")
        if self.min_power_speed > self.max_speed:
            raise ConfigError(f"{prefix}max_speed = {self.max_speed!r}: below the loiter speed "
                              f"v* = {self.min_power_speed:.3g} m/s that zeta1/zeta2 imply")


#: Which end of the feasible tau interval MURAL takes (model.md section 6): "exact", the sign of
#: AD - BC (B.7), or "theorem3", the sign of A (the paper's Theorem 3).
TAU_RULES = ("exact", "theorem3")


@dataclass(frozen=True)
class SchedulingConfig:
    """Device scheduling and the alternation of Algorithm 2 (model.md sections 6, 7)."""
    tau_rule: str = param("exact", "end of the tau interval: exact sign of AD-BC, or Theorem 3 "
                          "(sign of A)", choices=TAU_RULES)
    psi_beta: float = param(0.0, "psi1: stop when at most this many UAVs changed beta", ge=0)
    psi_waypoint: float = param(1.0, "psi2: stop when no waypoint moved more than this", ge=0,
                                unit="m")
    psi_tau: float = param(1e-3, "psi3: stop when tau changed by at most this", ge=0, le=1)
    max_rounds: int = param(3, "I_max, most alternation rounds per slot", ge=1, le=100)


@dataclass(frozen=True)
class RewardConfig:
    """The per-slot reward (19)-(20) in a normalised unit (model.md section 7)."""
    efficiency_scale: float = param(1e7, "eta divided by this is the reward (1e7 bit/J = "
                                    "10 Mbit/J is one unit)", gt=0, unit="bit/J")
    violation_penalty: float = param(1.0, "lambda_u, penalty when a UAV's energy constraint "
                                     "(10c) fails", ge=0)


@dataclass(frozen=True)
class WpmecConfig:
    """A whole scenario: every parameter of model.md with its default."""
    world: WorldConfig = field(default_factory=WorldConfig)
    channel: ChannelConfig = field(default_factory=ChannelConfig)
    device: DeviceConfig = field(default_factory=DeviceConfig)
    uav: UavConfig = field(default_factory=UavConfig)
    scheduling: SchedulingConfig = field(default_factory=SchedulingConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)

    def _check(self, prefix: str) -> None:
        # The mobility model crosses at most one intersection per slot.
        reach = self.device.speed_max * self.world.slot_length
        if reach >= self.world.street_spacing:
            raise ConfigError(f"{prefix}device.speed_max = {self.device.speed_max!r}: speed_max * "
                              f"slot_length = {reach:.3g} m must stay under world.street_spacing "
                              f"= {self.world.street_spacing!r} m (one intersection per slot)")

    def replace(self, **overrides: Any) -> "WpmecConfig":
        """Copy with ``section__key=value`` or ``{'section.key': value}`` overrides, validated."""
        return apply_overrides(self, {k.replace("__", "."): v for k, v in overrides.items()})


def make_config(data: Mapping[str, Any] | None = None,
                overrides: list[str] | Mapping[str, Any] | None = None) -> WpmecConfig:
    """Build and validate a configuration from a nested mapping and key=value overrides."""
    cfg = from_dict(WpmecConfig, data or {})
    validate(cfg)
    if overrides:
        cfg = apply_overrides(cfg, overrides)
    return cfg


def _yaml_problem(exc: Exception) -> str:
    """One line for a YAML error: what and where (PyYAML's own text spans several lines)."""
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    mark = getattr(exc, "problem_mark", None)
    return f"{problem} (line {mark.line + 1}, column {mark.column + 1})" if mark else problem


def _strict_loader():

    class StrictLoader(yaml.SafeLoader):
        """safe_load that refuses a key given twice in one mapping (safe_load keeps the last,
        silently)."""

        def construct_mapping(self, node, deep=False):
            seen = {}
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                if key in seen:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"key {key!r} given twice (first on line {seen[key]})",
                        key_node.start_mark)
                seen[key] = key_node.start_mark.line + 1
            return super().construct_mapping(node, deep=deep)
    return StrictLoader


def load_yaml_mapping(path: str | Path) -> dict[str, Any]:
    """Read a YAML file that must hold a mapping; errors name the file."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read configuration ({exc.strerror})") from None
    try:
        data = yaml.load(text, Loader=_strict_loader())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML: {_yaml_problem(exc)}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: expected a mapping of sections at the top level, "
                          f"got {type(data).__name__}")
    return data


def load_config(path: str | Path | None = None,
                overrides: list[str] | Mapping[str, Any] | None = None) -> WpmecConfig:
    """Load a YAML scenario file (sections as in WpmecConfig) and apply overrides."""
    data = load_yaml_mapping(path) if path is not None else {}
    try:
        return make_config(data, overrides)
    except ConfigError as exc:
        if path is not None:
            raise ConfigError(f"{path}: {exc}") from None
        raise
