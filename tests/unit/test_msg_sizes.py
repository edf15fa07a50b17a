"""sizes.py: every topic's predicted size equals the real serialized size of what the nodes
build, and the check names the topic, its size and the limit."""
import subprocess
import sys

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from builtin_interfaces.msg import Time
from nav_msgs.msg import Path
from visualization_msgs.msg import MarkerArray

from wpmec_msgs_py import sizes
from wpmec_msgs_py.tables import slot_to_stamp
from wpmec_msgs_py.viz import scene_markers, scene_markers_cdr, uav_path, uav_path_cdr
from wpmec_sim.config import make_config
from wpmec_sim.env import WpmecEnv
from wpmec_sim.messages import devices_to_msg, metrics_to_msg, state_to_msg, uav_to_msg
from wpmec_sim.metrics import slot_metrics
from rosgraph_msgs.msg import Clock

from wpmec_scheduler.algorithms import make_algorithm
from wpmec_scheduler.alternation import decide_slot


def wire(msg) -> int:
    """Bytes on the wire: serialize_message's CDR padded to a multiple of 4 as rmw_fastrtps
    sends it (tests/integration/test_load.py checks the padded size against a recorder)."""
    n = len(serialize_message(msg))
    return n + (-n % 4)


def built(M, U, A, beta):
    """The messages of one slot as the nodes build them (the same codec calls as the
    simulator, the device scheduler and the policy; greedy UAVs, MURAL's device side)."""
    cfg = make_config(overrides=[f"world.num_devices={M}", f"world.num_uavs={U}",
                                 f"world.num_aps={A}", "world.seed=5"])
    env = WpmecEnv(cfg, 1)
    env.reset(seed=5)
    policy, side = make_algorithm("greedy", cfg)
    policy.reset(1, 5)
    d = decide_slot(env.state, policy, side, cfg)
    env.step(d.uav, d.devices)
    s = env.state
    stamp = slot_to_stamp(s.slot, 1.0)
    uav_xyz = np.column_stack([s.uav_xy[0], np.full(U, cfg.world.uav_altitude)])
    msgs = {
        "/wpmec/state": state_to_msg(s, cfg).to_msg(1.0),
        "/wpmec/decision/devices": devices_to_msg(d.devices, s.slot, 2, True).to_msg(1.0),
        "/wpmec/decision/uavs": uav_to_msg(d.uav, s.slot, 2, True, cfg).to_msg(1.0),
        "/wpmec/metrics": metrics_to_msg(slot_metrics(env.last_record, 1.0, 0, rounds=2,
                                                      decision_latency_s=0.01)).to_msg(),
        "/clock": Clock(clock=stamp),
        "/wpmec/markers": scene_markers(
            stamp, device_xyz=np.column_stack([s.device_xy[0], np.zeros(M)]),
            device_energy=s.device_energy[0], device_capacity=cfg.device.battery_capacity,
            uav_xyz=uav_xyz, uav_beta=np.asarray(beta), ap_xyz=s.ap_xyz[0],
            laser_xyz=np.array(cfg.world.laser_position)),
    }
    return cfg, msgs


@pytest.mark.parametrize("M, U, A", [(1, 1, 1), (40, 4, 4), (7, 3, 2), (1000, 16, 9)])
def test_every_topic_size_is_the_serialized_size(M, U, A):
    cfg, msgs = built(M, U, A, np.zeros(U))  # every UAV charging: the longest labels
    predicted = sizes.topic_sizes_for(cfg)
    for topic, msg in msgs.items():
        assert predicted[topic] == wire(msg), topic
    assert set(predicted) == set(msgs) | {f"/wpmec/path/uav_{u}" for u in range(U)}
    assert set(sizes.topic_sizes_for(cfg, visualization=False)) == set(msgs) - {"/wpmec/markers"}


def test_markers_size_is_an_upper_bound_when_uavs_serve():
    cfg, msgs = built(30, 4, 4, [1, 0, 1, 1])
    real = wire(msgs["/wpmec/markers"])
    # 'serve' is one byte shorter than 'charge'; alignment padding may absorb the difference
    assert real <= sizes.topic_sizes_for(cfg)["/wpmec/markers"] <= real + 3 * 4


def test_markers_with_battery_percentages():
    stamp = slot_to_stamp(2, 1.0)
    m = scene_markers(stamp, device_xyz=np.zeros((5, 3)), device_energy=np.zeros(5),
                      device_capacity=1.0, uav_xyz=np.zeros((3, 3)), uav_beta=np.zeros(3),
                      uav_energy=np.full(3, 400.0), uav_capacity=400.0,
                      ap_xyz=np.zeros((2, 3)), laser_xyz=np.zeros(3))
    assert wire(m) == sizes.markers_size(5, 3, 2, uav_percent=True)


@pytest.mark.parametrize("poses", [0, 1, 2, 3, 500])
def test_path_size(poses):
    p = uav_path(np.arange(3 * poses, dtype=float).reshape(poses, 3), slot_to_stamp(9, 1.0))
    assert sizes.path_size(poses) == wire(p)


