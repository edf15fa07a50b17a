"""The graph drops malformed input without crashing (node kills: test_node_restarts.py)."""
import json
import time

import numpy as np
import pytest
import rclpy
from sensor_msgs.msg import PointCloud2, PointField

from wpmec_msgs_py import topics as T
from wpmec_msgs_py.contract import DeviceDecisionMsg, StateMsg, UavDecisionMsg
from wpmec_msgs_py.tables import slot_to_stamp
from wpmec_sim.config import make_config

from graph_helpers import wait_for

pytestmark = pytest.mark.ros


def read_summary(tmp_path):
    return json.loads((tmp_path / "summary.json").read_text())


def _bad_cloud(stamp):
    msg = PointCloud2()
    msg.header.stamp = stamp
    msg.header.frame_id = "map"
    msg.height, msg.width, msg.point_step, msg.row_step = 1, 3, 8, 24
    msg.fields = [PointField(name="nonsense", offset=0, datatype=PointField.FLOAT64, count=1)]
    msg.data = bytes(24)
    return msg


def test_malformed_messages_dropped_logged_counted(start_graph, tmp_path, ros_domain):
    cfg = make_config(overrides=["world.num_devices=10", "world.num_uavs=2"])
    g = start_graph(cfg, algorithm="greedy", slots=120, rate=20.0, decision_timeout=0.04,
                    visualization=False)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    node = rclpy.create_node("hostile", context=ctx)
    try:
        pubs = {name: node.create_publisher(PointCloud2, name, T.topic(name).qos)
                for name in (T.STATE, T.DEVICE_DECISION, T.UAV_DECISION)}
        assert wait_for(lambda: all(p.get_subscription_count() >= 2 for p in pubs.values()), 20)
        time.sleep(0.5)
        Tslot = cfg.world.slot_length
        nan_state = StateMsg.from_arrays(
            0, device_xyz=np.zeros((10, 3)), device_energy=np.zeros(10), ap_gain=np.zeros(10),
            uav_xyz=np.zeros((2, 3)), uav_energy=np.zeros(2), uav_beta=np.zeros(2)).to_msg(Tslot)
        # The encoder refuses NaN, so write one into the bytes as a hostile sender would.
        off = next(f.offset for f in nan_state.fields if f.name == "energy")
        data = bytearray(nan_state.data)
        data[off:off + 8] = np.float64(np.nan).tobytes()
        nan_state.data = bytes(data)
        stale_devices = DeviceDecisionMsg(0, 1, False, np.arange(10), np.ones(10), 0.5)
        stale_uavs = UavDecisionMsg(0, 1, True, np.arange(2), np.ones(2), np.zeros(2),
                                    np.zeros(2), np.full(2, 10.0))
        for _ in range(3):
            for name, pub in pubs.items():
                pub.publish(_bad_cloud(slot_to_stamp(5, Tslot)))
            pubs[T.STATE].publish(nan_state)
            pubs[T.DEVICE_DECISION].publish(stale_devices.to_msg(Tslot))
            pubs[T.UAV_DECISION].publish(stale_uavs.to_msg(Tslot))
            time.sleep(0.2)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert g.wait("simulator", 60) == 0, g.log_tail("simulator")
    g.stop()
    for name in ("simulator", "device_scheduler", "policy"):
        log = g.logs[name].read_text()
        assert "Traceback" not in log, log
        assert log.count("dropped a malformed message") >= 1, (name, log)
        line = [ln for ln in log.splitlines() if "dropped messages:" in ln][-1]
        assert int(line.split("dropped messages:")[1].split()[0]) >= 3, line
    doc = read_summary(tmp_path)
    assert len(doc["per_slot"]) == 120
    drops = doc["dropped_messages"]
    assert set(drops) == {T.DEVICE_DECISION, T.UAV_DECISION}
