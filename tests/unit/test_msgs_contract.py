"""Domain messages: exact round trips through CDR, validation paths, InputGuard."""

import array
import logging

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray

from wpmec_msgs_py.contract import (
    DEVICE_DECISION_DTYPE, METRICS_INDEX, METRICS_LABELS, STATE_DTYPE, UAV_DECISION_DTYPE,
    ContractError, DeviceDecisionMsg, InputGuard, MetricsMsg, StateMsg, UavDecisionMsg,
    metrics_plot_path,
)
from wpmec_msgs_py.tables import decode_table, encode_table, slot_to_stamp

T = 0.1


def wire(msg):
    return deserialize_message(serialize_message(msg), type(msg))


def state(M=40, U=4, slot=12, seed=0):
    rng = np.random.default_rng(seed)
    return StateMsg.from_arrays(
        slot, device_xyz=np.c_[rng.uniform(0, 1000, (M, 2)), np.zeros(M)],
        device_energy=rng.uniform(0, 0.5, M), ap_gain=rng.uniform(0, 1e-3, M),
        uav_xyz=np.c_[rng.uniform(0, 1000, (U, 2)), np.full(U, 10.0)],
        uav_energy=rng.uniform(200, 400, U), uav_beta=rng.integers(0, 2, U))


def dev_decision(M=40, **kw):
    rng = np.random.default_rng(1)
    args = dict(slot=12, round=2, final=False, ids=np.arange(M), alpha=rng.integers(0, 2, M),
                tau=0.4375)
    args.update(kw)
    return DeviceDecisionMsg(**args)


def uav_decision(U=4, **kw):
    rng = np.random.default_rng(2)
    args = dict(slot=12, round=3, final=True, ids=np.arange(U), beta=rng.integers(0, 2, U),
                x=rng.uniform(0, 1000, U), y=rng.uniform(0, 1000, U), z=np.full(U, 10.0))
    args.update(kw)
    return UavDecisionMsg(**args)


def metrics(**kw):
    d = {k: float(i) + 0.5 for i, k in enumerate(METRICS_LABELS)}
    d.update(slot=12, uav_violations=0, device_shortfalls=3, device_shortfalls_rounding=2,
             n_starved=1, infeasible=0, tau=0.4375,
             deadline_misses=2, missed=0, rounds=3, efficiency=1.2345678901234567e6,
             n_type1_devices=30, n_type2_devices=10, n_type1_uavs=3, n_type2_uavs=1)
    d.update(kw)
    return d


def err(fn, *args, **kw):
    with pytest.raises(ContractError) as e:
        fn(*args, **kw)
    return e.value


# ------------------------------------------------------------------------------- round trips

def test_state_round_trip_exact():
    s = state()
    msg = wire(s.to_msg(T))
    assert isinstance(msg, PointCloud2) and msg.width == 44
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 200_000_000)
    back = StateMsg.from_msg(msg, T, M=40, U=4)
    assert back == s
    assert back.devices['x'].tobytes() == s.devices['x'].tobytes()
    assert back.uavs.dtype == s.uavs.dtype and back.M == 40 and back.U == 4
    np.testing.assert_array_equal(back.uav_xyz, s.uav_xyz)


def test_state_wire_rows_are_self_explanatory():
    s = state(M=3, U=2)
    t = decode_table(s.to_msg(T), STATE_DTYPE)
    assert [f.name for f in s.to_msg(T).fields] == [
        'kind', 'id', 'x', 'y', 'z', 'energy', 'ap_gain', 'beta']
    assert t['kind'].tolist() == [0, 0, 0, 1, 1] and t['id'].tolist() == [0, 1, 2, 0, 1]
    assert (t['beta'][:3] == 0).all() and (t['ap_gain'][3:] == 0).all()
    np.testing.assert_array_equal(t['beta'][3:], s.uavs['beta'])


def test_state_empty_sides():
    s = state(M=0, U=0)
    assert StateMsg.from_msg(wire(s.to_msg(T)), T, M=0, U=0) == s


def test_state_accepts_dict_columns_and_casts():
    s = state(M=3, U=1)
    d = {n: s.devices[n] for n in s.devices.dtype.names}
    d['id'] = [0, 1, 2]
    u = {n: s.uavs[n].tolist() for n in s.uavs.dtype.names}
    assert StateMsg(s.slot, d, u) == s


def test_device_decision_round_trip_exact():
    d = dev_decision()
    msg = wire(d.to_msg(T))
    t = decode_table(msg, DEVICE_DECISION_DTYPE)
    assert (t['round'] == 2).all() and (t['final'] == 0).all() and (t['tau'] == 0.4375).all()
    back = DeviceDecisionMsg.from_msg(msg, T, M=40)
    assert back == d and back.tau == 0.4375 and back.round == 2 and back.final is False
    assert back.alpha.dtype == np.uint8 and back.ids.dtype == np.uint32
    assert (back.local, back.starved, back.infeasible) == (True, 0, False)


