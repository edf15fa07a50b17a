"""Fuzz of the message decoders, without ROS processes: whatever arrives on an input topic,
decoding either gives a valid message or raises ContractError (which InputGuard drops, logs
once and counts) — never another exception, never a message that breaks the contract.

The graph-level fuzz (tests/integration/test_fuzz_inputs.py) sends the same recipes through
real processes.
"""
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from hostile_messages import INPUT_TOPICS, MUTATIONS, decode, recipes, valid_message
from wpmec_msgs_py import topics as T
from wpmec_msgs_py.contract import (ContractError, DeviceDecisionMsg, InputGuard, MetricsMsg,
                                    StateMsg, UavDecisionMsg)
from wpmec_msgs_py.schema import METRICS_LABELS

pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")   # no overflow may escape

M, U, TSLOT = 7, 3, 1.0
# Reproducible in CI; WPMEC_FUZZ_EXAMPLES=5000 WPMEC_FUZZ_RANDOM=1 for a longer, fresh search.
_N = int(os.environ.get("WPMEC_FUZZ_EXAMPLES", "400"))
FAST = settings(max_examples=_N, deadline=None,
                derandomize=not os.environ.get("WPMEC_FUZZ_RANDOM"),
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def check_valid(topic, m):
    """A message that decoded keeps the contract."""
    if topic == T.STATE:
        assert isinstance(m, StateMsg) and m.M == M and m.U == U
        for a in (m.devices, m.uavs):
            for n in a.dtype.names:
                assert np.isfinite(a[n]).all()
    elif topic == T.DEVICE_DECISION:
        assert isinstance(m, DeviceDecisionMsg) and m.M == M and 0 <= m.tau <= 1
        assert set(np.unique(m.alpha)) <= {0, 1} and m.round >= 1
    else:
        assert isinstance(m, UavDecisionMsg) and m.U == U and m.round >= 1
        assert np.isfinite(m.xyz).all() and set(np.unique(m.beta)) <= {0, 1}


@FAST
@given(recipe=recipes(kinds=("malformed",)), slot=st.integers(0, 10**6))
def test_every_lie_is_refused_with_a_contract_error(recipe, slot):
    """Refused as built and as a subscriber gets it (serialised and back)."""
    msg = recipe.build(slot, TSLOT, M, U)
    for m in (msg, deserialize_message(serialize_message(msg), PointCloud2)):
        with pytest.raises(ContractError) as e:
            decode(recipe.topic, m, TSLOT, M, U)
        assert e.value.reason and str(e.value)   # (field is "" for a field named "")


@settings(max_examples=60, deadline=None, derandomize=True)
@given(recipe=recipes(kinds=("stale", "future")), slot=st.integers(0, 10**6))
def test_well_formed_hostile_messages_decode(recipe, slot):
    """Stale and future messages are well formed: the nodes, not the decoder, refuse them."""
    m = decode(recipe.topic, recipe.build(slot, TSLOT, M, U), TSLOT, M, U)
    check_valid(recipe.topic, m)
    assert (m.slot < slot or slot == 0) if recipe.kind == "stale" else m.slot > slot


def test_every_mutation_is_exercised():
    assert len(MUTATIONS) >= 20


_DATATYPES = st.sampled_from([0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 255])
_FIELD = st.builds(lambda name, off, dt, c: PointField(name=name, offset=off, datatype=dt,
                                                       count=c),
                   st.sampled_from(["id", "x", "y", "z", "kind", "energy", "ap_gain", "beta",
                                    "alpha", "tau", "round", "final", "local", "starved",
                                    "infeasible", "w", ""]),
                   st.one_of(st.integers(0, 64), st.integers(0, 2**32 - 1)), _DATATYPES,
                   st.one_of(st.just(1), st.integers(0, 2**32 - 1)))


@st.composite
def random_cloud(draw):
    """A PointCloud2 with every header field drawn: fields, sizes and data need not agree."""
    msg = PointCloud2()
    msg.header.frame_id = draw(st.sampled_from(["map", "", "odom"]))
    msg.header.stamp.sec = draw(st.integers(-(2**31), 2**31 - 1))
    msg.header.stamp.nanosec = draw(st.one_of(st.just(0), st.integers(0, 2**32 - 1)))
    msg.fields = draw(st.lists(_FIELD, max_size=12))
    msg.height = draw(st.one_of(st.just(1), st.integers(0, 2**32 - 1)))
    msg.width = draw(st.one_of(st.integers(0, 12), st.integers(0, 2**32 - 1)))
    msg.point_step = draw(st.one_of(st.integers(0, 80), st.integers(0, 2**32 - 1)))
    msg.row_step = draw(st.one_of(st.just(msg.width * msg.point_step % 2**32),
                                  st.integers(0, 2**32 - 1)))
    msg.is_bigendian = draw(st.booleans())
    msg.is_dense = draw(st.booleans())
    n = draw(st.one_of(st.just(msg.row_step * msg.height) if msg.row_step * msg.height < 4096
                       else st.just(0), st.integers(0, 512)))
    msg.data = draw(st.binary(min_size=n, max_size=n))
    return msg


@FAST
@given(msg=random_cloud(), topic=st.sampled_from(INPUT_TOPICS))
def test_random_clouds_decode_or_raise_contract_error(msg, topic):
    try:
        m = decode(topic, msg, TSLOT, M, U)
    except ContractError:
        return
    check_valid(topic, m)


@FAST
@given(topic=st.sampled_from(INPUT_TOPICS), seed=st.integers(0, 2**16),
       flips=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), min_size=1,
                      max_size=8))