def test_sizes_grow_linearly_in_M():
    a, b = sizes.topic_sizes(10_000, 16, 4), sizes.topic_sizes(10_004, 16, 4)  # 4: no padding
    growth = {k: b[k] - a[k] for k in a}
    assert growth["/wpmec/state"] == 4 * 46 and growth["/wpmec/decision/devices"] == 4 * 24
    assert growth["/wpmec/markers"] == 4 * 40
    assert all(v == 0 for k, v in growth.items()
               if k not in ("/wpmec/state", "/wpmec/decision/devices", "/wpmec/markers"))


def test_the_config_maximum_fits_the_measured_limit():
    """Up to config.py's largest M and U every message is under DELIVERY_LIMIT (the check
    stays for a limit or a range that changes)."""
    cfg = make_config(overrides=["world.num_devices=1000000", "world.num_uavs=64",
                                 "world.num_aps=1000"])
    got = sizes.check_config(cfg)
    assert max(got.values()) == got["/wpmec/state"] < sizes.DELIVERY_LIMIT


def test_check_names_topic_size_and_limit():
    cfg = make_config(overrides=["world.num_devices=10000", "world.num_uavs=16"])
    state = sizes.topic_sizes_for(cfg)["/wpmec/state"]
    with pytest.raises(sizes.MessageTooLarge) as e:
        sizes.check_config(cfg, limit=100_000)
    assert isinstance(e.value, ValueError)
    assert (e.value.topic, e.value.size, e.value.limit) == ("/wpmec/state", state, 100_000)
    text = str(e.value)
    assert "/wpmec/state" in text and f"{state:,}" in text and "100,000" in text
    assert "at M = 10,000, U = 16" in text
    sizes.check_sizes({"/a": 10, "/b": 20}, limit=20)  # at the limit: fine
    with pytest.raises(sizes.MessageTooLarge, match="/b"):
        sizes.check_sizes({"/a": 30, "/b": 40}, limit=20)  # the largest one is named


def test_sizes_module_needs_no_rclpy():
    code = ("import sys; import wpmec_msgs_py.sizes as s; s.topic_sizes(5, 2); "
            "assert not any(m.startswith(('rclpy', 'sensor_msgs', 'visualization_msgs')) "
            "for m in sys.modules), sorted(sys.modules)")
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("M, U, A, percent", [(0, 0, 0, False), (1, 1, 1, True), (5, 3, 2, False),
                                              (1000, 16, 4, True), (10_000, 16, 9, False)])
def test_scene_markers_cdr_is_the_serialized_marker_array(M, U, A, percent):
    """viz.scene_markers_cdr (numpy, for large M) is scene_markers serialized: the same message
    when deserialized, the same length (not compared byte for byte: rclpy leaves its
    alignment padding uninitialised)."""
    rng = np.random.default_rng(M)
    kw = dict(device_xyz=rng.uniform(0, 1000, (M, 3)), device_energy=rng.uniform(-0.1, 1.2, M),
              device_capacity=1.0, uav_xyz=rng.uniform(0, 1000, (U, 3)),
              uav_beta=rng.integers(0, 2, U), ap_xyz=rng.uniform(0, 1000, (A, 3)),
              laser_xyz=(1.5, 2.5, 0.0))
    if percent:
        kw.update(uav_energy=rng.uniform(0, 500, U), uav_capacity=400.0)
    stamp = slot_to_stamp(12345, 0.7)
    msg = scene_markers(stamp, **kw)
    raw = scene_markers_cdr(stamp, **kw)
    ref = serialize_message(msg)
    assert len(raw) == len(ref)
    # (through serialize_message on both sides: a Python message keeps float64 colours that
    # the wire stores as float32)
    assert deserialize_message(raw, MarkerArray) == deserialize_message(ref, MarkerArray)
    if U == 0 or not kw["uav_beta"].any():
        assert len(raw) + (-len(raw) % 4) == sizes.markers_size(M, U, A, uav_percent=percent)


@pytest.mark.parametrize("poses", [0, 1, 2, 3, 500])
@pytest.mark.parametrize("frame_id", ["map", "", "abcdefgh"])
def test_uav_path_cdr_is_the_serialized_path(poses, frame_id):
    """viz.uav_path_cdr (numpy) is uav_path serialized, with and without per-pose stamps."""
    q = np.random.default_rng(poses).uniform(0, 1000, (poses, 3))
    for stamps in (None, [Time(sec=i, nanosec=7 * i) for i in range(poses)]):
        ref = serialize_message(uav_path(q, slot_to_stamp(5, 1.0), pose_stamps=stamps,
                                         frame_id=frame_id))
        raw = uav_path_cdr(q, slot_to_stamp(5, 1.0), pose_stamps=stamps, frame_id=frame_id)
        assert len(raw) == len(ref)
        assert deserialize_message(raw, Path) == deserialize_message(ref, Path)
    if frame_id == "map":
        assert len(raw) + (-len(raw) % 4) == sizes.path_size(poses)
