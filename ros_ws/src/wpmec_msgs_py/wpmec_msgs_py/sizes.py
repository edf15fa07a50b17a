"""The serialized size of every topic's message for a scenario, and a check against what the
transport is known to deliver. numpy only (no rclpy): callable before any node starts.

Sizes are CDR as rmw_fastrtps puts it on the wire and rosbag2 records it: the 4-byte
encapsulation header, then little-endian XCDR1 (each primitive aligned to its own size, counted
from the end of the header; a string is a uint32 length with its NUL, then the bytes; a sequence
a uint32 count, then the elements), padded to a multiple of 4. ``tests/unit/test_msg_sizes.py``
checks every size against ``rclpy.serialization.serialize_message`` of the messages the nodes
really build (which leaves out that padding), ``tests/integration/test_load.py`` against the
bytes a recorder received. (Measured: messages up to 64 KiB arrive padded; the larger,
fragmented ones arrived unpadded, so for them a size here is up to 3 bytes over.)

What grows with M: /wpmec/state (46 bytes per device), /wpmec/decision/devices (24 bytes per
device) and /wpmec/markers (40 bytes per device: a Point and a ColorRGBA in one SPHERE_LIST).
At the largest M that config.py allows (1,000,000) these are 46 MB, 24 MB and 40 MB.

The limit (``DELIVERY_LIMIT``), measured with ``tests/benchmarks/bench_load.py --probe`` (two
processes, a PointCloud2 with the QoS of /wpmec/state (reliable, keep_last(1000)), each message
published after the last was acknowledged, like the slot loop; Fast DDS 2.14.5 of the Jazzy
wheels; 2-core VM at load 1-7): every message of 0.25, 0.5, 1, 4 MiB (20 each), 16 and 64 MiB
(5 each) arrived intact, over the default transports (SHM + UDPv4: SHM between processes of one
host) and over UDPv4 only (FASTDDS_BUILTIN_TRANSPORTS=UDPv4, what the multi-host setup uses);
64 MiB took 0.6 s (SHM) and 1 s (UDP) a message. One anomaly, on both transports: between
0.5 and about 0.6 MiB one message in 20 waited 2.4-2.6 s for its acknowledgement (a repair
that waits for the next heartbeat; the others took 6 ms); at 0.48 MiB and from about 0.65 MiB
none did. It is a delay, not a loss, but it is longer than the default 2 s decision deadline.

What Fast DDS documents (searched, not guessed): the SHM transport's segment is 512 KiB by
default and the docs warn that a segment close to or smaller than the data risks data loss;
rmw_fastrtps issues #576 and #739 report drops above about 0.5 MB over SHM with best-effort
QoS. Our topics are reliable: Fast DDS splits a large sample into fragments of at most 64 KiB
(one UDP datagram) and the reliable writer resends what a reader missed; CDR lengths are uint32,
so the format itself stops at 4 GiB. The limit below is therefore the largest size measured to
arrive, not a bound of the protocol: above it nothing is known, so a scenario that would publish
more is refused at start-up (``check_config``), naming the topic, its size and the limit. Every
scenario config.py allows (M <= 1,000,000, U <= 64) is under it (46 MB at most, the state).
"""

from __future__ import annotations

from typing import Any

from .schema import DEVICE_DECISION_DTYPE, METRICS_LABELS, STATE_DTYPE, UAV_DECISION_DTYPE

__all__ = ['DELIVERY_LIMIT', 'MessageTooLarge', 'topic_sizes', 'topic_sizes_for',
           'check_sizes', 'check_config', 'PATH_POSES', 'ENCAPSULATION']

#: Bytes of the CDR encapsulation header in front of every serialized message.
ENCAPSULATION = 4
#: The largest serialized message (bytes) measured to arrive whole and intact over both the
#: default transports (SHM + UDPv4) and UDPv4 alone; see the module docstring.
DELIVERY_LIMIT = 64 * 2**20
#: The simulator publishes the last this many poses of each UAV's path (simulator_node.py uses this).
PATH_POSES = 500
FRAME_ID = 'map'


class MessageTooLarge(ValueError):
    """A topic's message would exceed the delivery limit. Attributes: topic, size, limit."""

    def __init__(self, topic: str, size: int, limit: int, detail: str = ''):
        self.topic, self.size, self.limit = topic, int(size), int(limit)
        super().__init__(
            f'{topic}: a message of {self.size:,} bytes exceeds the {self.limit:,} bytes that the '
            f'transport is known to deliver{detail} (wpmec_msgs_py/sizes.py: DELIVERY_LIMIT, '
            f'measured by tests/benchmarks/bench_load.py --probe)')


class _Cdr:
    """A running CDR size (offset from the end of the encapsulation header)."""

    def __init__(self) -> None:
        self.n = 0

    def prim(self, size: int, count: int = 1) -> None:
        self.n += -self.n % size
        self.n += size * count

    def string(self, text: str) -> None:
        self.prim(4)
        self.n += len(text.encode()) + 1

    def seq(self, count: int, elem_align: int, elem_size: int) -> None:
        """A sequence of ``count`` elements whose size is a multiple of their alignment."""
        self.prim(4)
        if count:
            self.n += -self.n % elem_align
            self.n += elem_size * count

    def header(self, frame_id: str = FRAME_ID) -> None:
        self.prim(4, 2)          # stamp: int32 sec, uint32 nanosec
        self.string(frame_id)

    def pose(self) -> None:
        self.prim(8, 7)          # position xyz, orientation xyzw

    @property
    def total(self) -> int:
        # rmw_fastrtps pads the payload to a multiple of 4 (the count in the encapsulation
        # options): what travels and what a raw subscriber or rosbag2 gets. serialize_message
        # returns it unpadded, up to 3 bytes shorter.
        return ENCAPSULATION + self.n + (-self.n % 4)


