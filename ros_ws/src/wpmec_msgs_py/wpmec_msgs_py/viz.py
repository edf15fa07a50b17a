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

import struct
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

__all__ = ['VizStyle', 'scene_markers', 'scene_markers_cdr', 'state_markers', 'uav_path',
           'uav_path_cdr', 'energy_colour', 'SERVING_COLOUR', 'CHARGING_COLOUR']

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
    # tolist() first: Python floats, no numpy scalar per coordinate (3x faster at M = 10,000)
    return [Point(x=x, y=y, z=z) for x, y, z in np.asarray(xyz, dtype=np.float64).tolist()]


def _xyz(name: str, value: Any) -> np.ndarray:
    q = np.asarray(value, dtype=np.float64).reshape(-1, 3) if np.size(value) else np.zeros((0, 3))
    if not np.isfinite(q).all():
        raise ValueError(f'{name}: non-finite coordinates')
    return q


@dataclass
class _Spec:
    """One marker of the scene as plain values: what scene_markers builds a Marker from and
    scene_markers_cdr writes bytes from (one description, two encodings)."""

    ns: str
    id: int
    type: int
    scale: tuple[float, float, float]
    position: Any = (0.0, 0.0, 0.0)
    color: Any = (0.0, 0.0, 0.0, 0.0)    # rgba; a DELETEd list marker keeps the default
    action: int = Marker.ADD
    points: np.ndarray | None = None     # (n, 3) float64
    colors: np.ndarray | None = None     # (n, 3) rgb, alpha 1
    text: str = ''


def _list_spec(ns: str, mtype: int, size: float, xyz: np.ndarray, colours: np.ndarray | None,
               colour: Any) -> _Spec:
    m = _Spec(ns, 0, mtype, (size, size, size))
    if xyz.shape[0] == 0:
        m.action = Marker.DELETE  # RViz refuses list markers without points
        return m
    m.points = xyz
    m.color = (*colour, 1.0)
    m.colors = colours
    return m


def _scene_specs(device_xyz: Any, device_energy: Any, device_capacity: float,
                 uav_xyz: Any, uav_beta: Any, ap_xyz: Any, laser_xyz: Any,
                 uav_energy: Any, uav_capacity: float | None, style: VizStyle) -> list[_Spec]:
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

    out = [_list_spec('devices', Marker.SPHERE_LIST, style.device_diameter, dq,
                      energy_colour(de / device_capacity), (0.0, 1.0, 0.0))]
    for u in range(uq.shape[0]):
        serving = bool(ub[u])
        s = style.uav_diameter
        out.append(_Spec('uavs', u, Marker.SPHERE, (s, s, s), uq[u],
                         (*(SERVING_COLOUR if serving else CHARGING_COLOUR), 1.0)))
        text = f'uav_{u} {"serve" if serving else "charge"}'
        if ufrac is not None:
            text += f' {100 * ufrac[u]:.0f}%'
        out.append(_Spec('uav_labels', u, Marker.TEXT_VIEW_FACING, (0.0, 0.0, style.text_height),
                         uq[u] + np.array([0.0, 0.0, style.text_offset]), (1.0, 1.0, 1.0, 1.0),
                         text=text))
    out.append(_list_spec('aps', Marker.CUBE_LIST, style.ap_size, aq, None, AP_COLOUR))
    out.append(_Spec('laser', 0, Marker.CYLINDER,
                     (style.laser_diameter, style.laser_diameter, style.laser_height),
                     lq[0] + np.array([0.0, 0.0, style.laser_height / 2]), (*LASER_COLOUR, 1.0)))
    return out


def _to_marker(sp: _Spec, header: Header) -> Marker:
    m = Marker()
    m.header = header
    m.ns = sp.ns
    m.id = sp.id
    m.type = sp.type
    m.action = sp.action
    p = sp.position
    m.pose = Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                  orientation=Quaternion(w=1.0))
    m.scale = Vector3(x=float(sp.scale[0]), y=float(sp.scale[1]), z=float(sp.scale[2]))
    m.lifetime = DurationMsg(sec=0, nanosec=0)  # until replaced
    if sp.action != Marker.DELETE:
        m.color = _rgba(sp.color[:3], sp.color[3])
    if sp.points is not None:
        m.points = _points(sp.points)
    if sp.colors is not None:
        m.colors = [ColorRGBA(r=r, g=g, b=b, a=1.0)
                    for r, g, b in np.asarray(sp.colors, dtype=np.float64).tolist()]
    m.text = sp.text
    return m