def test_device_decision_scheduler_findings_round_trip():
    d = dev_decision(local=False, starved=3, infeasible=True, final=True)
    back = DeviceDecisionMsg.from_msg(wire(d.to_msg(T)), T)
    assert back == d and (back.local, back.starved, back.infeasible) == (False, 3, True)
    assert back != dev_decision(local=False, starved=2, infeasible=True, final=True)


def test_uav_decision_round_trip_exact():
    u = uav_decision()
    msg = wire(u.to_msg(T))
    assert [f.name for f in msg.fields] == list(UAV_DECISION_DTYPE.names)
    back = UavDecisionMsg.from_msg(msg, T, U=4)
    assert back == u and back.final is True and back.round == 3
    np.testing.assert_array_equal(back.xyz, u.xyz)


def test_metrics_round_trip_exact():
    m = MetricsMsg.from_dict(metrics())
    msg = wire(m.to_msg())
    assert isinstance(msg, Float64MultiArray)
    # one dimension, as MultiArrayLayout means it: size = stride = the metric count, the
    # label the names in data order (issue 15: 28 dims of size 1 read as one element)
    [dim] = msg.layout.dim
    n = len(METRICS_LABELS)
    assert (dim.size, dim.stride, msg.layout.data_offset) == (n, n, 0) == (len(msg.data), n, 0)
    assert dim.label.split(',') == list(METRICS_LABELS)
    assert msg.data[METRICS_INDEX['efficiency']] == 1.2345678901234567e6
    back = MetricsMsg.from_msg(msg)
    assert back == m and back.to_dict() == m.to_dict() and back.slot == 12
    assert back['efficiency'] == 1.2345678901234567e6
    assert metrics_plot_path('efficiency') == '/wpmec/metrics/data[8]'


def test_metrics_labels_defined_once_and_required_ones_present():
    required = ('slot', 'sim_time', 'bits_local', 'bits_offloaded', 'bits', 'energy_devices',
                'energy_uavs', 'energy', 'efficiency', 'harvested_devices', 'harvested_uavs',
                'wasted_devices', 'wasted_uavs', 'uav_violations', 'device_shortfalls', 'n_starved', 'infeasible', 'tau',
                'deadline_misses', 'missed', 'decision_latency_s', 'rounds')
    assert isinstance(METRICS_LABELS, tuple) and len(set(METRICS_LABELS)) == len(METRICS_LABELS)
    assert set(required) <= set(METRICS_LABELS)


def test_equality_detects_differences():
    d = dev_decision()
    assert d != dev_decision(tau=0.5)
    assert d != dev_decision(round=3)
    assert state() != state(seed=1)
    assert d != 'not a message'


# ------------------------------------------------------------------------------- validation

@pytest.mark.parametrize('kw, field', [
    (dict(ids=[0, 2, 1] + list(range(3, 40))), 'id'),
    (dict(ids=np.arange(1, 41)), 'id'),
    (dict(alpha=np.full(40, 2)), 'alpha'),
    (dict(alpha=np.ones(39)), 'alpha'),
    (dict(alpha=np.full(40, 0.5)), 'alpha'),
    (dict(tau=1.01), 'tau'),
    (dict(tau=-0.1), 'tau'),
    (dict(tau=float('nan')), 'tau'),
    (dict(round=0), 'round'),
    (dict(round=1.5), 'round'),
    (dict(final=2), 'final'),
    (dict(slot=-1), 'slot'),
    (dict(ids=np.arange(0), alpha=np.ones(0)), 'id'),
    (dict(local=2), 'local'),
    (dict(infeasible='yes'), 'infeasible'),
    (dict(starved=-1), 'starved'),
    (dict(starved=41), 'starved'),
    (dict(starved=1.5), 'starved'),
])
def test_device_decision_validation(kw, field):
    assert err(dev_decision, **kw).field == field


@pytest.mark.parametrize('kw, field', [
    (dict(ids=[1, 0, 2, 3]), 'id'),
    (dict(beta=np.array([0, 1, 3, 0])), 'beta'),
    (dict(x=np.array([0, np.nan, 0, 0])), 'x'),
    (dict(y=np.array([0, np.inf, 0, 0])), 'y'),
    (dict(z=np.zeros(3)), 'z'),
    (dict(round=0), 'round'),
    (dict(slot=2.5), 'slot'),
])
def test_uav_decision_validation(kw, field):
    assert err(uav_decision, **kw).field == field


