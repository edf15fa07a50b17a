"""Hypothesis strategies for hostile input on the three input topics (shared by the decoder
property test and the graph fuzz test).

A strategy draws a ``Recipe``: which topic, what kind of bad message and the drawn details; the
message itself is built by ``recipe.build(slot, T)`` at send time, because the slot it names
(stale, future) is relative to the slot the run is on when it is sent.

Kinds:

* ``malformed``: a well-formed message, then one lie (``MUTATIONS``): a field missing, extra,
  renamed, duplicated, of another or unknown datatype, count != 1, bad or overlapping offsets;
  point_step / row_step / width / height / data length that do not agree; absurd sizes;
  big endian; another frame; a stamp off the slot grid or with nanosec >= 1e9; NaN / +-inf in a
  float column; ids out of order; flags that are not 0/1; tau outside [0, 1]; round 0; a
  per-message value that differs between rows; the wrong number of rows (up to tens of
  thousands: huge arrays that do arrive). Every recipe of this kind must fail to decode
  (``must_fail``): the graph fuzz relies on every subscriber refusing it.
* ``stale``: a valid message of an earlier slot (any round, final or not).
* ``future``: a valid message of a slot beyond the run.
* ``replay``: an exact copy of a decision the real sender published ``back`` slots ago (a
  duplicate round); built by the sender, which records the real decisions.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from hypothesis import strategies as st
from sensor_msgs.msg import PointCloud2, PointField

from wpmec_msgs_py import topics as T
from wpmec_msgs_py.contract import DeviceDecisionMsg, StateMsg, UavDecisionMsg
from wpmec_msgs_py.tables import MAX_POINT_STEP, MAX_ROWS, slot_to_stamp

INPUT_TOPICS = (T.STATE, T.DEVICE_DECISION, T.UAV_DECISION)
#: The subscriber nodes of each input topic that decode it (the recorder stores it raw).
SUBSCRIBERS = {T.STATE: ("device_scheduler", "policy"),
               T.DEVICE_DECISION: ("policy", "simulator"),
               T.UAV_DECISION: ("device_scheduler", "simulator")}
FLOAT_FIELDS = {T.STATE: ("x", "y", "z", "energy", "ap_gain", "beta"),
                T.DEVICE_DECISION: ("tau",),
                T.UAV_DECISION: ("x", "y", "z")}
_U32 = 2**32 - 1


# ---------------------------------------------------------------------------------------------
# Valid messages


def valid_message(topic: str, slot: int, T_: float, M: int, U: int, seed: int,
                  rnd: int = 1, final: bool = False) -> PointCloud2:
    """A valid message of ``topic`` for slot ``slot`` with content from ``seed``."""
    rng = np.random.default_rng(seed)
    if topic == T.STATE:
        return StateMsg.from_arrays(
            slot, device_xyz=rng.uniform(0, 1000, (M, 3)) * [1, 1, 0],
            device_energy=rng.uniform(0, 5, M), ap_gain=rng.uniform(0, 1e-3, M),
            uav_xyz=rng.uniform(0, 1000, (U, 3)), uav_energy=rng.uniform(0, 500, U),
            uav_beta=rng.integers(0, 2, U)).to_msg(T_)
    if topic == T.DEVICE_DECISION:
        return DeviceDecisionMsg(slot, rnd, final, np.arange(M), rng.integers(0, 2, M),
                                 float(rng.uniform(0, 1))).to_msg(T_)
    return UavDecisionMsg(slot, rnd, final, np.arange(U), rng.integers(0, 2, U),
                          rng.uniform(0, 1000, U), rng.uniform(0, 1000, U),
                          np.full(U, 100.0)).to_msg(T_)


def decode(topic: str, msg: Any, T_: float, M: int, U: int):
    """What the subscriber nodes run on the message (raises ContractError when malformed)."""
    if topic == T.STATE:
        return StateMsg.from_msg(msg, T_, M=M, U=U)
    if topic == T.DEVICE_DECISION:
        return DeviceDecisionMsg.from_msg(msg, T_, M=M)
    return UavDecisionMsg.from_msg(msg, T_, U=U)


# ---------------------------------------------------------------------------------------------
# Lies on the wire


def _fields(msg):
    return [PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
            for f in msg.fields]


def _field(msg, name):
    return next(f for f in msg.fields if f.name == name)


def _poke(msg, name, row, raw: bytes):
    f = _field(msg, name)
    data = bytearray(bytes(msg.data))
    at = row * msg.point_step + f.offset
    data[at:at + len(raw)] = raw
    msg.data = bytes(data)


def _rows(msg) -> int:
    return int(msg.width) * int(msg.height)


def m_drop_field(msg, p, topic):
    fs = _fields(msg)
    del fs[p["i"] % len(fs)]
    msg.fields = fs


def m_extra_field(msg, p, topic):
    fs = _fields(msg)
    fs.append(PointField(name=p["name"], offset=0, datatype=PointField.UINT8, count=1))
    msg.fields = fs  # offset 0 overlaps the first field too


def m_rename_field(msg, p, topic):
    fs = _fields(msg)
    fs[p["i"] % len(fs)].name = p["name"]
    msg.fields = fs


def m_duplicate_field(msg, p, topic):
    fs = _fields(msg)
    fs.append(fs[p["i"] % len(fs)])
    msg.fields = fs


def m_datatype(msg, p, topic):
    fs = _fields(msg)
    f = fs[p["i"] % len(fs)]
    # FLOAT32 (7) and INT16 (3) appear in no schema; 0 and 9.. are no PointField datatype.
    f.datatype = p["datatype"]
    msg.fields = fs


def m_count(msg, p, topic):
    fs = _fields(msg)
    fs[p["i"] % len(fs)].count = p["count"]
    msg.fields = fs


def m_offset(msg, p, topic):
    fs = _fields(msg)
    f = fs[p["i"] % len(fs)]
    f.offset = p["offset"] if p["offset"] != f.offset else f.offset + 1  # packed: overlaps
    msg.fields = fs


def m_point_step(msg, p, topic):
    msg.point_step = p["value"]


def m_row_step(msg, p, topic):
    msg.row_step = (msg.row_step + p["delta"]) % (_U32 + 1)


def m_width(msg, p, topic):
    msg.width = p["value"]


def m_height(msg, p, topic):
    msg.height = p["value"]


def m_data_length(msg, p, topic):
    data = bytes(msg.data)
    msg.data = data[:max(0, len(data) - p["cut"])] if p["cut"] > 0 else data + bytes(-p["cut"])


def m_bigendian(msg, p, topic):
    msg.is_bigendian = True


def m_frame(msg, p, topic):
    msg.header.frame_id = p["frame"]


def m_stamp(msg, p, topic):
    if p["nanosec"] is not None:
        msg.header.stamp.nanosec = p["nanosec"]
    else:
        msg.header.stamp.sec = p["sec"]


def m_non_finite(msg, p, topic):
    names = FLOAT_FIELDS[topic]
    _poke(msg, names[p["i"] % len(names)], p["row"] % _rows(msg), struct.pack("<d", p["value"]))


def m_ids(msg, p, topic):
    row = p["row"] % _rows(msg)
    now = struct.unpack_from("<I", bytes(msg.data), row * msg.point_step + _field(msg, "id").offset)[0]
    value = p["value"] if p["value"] != now else now + 1
    _poke(msg, "id", row, struct.pack("<I", value % (_U32 + 1)))


def m_flag(msg, p, topic):
    name = {T.STATE: "kind", T.DEVICE_DECISION: "alpha", T.UAV_DECISION: "beta"}[topic]
    _poke(msg, name, p["row"] % _rows(msg), bytes([p["value"]]))


def m_round(msg, p, topic):
    if topic == T.STATE:  # a device row with a beta / a UAV row with an AP gain
        _poke(msg, "beta", 0, struct.pack("<d", 1.0))
        return
    n = _rows(msg)
    if p["all"] or n == 1:       # round 0 everywhere
        rows, value = range(n), 0
    else:                        # one row with another round than the others
        f = _field(msg, "round")
        r0 = struct.unpack_from("<I", bytes(msg.data), f.offset)[0]
        rows = [1 + p["row"] % (n - 1)]
        value = p["value"] if p["value"] != r0 else r0 + 1
    for r in rows:
        _poke(msg, "round", r, struct.pack("<I", value))


def m_tau(msg, p, topic):
    if topic == T.DEVICE_DECISION:
        for r in range(_rows(msg)):
            _poke(msg, "tau", r, struct.pack("<d", p["value"]))
    elif topic == T.STATE:
        _poke(msg, "ap_gain", _rows(msg) - 1, struct.pack("<d", 0.5))  # a UAV row's AP gain
    else:
        _poke(msg, "final", 0, bytes([2]))


def m_row_count(msg, p, topic):
    pass  # built with another M / U in Recipe.build


MUTATIONS = {
    "drop_field": (m_drop_field, st.fixed_dictionaries({"i": st.integers(0, 20)})),
    "extra_field": (m_extra_field, st.fixed_dictionaries(
        {"name": st.sampled_from(["bogus", "speed", "", "x\x00y", "é" * 40])})),
    "rename_field": (m_rename_field, st.fixed_dictionaries(
        {"i": st.integers(0, 20), "name": st.sampled_from(["ID", "bogus", "x ", ""])})),
    "duplicate_field": (m_duplicate_field, st.fixed_dictionaries({"i": st.integers(0, 20)})),
    "datatype": (m_datatype, st.fixed_dictionaries(
        {"i": st.integers(0, 20), "datatype": st.sampled_from([0, 3, 7, 9, 200, 255])})),
    "count": (m_count, st.fixed_dictionaries(
        {"i": st.integers(0, 20), "count": st.sampled_from([0, 2, 3, 1000, _U32])})),
    "offset": (m_offset, st.fixed_dictionaries(
        {"i": st.integers(1, 20), "offset": st.sampled_from([0, 1, 4095, 2**31, _U32])})),
    "point_step": (m_point_step, st.fixed_dictionaries(
        {"value": st.sampled_from([0, 1, 7, MAX_POINT_STEP + 1, 2**31, _U32])})),
    "row_step": (m_row_step, st.fixed_dictionaries(
        {"delta": st.sampled_from([-1, 1, 8, -(2**20), 2**31])})),
    "width": (m_width, st.fixed_dictionaries(
        {"value": st.sampled_from([0, 1, MAX_ROWS + 1, 2**31, _U32])})),
    "height": (m_height, st.fixed_dictionaries({"value": st.sampled_from([0, 2, 3, _U32])})),
    "data_length": (m_data_length, st.fixed_dictionaries(
        {"cut": st.sampled_from([1, 7, 10**9, -1, -8, -(10**5)])})),
    "big_endian": (m_bigendian, st.just({})),
    "frame": (m_frame, st.fixed_dictionaries(
        {"frame": st.sampled_from(["", "world", "MAP", "map "])})),
    "stamp": (m_stamp, st.one_of(
        st.fixed_dictionaries({"nanosec": st.sampled_from([10**9, _U32, 1001, 999_999])}),
        st.fixed_dictionaries({"nanosec": st.none(), "sec": st.sampled_from([-1, -(2**31)])}))),
    "non_finite": (m_non_finite, st.fixed_dictionaries(
        {"i": st.integers(0, 5), "row": st.integers(0, 10**6),
         "value": st.sampled_from([float("nan"), float("inf"), float("-inf")])})),
    "ids": (m_ids, st.fixed_dictionaries(
        {"row": st.integers(0, 10**6), "value": st.integers(0, _U32)})),
    "flag": (m_flag, st.fixed_dictionaries(
        {"row": st.integers(0, 10**6), "value": st.integers(2, 255)})),
    "round": (m_round, st.fixed_dictionaries(
        {"all": st.booleans(), "row": st.integers(0, 10**6), "value": st.integers(0, _U32)})),
    "tau": (m_tau, st.fixed_dictionaries(
        {"value": st.sampled_from([-1e-9, 1.0000001, -5.0, 1e308, 2.0])})),
    "row_count": (m_row_count, st.fixed_dictionaries(
        {"delta": st.sampled_from([-1, 1, 2, 37, 20_000])})),
}


# ---------------------------------------------------------------------------------------------
# Recipes


@dataclass(frozen=True)
class Recipe:
    """One bad message to send: ``build(slot, T)`` makes it (``slot``: the slot the run is on)."""
    topic: str
    kind: str                      # malformed | stale | future
    mutation: str = ""             # for malformed
    params: dict = field(default_factory=dict)
    seed: int = 0
    back: int = 1                  # stale: slots before ``slot`` (clipped at 0)
    ahead: int = 10**6             # future: slots after ``slot``
    rnd: int = 1
    final: bool = False

    @property
    def label(self) -> str:
        return f"{self.kind}:{self.mutation}" if self.mutation else self.kind

    def build(self, slot: int, T_: float, M: int, U: int) -> PointCloud2:
        if self.kind == "stale":
            return valid_message(self.topic, max(0, slot - self.back), T_, M, U, self.seed,
                                 self.rnd, self.final)
        if self.kind == "future":
            last = int((2**31 - 1) / T_) - 1   # the last slot a Time can carry
            return valid_message(self.topic, min(slot + self.ahead, last), T_, M, U, self.seed,
                                 self.rnd, self.final)
        m, u = M, U
        if self.mutation == "row_count":
            d = self.params["delta"]
            if self.topic == T.UAV_DECISION:
                u = max(1, U + d) if U + d != U else U + 1
            elif self.topic == T.DEVICE_DECISION:
                m = max(1, M + d) if M + d != M else M + 1
            else:  # the state: a device or a UAV too many or too few
                m, u = (M + d, U) if d > 0 or M + d >= 0 else (M, U + 1)
            if (m, u) == (M, U):
                m += 1
        msg = valid_message(self.topic, slot, T_, m, u, self.seed, self.rnd, self.final)
        fn = MUTATIONS[self.mutation][0]
        fn(msg, self.params, self.topic)
        return msg


@st.composite
def malformed(draw, topics=INPUT_TOPICS):
    topic = draw(st.sampled_from(topics))
    name = draw(st.sampled_from(sorted(MUTATIONS)))
    params = draw(MUTATIONS[name][1])
    return Recipe(topic, "malformed", name, params, seed=draw(st.integers(0, 2**16)),
                  rnd=draw(st.integers(1, 3)), final=draw(st.booleans()))


@st.composite
def well_formed(draw, kind, topics=INPUT_TOPICS, max_back=50, min_ahead=10**4):
    if kind == "replay":
        topics = [t for t in topics if t != T.STATE] or [T.DEVICE_DECISION]
    topic = draw(st.sampled_from(topics))
    kw = {}
    if kind in ("stale", "replay"):
        kw["back"] = draw(st.integers(1, max_back))
    else:
        kw["ahead"] = draw(st.one_of(st.integers(min_ahead, min_ahead * 10),
                                     st.just(2**31 - 1)))
    return Recipe(topic, kind, seed=draw(st.integers(0, 2**16)), rnd=draw(st.integers(1, 6)),
                  final=draw(st.booleans()), **kw)


def recipes(kinds=("malformed", "stale", "future"), topics=INPUT_TOPICS, **kw):
    parts = {"malformed": malformed(topics), "stale": well_formed("stale", topics, **kw),
             "future": well_formed("future", topics, **kw),
             "replay": well_formed("replay", topics, **kw)}
    return st.one_of(*[parts[k] for k in kinds])