def test_corrupted_bytes_of_a_valid_message(topic, seed, flips):
    """Random bytes overwritten in a valid message's data: decoded values stay in contract."""
    msg = valid_message(topic, 3, TSLOT, M, U, seed)
    data = bytearray(bytes(msg.data))
    for at, b in flips:
        data[at % len(data)] = b
    msg.data = bytes(data)
    try:
        m = decode(topic, msg, TSLOT, M, U)
    except ContractError:
        return
    check_valid(topic, m)


_FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(0, 5).map(float))


@FAST
@given(labels=st.one_of(st.just(list(METRICS_LABELS)),
                        st.lists(st.sampled_from(list(METRICS_LABELS) + ["bogus", ""]),
                                 max_size=40)),
       data=st.lists(_FLOATS, max_size=40), offset=st.one_of(st.just(0), st.integers(0, 2**32 - 1)))
def test_metrics_decode_or_raise_contract_error(labels, data, offset):
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=k, size=1, stride=1) for k in labels]
    msg.layout.data_offset = offset
    msg.data = data
    try:
        m = MetricsMsg.from_msg(msg)
    except ContractError:
        return
    assert all(math.isfinite(v) for v in m.values.values()) and len(m.values) == len(METRICS_LABELS)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.sampled_from(INPUT_TOPICS), recipes(kinds=("malformed",))),
                max_size=30))
def test_input_guard_counts_every_drop_and_logs_each_reason_once(sent):
    """InputGuard: every refused message counted under its topic and reason, and exactly one
    log line per (topic, reason)."""
    class Log:
        lines = []

        def warning(self, s):
            self.lines.append(s)
    log = Log()
    log.lines = []
    guard = InputGuard(log)
    for topic, recipe in sent:
        assert guard.accept(topic, decode, recipe.topic, recipe.build(5, TSLOT, M, U),
                            TSLOT, M, U) is None
    assert guard.total == len(sent)
    for topic in INPUT_TOPICS:
        assert guard.dropped[topic] == sum(1 for t, _ in sent if t == topic)
    summary = guard.summary()
    assert len(log.lines) == sum(len(v) for v in summary.values())
    for topic, reasons in summary.items():
        for key in reasons:
            assert sum(1 for ln in log.lines
                       if f"on {topic}:" in ln and f"for {key} on this topic" in ln) == 1


def test_input_guard_stays_bounded_whatever_the_field_names():
    """A sender picks the field names that reason keys carry: 10,000 different ones make at
    most MAX_REASONS + 1 keys and log lines per topic, each line short; every drop counted."""
    lines = []
    guard = InputGuard(type("L", (), {"warning": staticmethod(lines.append)})())
    for i in range(10_000):
        msg = valid_message(T.STATE, 3, TSLOT, M, U, 0)
        fs = list(msg.fields)
        fs.append(PointField(name=f"f{i}" + "z" * 5000, offset=0, datatype=77, count=1))
        msg.fields = fs
        guard.accept(T.STATE, decode, T.STATE, msg, TSLOT, M, U)
    guard.count(T.STATE, "stale_slot")
    assert guard.total == 10_001 and guard.dropped[T.STATE] == 10_001
    keys = guard.summary()[T.STATE]
    assert len(keys) == InputGuard.MAX_REASONS + 1 and InputGuard.OVERFLOW in keys
    assert keys[InputGuard.OVERFLOW] == 10_001 - InputGuard.MAX_REASONS
    assert len(lines) == InputGuard.MAX_REASONS + 1
    assert all(len(ln) < InputGuard.MAX_DETAIL + 2 * InputGuard.MAX_KEY + 100 for ln in lines)
