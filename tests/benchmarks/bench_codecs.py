"""CPU time of the table codecs per message, against rclpy's own conversion (a script).

    .venv/bin/python tests/benchmarks/bench_codecs.py [--size 40x4]

For the state, a device decision and a UAV decision of (M, U): ``to_msg`` (build and validate
the contract message's PointCloud2) and ``from_msg`` (decode and validate one), and, for scale,
rclpy's ``serialize_message`` / ``deserialize_message`` of the same PointCloud2 (what the
middleware adds on each side). Best of 7 runs of 2,000 calls, in CPU time of this process.
"""
from __future__ import annotations

import argparse
import os
import time
import timeit

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2
from wpmec_msgs_py.contract import DeviceDecisionMsg, StateMsg, UavDecisionMsg


def best_us(fn, n: int = 2000) -> float:
    return 1e6 * min(timeit.repeat(fn, number=n, repeat=7, timer=time.process_time)) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="40x4")
    args = ap.parse_args()
    M, U = map(int, args.size.split("x"))
    rng = np.random.default_rng(0)
    state = StateMsg.from_arrays(
        5, device_xyz=rng.random((M, 3)), device_energy=rng.random(M), ap_gain=rng.random(M),
        uav_xyz=rng.random((U, 3)), uav_energy=rng.random(U),
        uav_beta=(rng.random(U) > 0.5).astype(np.uint8))
    devices = DeviceDecisionMsg(5, 1, False, np.arange(M),
                                (rng.random(M) > 0.5).astype(np.uint8), 0.3, starved=2)
    uavs = UavDecisionMsg(5, 1, False, np.arange(U), (rng.random(U) > 0.5).astype(np.uint8),
                          rng.random(U), rng.random(U), rng.random(U))
    T = 1.0
    print(f"(M, U) = ({M}, {U}); load average {os.getloadavg()}")
    print("| message | to_msg µs | from_msg µs | rclpy serialize µs | rclpy deserialize µs |")
    print("|---|---:|---:|---:|---:|")
    for name, m, kw in (("state", state, {"M": M, "U": U}), ("device decision", devices,
                                                           {"M": M}),
                        ("UAV decision", uavs, {"U": U})):
        msg = m.to_msg(T)
        raw = serialize_message(msg)
        assert type(m).from_msg(deserialize_message(raw, PointCloud2), T, **kw) == m
        print(f"| {name} | {best_us(lambda: m.to_msg(T)):.0f} | "
              f"{best_us(lambda: type(m).from_msg(msg, T, **kw)):.0f} | "
              f"{best_us(lambda: serialize_message(msg)):.0f} | "
              f"{best_us(lambda: deserialize_message(raw, PointCloud2)):.0f} |")
    print(f"load average {os.getloadavg()} at the end")


if __name__ == "__main__":
    main()
