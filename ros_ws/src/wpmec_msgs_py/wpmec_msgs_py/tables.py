"""numpy tables <-> sensor_msgs/PointCloud2, without sensor_msgs_py.

A table is a dict of equal-length 1-D arrays or a 1-D numpy structured array. It travels as an
unorganised point cloud: height 1, width = rows, one PointField (count 1) per column, packed in
column order, little endian, dense. Columns are FLOAT64 for floats and UINT8 / UINT32 / INT32 for
integers (bool -> UINT8, uint8 -> UINT8, other unsigned -> UINT32, signed -> INT32), unless an
explicit schema says otherwise. The header carries the simulation time of the slot (see
``slot_to_stamp``) and frame ``map``.

Decoding checks everything a foreign or corrupted message could get wrong and raises
``ContractError`` (a ``ValueError``) naming the field at fault. Both directions are whole-array
numpy operations (``tobytes`` / ``frombuffer``): no Python code runs per row.
"""

from __future__ import annotations

import array
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

__all__ = [
    'ContractError',
    'FRAME_ID',
    'MAX_ROWS',
    'MAX_POINT_STEP',
    'MAX_FIELDS',
    'POINTFIELD_DTYPES',
    'encode_table',
    'decode_table',
    'as_structured',
    'slot_to_stamp',
    'stamp_to_slot',
    'period_ns',
]

FRAME_ID = 'map'
#: Sizes beyond these are refused on decode as absurd (a corrupted or hostile message).
MAX_ROWS = 10_000_000
MAX_POINT_STEP = 4096
MAX_FIELDS = 256
#: A stamp may sit this far (ns) off the slot grid and still name a slot.
STAMP_TOLERANCE_NS = 1000
_NS = 1_000_000_000
_INT32_MAX = 2**31 - 1


class ContractError(ValueError):
    """A message or table breaks the contract. ``field`` names what is wrong, ``reason`` says
    how, in a short stable key (for counting), and the message says it in words."""

    def __init__(self, field: str, reason: str, detail: str = ''):
        self.field = field
        self.reason = reason
        self.detail = detail or reason
        super().__init__(f'{field}: {self.detail}')

    @property
    def key(self) -> str:
        """A stable key for counting and once-only logging: ``field:reason``."""
        return f'{self.field}:{self.reason}'


#: PointField datatype -> little-endian numpy dtype.
POINTFIELD_DTYPES: dict[int, np.dtype] = {
    PointField.INT8: np.dtype('<i1'),
    PointField.UINT8: np.dtype('<u1'),
    PointField.INT16: np.dtype('<i2'),
    PointField.UINT16: np.dtype('<u2'),
    PointField.INT32: np.dtype('<i4'),
    PointField.UINT32: np.dtype('<u4'),
    PointField.FLOAT32: np.dtype('<f4'),
    PointField.FLOAT64: np.dtype('<f8'),
}
_DTYPE_TO_POINTFIELD = {dt.str: code for code, dt in POINTFIELD_DTYPES.items()}
_POINTFIELD_NAMES = {
    PointField.INT8: 'INT8', PointField.UINT8: 'UINT8', PointField.INT16: 'INT16',
    PointField.UINT16: 'UINT16', PointField.INT32: 'INT32', PointField.UINT32: 'UINT32',
    PointField.FLOAT32: 'FLOAT32', PointField.FLOAT64: 'FLOAT64',
}


def _pf_name(code: int) -> str:
    return _POINTFIELD_NAMES.get(code, f'unknown datatype {code}')


# ---------------------------------------------------------------------------------------------
# Time


def period_ns(T: float) -> int:
    """The slot length in whole nanoseconds (T in seconds, > 0)."""
    try:
        Tf = float(T)
    except (TypeError, ValueError):
        raise ContractError('T', 'invalid', f'slot length must be a number, got {T!r}') from None
    if not math.isfinite(Tf) or Tf <= 0:
        raise ContractError('T', 'invalid', f'slot length must be finite and > 0, got {T!r}')
    ns = round(Tf * _NS)
    if ns < 1:
        raise ContractError('T', 'invalid', f'slot length {T!r} s is under 1 ns')
    return ns


def _as_slot(slot: Any) -> int:
    if isinstance(slot, (bool, np.bool_)):
        raise ContractError('slot', 'invalid', f'slot must be an integer, got {slot!r}')
    if isinstance(slot, (int, np.integer)):
        s = int(slot)
    else:
        try:
            f = float(slot)
        except (TypeError, ValueError):
            raise ContractError('slot', 'invalid', f'slot must be an integer, got {slot!r}') from None
        if not f.is_integer():
            raise ContractError('slot', 'invalid', f'slot must be an integer, got {slot!r}')
        s = int(f)
    if s < 0:
        raise ContractError('slot', 'negative', f'slot must be >= 0, got {s}')
    return s