def test_from_msg_row_counts():
    assert err(DeviceDecisionMsg.from_msg, dev_decision().to_msg(T), T, M=41).field == 'rows'
    assert err(UavDecisionMsg.from_msg, uav_decision().to_msg(T), T, U=5).field == 'rows'
    msg = state().to_msg(T)
    assert err(StateMsg.from_msg, msg, T, M=39).field == 'devices'
    assert err(StateMsg.from_msg, msg, T, U=3).field == 'uavs'


def _rewrite(msg, schema, **cols):
    """Re-encode a message's table with some columns replaced (a malformed producer)."""
    t = decode_table(msg, schema)
    for k, v in cols.items():
        t[k] = v
    out = encode_table(t, msg.header.stamp, schema=schema)
    return out


def test_decode_validates_uniform_columns():
    msg = dev_decision().to_msg(T)
    e = err(DeviceDecisionMsg.from_msg, _rewrite(msg, DEVICE_DECISION_DTYPE,
                                                 tau=np.linspace(0, 1, 40)), T)
    assert (e.field, e.reason) == ('tau', 'not_uniform')
    rnd = np.full(40, 2)
    rnd[5] = 3
    assert err(DeviceDecisionMsg.from_msg,
               _rewrite(msg, DEVICE_DECISION_DTYPE, round=rnd), T).field == 'round'
    fin = np.zeros(4)
    fin[1] = 1
    assert err(UavDecisionMsg.from_msg, _rewrite(uav_decision().to_msg(T), UAV_DECISION_DTYPE,
                                                 final=fin), T).field == 'final'


def test_decode_validates_values():
    msg = dev_decision().to_msg(T)
    assert err(DeviceDecisionMsg.from_msg, _rewrite(msg, DEVICE_DECISION_DTYPE, round=0), T).field == 'round'
    assert err(DeviceDecisionMsg.from_msg, _rewrite(msg, DEVICE_DECISION_DTYPE, alpha=7), T).field == 'alpha'
    assert err(DeviceDecisionMsg.from_msg, _rewrite(msg, DEVICE_DECISION_DTYPE, tau=2.0), T).field == 'tau'
    assert err(DeviceDecisionMsg.from_msg, _rewrite(msg, DEVICE_DECISION_DTYPE, id=3), T).field == 'id'
    assert err(DeviceDecisionMsg.from_msg, _rewrite(msg, DEVICE_DECISION_DTYPE, final=2), T).field == 'final'
    assert err(DeviceDecisionMsg.from_msg, _rewrite(msg, DEVICE_DECISION_DTYPE, starved=99), T).field == 'starved'
    starved = np.zeros(40)
    starved[3] = 1
    assert err(DeviceDecisionMsg.from_msg,
               _rewrite(msg, DEVICE_DECISION_DTYPE, starved=starved), T).reason == 'not_uniform'


def test_decode_validates_state_rows():
    msg = state(M=3, U=2).to_msg(T)
    kind = np.array([0, 0, 0, 1, 2])
    assert err(StateMsg.from_msg, _rewrite(msg, STATE_DTYPE, kind=kind), T).field == 'kind'
    assert err(StateMsg.from_msg, _rewrite(msg, STATE_DTYPE, ap_gain=1.0), T).field == 'ap_gain'
    assert err(StateMsg.from_msg, _rewrite(msg, STATE_DTYPE, beta=1), T).field == 'beta'
    ids = np.array([0, 2, 1, 0, 1])
    assert err(StateMsg.from_msg, _rewrite(msg, STATE_DTYPE, id=ids), T).field == 'devices.id'
    beta = np.array([0, 0, 0, 1, 5])
    e = err(StateMsg.from_msg, _rewrite(msg, STATE_DTYPE, beta=beta), T)
    assert e.field == 'uavs.beta'


def test_state_construction_errors_name_the_side():
    s = state(M=3, U=2)
    d = {n: s.devices[n] for n in s.devices.dtype.names}
    d['energy'] = np.array([0.1, np.nan, 0.2])
    assert err(StateMsg, 0, d, s.uavs).field == 'devices.energy'
    u = {n: s.uavs[n] for n in s.uavs.dtype.names if n != 'beta'}
    e = err(StateMsg, 0, s.devices, u)
    assert e.field == 'uavs.fields' and e.reason == 'missing'
    assert err(StateMsg.from_arrays, 0, device_xyz=np.zeros((3, 2)), device_energy=np.zeros(3),
               ap_gain=np.zeros(3), uav_xyz=np.zeros((1, 3)), uav_energy=[1.0],
               uav_beta=[1]).field == 'device_xyz'


