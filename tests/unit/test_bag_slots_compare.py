"""`wpmec bag info`'s slot count from whichever slot-stamped topics a bag holds (a what-if bag
has the decisions only), and `compare`'s flown positions (clamped waypoints), not raw ones."""
import numpy as np
import pytest
import yaml
from rclpy.serialization import serialize_message

from wpmec_msgs_py import topics as T
from wpmec_sim.bag import BagWriter, default_qos_profile, open_bag
from wpmec_sim.bag.compare import flown_distance_max_m, flown_xy
from wpmec_sim.bag.slots import recorded_slots
from wpmec_sim.config import make_config
from wpmec_sim.messages import metrics_to_msg, state_to_msg, uav_to_msg
from wpmec_sim.physics import DeviceDecision, UavDecision, initial_state
from wpmec_sim.messages import devices_to_msg
from wpmec_msgs_py.schema import METRICS_LABELS

SCENARIO = {"world": {"num_devices": 3, "num_uavs": 2, "num_aps": 1, "slot_length": 0.5}}


@pytest.fixture(scope="module")
def cfg():
    return make_config(SCENARIO)


def _bag(path, cfg, *, state_slots=(), decision_slots=(), metric_slots=()):
    Tlen = cfg.world.slot_length
    state, _ = initial_state(cfg, [3])
    M, U = cfg.world.num_devices, cfg.world.num_uavs
    with BagWriter(path, custom_data={"scenario": yaml.safe_dump(SCENARIO)}) as w:
        for name in (T.STATE, T.DEVICE_DECISION, T.UAV_DECISION, T.METRICS):
            w.add_topic(name, T.topic(name).type_name, [default_qos_profile()])
        t0 = 10**18
        for s in state_slots:
            state.slot = s
            w.write(T.STATE, serialize_message(state_to_msg(state, cfg).to_msg(Tlen)),
                    t0 + s * 10)
        for s in decision_slots:
            for r in (1, 2):   # two rounds: one slot, not two
                d = DeviceDecision(np.ones((1, M), np.int8), np.array([0.5]))
                u = UavDecision(np.ones((1, U), np.int8), state.uav_xy.copy())
                w.write(T.DEVICE_DECISION, serialize_message(
                    devices_to_msg(d, s, r, r == 2).to_msg(Tlen)), t0 + s * 10 + r)
                w.write(T.UAV_DECISION, serialize_message(
                    uav_to_msg(u, s, r, r == 2, cfg).to_msg(Tlen)), t0 + s * 10 + r)
        for s in metric_slots:
            m = {k: 0.0 for k in METRICS_LABELS}
            m.update(slot=s, sim_time=s * Tlen)
            w.write(T.METRICS, serialize_message(metrics_to_msg(m).to_msg()), t0 + s * 10 + 5)
    return open_bag(path)


def test_decisions_only_bag_counts_its_slots(tmp_path, cfg):
    """A what-if bag (decisions only): 'slots 0' before; now its 7 slots (T = 0.5 s)."""
    bag = _bag(tmp_path / "whatif", cfg, decision_slots=range(3, 10))
    rs = recorded_slots(bag, cfg.world.slot_length)
    assert rs.info() == {"slots": 7, "first_slot": 3, "last_slot": 9,
                         "slot_topics": {T.DEVICE_DECISION: 7, T.UAV_DECISION: 7}}
    assert rs.unreadable == 0


def test_slots_are_the_union_of_the_slot_stamped_topics(tmp_path, cfg):
    bag = _bag(tmp_path / "full", cfg, state_slots=range(0, 6), decision_slots=range(0, 5),
               metric_slots=range(0, 5))
    info = recorded_slots(bag, cfg.world.slot_length).info()
    assert (info["slots"], info["first_slot"], info["last_slot"]) == (6, 0, 5)
    assert info["slot_topics"] == {T.METRICS: 5, T.STATE: 6, T.DEVICE_DECISION: 5,
                                   T.UAV_DECISION: 5}
    states_only = _bag(tmp_path / "states", cfg, state_slots=(4, 5))
    assert recorded_slots(states_only, cfg.world.slot_length).info()["slots"] == 2
    empty = _bag(tmp_path / "empty", cfg)
    assert recorded_slots(empty, cfg.world.slot_length).info() == \
        {"slots": 0, "first_slot": None, "last_slot": None, "slot_topics": {}}


def _uav_msg(cfg, xy):
    xy = np.asarray(xy, float)[None]
    return uav_to_msg(UavDecision(np.ones((1, len(xy[0])), np.int8), xy), 0, 1, True, cfg)


def test_flown_distance_is_of_the_clamped_waypoints(cfg):
    state, _ = initial_state(cfg, [1])
    state.uav_xy[0] = [[500.0, 500.0], [10.0, 10.0]]
    s = state_to_msg(state, cfg)
    reach = cfg.uav.max_speed * cfg.world.slot_length           # 25 m in 0.5 s
    a = _uav_msg(cfg, [[500.0 + 392.0, 500.0], [-25.0, 10.0]])  # far away; outside the area
    b = _uav_msg(cfg, [[500.0, 500.0], [10.0, 10.0]])           # stay
    raw = float(np.hypot(a.x - b.x, a.y - b.y).max())
    assert raw == pytest.approx(392.0)
    np.testing.assert_allclose(flown_xy(cfg, s, a), [[500.0 + reach, 500.0], [0.0, 10.0]])
    assert flown_distance_max_m(cfg, s, a, b) == pytest.approx(reach)
    assert flown_distance_max_m(cfg, s, a, a) == 0.0
    assert flown_distance_max_m(None, s, a, b) is None
    assert flown_distance_max_m(cfg, None, a, b) is None