def scene_markers(stamp: Time, *, device_xyz: Any, device_energy: Any, device_capacity: float,
                  uav_xyz: Any, uav_beta: Any, ap_xyz: Any, laser_xyz: Any,
                  uav_energy: Any = None, uav_capacity: float | None = None,
                  frame_id: str = FRAME_ID, style: VizStyle = VizStyle()) -> MarkerArray:
    """The scene as a MarkerArray (see the module docstring for namespaces and colours).
    The UAV labels show the battery percentage when ``uav_energy`` and ``uav_capacity`` are
    given. At large M prefer ``scene_markers_cdr`` (same bytes, no Python object per device)."""
    header = Header(stamp=stamp, frame_id=frame_id)
    specs = _scene_specs(device_xyz, device_energy, device_capacity, uav_xyz, uav_beta, ap_xyz,
                         laser_xyz, uav_energy, uav_capacity, style)
    return MarkerArray(markers=[_to_marker(sp, header) for sp in specs])


class _CdrWriter:
    """Little-endian XCDR1 as rmw_fastrtps / serialize_message write it (see sizes.py):
    primitives aligned to their size from the end of the 4-byte encapsulation header."""

    def __init__(self) -> None:
        self.parts: list[bytes] = [b'\x00\x01\x00\x00']   # CDR_LE, no options
        self.n = 0

    def _align(self, a: int) -> None:
        pad = -self.n % a
        if pad:
            self.parts.append(bytes(pad))
            self.n += pad

    def put(self, fmt: str, *values: Any, align: int) -> None:
        self._align(align)
        b = struct.pack('<' + fmt, *values)
        self.parts.append(b)
        self.n += len(b)

    def string(self, text: str) -> None:
        b = text.encode() + b'\x00'
        self.put('I', len(b), align=4)
        self.parts.append(b)
        self.n += len(b)

    def array(self, arr: np.ndarray | None, align: int) -> None:
        """A sequence of fixed-size elements given as a C-contiguous little-endian array."""
        count = 0 if arr is None else arr.shape[0]
        self.put('I', count, align=4)
        if count:
            self._align(align)
            b = arr.tobytes()
            self.parts.append(b)
            self.n += len(b)

    def header(self, stamp: Any, frame_id: str) -> None:
        self.put('iI', int(stamp.sec), int(stamp.nanosec), align=4)
        self.string(frame_id)

    def bytes(self) -> bytes:
        return b''.join(self.parts)


_ZERO_STAMP = Time(sec=0, nanosec=0)


def _write_marker(w: _CdrWriter, sp: _Spec, stamp: Time, frame_id: str) -> None:
    w.header(stamp, frame_id)
    w.string(sp.ns)
    w.put('iii', sp.id, sp.type, sp.action, align=4)
    p = sp.position
    w.put('7d', float(p[0]), float(p[1]), float(p[2]), 0.0, 0.0, 0.0, 1.0, align=8)
    w.put('3d', *map(float, sp.scale), align=8)
    c = sp.color if sp.action != Marker.DELETE else (0.0, 0.0, 0.0, 0.0)
    w.put('4f', *map(float, c), align=4)
    w.put('iIB', 0, 0, 0, align=4)                     # lifetime, frame_locked
    w.array(None if sp.points is None else np.ascontiguousarray(sp.points, '<f8'), 8)
    rgba = None
    if sp.colors is not None:
        rgba = np.ones((sp.colors.shape[0], 4), '<f4')  # float32 rgba, as ColorRGBA stores it
        rgba[:, :3] = sp.colors
    w.array(rgba, 4)
    w.string('')                                      # texture_resource
    w.header(_ZERO_STAMP, '')                         # texture: header, format, data
    w.string('')
    w.array(None, 1)
    w.array(None, 4)                                  # uv_coordinates
    w.string(sp.text)
    w.string('')                                      # mesh_resource
    w.string('')                                      # mesh_file: filename, data
    w.array(None, 1)
    w.put('B', 0, align=1)                            # mesh_use_embedded_materials


