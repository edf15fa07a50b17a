"""The table codecs' shortcuts change no result: decode_table's memoised layouts (a message's
field list checked once) and as_structured's single copy of an already-packed schema table give
what the full checks give, and refuse what they refuse; the memos stay bounded whatever a
sender varies."""
import numpy as np
import pytest
from sensor_msgs.msg import PointField

from wpmec_msgs_py import tables
from wpmec_msgs_py.contract import STATE_DTYPE, ContractError, StateMsg
from wpmec_msgs_py.tables import as_structured, decode_table, encode_table, slot_to_stamp


def _table(rows=7, seed=0):
    rng = np.random.default_rng(seed)
    t = np.zeros(rows, STATE_DTYPE)
    for name in STATE_DTYPE.names:
        if STATE_DTYPE.fields[name][0].kind == 'f':
            t[name] = rng.normal(size=rows)
    t['id'] = np.arange(rows)
    return t


def _fresh(fn, *args, **kwargs):
    tables._layouts.clear()
    tables._schemas.clear()
    return fn(*args, **kwargs)


@pytest.mark.parametrize("schema", [STATE_DTYPE, None])
def test_memoised_decode_equals_a_fresh_one(schema):
    msg = encode_table(_table(), slot_to_stamp(3, 1.0), schema=STATE_DTYPE)
    first = _fresh(decode_table, msg, schema)
    for _ in range(3):      # from the memo now
        again = decode_table(msg, schema)
        assert again.dtype == first.dtype and again.tobytes() == first.tobytes()
        assert again is not first and again.flags.writeable


def test_a_memoised_layout_still_checks_each_message():
    good = encode_table(_table(), slot_to_stamp(0, 1.0), schema=STATE_DTYPE)
    decode_table(good, STATE_DTYPE)         # its layout is memoised now
    nan = _table()
    nan['x'][4] = np.nan
    msg = encode_table(_table(), slot_to_stamp(0, 1.0), schema=STATE_DTYPE)
    msg.data = np.frombuffer(nan.tobytes(), np.uint8).tolist()
    with pytest.raises(ContractError) as e:
        decode_table(msg, STATE_DTYPE)
    assert e.value.key == 'x:non_finite' and 'row 4' in str(e.value)
    short = encode_table(_table(), slot_to_stamp(0, 1.0), schema=STATE_DTYPE)
    short.row_step -= 1
    with pytest.raises(ContractError, match='row_step'):
        decode_table(short, STATE_DTYPE)


def test_a_bad_layout_is_refused_every_time_and_never_memoised():
    msg = encode_table(_table(), slot_to_stamp(0, 1.0), schema=STATE_DTYPE)
    fields = list(msg.fields)
    fields[1] = PointField(name=fields[1].name, offset=fields[1].offset, datatype=42, count=1)
    msg.fields = fields
    tables._layouts.clear()
    for _ in range(2):
        with pytest.raises(ContractError) as e:
            decode_table(msg, STATE_DTYPE)
        assert e.value.reason == 'datatype'
    assert not tables._layouts


def test_the_memos_stay_bounded():
    tables._layouts.clear()
    for k in range(3 * tables._MEMO_MAX):
        msg = encode_table({f'c{k}': np.arange(3.0)}, slot_to_stamp(0, 1.0))
        decode_table(msg)
    assert 0 < len(tables._layouts) <= tables._MEMO_MAX


def test_packed_schema_table_takes_one_copy_with_the_same_checks():
    t = _table()
    fast = as_structured(t, STATE_DTYPE)
    slow = as_structured({n: t[n] for n in STATE_DTYPE.names}, STATE_DTYPE)
    assert fast.dtype == slow.dtype and fast.tobytes() == slow.tobytes()
    assert not np.shares_memory(fast, t)
    t['energy'][2] = np.inf
    for table in (t, {n: t[n] for n in STATE_DTYPE.names}):
        with pytest.raises(ContractError) as e:
            as_structured(table, STATE_DTYPE)
        assert e.value.key == 'energy:non_finite' and 'row 2' in str(e.value)


def test_state_round_trip_is_unchanged():
    rng = np.random.default_rng(1)
    M, U = 40, 4
    st = StateMsg.from_arrays(9, device_xyz=rng.random((M, 3)), device_energy=rng.random(M),
                              ap_gain=rng.random(M), uav_xyz=rng.random((U, 3)),
                              uav_energy=rng.random(U), uav_beta=np.array([0, 1, 1, 0]))
    msg = st.to_msg(0.5)
    assert _fresh(StateMsg.from_msg, msg, 0.5, M=M, U=U) == st
    assert StateMsg.from_msg(msg, 0.5, M=M, U=U) == st