def slot_to_stamp(slot: int, T: float) -> Time:
    """The simulation time of slot ``slot`` (slot * T, T rounded to whole ns) as an exact
    builtin_interfaces/Time; integer arithmetic, so no slot drifts."""
    ns = _as_slot(slot) * period_ns(T)
    sec, nanosec = divmod(ns, _NS)
    if sec > _INT32_MAX:
        raise ContractError('header.stamp', 'overflow',
                            f'slot {slot} at T={T} s is beyond the int32 seconds of a Time')
    return Time(sec=sec, nanosec=nanosec)


def nearest_slot(ns: int, T: float) -> int:
    """The slot nearest to simulation time ``ns`` (nanoseconds): round(ns / T), half up, exactly
    (integer nanoseconds, no float rounding)."""
    Tn = period_ns(T)
    return (2 * ns + Tn) // (2 * Tn)


def stamp_to_slot(stamp: Time, T: float) -> int:
    """The slot whose simulation time is ``stamp``: round(stamp / T). Refuses a stamp more than
    1e-6 s off the slot grid, a negative one, or one with nanosec >= 1e9."""
    Tn = period_ns(T)
    sec, nanosec = int(stamp.sec), int(stamp.nanosec)
    if not 0 <= nanosec < _NS:
        raise ContractError('header.stamp', 'invalid', f'nanosec {nanosec} is not in [0, 1e9)')
    ns = sec * _NS + nanosec
    if ns < 0:
        raise ContractError('header.stamp', 'negative', f'stamp {sec}.{nanosec:09d} is before 0')
    slot = nearest_slot(ns, T)
    off = ns - slot * Tn
    if abs(off) > STAMP_TOLERANCE_NS:
        raise ContractError('header.stamp', 'off_grid',
                            f'stamp {sec}.{nanosec:09d} s is {off} ns off the slot grid of T={T} s')
    return slot


# ---------------------------------------------------------------------------------------------
# Tables


def _infer_dtype(name: str, arr: np.ndarray) -> np.dtype:
    k = arr.dtype.kind
    if k == 'b' or arr.dtype == np.uint8:
        return np.dtype('<u1')
    if k == 'u':
        return np.dtype('<u4')
    if k == 'i':
        return np.dtype('<i4')
    if k == 'f':
        return np.dtype('<f8')
    raise ContractError(name, 'datatype', f'cannot encode a column of dtype {arr.dtype}')


def _cast_column(name: str, arr: np.ndarray, dt: np.dtype) -> np.ndarray:
    """Cast one column to ``dt``, refusing values that would change (fractions, overflow,
    non-finite)."""
    if arr.dtype == dt:
        if dt.kind == 'f' and not np.isfinite(arr).all():
            raise ContractError(name, 'non_finite', _first_bad(arr))
        return arr
    k = arr.dtype.kind
    if dt.kind == 'f':
        if k not in 'biuf':
            raise ContractError(name, 'datatype', f'cannot encode dtype {arr.dtype} as {dt}')
        out = arr.astype(dt)
        if not np.isfinite(out).all():
            raise ContractError(name, 'non_finite', _first_bad(out))
        return out
    # integer target
    if k == 'f':
        if not np.isfinite(arr).all():
            raise ContractError(name, 'non_finite', _first_bad(arr))
        if (arr != np.round(arr)).any():
            raise ContractError(name, 'not_integral', f'values must be integers for {dt}')
    elif k not in 'biu':
        raise ContractError(name, 'datatype', f'cannot encode dtype {arr.dtype} as {dt}')
    if arr.size and k != 'b':
        info = np.iinfo(dt)
        lo, hi = arr.min(), arr.max()
        if lo < info.min or hi > info.max:
            raise ContractError(name, 'out_of_range',
                                f'values in [{lo}, {hi}] do not fit {dt.name}')
    return arr.astype(dt)


def _first_bad(arr: np.ndarray) -> str:
    i = int(np.flatnonzero(~np.isfinite(arr))[0])
    return f'non-finite value {arr[i]} in row {i}'


#: Bounds of the memos below: a sender chooses the layouts it sends, so they must not grow
#: without bound; when full, a memo starts over (a lookup is only a shortcut).
_MEMO_MAX = 64
_schemas: dict[np.dtype, tuple[np.dtype, tuple[np.dtype, ...], np.dtype]] = {}
_layouts: dict[tuple, tuple] = {}


def _memo_put(memo: dict, key: Any, value: Any) -> Any:
    if len(memo) >= _MEMO_MAX:
        memo.clear()
    memo[key] = value
    return value


