"""Write/read throughput of wpmec_sim.bag for PointCloud2 messages (bytes only).

    .venv/bin/python tests/benchmarks/bench_bag_io.py [--messages 10000] [--rows 44 1008]

Messages are serialized before timing (1,000 distinct clouds, cycled, so no chunk holds two
identical payloads); the write time includes BagWriter.close() (last chunk, summary,
metadata.yaml), the read time is open_bag() plus iterating every message. MB = 10^6 bytes of
CDR payload. Point data is random float32 (x, y, z, intensity), which compresses poorly; real
clouds compress better.
"""
import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from wpmec_sim.bag import BagWriter, default_qos_profile, open_bag


def clouds(rows, distinct=1000, seed=0):
    rng = np.random.default_rng(seed)
    fields = [PointField(name=n, offset=4 * k, datatype=PointField.FLOAT32, count=1)
              for k, n in enumerate(('x', 'y', 'z', 'intensity'))]
    out = []
    for i in range(distinct):
        pts = rng.uniform(-50, 50, size=(rows, 4)).astype(np.float32)
        msg = PointCloud2(header=Header(frame_id='map'), height=rows, width=1, fields=fields,
                          is_bigendian=False, point_step=16, row_step=16,
                          data=pts.tobytes(), is_dense=True)
        msg.header.stamp.sec = i
        out.append(serialize_message(msg))
    return out


def bench(payloads, n, compression, workdir):
    bag = Path(workdir) / f'bench_{compression}_{len(payloads[0])}'
    t0 = time.perf_counter()
    w = BagWriter(bag, compression=compression)
    w.add_topic('/cloud', 'sensor_msgs/msg/PointCloud2', [default_qos_profile()])
    m = len(payloads)
    for i in range(n):
        w.write('/cloud', payloads[i % m], 1_000_000_000 + i * 1_000_000)
    w.close()
    t_write = time.perf_counter() - t0
    t0 = time.perf_counter()
    got = 0
    nbytes = 0
    for msg in open_bag(bag).messages():
        got += 1
        nbytes += len(msg.data)
    t_read = time.perf_counter() - t0
    assert got == n
    size = (bag / f'{bag.name}_0.mcap').stat().st_size
    return t_write, t_read, nbytes, size


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--messages', type=int, default=10_000)
    ap.add_argument('--rows', type=int, nargs='+', default=[44, 1008])
    ap.add_argument('--compression', nargs='+', default=['zstd', 'lz4', 'none'])
    args = ap.parse_args()
    print(f'{"rows":>5} {"msg B":>6} {"compr":>5} | {"write msg/s":>11} {"MB/s":>7} | '
          f'{"read msg/s":>10} {"MB/s":>7} | {"file MB":>7} {"ratio":>5}')
    with tempfile.TemporaryDirectory() as tmp:
        for rows in args.rows:
            payloads = clouds(rows)
            for comp in args.compression:
                tw, tr, nbytes, size = bench(payloads, args.messages, comp, tmp)
                mb = nbytes / 1e6
                print(f'{rows:>5} {len(payloads[0]):>6} {comp:>5} | '
                      f'{args.messages / tw:>11,.0f} {mb / tw:>7.1f} | '
                      f'{args.messages / tr:>10,.0f} {mb / tr:>7.1f} | '
                      f'{size / 1e6:>7.1f} {nbytes / size:>5.2f}')


if __name__ == '__main__':
    main()
