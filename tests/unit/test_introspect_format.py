"""wpmec topic echo's message -> YAML/CSV and its generic PointCloud2 decoder, without a graph."""
import array

import numpy as np
import pytest
import yaml
from sensor_msgs.msg import CameraInfo, PointCloud2, PointField
from std_msgs.msg import ByteMultiArray, Float64MultiArray, Header, MultiArrayDimension, String
from visualization_msgs.msg import Marker, MarkerArray

from wpmec_bringup import introspect as I
from wpmec_bringup.cli import build_parser

F = PointField


def cloud(points: np.ndarray, *, height=1, big=False, point_step=None, row_pad=0,
          counts=None) -> PointCloud2:
    """A PointCloud2 of a structured array, with optional padding, rows and byte order."""
    dt = points.dtype
    code = {np.dtype(c).str[1:]: k for k, (_, c) in I.POINTFIELD_TYPES.items()}
    fields = []
    for name in dt.names:
        sub, off = dt.fields[name][0], dt.fields[name][1]
        base = sub.base if sub.shape else sub
        fields.append(F(name=name, offset=off, datatype=code[base.str[1:]],
                        count=int(np.prod(sub.shape)) if sub.shape else 1))
    step = point_step or dt.itemsize
    width = len(points) // height
    wire = np.zeros(len(points), dtype=np.dtype({"names": dt.names,
                                                 "formats": [dt.fields[n][0] for n in dt.names],
                                                 "offsets": [dt.fields[n][1] for n in dt.names],
                                                 "itemsize": step}))
    for n in dt.names:
        wire[n] = points[n]
    if big:
        wire = wire.astype(wire.dtype.newbyteorder(">"))
    raw = wire.tobytes()
    row_bytes = width * step
    data = b"".join(raw[r * row_bytes:(r + 1) * row_bytes] + b"\xee" * row_pad
                    for r in range(height))
    return PointCloud2(header=Header(frame_id="map"), height=height, width=width, fields=fields,
                       is_bigendian=big, point_step=step, row_step=row_bytes + row_pad,
                       data=array.array("B", data), is_dense=True)


def sample(n=5):
    dt = np.dtype([("kind", "u1"), ("id", "<u4"), ("x", "<f8"), ("t", "<i2"), ("v", "<f4")])
    pts = np.zeros(n, dtype=dt)
    pts["kind"] = np.arange(n) % 2
    pts["id"] = np.arange(n) * 1000
    pts["x"] = np.linspace(-1.5, 2.25, n)
    pts["t"] = -np.arange(n)
    pts["v"] = np.float32(0.1) * np.arange(n)
    return pts


def assert_rows_equal(rows, pts):
    assert rows.dtype.names == pts.dtype.names
    for n in pts.dtype.names:
        np.testing.assert_array_equal(rows[n], pts[n])


@pytest.mark.parametrize("big", [False, True])
@pytest.mark.parametrize("layout", ["packed", "padded_points", "padded_rows"])
def test_cloud_rows_decodes_any_layout(big, layout):
    pts = sample(6)
    kw = {"packed": {}, "padded_points": {"point_step": 32},
          "padded_rows": {"height": 2, "row_pad": 7}}[layout]
    msg = cloud(pts, big=big, **kw)
    assert_rows_equal(I.cloud_rows(msg), pts)


def test_cloud_rows_counts_names_and_unknown_datatypes():
    dt = np.dtype([("normal", "<f4", (3,)), ("i", "<i1")])
    pts = np.zeros(2, dtype=dt)
    pts["normal"] = [[1, 2, 3], [4, 5, 6]]
    pts["i"] = [-1, 7]
    msg = cloud(pts)
    msg.fields = [*msg.fields, F(name="", offset=12, datatype=1, count=1),
                  F(name="mystery", offset=0, datatype=99, count=1)]
    rows = I.cloud_rows(msg)
    assert rows.dtype.names == ("normal", "i", "field_2")
    np.testing.assert_array_equal(rows["normal"], pts["normal"])
    text = I.cloud_to_text(msg)
    assert "normal[0]  normal[1]  normal[2]" in text
    assert "'mystery': unknown datatype, not shown" in text