def _schema_info(schema: Any) -> tuple[np.dtype, tuple[np.dtype, ...], np.dtype] | None:
    """``schema`` checked (``_normalise_schema``) with its columns' little-endian dtypes and
    the packed dtype of those; memoised by schema, as every message of a topic has one."""
    if schema is None:
        return None
    dt = np.dtype(schema)
    info = _schemas.get(dt)
    if info is None:
        dt = _normalise_schema(dt)
        dtypes = tuple(dt.fields[name][0].newbyteorder('<') for name in dt.names)
        info = _memo_put(_schemas, dt, (dt, dtypes, np.dtype(list(zip(dt.names, dtypes)))))
    return info


def _normalise_schema(schema: Any) -> np.dtype | None:
    if schema is None:
        return None
    dt = np.dtype(schema)
    if dt.names is None:
        raise TypeError('schema must be a structured dtype')
    for n in dt.names:
        sub = dt.fields[n][0]
        if sub.newbyteorder('<').str not in _DTYPE_TO_POINTFIELD or sub.shape:
            raise TypeError(f'schema field {n!r} has dtype {sub} that no PointField carries')
    return dt


def as_structured(table: Mapping[str, Any] | np.ndarray, schema: Any = None) -> np.ndarray:
    """The table as a packed little-endian structured array (schema order when a schema is
    given, else column order), with each column cast to its encodable dtype. Raises
    ContractError for missing / extra columns, ragged or non-1-D columns, non-finite floats and
    integers that do not fit."""
    info = _schema_info(schema)
    dt_schema = None if info is None else info[0]
    if isinstance(table, np.ndarray):
        if table.dtype.names is None:
            raise ContractError('table', 'not_structured', 'a table array must be structured')
        if table.ndim != 1:
            raise ContractError('table', 'shape', f'a table must be 1-D, got shape {table.shape}')
        if info is not None and table.dtype == info[2]:
            # already the packed schema table (a decoded one): the checks of _cast_column, one
            # copy instead of one per column
            for name, dt in zip(dt_schema.names, info[1]):
                if dt.kind == 'f' and not np.isfinite(table[name]).all():
                    raise ContractError(name, 'non_finite', _first_bad(table[name]))
            return table.copy()
        columns = {n: table[n] for n in table.dtype.names}
    elif isinstance(table, Mapping):
        columns = {str(k): np.asarray(v) for k, v in table.items()}
    else:
        raise ContractError('table', 'type', f'expected a dict or structured array, got {type(table)}')

    if dt_schema is not None:
        _check_names(list(columns), dt_schema.names)
        names = dt_schema.names
    else:
        names = tuple(columns)
    if len(names) > MAX_FIELDS:
        raise ContractError('fields', 'too_many', f'{len(names)} fields (max {MAX_FIELDS})')

    n = None
    for name in names:
        col = columns[name]
        if col.ndim != 1:
            raise ContractError(name, 'shape', f'column must be 1-D, got shape {col.shape}')
        if n is None:
            n = col.shape[0]
        elif col.shape[0] != n:
            raise ContractError(name, 'length', f'column has {col.shape[0]} rows, others {n}')
    n = n or 0

    if info is not None:
        dtypes, out_dtype = info[1], info[2]
    else:
        dtypes = [_infer_dtype(name, columns[name]) for name in names]
        out_dtype = np.dtype(list(zip(names, dtypes)))
    out = np.empty(n, dtype=out_dtype)
    for name, dt in zip(names, dtypes):
        out[name] = _cast_column(name, columns[name], dt)
    return out


def encode_table(table: Mapping[str, Any] | np.ndarray, stamp: Time, *,
                 schema: Any = None, frame_id: str = FRAME_ID) -> PointCloud2:
    """Encode a table as a PointCloud2 (height 1, width rows, packed, little endian, dense)."""
    arr = as_structured(table, schema)
    dt = arr.dtype
    fields = [PointField(name=name, offset=dt.fields[name][1],
                         datatype=_DTYPE_TO_POINTFIELD[dt.fields[name][0].str], count=1)
              for name in dt.names]
    msg = PointCloud2()
    msg.header = Header(stamp=stamp, frame_id=frame_id)
    msg.height = 1
    msg.width = arr.shape[0]
    msg.fields = fields
    msg.is_bigendian = False
    msg.point_step = dt.itemsize
    msg.row_step = dt.itemsize * arr.shape[0]
    msg.data = array.array('B', arr.tobytes())
    msg.is_dense = True
    return msg


def _check_names(got: list[str], expected: tuple[str, ...]) -> None:
    missing = [n for n in expected if n not in got]
    extra = [n for n in got if n not in expected]
    if missing or extra:
        parts = []
        if missing:
            parts.append(f'missing {missing}')
        if extra:
            parts.append(f'unexpected {extra}')
        raise ContractError('fields', 'missing' if missing else 'extra',
                            f'{"; ".join(parts)} (expected {list(expected)})')