def scene_markers_cdr(stamp: Time, *, device_xyz: Any, device_energy: Any,
                      device_capacity: float, uav_xyz: Any, uav_beta: Any, ap_xyz: Any,
                      laser_xyz: Any, uav_energy: Any = None, uav_capacity: float | None = None,
                      frame_id: str = FRAME_ID, style: VizStyle = VizStyle()) -> bytes:
    """``serialize_message(scene_markers(...))``, byte for byte, written with numpy: a
    publisher takes it as is (``Publisher.publish(bytes)``). Why: scene_markers builds a Point
    and a ColorRGBA object per device and rclpy converts each one again when it publishes:
    88 ms of CPU a slot at M = 10,000 and 0.92 s at M = 100,000 (build + serialize, 2-core
    VM), against 2.4 ms and 11 ms for this (a headless slot of the physics and the schedulers
    at M = 10,000 costs about 24 ms). tests/unit/test_msg_sizes.py checks it against
    serialize_message."""
    specs = _scene_specs(device_xyz, device_energy, device_capacity, uav_xyz, uav_beta, ap_xyz,
                         laser_xyz, uav_energy, uav_capacity, style)
    w = _CdrWriter()
    w.put('I', len(specs), align=4)
    for sp in specs:
        _write_marker(w, sp, stamp, frame_id)
    return w.bytes()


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


def uav_path_cdr(points: Any, stamp: Time, *, pose_stamps: list[Time] | None = None,
                 pose_times_ns: Any = None, frame_id: str = FRAME_ID) -> bytes:
    """``serialize_message(uav_path(...))`` written with numpy (a publisher takes the bytes as
    is). Why: uav_path builds a PoseStamped, a Header, a Pose, a Point and a Quaternion per
    pose, and the simulator publishes the last 500 poses of every UAV every slot: 16 paths of
    500 poses cost 327 ms of CPU a slot (U = 16, any M, from slot 500 on; 2-core VM), more than
    the physics at M = 10,000; this costs 1.8 ms.

    Each pose's stamp: ``pose_stamps`` (Time messages) or ``pose_times_ns`` (integer
    nanoseconds, an array: what a simulator keeps per pose), else the message's ``stamp``."""
    q = _xyz('points', points)
    k = q.shape[0]
    if pose_times_ns is not None:
        ns = np.asarray(pose_times_ns, dtype=np.int64)
        if ns.shape != (k,):
            raise ValueError(f'pose_times_ns: shape {ns.shape} for {k} points')
        sec, nsec = (ns // 1_000_000_000).astype('<i4'), (ns % 1_000_000_000).astype('<u4')
    else:
        if pose_stamps is not None and len(pose_stamps) != k:
            raise ValueError(f'pose_stamps: {len(pose_stamps)} stamps for {k} points')
        sec = np.array([s.sec for s in pose_stamps] if pose_stamps is not None
                       else [stamp.sec] * k, dtype='<i4')
        nsec = np.array([s.nanosec for s in pose_stamps] if pose_stamps is not None
                        else [stamp.nanosec] * k, dtype='<u4')
    w = _CdrWriter()
    w.header(stamp, frame_id)
    w.put('I', k, align=4)
    if k == 0:
        return w.bytes()
    frame = frame_id.encode() + b'\x00'

    def pose_stamped(i: int) -> None:
        w.put('iI', int(sec[i]), int(nsec[i]), align=4)
        w.string(frame_id)
        w.put('7d', *q[i], 0.0, 0.0, 0.0, 1.0, align=8)
    pose_stamped(0)   # the first one may start 4 bytes off the 8-byte grid
    if k > 1:
        # Every further element starts on the 8-byte grid (each one ends with a float64), so
        # they all have this one layout: stamp, frame_id length and bytes, padding, pose.
        assert w.n % 8 == 0
        pose_at = 12 + len(frame) + (-(12 + len(frame)) % 8)
        dt = np.dtype({'names': ['sec', 'nsec', 'len', 'frame', 'pose'],
                       'formats': ['<i4', '<u4', '<u4', f'S{len(frame)}', ('<f8', 7)],
                       'offsets': [0, 4, 8, 12, pose_at], 'itemsize': pose_at + 56})
        rest = np.zeros(k - 1, dt)
        rest['sec'], rest['nsec'], rest['len'] = sec[1:], nsec[1:], len(frame)
        rest['frame'] = frame
        rest['pose'][:, :3] = q[1:]
        rest['pose'][:, 6] = 1.0
        w.parts.append(rest.tobytes())
        w.n += rest.nbytes
    return w.bytes()