def test_cloud_rows_refuses_short_data_and_bad_offsets():
    msg = cloud(sample(4))
    msg.data = msg.data[:-1]
    with pytest.raises(I.IntrospectionError, match="too few"):
        I.cloud_rows(msg)
    msg = cloud(sample(4))
    msg.fields[2].offset = msg.point_step - 2
    with pytest.raises(I.IntrospectionError, match="does not fit point_step"):
        I.cloud_rows(msg)


def parse_table(text: str) -> tuple[list[str], list[list[str]]]:
    body = text.split("rows:\n", 1)[1].split("---")[0]
    lines = [ln.split() for ln in body.splitlines() if ln.strip()]
    return lines[0], lines[1:]


def test_cloud_text_is_yaml_around_a_table():
    pts = sample(5)
    text = I.cloud_to_text(cloud(pts))
    head = yaml.safe_load(text.split("rows:")[0])
    assert head["width"] == 5 and head["height"] == 1 and head["header"]["frame_id"] == "map"
    assert [f["name"] for f in head["fields"]] == list(pts.dtype.names)
    cols, rows = parse_table(text)
    assert cols == list(pts.dtype.names)
    for r, p in zip(rows, pts):
        assert int(r[0]) == p["kind"] and int(r[1]) == p["id"] and int(r[3]) == p["t"]
        assert float(r[2]) == pytest.approx(p["x"], rel=1e-9)
        assert "." in r[2] or "e" in r[2]  # floats read as floats


def test_cloud_table_truncates_like_ros2():
    text = I.cloud_to_text(cloud(sample(10)), truncate_length=3)
    assert "... (7 more rows; --full-length shows all)" in text
    assert len(parse_table(text)[1]) == 4  # 3 rows + the '...' line


def test_cloud_csv_is_exact():
    pts = sample(4)
    pts["x"] = [1 / 3, np.pi, -1e-300, 12345.678901234567]
    msg = cloud(pts)
    msg.header.stamp.sec, msg.header.stamp.nanosec = 7, 0
    lines = I.cloud_to_csv(msg, header=True).splitlines()
    assert lines[0] == "stamp,kind,id,x,t,v"
    for line, p in zip(lines[1:], pts):
        cells = line.split(",")
        assert float(cells[0]) == 7.0
        assert float(cells[3]) == p["x"]  # repr round-trips
        assert np.float32(float(cells[5])) == p["v"]


def test_message_to_dict_and_yaml_like_ros2_echo():
    m = Float64MultiArray(data=[1.0, 2.5])
    m.layout.dim = [MultiArrayDimension(label="slot", size=1, stride=1)]
    d = I.message_to_dict(m)
    assert d == {"layout": {"dim": [{"label": "slot", "size": 1, "stride": 1}],
                            "data_offset": 0}, "data": [1.0, 2.5]}
    assert yaml.safe_load(I.message_to_yaml(m)) == d
    info = CameraInfo()
    info.k[0] = 3.0
    assert I.message_to_dict(info)["k"][0] == 3.0
    noarr = I.message_to_dict(info, no_arr=True)
    assert noarr["k"] == "<array type: double[9]>"
    assert noarr["d"] == "<sequence type: double, length: 0>"
    assert I.message_to_dict(MarkerArray(markers=[Marker()] * 2), no_arr=True)["markers"] == \
        "<sequence type: visualization_msgs/msg/Marker, length: 2>"
    assert I.message_to_dict(ByteMultiArray(data=[b"\x01", b"\xff"]))["data"] == [1, 255]
    s = I.message_to_dict(String(data="x" * 200), truncate_length=128)["data"]
    assert s == "x" * 128 + "..."
    assert I.message_to_dict(String(data="abc"), no_str=True)["data"] == "<string length: <3>>"
    long = I.message_to_dict(Float64MultiArray(data=list(range(200))), truncate_length=128)
    assert len(long["data"]) == 129 and long["data"][-1] == "..."


