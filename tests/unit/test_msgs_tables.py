"""numpy <-> PointCloud2 codec: round trips, stamps, every validation path, speed."""

import array
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2, PointField

from wpmec_msgs_py.tables import (
    MAX_POINT_STEP, ContractError, as_structured, decode_table, encode_table, period_ns,
    slot_to_stamp, stamp_to_slot,
)

SCHEMA = np.dtype([('id', '<u4'), ('x', '<f8'), ('flag', '<u1'), ('k', '<i4')])
STAMP = Time(sec=3, nanosec=0)


def table(n=5, seed=0):
    rng = np.random.default_rng(seed)
    return {'id': np.arange(n, dtype=np.uint32), 'x': rng.normal(size=n),
            'flag': rng.integers(0, 2, n).astype(np.uint8), 'k': rng.integers(-5, 5, n)}


def wire(msg):
    return deserialize_message(serialize_message(msg), PointCloud2)


# ------------------------------------------------------------------------------- round trips

def test_round_trip_dict_through_serialization():
    t = table(7)
    msg = encode_table(t, STAMP, schema=SCHEMA)
    out = decode_table(wire(msg), SCHEMA)
    assert out.dtype == SCHEMA
    for name in SCHEMA.names:
        np.testing.assert_array_equal(out[name], t[name])
    assert out['x'].tobytes() == t['x'].tobytes()  # bit-exact floats


def test_round_trip_structured_array_without_schema():
    arr = as_structured(table(4))
    out = decode_table(wire(encode_table(arr, STAMP)))
    assert out.dtype == arr.dtype
    assert np.array_equal(out, arr)


def test_layout_is_packed_little_endian_dense_height_1():
    msg = encode_table(table(3), STAMP, schema=SCHEMA)
    assert (msg.height, msg.width) == (1, 3)
    assert msg.point_step == 4 + 8 + 1 + 4
    assert msg.row_step == 3 * msg.point_step
    assert len(msg.data) == msg.row_step
    assert msg.is_bigendian is False and msg.is_dense is True
    assert msg.header.frame_id == 'map' and msg.header.stamp == STAMP
    assert [(f.name, f.offset, f.datatype, f.count) for f in msg.fields] == [
        ('id', 0, PointField.UINT32, 1), ('x', 4, PointField.FLOAT64, 1),
        ('flag', 12, PointField.UINT8, 1), ('k', 13, PointField.INT32, 1)]


def test_dtype_inference():
    t = {'b': np.array([True, False]), 'u8': np.array([1, 2], np.uint8),
         'u64': np.array([1, 2], np.uint64), 'i64': np.array([-1, 2]),
         'f32': np.array([0.5, 1.5], np.float32), 'f64': np.array([0.25, 2.0])}
    msg = encode_table(t, STAMP)
    assert [f.datatype for f in msg.fields] == [
        PointField.UINT8, PointField.UINT8, PointField.UINT32, PointField.INT32,
        PointField.FLOAT64, PointField.FLOAT64]
    out = decode_table(msg)
    assert out['b'].tolist() == [1, 0] and out['i64'].tolist() == [-1, 2]
    assert out['f32'].tolist() == [0.5, 1.5]


def test_schema_order_wins_and_casts_safely():
    t = table(3)
    shuffled = {k: t[k] for k in reversed(SCHEMA.names)}
    msg = encode_table(shuffled, STAMP, schema=SCHEMA)
    assert [f.name for f in msg.fields] == list(SCHEMA.names)
    # integral floats may go to an integer column; the values survive
    t2 = dict(t, id=np.arange(3, dtype=np.float64))
    assert decode_table(encode_table(t2, STAMP, schema=SCHEMA), SCHEMA)['id'].tolist() == [0, 1, 2]


def test_decode_reorders_to_schema_and_accepts_padding():
    # a foreign encoder: fields in another order, 3 padding bytes per point
    arr = np.zeros(2, dtype=np.dtype({'names': ['x', 'id'], 'formats': ['<f8', '<u4'],
                                      'offsets': [0, 8], 'itemsize': 15}))
    arr['x'], arr['id'] = [1.5, -2.0], [7, 9]
    msg = PointCloud2(height=1, width=2, point_step=15, row_step=30, is_dense=True,
                      fields=[PointField(name='x', offset=0, datatype=PointField.FLOAT64, count=1),
                              PointField(name='id', offset=8, datatype=PointField.UINT32, count=1)])
    msg.data = array.array('B', arr.tobytes())
    want = np.dtype([('id', '<u4'), ('x', '<f8')])
    out = decode_table(msg, want)
    assert out.dtype == want and out['id'].tolist() == [7, 9] and out['x'].tolist() == [1.5, -2.0]


