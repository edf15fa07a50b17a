"""RViz views of the scene: visualization_msgs/MarkerArray and nav_msgs/Path.

Pure functions of arrays: nothing here knows the simulator. Frame 'map', metres.

Namespaces (stable ids, so each message replaces the previous one in RViz):
  devices     one SPHERE_LIST, colour per device from red (empty battery) to green (full)
  uavs        one SPHERE per UAV (id u), blue when serving (beta 1), orange when charging
  uav_labels  one TEXT_VIEW_FACING per UAV (id u): 'uav_u serve|charge [NN%]'
  aps         one CUBE_LIST of the access points
  laser       one CYLINDER at the laser emitter
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration as DurationMsg
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, Vector3
from nav_msgs.msg import Path
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from .tables import FRAME_ID, slot_to_stamp

__all__ = ['VizStyle', 'scene_markers', 'state_markers', 'uav_path', 'energy_colour',
           'SERVING_COLOUR', 'CHARGING_COLOUR']

SERVING_COLOUR = (0.12, 0.47, 0.71)   # blue
CHARGING_COLOUR = (1.0, 0.5, 0.05)    # orange
AP_COLOUR = (0.5, 0.5, 0.5)
LASER_COLOUR = (0.8, 0.1, 0.8)


@dataclass(frozen=True)
class VizStyle:
    """Marker sizes in metres (the default area is 1000 m wide)."""

    device_diameter: float = 15.0
    uav_diameter: float = 30.0
    ap_size: float = 20.0
    laser_diameter: float = 20.0
    laser_height: float = 40.0
    text_height: float = 20.0
    text_offset: float = 30.0


def energy_colour(fraction: Any) -> np.ndarray:
    """RGB per battery fraction: red at 0, green at 1 (clipped; NaN counts as empty)."""
    f = np.nan_to_num(np.clip(np.asarray(fraction, dtype=np.float64), 0.0, 1.0), nan=0.0)
    return np.stack([1.0 - f, f, np.zeros_like(f)], axis=-1)


def _rgba(rgb: Any, a: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=float(rgb[0]), g=float(rgb[1]), b=float(rgb[2]), a=float(a))


def _points(xyz: np.ndarray) -> list[Point]:
    return [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in xyz]


def _xyz(name: str, value: Any) -> np.ndarray:
    q = np.asarray(value, dtype=np.float64).reshape(-1, 3) if np.size(value) else np.zeros((0, 3))
    if not np.isfinite(q).all():
        raise ValueError(f'{name}: non-finite coordinates')
    return q


def _marker(ns: str, mid: int, mtype: int, header: Header, scale: tuple[float, float, float],
            xyz: Any = (0.0, 0.0, 0.0)) -> Marker:
    m = Marker()
    m.header = header
    m.ns = ns
    m.id = mid
    m.type = mtype
    m.action = Marker.ADD
    m.pose = Pose(position=Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
                  orientation=Quaternion(w=1.0))
    m.scale = Vector3(x=float(scale[0]), y=float(scale[1]), z=float(scale[2]))
    m.lifetime = DurationMsg(sec=0, nanosec=0)  # until replaced
    return m


def _list_marker(ns: str, mtype: int, header: Header, size: float, xyz: np.ndarray,
                 colours: np.ndarray | None, colour: Any) -> Marker:
    m = _marker(ns, 0, mtype, header, (size, size, size))
    if xyz.shape[0] == 0:
        m.action = Marker.DELETE  # RViz refuses list markers without points
        return m
    m.points = _points(xyz)
    m.color = _rgba(colour)
    if colours is not None:
        m.colors = [_rgba(c) for c in colours]
    return m


def scene_markers(stamp: Time, *, device_xyz: Any, device_energy: Any, device_capacity: float,
                  uav_xyz: Any, uav_beta: Any, ap_xyz: Any, laser_xyz: Any,
                  uav_energy: Any = None, uav_capacity: float | None = None,
                  frame_id: str = FRAME_ID, style: VizStyle = VizStyle()) -> MarkerArray:
    """The scene as a MarkerArray (see the module docstring for namespaces and colours).
    The UAV labels show the battery percentage when ``uav_energy`` and ``uav_capacity`` are
    given."""
    header = Header(stamp=stamp, frame_id=frame_id)
    dq, uq, aq = _xyz('device_xyz', device_xyz), _xyz('uav_xyz', uav_xyz), _xyz('ap_xyz', ap_xyz)
    lq = _xyz('laser_xyz', laser_xyz)
    if lq.shape[0] != 1:
        raise ValueError(f'laser_xyz: one emitter position (3,), got {lq.shape[0]}')
    de = np.asarray(device_energy, dtype=np.float64).reshape(-1)
    ub = np.asarray(uav_beta).reshape(-1)
    if de.shape[0] != dq.shape[0]:
        raise ValueError(f'device_energy: {de.shape[0]} values for {dq.shape[0]} devices')
    if ub.shape[0] != uq.shape[0]:
        raise ValueError(f'uav_beta: {ub.shape[0]} values for {uq.shape[0]} UAVs')
    if not device_capacity > 0:
        raise ValueError('device_capacity must be > 0')
    ufrac = None
    if uav_energy is not None:
        ue = np.asarray(uav_energy, dtype=np.float64).reshape(-1)
        if ue.shape[0] != uq.shape[0]:
            raise ValueError(f'uav_energy: {ue.shape[0]} values for {uq.shape[0]} UAVs')
        if uav_capacity is None or not uav_capacity > 0:
            raise ValueError('uav_capacity must be > 0 when uav_energy is given')
        ufrac = np.nan_to_num(np.clip(ue / uav_capacity, 0.0, 1.0), nan=0.0)

    out = MarkerArray()
    out.markers.append(_list_marker('devices', Marker.SPHERE_LIST, header, style.device_diameter,
                                    dq, energy_colour(de / device_capacity), (0.0, 1.0, 0.0)))
    for u in range(uq.shape[0]):
        serving = bool(ub[u])
        colour = SERVING_COLOUR if serving else CHARGING_COLOUR
        s = style.uav_diameter
        body = _marker('uavs', u, Marker.SPHERE, header, (s, s, s), uq[u])
        body.color = _rgba(colour)
        out.markers.append(body)
        text_at = uq[u] + np.array([0.0, 0.0, style.text_offset])
        label = _marker('uav_labels', u, Marker.TEXT_VIEW_FACING, header,
                        (0.0, 0.0, style.text_height), text_at)
        label.color = _rgba((1.0, 1.0, 1.0))
        label.text = f'uav_{u} {"serve" if serving else "charge"}'
        if ufrac is not None:
            label.text += f' {100 * ufrac[u]:.0f}%'
        out.markers.append(label)
    out.markers.append(_list_marker('aps', Marker.CUBE_LIST, header, style.ap_size, aq, None,
                                    AP_COLOUR))
    laser = _marker('laser', 0, Marker.CYLINDER, header,
                    (style.laser_diameter, style.laser_diameter, style.laser_height),
                    lq[0] + np.array([0.0, 0.0, style.laser_height / 2]))
    laser.color = _rgba(LASER_COLOUR)
    out.markers.append(laser)
    return out


def state_markers(state: Any, T: float, *, ap_xyz: Any, laser_xyz: Any, device_capacity: float,
                  uav_capacity: float, style: VizStyle = VizStyle()) -> MarkerArray:
    """``scene_markers`` of a ``contract.StateMsg``, stamped with its slot's time."""
    return scene_markers(slot_to_stamp(state.slot, T), device_xyz=state.device_xyz,
                         device_energy=state.devices['energy'], device_capacity=device_capacity,
                         uav_xyz=state.uav_xyz, uav_energy=state.uavs['energy'],
                         uav_capacity=uav_capacity, uav_beta=state.uavs['beta'], ap_xyz=ap_xyz,
                         laser_xyz=laser_xyz, style=style)


def uav_path(points: Any, stamp: Time, *, pose_stamps: list[Time] | None = None,
             frame_id: str = FRAME_ID) -> Path:
    """A nav_msgs/Path through ``points`` (shape (K, 3)); each pose is stamped ``stamp``
    unless ``pose_stamps`` gives one per point."""
    q = _xyz('points', points)
    if pose_stamps is not None and len(pose_stamps) != q.shape[0]:
        raise ValueError(f'pose_stamps: {len(pose_stamps)} stamps for {q.shape[0]} points')
    header = Header(stamp=stamp, frame_id=frame_id)
    path = Path(header=header)
    path.poses = [
        PoseStamped(header=Header(stamp=pose_stamps[k] if pose_stamps is not None else stamp,
                                  frame_id=frame_id),
                    pose=Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                              orientation=Quaternion(w=1.0)))
        for k, p in enumerate(q)]
    return path