def test_message_to_csv():
    m = Float64MultiArray(data=[1.0, 2.5])
    assert I.message_to_csv(m) == "0,1.0,2.5"


def echo_args(*argv):
    args = build_parser().parse_args(["topic", "echo", "/t", *argv])
    return args


def test_echo_formatter_fields_and_modes():
    pts = sample(3)
    msg = cloud(pts)
    msg.header.stamp.sec = 4
    fmt = I.EchoFormatter(echo_args())
    assert "rows:" in fmt(msg) and fmt(msg).endswith("---\n")
    assert yaml.safe_load(I.EchoFormatter(echo_args("--field", "header.stamp"))(msg)
                          .split("---")[0]) == {"sec": 4, "nanosec": 0}
    assert I.EchoFormatter(echo_args("--field", "width"))(msg) == "3\n---\n"
    assert I.EchoFormatter(echo_args("--field", "fields[1].name"))(msg) == "id\n---\n"
    nodecode = I.EchoFormatter(echo_args("--no-decode"))(msg)
    assert "rows:" not in nodecode and yaml.safe_load(nodecode.split("---")[0])["data"][:1] == [0]
    noarr = yaml.safe_load(I.EchoFormatter(echo_args("--no-arr"))(msg).split("---")[0])
    assert noarr["data"] == f"<sequence type: uint8, length: {len(msg.data)}>"
    csv = I.EchoFormatter(echo_args("--csv"))
    first, second = csv(msg), csv(msg)
    assert first.splitlines()[0].startswith("stamp,") and not second.startswith("stamp,")
    with pytest.raises(I.IntrospectionError, match="Invalid field"):
        I.EchoFormatter(echo_args("--field", "nope"))(msg)


def test_message_class_resolves_type_names():
    assert I.message_class("sensor_msgs/msg/PointCloud2") is PointCloud2
    assert I.message_class("sensor_msgs/PointCloud2") is PointCloud2
    from rcl_interfaces.srv import GetParameters
    assert I.message_class("rcl_interfaces/srv/GetParameters_Event") is GetParameters.Event
    for bad in ("nonsense", "no_such_pkg/msg/X", "std_msgs/msg/Nope"):
        with pytest.raises(I.IntrospectionError):
            I.message_class(bad)


def test_rate_window_statistics():
    w = I.RateWindow(window=3)
    for t in (0.0, 0.1, 0.2, 0.4, 0.5):
        w.add(t)
    s = w.stats()
    assert s["window"] == 3 and s["min"] == pytest.approx(0.1) and s["max"] == pytest.approx(0.2)
    assert s["rate"] == pytest.approx(3 / 0.4)
    assert I.format_hz(s).startswith("average rate: 7.500\n\tmin: 0.100s max: 0.200s std dev: ")
    assert I.format_bw({"bytes_per_s": 20480.0, "n": 10, "mean": 2048.0, "min": 2048,
                        "max": 2048}) == ("20.48 KB/s from 10 messages\n\tMessage size mean: "
                                          "2.05 KB min: 2.05 KB max: 2.05 KB")


def test_names():
    assert I.expand_name("wpmec/state") == "/wpmec/state"
    assert I.is_hidden("/_private/x") and not I.is_hidden("/wpmec/state")
    assert I.full_node_name("simulator", "/") == "/simulator"
    assert I.full_node_name("a", "/ns") == "/ns/a"


def test_cli_registers_node_and_topic_verbs():
    p = build_parser()
    for argv in (["node", "list"], ["node", "info", "/simulator"], ["topic", "list", "-t"],
                 ["topic", "info", "/x", "-v"], ["topic", "echo", "/x", "--once"],
                 ["topic", "hz", "/x", "--window", "5"], ["topic", "bw", "/x"]):
        assert callable(p.parse_args(argv).func)
    with pytest.raises(SystemExit):
        p.parse_args(["topic", "hz", "/x", "--window", "0"])
