"""The domain messages: plain dataclasses of numpy arrays <-> standard messages.

Every message validates itself when it is built (so a node cannot publish a malformed one) and
``from_msg`` validates what arrives (so a node cannot act on one): field set and datatypes, row
counts, ids 0..n-1 in order, binary flags in {0, 1}, tau in [0, 1], finite floats, round >= 1,
slot >= 0. Every failure is a ``ContractError`` naming the field. Nodes wrap their decoding in
``InputGuard.accept`` so that a malformed message is dropped, logged once and counted.

The schemas live in ``schema.py`` (numpy only) and are re-exported here.
"""

from __future__ import annotations

import array
import logging
import math
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout

from .schema import (
    DEVICE_DECISION_DTYPE, DEVICE_DECISION_FIELDS, DEVICE_DTYPE, DEVICE_FIELDS, KIND_DEVICE,
    KIND_UAV, METRICS_COUNTS, METRICS_FIELDS, METRICS_INDEX, METRICS_LABELS, STATE_DTYPE,
    STATE_FIELDS, UAV_DECISION_DTYPE, UAV_DECISION_FIELDS, UAV_DTYPE, UAV_FIELDS, FieldSpec,
)
from .tables import (
    FRAME_ID, ContractError, _as_slot, _cast_column, as_structured, decode_table, encode_table,
    slot_to_stamp, stamp_to_slot,
)

__all__ = [
    'ContractError',
    'StateMsg',
    'DeviceDecisionMsg',
    'UavDecisionMsg',
    'MetricsMsg',
    'InputGuard',
    'metrics_plot_path',
    'METRICS_DIM_LABEL',
    # re-exported schemas
    'FieldSpec', 'STATE_FIELDS', 'STATE_DTYPE', 'DEVICE_FIELDS', 'DEVICE_DTYPE', 'UAV_FIELDS',
    'UAV_DTYPE', 'DEVICE_DECISION_FIELDS', 'DEVICE_DECISION_DTYPE', 'UAV_DECISION_FIELDS',
    'UAV_DECISION_DTYPE', 'METRICS_FIELDS', 'METRICS_LABELS', 'METRICS_INDEX', 'KIND_DEVICE',
    'KIND_UAV',
]

_U4_MAX = 2**32 - 1


# ---------------------------------------------------------------------------------------------
# Validation helpers


def _column(name: str, value: Any, dtype: str) -> np.ndarray:
    arr = np.asarray(value)
    if arr.ndim != 1:
        raise ContractError(name, 'shape', f'must be 1-D, got shape {arr.shape}')
    return np.ascontiguousarray(_cast_column(name, arr, np.dtype(dtype)))


def _check_ids(name: str, ids: np.ndarray) -> None:
    if not np.array_equal(ids, np.arange(ids.shape[0])):
        bad = int(np.flatnonzero(ids != np.arange(ids.shape[0]))[0])
        raise ContractError(name, 'ids', f'ids must be 0..{ids.shape[0] - 1} in order; '
                                         f'row {bad} has {ids[bad]}')


def _check_binary(name: str, arr: np.ndarray) -> None:
    if arr.size and arr.max() > 1:
        bad = int(np.flatnonzero(arr > 1)[0])
        raise ContractError(name, 'not_binary', f'must be 0 or 1; row {bad} has {arr[bad]}')


def _check_len(name: str, arr: np.ndarray, n: int) -> None:
    if arr.shape[0] != n:
        raise ContractError(name, 'length', f'{arr.shape[0]} rows, expected {n}')


def _as_round(value: Any) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        if isinstance(value, (float, np.floating)) and float(value).is_integer():
            value = int(value)
        else:
            raise ContractError('round', 'invalid', f'must be an integer, got {value!r}')
    r = int(value)
    if not 1 <= r <= _U4_MAX:
        raise ContractError('round', 'invalid', f'must be >= 1, got {r}')
    return r


def _as_flag(name: str, value: Any) -> bool:
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer, float, np.floating)) and value in (0, 1):
        return bool(value)
    raise ContractError(name, 'not_binary', f'must be a bool or 0 / 1, got {value!r}')