def test_decode_checks_header_and_layout():
    msg = dev_decision().to_msg(T)
    msg.header.frame_id = 'odom'
    assert err(DeviceDecisionMsg.from_msg, msg, T).field == 'header.frame_id'
    msg = dev_decision().to_msg(T)
    msg.header.stamp.nanosec += 5_000_000
    assert err(DeviceDecisionMsg.from_msg, msg, T).field == 'header.stamp'
    msg = dev_decision().to_msg(T)
    msg.fields = [f for f in msg.fields if f.name != 'final']
    assert err(DeviceDecisionMsg.from_msg, msg, T).field == 'fields'
    # a state table where a decision is expected
    assert err(DeviceDecisionMsg.from_msg, state().to_msg(T), T).field == 'fields'
    empty = encode_table({k: np.zeros(0, DEVICE_DECISION_DTYPE[k]) for k in DEVICE_DECISION_DTYPE.names},
                         slot_to_stamp(1, T), schema=DEVICE_DECISION_DTYPE)
    assert err(DeviceDecisionMsg.from_msg, empty, T).field == 'id'


@pytest.mark.parametrize('kw, field', [
    (dict(efficiency=float('nan')), 'efficiency'),
    (dict(slot=-1), 'slot'),
    (dict(rounds=1.5), 'rounds'),
    (dict(infeasible=2), 'infeasible'),
    (dict(tau=1.5), 'tau'),
    (dict(bits='many'), 'bits'),
    (dict(extra_metric=1.0), 'metrics'),
])
def test_metrics_validation(kw, field):
    assert err(MetricsMsg.from_dict, metrics(**kw)).field == field


def test_metrics_missing_label_and_bad_layout():
    d = metrics()
    del d['wasted_devices']
    e = err(MetricsMsg.from_dict, d)
    assert e.reason == 'missing' and 'wasted_devices' in str(e)
    msg = MetricsMsg.from_dict(metrics()).to_msg()
    msg.layout.dim[0].label = msg.layout.dim[0].label.replace('wasted_devices', 'bogus')
    assert err(MetricsMsg.from_msg, msg).field == 'layout.dim'
    msg = MetricsMsg.from_dict(metrics()).to_msg()
    msg.layout.dim[0].size = 1
    assert err(MetricsMsg.from_msg, msg).field == 'layout.dim'
    # the layout of bags recorded before (one dim of size 1 per metric) still reads
    from std_msgs.msg import MultiArrayDimension
    old = MetricsMsg.from_dict(metrics()).to_msg()
    old.layout.dim = [MultiArrayDimension(label=k, size=1, stride=1) for k in METRICS_LABELS]
    assert MetricsMsg.from_msg(old) == MetricsMsg.from_dict(metrics())
    msg = MetricsMsg.from_dict(metrics()).to_msg()
    msg.data = array.array('d', list(msg.data)[:-1])
    assert err(MetricsMsg.from_msg, msg).field == 'data'
    msg = MetricsMsg.from_dict(metrics()).to_msg()
    msg.layout.data_offset = 1
    assert err(MetricsMsg.from_msg, msg).field == 'layout.data_offset'


# ------------------------------------------------------------------------------- InputGuard

class ListLogger:
    def __init__(self):
        self.lines = []

    def warning(self, text):
        self.lines.append(text)


def test_input_guard_drops_logs_once_and_counts():
    log = ListLogger()
    guard = InputGuard(log)
    good = dev_decision().to_msg(T)
    bad = dev_decision().to_msg(T)
    bad.header.frame_id = 'odom'
    topic = '/wpmec/decision/devices'
    assert guard.accept(topic, DeviceDecisionMsg.from_msg, good, T) == dev_decision()
    for _ in range(5):
        assert guard.accept(topic, DeviceDecisionMsg.from_msg, bad, T) is None
    assert guard.accept(topic, lambda: DeviceDecisionMsg.from_msg(good, T, M=3)) is None
    assert guard.dropped[topic] == 6 and guard.total == 6
    assert len(log.lines) == 2  # one per (topic, reason)
    assert 'header.frame_id' in log.lines[0] and topic in log.lines[0]
    assert guard.summary() == {topic: {'header.frame_id:frame': 5, 'rows:count': 1}}


def test_input_guard_counts_node_decided_drops():
    log = ListLogger()
    guard = InputGuard(log)
    for _ in range(3):
        guard.count('/wpmec/state', 'stale_slot')
    guard.count('/wpmec/state', 'wrong_round', 'round 3 after 1')
    assert guard.dropped['/wpmec/state'] == 4
    assert guard.summary() == {'/wpmec/state': {'stale_slot': 3, 'wrong_round': 1}}
    assert len(log.lines) == 2 and 'round 3 after 1' in log.lines[1]


def test_input_guard_lets_bugs_through_and_defaults_to_logging(caplog):
    guard = InputGuard()
    with pytest.raises(ZeroDivisionError):
        guard.accept('/t', lambda: 1 / 0)
    with caplog.at_level(logging.WARNING, logger='wpmec_msgs_py'):
        assert guard.accept('/t', MetricsMsg.from_dict, {}) is None
    assert 'dropped a malformed message on /t' in caplog.text