def test_empty_table():
    t = {k: np.zeros(0, SCHEMA[k]) for k in SCHEMA.names}
    msg = encode_table(t, STAMP, schema=SCHEMA)
    assert msg.width == 0 and len(msg.data) == 0
    out = decode_table(wire(msg), SCHEMA)
    assert out.shape == (0,) and out.dtype == SCHEMA


def test_decode_returns_a_copy():
    msg = encode_table(table(3), STAMP, schema=SCHEMA)
    out = decode_table(msg, SCHEMA)
    out['x'][:] = 99.0
    assert decode_table(msg, SCHEMA)['x'][0] != 99.0


# ------------------------------------------------------------------------------- stamps

@pytest.mark.parametrize('slot, T, sec, nanosec', [
    (0, 1.0, 0, 0), (1, 1.0, 1, 0), (7, 0.1, 0, 700_000_000), (10, 0.1, 1, 0),
    (123_456_789, 0.1, 12_345_678, 900_000_000), (3, 0.25, 0, 750_000_000),
    (2_000_000_000, 1.0, 2_000_000_000, 0), (5, 1e-9, 0, 5)])
def test_slot_to_stamp_exact(slot, T, sec, nanosec):
    st = slot_to_stamp(slot, T)
    assert (st.sec, st.nanosec) == (sec, nanosec)
    assert stamp_to_slot(st, T) == slot


def test_stamp_slot_round_trip_many_slots():
    for T in (1.0, 0.1, 0.05, 1 / 3):
        for slot in list(range(0, 2000, 7)) + [10**6 + 1, 10**8 + 3]:
            assert stamp_to_slot(slot_to_stamp(slot, T), T) == slot


def test_stamp_tolerance_and_refusal():
    assert stamp_to_slot(Time(sec=4, nanosec=999), 1.0) == 4          # 999 ns off: fine
    assert stamp_to_slot(Time(sec=4, nanosec=999_999_000), 1.0) == 5  # 1000 ns early: fine
    with pytest.raises(ContractError, match='off the slot grid') as e:
        stamp_to_slot(Time(sec=4, nanosec=1001), 1.0)
    assert e.value.field == 'header.stamp'
    with pytest.raises(ContractError, match='off the slot grid'):
        stamp_to_slot(Time(sec=0, nanosec=50_000_000), 0.1)
    with pytest.raises(ContractError, match='before 0'):
        stamp_to_slot(Time(sec=-1, nanosec=0), 1.0)
    with pytest.raises(ContractError, match='nanosec'):
        stamp_to_slot(Time(sec=0, nanosec=1_500_000_000), 1.0)


@pytest.mark.parametrize('slot', [-1, 1.5, 'x', True, None])
def test_slot_to_stamp_refuses_bad_slots(slot):
    with pytest.raises(ContractError) as e:
        slot_to_stamp(slot, 1.0)
    assert e.value.field == 'slot'


def test_slot_to_stamp_accepts_integral_numbers():
    assert slot_to_stamp(np.int64(3), 1.0).sec == 3
    assert slot_to_stamp(3.0, 1.0).sec == 3


@pytest.mark.parametrize('T', [0, -1.0, float('nan'), float('inf'), 1e-12, 'a'])
def test_bad_period(T):
    with pytest.raises(ContractError) as e:
        period_ns(T)
    assert e.value.field == 'T'


def test_stamp_overflow():
    with pytest.raises(ContractError, match='int32'):
        slot_to_stamp(2**31, 1.0)


# ------------------------------------------------------------------------------- errors

def err(fn, *args, **kw):
    with pytest.raises(ContractError) as e:
        fn(*args, **kw)
    assert isinstance(e.value, ValueError)
    return e.value


def good():
    return encode_table(table(4), STAMP, schema=SCHEMA)


def test_missing_field():
    msg = good()
    msg.fields = [f for f in msg.fields if f.name != 'k']
    e = err(decode_table, msg, SCHEMA)
    assert e.field == 'fields' and e.reason == 'missing' and "'k'" in str(e)


def test_extra_field():
    t = dict(table(4), extra=np.zeros(4))
    e = err(decode_table, encode_table(t, STAMP), SCHEMA)
    assert e.field == 'fields' and e.reason == 'extra' and "'extra'" in str(e)


def test_wrong_datatype():
    t = dict(table(4), k=np.zeros(4))  # float where INT32 is expected
    e = err(decode_table, encode_table(t, STAMP), SCHEMA)
    assert e.field == 'k' and e.reason == 'datatype' and 'INT32' in str(e) and 'FLOAT64' in str(e)


def test_unknown_datatype_and_count():
    msg = good()
    msg.fields[1].datatype = 42
    assert err(decode_table, msg).field == 'x'
    msg = good()
    msg.fields[1].count = 2
    e = err(decode_table, msg)
    assert (e.field, e.reason) == ('x', 'count')


def test_duplicate_and_overlapping_fields():
    msg = good()
    msg.fields[2].name = 'x'
    assert err(decode_table, msg).reason == 'duplicate'
    msg = good()
    msg.fields[2].offset = 5  # inside x
    assert err(decode_table, msg).reason == 'overlap'


