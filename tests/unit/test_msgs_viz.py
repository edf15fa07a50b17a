"""RViz markers and paths: valid, serialisable messages with the documented colours."""

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from nav_msgs.msg import Path
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker, MarkerArray

from wpmec_msgs_py import viz
from wpmec_msgs_py.contract import StateMsg

STAMP = Time(sec=7, nanosec=0)


def scene(M=5, U=3, **kw):
    rng = np.random.default_rng(0)
    args = dict(device_xyz=np.c_[rng.uniform(0, 1000, (M, 2)), np.zeros(M)],
                device_energy=np.linspace(0, 0.5, M), device_capacity=0.5,
                uav_xyz=np.c_[rng.uniform(0, 1000, (U, 2)), np.full(U, 10.0)],
                uav_energy=np.array([400.0, 100.0, 0.0])[:U], uav_capacity=400.0,
                uav_beta=np.array([1, 0, 1])[:U], ap_xyz=rng.uniform(0, 1000, (4, 3)),
                laser_xyz=(500.0, 500.0, 0.0))
    args.update(kw)
    return viz.scene_markers(STAMP, **args)


def by_ns(ma):
    out = {}
    for m in ma.markers:
        out.setdefault(m.ns, []).append(m)
    return out


def test_scene_markers_structure_and_serialisation():
    ma = scene()
    raw = serialize_message(ma)
    back = deserialize_message(raw, MarkerArray)
    # (colours are float32 on the wire.) Not compared byte for byte: rclpy leaves the CDR
    # alignment padding uninitialised, so two serializations of one message can differ there
    # (seen at byte 48, the padding before the first pose, after other tests filled the heap).
    again = serialize_message(back)
    assert len(again) == len(raw) and deserialize_message(again, MarkerArray) == back
    assert len(back.markers) == len(ma.markers) == 1 + 3 + 3 + 1 + 1
    ns = by_ns(ma)
    assert set(ns) == {'devices', 'uavs', 'uav_labels', 'aps', 'laser'}
    for m in ma.markers:
        assert m.header.frame_id == 'map' and m.header.stamp == STAMP
        assert m.action == Marker.ADD and m.pose.orientation.w == 1.0
        assert m.color.a == 1.0
    [dev] = ns['devices']
    assert dev.type == Marker.SPHERE_LIST and len(dev.points) == len(dev.colors) == 5
    assert ns['aps'][0].type == Marker.CUBE_LIST and len(ns['aps'][0].points) == 4
    assert ns['laser'][0].type == Marker.CYLINDER and ns['laser'][0].pose.position.x == 500.0
    assert [m.id for m in ns['uavs']] == [0, 1, 2] and all(m.type == Marker.SPHERE for m in ns['uavs'])
    assert all(m.type == Marker.TEXT_VIEW_FACING for m in ns['uav_labels'])
    # marker ids unique per namespace
    assert len({(m.ns, m.id) for m in ma.markers}) == len(ma.markers)


def test_colours():
    ns = by_ns(scene())
    cols = ns['devices'][0].colors
    assert (cols[0].r, cols[0].g) == (1.0, 0.0)     # empty: red
    assert (cols[-1].r, cols[-1].g) == (0.0, 1.0)   # full: green
    serve, charge = ns['uavs'][0].color, ns['uavs'][1].color
    assert (serve.r, serve.g, serve.b) == pytest.approx(viz.SERVING_COLOUR)
    assert (charge.r, charge.g, charge.b) == pytest.approx(viz.CHARGING_COLOUR)
    labels = [m.text for m in ns['uav_labels']]
    assert labels == ['uav_0 serve 100%', 'uav_1 charge 25%', 'uav_2 serve 0%']
    np.testing.assert_array_equal(viz.energy_colour([-1, 0.5, 2, np.nan]),
                                  [[1, 0, 0], [0.5, 0.5, 0], [0, 1, 0], [1, 0, 0]])


def test_no_devices_deletes_the_list_marker():
    ma = scene(M=0, device_energy=np.zeros(0), device_xyz=np.zeros((0, 3)))
    [dev] = by_ns(ma)['devices']
    assert dev.action == Marker.DELETE and len(dev.points) == 0


def test_state_markers_from_a_state_msg():
    s = StateMsg.from_arrays(30, device_xyz=np.zeros((2, 3)), device_energy=[0.0, 0.5],
                             ap_gain=[0.0, 0.0], uav_xyz=[[1.0, 2.0, 10.0]], uav_energy=[200.0],
                             uav_beta=[0])
    ma = viz.state_markers(s, 0.1, ap_xyz=np.zeros((1, 3)), laser_xyz=[500, 500, 0],
                           device_capacity=0.5, uav_capacity=400.0)
    assert ma.markers[0].header.stamp == Time(sec=3, nanosec=0)
    assert by_ns(ma)['uav_labels'][0].text == 'uav_0 charge 50%'


def test_uav_energy_is_optional():
    ma = scene(uav_energy=None, uav_capacity=None)
    assert [m.text for m in by_ns(ma)['uav_labels']] == ['uav_0 serve', 'uav_1 charge', 'uav_2 serve']
    with pytest.raises(ValueError):
        scene(uav_capacity=None)


@pytest.mark.parametrize('kw', [
    dict(device_energy=np.zeros(4)),
    dict(uav_beta=np.array([1, 0])),
    dict(uav_energy=np.zeros(2)),
    dict(laser_xyz=np.zeros((2, 3))),
    dict(device_capacity=0.0),
    dict(ap_xyz=np.array([[np.nan, 0, 0]])),
])
def test_scene_markers_refuse_bad_input(kw):
    with pytest.raises(ValueError):
        scene(**kw)


def test_uav_path():
    pts = np.array([[0.0, 0.0, 10.0], [25.0, 0.0, 10.0], [50.0, 25.0, 10.0]])
    p = viz.uav_path(pts, STAMP)
    back = deserialize_message(serialize_message(p), Path)
    assert back == p and p.header.frame_id == 'map' and p.header.stamp == STAMP
    assert [(q.pose.position.x, q.pose.position.y, q.pose.position.z) for q in p.poses] == \
        [tuple(r) for r in pts]
    assert all(q.header.frame_id == 'map' and q.pose.orientation.w == 1.0 for q in p.poses)
    stamps = [Time(sec=k) for k in range(3)]
    p = viz.uav_path(pts, STAMP, pose_stamps=stamps)
    assert [q.header.stamp.sec for q in p.poses] == [0, 1, 2]
    assert viz.uav_path(np.zeros((0, 3)), STAMP).poses == []
    with pytest.raises(ValueError):
        viz.uav_path(pts, STAMP, pose_stamps=stamps[:2])