def _as_count(name: str, value: Any, most: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        if isinstance(value, (float, np.floating)) and float(value).is_integer():
            value = int(value)
        else:
            raise ContractError(name, 'invalid', f'must be an integer, got {value!r}')
    c = int(value)
    if not 0 <= c <= most:
        raise ContractError(name, 'out_of_range', f'must be in [0, {most}], got {c}')
    return c


def _as_unit(name: str, value: Any) -> float:
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise ContractError(name, 'invalid', f'must be a number, got {value!r}') from None
    if not math.isfinite(f):
        raise ContractError(name, 'non_finite', f'non-finite value {f}')
    if not 0.0 <= f <= 1.0:
        raise ContractError(name, 'out_of_range', f'must be in [0, 1], got {f}')
    return f


def _check_frame(msg: PointCloud2) -> None:
    if msg.header.frame_id != FRAME_ID:
        raise ContractError('header.frame_id', 'frame',
                            f'expected {FRAME_ID!r}, got {msg.header.frame_id!r}')


def _check_rows(what: str, got: int, expected: int | None) -> None:
    if expected is not None and got != expected:
        raise ContractError(what, 'count', f'{got} rows, expected {expected}')


def _uniform(table: np.ndarray, name: str) -> Any:
    col = table[name]
    if (col != col[0]).any():
        bad = int(np.flatnonzero(col != col[0])[0])
        raise ContractError(name, 'not_uniform',
                            f'must be the same in every row; row 0 has {col[0]}, row {bad} {col[bad]}')
    return col[0]


def _arrays_equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.dtype == b.dtype and a.shape == b.shape and bool(np.array_equal(a, b))
    return a == b


class _ArrayDataclass:
    """Equality by value for dataclasses that hold numpy arrays."""

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(_arrays_equal(getattr(self, f), getattr(other, f))
                   for f in self.__dataclass_fields__)

    __hash__ = None  # mutable arrays inside


# ---------------------------------------------------------------------------------------------
# /wpmec/state


@dataclass(eq=False)
class StateMsg(_ArrayDataclass):
    """The state at the start of slot ``slot``. ``devices`` is a structured array of
    DEVICE_DTYPE (id, x, y, z, energy, ap_gain), ``uavs`` one of UAV_DTYPE (id, x, y, z, energy,
    beta); a dict of columns is accepted too. On the wire: one PointCloud2 of STATE_FIELDS, the
    device rows (kind 0) then the UAV rows (kind 1)."""

    slot: int
    devices: np.ndarray
    uavs: np.ndarray

    def __post_init__(self) -> None:
        self.slot = _as_slot(self.slot)
        self.devices = _prefixed(as_structured, 'devices', self.devices, DEVICE_DTYPE)
        self.uavs = _prefixed(as_structured, 'uavs', self.uavs, UAV_DTYPE)
        _check_ids('devices.id', self.devices['id'])
        _check_ids('uavs.id', self.uavs['id'])
        _check_binary('uavs.beta', self.uavs['beta'])

    @classmethod
    def from_arrays(cls, slot: int, *, device_xyz: Any, device_energy: Any, ap_gain: Any,
                    uav_xyz: Any, uav_energy: Any, uav_beta: Any) -> StateMsg:
        """Build from position arrays of shape (M, 3) / (U, 3) and 1-D per-agent arrays."""
        dq, uq = _xyz('device_xyz', device_xyz), _xyz('uav_xyz', uav_xyz)
        devices = {'id': np.arange(dq.shape[0], dtype=np.uint32), 'x': dq[:, 0], 'y': dq[:, 1],
                   'z': dq[:, 2], 'energy': device_energy, 'ap_gain': ap_gain}
        uavs = {'id': np.arange(uq.shape[0], dtype=np.uint32), 'x': uq[:, 0], 'y': uq[:, 1],
                'z': uq[:, 2], 'energy': uav_energy, 'beta': uav_beta}
        return cls(slot, devices, uavs)

    @property
    def M(self) -> int:
        return int(self.devices.shape[0])

    @property
    def U(self) -> int:
        return int(self.uavs.shape[0])

    @property
    def device_xyz(self) -> np.ndarray:
        return np.stack([self.devices['x'], self.devices['y'], self.devices['z']], axis=1)

    @property
    def uav_xyz(self) -> np.ndarray:
        return np.stack([self.uavs['x'], self.uavs['y'], self.uavs['z']], axis=1)

    def to_table(self) -> np.ndarray:
        """The wire table (STATE_DTYPE): devices then UAVs."""
        M, U = self.M, self.U
        t = np.zeros(M + U, dtype=STATE_DTYPE)
        t['kind'][M:] = KIND_UAV
        for name in DEVICE_DTYPE.names:
            t[name][:M] = self.devices[name]
        for name in UAV_DTYPE.names:
            t[name][M:] = self.uavs[name]
        return t

    def to_msg(self, T: float) -> PointCloud2:
        return encode_table(self.to_table(), slot_to_stamp(self.slot, T), schema=STATE_DTYPE)

    @classmethod
    def from_msg(cls, msg: PointCloud2, T: float, *, M: int | None = None,
                 U: int | None = None) -> StateMsg:
        """Decode and validate; ``M`` / ``U``, when given, are the expected counts."""
        _check_frame(msg)
        slot = stamp_to_slot(msg.header.stamp, T)
        t = decode_table(msg, STATE_DTYPE)
        kind = t['kind']
        _check_binary('kind', kind)
        dev, uav = t[kind == KIND_DEVICE], t[kind == KIND_UAV]
        _check_rows('devices', dev.shape[0], M)
        _check_rows('uavs', uav.shape[0], U)
        if (uav['ap_gain'] != 0).any():
            raise ContractError('ap_gain', 'not_zero', 'must be 0 in UAV rows')
        if (dev['beta'] != 0).any():
            raise ContractError('beta', 'not_zero', 'must be 0 in device rows')
        devices = np.empty(dev.shape[0], DEVICE_DTYPE)
        for name in DEVICE_DTYPE.names:
            devices[name] = dev[name]
        uavs = np.empty(uav.shape[0], UAV_DTYPE)
        for name in UAV_DTYPE.names:
            uavs[name] = uav[name]
        return cls(slot, devices, uavs)


def _prefixed(fn: Callable[..., Any], prefix: str, *args: Any) -> Any:
    try:
        return fn(*args)
    except ContractError as e:
        raise ContractError(f'{prefix}.{e.field}', e.reason, e.detail) from None


def _xyz(name: str, value: Any) -> np.ndarray:
    q = np.asarray(value, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != 3:
        raise ContractError(name, 'shape', f'must have shape (n, 3), got {q.shape}')
    return q


# ---------------------------------------------------------------------------------------------
# /wpmec/decision/devices


@dataclass(eq=False)
class DeviceDecisionMsg(_ArrayDataclass):
    """Round ``round`` of the device side's decision for slot ``slot``: alpha per device and
    the common tau. ``final`` is 1 only at round I_max; the applied device decision is the one of
    the round whose UAV decision is final. ``local`` is False for the
    offloading-only (OO) baseline; ``starved`` (devices no tau could satisfy) and ``infeasible``
    are what the scheduler found, for the simulator's metrics."""

    slot: int
    round: int
    final: bool
    ids: np.ndarray
    alpha: np.ndarray
    tau: float
    local: bool = True
    starved: int = 0
    infeasible: bool = False

    def __post_init__(self) -> None:
        self.slot = _as_slot(self.slot)
        self.round = _as_round(self.round)
        self.final = _as_flag('final', self.final)
        self.ids = _column('id', self.ids, '<u4')
        self.alpha = _column('alpha', self.alpha, '<u1')
        self.tau = _as_unit('tau', self.tau)
        self.local = _as_flag('local', self.local)
        self.infeasible = _as_flag('infeasible', self.infeasible)
        self.starved = _as_count('starved', self.starved, self.ids.shape[0])
        _check_len('alpha', self.alpha, self.ids.shape[0])
        if self.ids.shape[0] == 0:
            raise ContractError('id', 'empty', 'a device decision needs at least one device '
                                               '(its rows carry tau, round and final)')
        _check_ids('id', self.ids)
        _check_binary('alpha', self.alpha)

    @property
    def M(self) -> int:
        return int(self.ids.shape[0])

    def to_msg(self, T: float) -> PointCloud2:
        n = self.M
        table = {'id': self.ids, 'alpha': self.alpha, 'tau': np.full(n, self.tau),
                 'round': np.full(n, self.round, np.uint32),
                 'final': np.full(n, self.final, np.uint8),
                 'local': np.full(n, self.local, np.uint8),
                 'starved': np.full(n, self.starved, np.uint32),
                 'infeasible': np.full(n, self.infeasible, np.uint8)}
        return encode_table(table, slot_to_stamp(self.slot, T), schema=DEVICE_DECISION_DTYPE)

    @classmethod
    def from_msg(cls, msg: PointCloud2, T: float, *, M: int | None = None) -> DeviceDecisionMsg:
        _check_frame(msg)
        slot = stamp_to_slot(msg.header.stamp, T)
        t = decode_table(msg, DEVICE_DECISION_DTYPE)
        _check_rows('rows', t.shape[0], M)
        if t.shape[0] == 0:
            raise ContractError('id', 'empty', 'no rows')
        u = {k: _uniform(t, k) for k in ('tau', 'round', 'final', 'local', 'starved', 'infeasible')}
        return cls(slot, int(u['round']), int(u['final']), t['id'], t['alpha'], float(u['tau']),
                   local=int(u['local']), starved=int(u['starved']),
                   infeasible=int(u['infeasible']))


# ---------------------------------------------------------------------------------------------
# /wpmec/decision/uavs


@dataclass(eq=False)
class UavDecisionMsg(_ArrayDataclass):
    """Round ``round`` of the UAV side's decision for slot ``slot``: beta and the waypoint
    (x, y, z) per UAV. ``final`` marks the round that is applied."""

    slot: int
    round: int
    final: bool
    ids: np.ndarray
    beta: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray

    def __post_init__(self) -> None:
        self.slot = _as_slot(self.slot)
        self.round = _as_round(self.round)
        self.final = _as_flag('final', self.final)
        self.ids = _column('id', self.ids, '<u4')
        self.beta = _column('beta', self.beta, '<u1')
        self.x = _column('x', self.x, '<f8')
        self.y = _column('y', self.y, '<f8')
        self.z = _column('z', self.z, '<f8')
        n = self.ids.shape[0]
        for name in ('beta', 'x', 'y', 'z'):
            _check_len(name, getattr(self, name), n)
        if n == 0:
            raise ContractError('id', 'empty', 'a UAV decision needs at least one UAV '
                                               '(its rows carry round and final)')
        _check_ids('id', self.ids)
        _check_binary('beta', self.beta)

    @property
    def U(self) -> int:
        return int(self.ids.shape[0])

    @property
    def xyz(self) -> np.ndarray:
        return np.stack([self.x, self.y, self.z], axis=1)

    def to_msg(self, T: float) -> PointCloud2:
        n = self.U
        table = {'id': self.ids, 'beta': self.beta, 'x': self.x, 'y': self.y, 'z': self.z,
                 'round': np.full(n, self.round, np.uint32),
                 'final': np.full(n, self.final, np.uint8)}
        return encode_table(table, slot_to_stamp(self.slot, T), schema=UAV_DECISION_DTYPE)

    @classmethod
    def from_msg(cls, msg: PointCloud2, T: float, *, U: int | None = None) -> UavDecisionMsg:
        _check_frame(msg)
        slot = stamp_to_slot(msg.header.stamp, T)
        t = decode_table(msg, UAV_DECISION_DTYPE)
        _check_rows('rows', t.shape[0], U)
        if t.shape[0] == 0:
            raise ContractError('id', 'empty', 'no rows')
        rnd, final = _uniform(t, 'round'), _uniform(t, 'final')
        return cls(slot, int(rnd), int(final), t['id'], t['beta'], t['x'], t['y'], t['z'])


# ---------------------------------------------------------------------------------------------
# /wpmec/metrics

#: layout.dim[0].label of /wpmec/metrics: the metric names in data order, joined by commas.
METRICS_DIM_LABEL = ','.join(METRICS_LABELS)


def metrics_plot_path(label: str, topic: str = '/wpmec/metrics') -> str:
    """Where a plotting tool finds a metric: e.g. '/wpmec/metrics/data[8]' for efficiency."""
    return f'{topic}/data[{METRICS_INDEX[label]}]'


@dataclass(eq=False)
class MetricsMsg(_ArrayDataclass):
    """One slot's metrics, keyed by METRICS_LABELS (all of them, nothing else). On the wire a
    Float64MultiArray of one dimension, as MultiArrayLayout means it: ``layout.dim[0]`` has
    size = stride = len(METRICS_LABELS) and its label is METRICS_LABELS joined by commas
    (``METRICS_DIM_LABEL``): name i labels data[i]. ``from_msg`` also reads the layout of bags
    recorded before (one dim per metric, size 1, stride 1, each labelled with its name)."""

    values: dict[str, float]

    def __post_init__(self) -> None:
        if not isinstance(self.values, Mapping):
            raise ContractError('metrics', 'type', f'expected a mapping, got {type(self.values)}')
        keys = [str(k) for k in self.values]
        missing = [k for k in METRICS_LABELS if k not in self.values]
        extra = [k for k in keys if k not in METRICS_INDEX]
        if missing or extra:
            parts = ([f'missing {missing}'] if missing else []) + ([f'unexpected {extra}'] if extra else [])
            raise ContractError('metrics', 'missing' if missing else 'extra', '; '.join(parts))
        vals: dict[str, float] = {}
        for k in METRICS_LABELS:
            v = self.values[k]
            try:
                f = float(v)
            except (TypeError, ValueError):
                raise ContractError(k, 'invalid', f'must be a number, got {v!r}') from None
            if not math.isfinite(f):
                raise ContractError(k, 'non_finite', f'non-finite value {f}')
            if k in METRICS_COUNTS and (f < 0 or not f.is_integer()):
                raise ContractError(k, 'not_count', f'must be a non-negative integer, got {f}')
            vals[k] = f
        if vals['infeasible'] not in (0.0, 1.0):
            raise ContractError('infeasible', 'not_binary', f'must be 0 or 1, got {vals["infeasible"]}')
        _as_unit('tau', vals['tau'])
        self.values = vals

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> MetricsMsg:
        return cls(dict(d))

    def to_dict(self) -> dict[str, float]:
        return dict(self.values)

    def __getitem__(self, label: str) -> float:
        return self.values[label]

    @property
    def slot(self) -> int:
        return int(self.values['slot'])

    def to_array(self) -> np.ndarray:
        return np.array([self.values[k] for k in METRICS_LABELS], dtype=np.float64)

    def to_msg(self) -> Float64MultiArray:
        msg = Float64MultiArray()
        n = len(METRICS_LABELS)
        msg.layout = MultiArrayLayout(
            dim=[MultiArrayDimension(label=METRICS_DIM_LABEL, size=n, stride=n)], data_offset=0)
        msg.data = array.array('d', self.to_array().tobytes())
        return msg

    @classmethod
    def from_msg(cls, msg: Float64MultiArray) -> MetricsMsg:
        dims = msg.layout.dim
        if len(dims) == 1:
            labels = tuple(dims[0].label.split(','))
            n = len(labels)
            if labels == METRICS_LABELS and (dims[0].size != n or dims[0].stride != n):
                raise ContractError('layout.dim', 'size',
                                    f'size {dims[0].size} and stride {dims[0].stride}, '
                                    f'expected {n} and {n}')
        else:   # the layout of bags recorded before: one dim (size 1) per metric
            labels = tuple(d.label for d in dims)
        if labels != METRICS_LABELS:
            missing = [k for k in METRICS_LABELS if k not in labels]
            extra = [k for k in labels if k not in METRICS_INDEX]
            raise ContractError('layout.dim', 'labels',
                                f'labels must be METRICS_LABELS in order; missing {missing}, '
                                f'unexpected {extra}')
        if msg.layout.data_offset != 0:
            raise ContractError('layout.data_offset', 'invalid',
                                f'must be 0, got {msg.layout.data_offset}')
        data = np.asarray(msg.data, dtype=np.float64)
        if data.shape[0] != len(METRICS_LABELS):
            raise ContractError('data', 'length',
                                f'{data.shape[0]} values, expected {len(METRICS_LABELS)}')
        return cls(dict(zip(METRICS_LABELS, data.tolist())))


# ---------------------------------------------------------------------------------------------
# Dropping malformed input in one place

R = TypeVar('R')


class InputGuard:
    """What a node does with a malformed message: drop it, log once per (topic, reason), count.

    ``guard.accept(topic, fn, *args)`` returns ``fn(*args)``, or None when it raises
    ContractError. Other exceptions are bugs, not bad input, and propagate. ``guard.count(topic,
    reason)`` records a drop the node decides itself (a stale slot, a wrong round).

    A reason key can name a field of the message (``field:reason``), and the sender chooses the
    field names: so that a sender cannot grow the counters or the log without bound, a topic
    keeps at most ``MAX_REASONS`` distinct keys; drops under any further key are counted under
    ``OVERFLOW`` (logged once, like any key); a key is cut at ``MAX_KEY`` characters and a
    logged detail at ``MAX_DETAIL``.
    """

    MAX_REASONS = 64
    MAX_KEY = 100
    MAX_DETAIL = 300
    OVERFLOW = '*:other_reasons'

    def __init__(self, logger: Any = None):
        self._logger = logger if logger is not None else logging.getLogger('wpmec_msgs_py')
        self.dropped: Counter[str] = Counter()
        self.reasons: Counter[tuple[str, str]] = Counter()
        self._keys: Counter[str] = Counter()   # distinct keys per topic

    def accept(self, topic: str, fn: Callable[..., R], *args: Any, **kwargs: Any) -> R | None:
        try:
            return fn(*args, **kwargs)
        except ContractError as e:
            self._drop(topic, e.key, 'a malformed message', str(e))
            return None

    def count(self, topic: str, reason: str, detail: str = '') -> None:
        """Count (and log once) a well-formed message the node drops for its own reasons,
        e.g. 'stale_slot' or 'wrong_round'."""
        self._drop(topic, reason, 'a message', f'{reason}: {detail}' if detail else reason)

    def _drop(self, topic: str, key: str, what: str, detail: str) -> None:
        if len(key) > self.MAX_KEY:
            key = key[:self.MAX_KEY - 3] + '...'
        if (topic, key) not in self.reasons:
            if self._keys[topic] >= self.MAX_REASONS:
                key, detail = self.OVERFLOW, (f'more than {self.MAX_REASONS} different reasons '
                                              f'on this topic; the latest: {detail}')
            else:
                self._keys[topic] += 1
        self.dropped[topic] += 1
        self.reasons[(topic, key)] += 1
        if self.reasons[(topic, key)] == 1:
            if len(detail) > self.MAX_DETAIL:
                detail = detail[:self.MAX_DETAIL] + '...'
            self._logger.warning(f'dropped {what} on {topic}: {detail} '
                                 f'(further drops for {key} on this topic are counted, not logged)')

    @property
    def total(self) -> int:
        return sum(self.dropped.values())

    def summary(self) -> dict[str, dict[str, int]]:
        """Drops per topic and reason: {topic: {'field:reason': count}}."""
        out: dict[str, dict[str, int]] = {}
        for (topic, key), n in sorted(self.reasons.items()):
            out.setdefault(topic, {})[key] = n
        return out