def test_data_length_mismatch():
    msg = good()
    msg.data = msg.data[:-1]
    e = err(decode_table, msg, SCHEMA)
    assert e.field == 'data' and e.reason == 'length'


def test_point_step_mismatch():
    msg = good()
    msg.point_step -= 1
    msg.row_step = msg.point_step * msg.width
    e = err(decode_table, msg, SCHEMA)
    assert e.field == 'point_step' and e.reason == 'mismatch'


def test_row_step_mismatch():
    msg = good()
    msg.row_step += 1
    assert err(decode_table, msg).field == 'row_step'


def test_big_endian_refused():
    msg = good()
    msg.is_bigendian = True
    assert err(decode_table, msg).field == 'is_bigendian'


def test_non_finite_on_decode_and_encode():
    arr = as_structured(table(4), SCHEMA)
    arr['x'][2] = np.nan
    msg = PointCloud2(height=1, width=4, point_step=SCHEMA.itemsize, row_step=4 * SCHEMA.itemsize,
                      fields=good().fields, data=array.array('B', arr.tobytes()))
    e = err(decode_table, msg, SCHEMA)
    assert (e.field, e.reason) == ('x', 'non_finite') and 'row 2' in str(e)
    assert np.isnan(decode_table(msg, SCHEMA, allow_non_finite=True)['x'][2])
    e = err(encode_table, dict(table(4), x=np.array([0, np.inf, 0, 0])), STAMP)
    assert (e.field, e.reason) == ('x', 'non_finite')


def test_absurd_sizes():
    msg = good()
    msg.width = 10**9
    assert err(decode_table, msg).reason == 'absurd_size'
    msg = good()
    msg.point_step = MAX_POINT_STEP + 1
    assert err(decode_table, msg).field == 'point_step'
    msg = good()
    msg.fields = [PointField(name=f'f{i}', offset=i, datatype=PointField.UINT8, count=1)
                  for i in range(300)]
    assert err(decode_table, msg).reason == 'too_many'
    e = err(decode_table, good(), max_rows=3)
    assert e.reason == 'absurd_size'


@pytest.mark.parametrize('bad, field, reason', [
    ({'id': np.array([-1, 0, 1, 2])}, 'id', 'out_of_range'),
    ({'id': np.array([0, 1, 2, 2**32])}, 'id', 'out_of_range'),
    ({'flag': np.array([0, 1, 256, 0])}, 'flag', 'out_of_range'),
    ({'k': np.array([0.5, 1, 2, 3])}, 'k', 'not_integral'),
    ({'k': np.array([0, 1, 2])}, 'k', 'length'),
    ({'k': np.zeros((4, 2))}, 'k', 'shape'),
    ({'x': np.array(['a', 'b', 'c', 'd'])}, 'x', 'datatype'),
])
def test_encode_refuses_values_that_would_change(bad, field, reason):
    e = err(encode_table, dict(table(4), **bad), STAMP, schema=SCHEMA)
    assert (e.field, e.reason) == (field, reason)


def test_encode_schema_field_set():
    t = table(4)
    del t['k']
    assert err(encode_table, t, STAMP, schema=SCHEMA).reason == 'missing'
    assert err(encode_table, dict(table(4), z=np.zeros(4)), STAMP, schema=SCHEMA).reason == 'extra'


def test_encode_refuses_non_tables():
    assert err(encode_table, [1, 2, 3], STAMP).field == 'table'
    assert err(encode_table, np.zeros(3), STAMP).reason == 'not_structured'
    with pytest.raises(TypeError):
        encode_table(table(2), STAMP, schema=np.dtype('<f8'))


def test_error_key_is_stable():
    e = ContractError('x', 'non_finite', 'row 3')
    assert e.key == 'x:non_finite' and str(e) == 'x: row 3'


# ------------------------------------------------------------------------------- speed

def test_10k_rows_encode_decode_fast():
    n = 10_000
    rng = np.random.default_rng(1)
    schema = np.dtype([('kind', '<u1'), ('id', '<u4')] + [(c, '<f8') for c in 'xyzeg'] +
                      [('beta', '<u1')])
    t = {name: (rng.normal(size=n) if schema[name].kind == 'f'
                else rng.integers(0, 2, n).astype(schema[name])) for name in schema.names}
    msg = encode_table(t, STAMP, schema=schema)
    out = decode_table(wire(msg), schema)
    for name in schema.names:
        np.testing.assert_array_equal(out[name], t[name])
    best = float('inf')
    for _ in range(20):
        t0 = time.perf_counter()
        decode_table(encode_table(t, STAMP, schema=schema), schema)
        best = min(best, time.perf_counter() - t0)
    assert best < 0.005, f'encode+decode of 10k rows took {best * 1e3:.2f} ms'