def decode_table(msg: PointCloud2, schema: Any = None, *,
                 allow_non_finite: bool = False, max_rows: int = MAX_ROWS) -> np.ndarray:
    """Decode a PointCloud2 into a packed structured array (a copy, in schema order when a
    schema is given, else in the message's field order). Validates the layout, the field set and
    datatypes against ``schema`` and that float columns are finite."""
    info = _schema_info(schema)
    dt_schema = None if info is None else info[0]
    if msg.is_bigendian:
        raise ContractError('is_bigendian', 'big_endian', 'big-endian clouds are not accepted')
    fields = list(msg.fields)
    if len(fields) > MAX_FIELDS:
        raise ContractError('fields', 'too_many', f'{len(fields)} fields (max {MAX_FIELDS})')
    height, width = int(msg.height), int(msg.width)
    point_step, row_step = int(msg.point_step), int(msg.row_step)
    rows = height * width
    if rows > max_rows:
        raise ContractError('width', 'absurd_size', f'{height} x {width} rows (max {max_rows})')
    if point_step > MAX_POINT_STEP:
        raise ContractError('point_step', 'absurd_size', f'{point_step} bytes (max {MAX_POINT_STEP})')

    key = (dt_schema, point_step, tuple((f.name, f.offset, f.datatype, f.count) for f in fields))
    layout = _layouts.get(key)
    if layout is None:
        layout = _memo_put(_layouts, key, _check_layout(fields, point_step, dt_schema))
    names, out_names, out_dtype, wire_dtype, float_names = layout

    if row_step != width * point_step:
        raise ContractError('row_step', 'mismatch',
                            f'row_step {row_step} != width {width} x point_step {point_step}')
    data = msg.data
    nbytes = len(data)
    if nbytes != row_step * height:
        raise ContractError('data', 'length',
                            f'{nbytes} bytes != row_step {row_step} x height {height}')

    if rows == 0:
        out = np.empty(0, dtype=out_dtype)
    else:
        view = np.frombuffer(data, dtype=wire_dtype, count=rows)
        if wire_dtype == out_dtype:
            out = view.copy()
        else:
            out = np.empty(rows, dtype=out_dtype)
            for n in out_names:
                out[n] = view[n]
    if not allow_non_finite:
        for n in float_names:
            col = out[n]
            if not np.isfinite(col).all():
                raise ContractError(n, 'non_finite', _first_bad(col))
    return out


def _check_layout(fields: list, point_step: int, dt_schema: np.dtype | None) -> tuple:
    """decode_table's checks of a message's fields against ``point_step`` and the schema, and
    what it decodes with: (names, out_names, out_dtype, wire_dtype, float column names). A pure
    function of the field list, point_step and schema, so decode_table memoises it."""
    names, formats, offsets = [], [], []
    for f in fields:
        if f.name in names:
            raise ContractError(f.name, 'duplicate', 'field appears twice')
        if f.datatype not in POINTFIELD_DTYPES:
            raise ContractError(f.name, 'datatype', f'unknown PointField datatype {f.datatype}')
        if f.count != 1:
            raise ContractError(f.name, 'count', f'count {f.count}, only 1 is accepted')
        dt = POINTFIELD_DTYPES[f.datatype]
        if f.offset + dt.itemsize > point_step:
            raise ContractError('point_step', 'mismatch',
                                f'field {f.name!r} at offset {f.offset} ({dt.itemsize} bytes) '
                                f'does not fit point_step {point_step}')
        names.append(f.name)
        formats.append(dt)
        offsets.append(int(f.offset))
    order = sorted(range(len(names)), key=offsets.__getitem__)
    for a, b in zip(order, order[1:]):
        if offsets[a] + formats[a].itemsize > offsets[b]:
            raise ContractError(names[b], 'overlap', f'field overlaps {names[a]!r}')

    if dt_schema is not None:
        _check_names(names, dt_schema.names)
        for name, dt in zip(names, formats):
            want = dt_schema.fields[name][0].newbyteorder('<')
            if want != dt:
                raise ContractError(name, 'datatype',
                                    f'expected {_pf_name(_DTYPE_TO_POINTFIELD[want.str])}, got '
                                    f'{_pf_name(_DTYPE_TO_POINTFIELD[dt.str])}')
        out_names = dt_schema.names
    else:
        out_names = tuple(names)
    by_name = dict(zip(names, formats))
    out_dtype = np.dtype([(n, by_name[n]) for n in out_names])
    wire_dtype = np.dtype({'names': names, 'formats': formats, 'offsets': offsets,
                           'itemsize': point_step})
    float_names = tuple(n for n in out_names if by_name[n].kind == 'f')
    return names, out_names, out_dtype, wire_dtype, float_names