def point_cloud2_size(rows: int, dtype: Any, frame_id: str = FRAME_ID) -> int:
    """A PointCloud2 table of ``rows`` rows with the fields of the structured ``dtype``."""
    c = _Cdr()
    c.header(frame_id)
    c.prim(4, 2)                 # height, width
    c.prim(4)                    # fields: count
    for name in dtype.names:     # PointField: name, uint32 offset, uint8 datatype, uint32 count
        c.string(name)
        c.prim(4)
        c.prim(1)
        c.prim(4)
    c.prim(1)                    # is_bigendian
    c.prim(4, 2)                 # point_step, row_step
    c.seq(rows * dtype.itemsize, 1, 1)  # data
    c.prim(1)                    # is_dense
    return c.total


def _marker(c: _Cdr, ns: str, n_points: int = 0, n_colors: int = 0, text: str = '') -> None:
    c.header()
    c.string(ns)
    c.prim(4, 3)                 # id, type, action
    c.pose()
    c.prim(8, 3)                 # scale
    c.prim(4, 4)                 # color (float32 rgba)
    c.prim(4, 2)                 # lifetime
    c.prim(1)                    # frame_locked
    c.seq(n_points, 8, 24)       # points
    c.seq(n_colors, 4, 16)       # colors
    c.string('')                 # texture_resource
    c.header('')                 # texture: CompressedImage (header, format, data)
    c.string('')
    c.seq(0, 1, 1)
    c.seq(0, 4, 8)               # uv_coordinates
    c.string(text)
    c.string('')                 # mesh_resource
    c.string('')                 # mesh_file: filename, data
    c.seq(0, 1, 1)
    c.prim(1)                    # mesh_use_embedded_materials


def markers_size(M: int, U: int, num_aps: int, *, uav_percent: bool = False) -> int:
    """viz.scene_markers as the simulator publishes it. Exact when every UAV charges (the
    longer label), an upper bound otherwise; ``uav_percent``: labels with ' 100%'."""
    c = _Cdr()
    c.prim(4)                    # markers: count
    _marker(c, 'devices', M, M)
    for u in range(U):
        _marker(c, 'uavs')
        _marker(c, 'uav_labels', text=f'uav_{u} charge' + (' 100%' if uav_percent else ''))
    _marker(c, 'aps', num_aps)
    _marker(c, 'laser')
    return c.total


def path_size(poses: int) -> int:
    """A nav_msgs/Path of ``poses`` PoseStamped, every header in frame 'map'."""
    c = _Cdr()
    c.header()
    c.prim(4)
    for _ in range(poses):       # short loop (<= PATH_POSES): alignment differs in the first
        c.header()
        c.pose()
    return c.total


def metrics_size(n: int = len(METRICS_LABELS)) -> int:
    """std_msgs/Float64MultiArray of the metrics vector (one dimension, labelled with the first
    ``n`` metric names joined by commas: contract.MetricsMsg)."""
    c = _Cdr()
    c.prim(4)                    # one dimension
    c.string(','.join(METRICS_LABELS[:n]))
    c.prim(4, 2)                 # size, stride
    c.prim(4)                    # data_offset
    c.seq(n, 8, 8)
    return c.total


def clock_size() -> int:
    c = _Cdr()
    c.prim(4, 2)
    return c.total


def topic_sizes(M: int, U: int, num_aps: int = 4, *, visualization: bool = True,
                path_poses: int = PATH_POSES) -> dict[str, int]:
    """Serialized bytes of one message of every topic of a run (the largest one a run
    publishes: markers with every UAV charging, paths at ``path_poses`` poses)."""
    sizes = {
        '/wpmec/state': point_cloud2_size(M + U, STATE_DTYPE),
        '/wpmec/decision/devices': point_cloud2_size(M, DEVICE_DECISION_DTYPE),
        '/wpmec/decision/uavs': point_cloud2_size(U, UAV_DECISION_DTYPE),
        '/wpmec/metrics': metrics_size(),
        '/clock': clock_size(),
    }
    if visualization:
        sizes['/wpmec/markers'] = markers_size(M, U, num_aps)
        p = path_size(path_poses)
        for u in range(U):
            sizes[f'/wpmec/path/uav_{u}'] = p
    return sizes


def topic_sizes_for(cfg: Any, *, visualization: bool = True) -> dict[str, int]:
    """``topic_sizes`` of a WpmecConfig (world.num_devices, num_uavs, num_aps)."""
    w = cfg.world
    return topic_sizes(w.num_devices, w.num_uavs, w.num_aps, visualization=visualization)


def check_sizes(sizes: dict[str, int], limit: int = DELIVERY_LIMIT, *, detail: str = '') -> None:
    """Raise MessageTooLarge for the largest message over ``limit`` (the topic, its size and
    the limit in the message); return None when every one fits."""
    over = {k: v for k, v in sizes.items() if v > limit}
    if over:
        topic = max(over, key=over.get)
        raise MessageTooLarge(topic, over[topic], limit, detail)


def check_config(cfg: Any, *, visualization: bool = True,
                 limit: int = DELIVERY_LIMIT) -> dict[str, int]:
    """Check a scenario's messages against the limit (raises MessageTooLarge, naming M and U);
    returns the sizes."""
    sizes = topic_sizes_for(cfg, visualization=visualization)
    w = cfg.world
    check_sizes(sizes, limit, detail=f' at M = {w.num_devices:,}, U = {w.num_uavs}')
    return sizes

