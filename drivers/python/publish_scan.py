#!/usr/bin/env python3
"""An in-house LiDAR driver in Python: publishes KITTI ``.bin`` scans to oneshotd.

Uses only the PyPI package ``iceoryx2==0.10.0`` and the documented frame layout
(``drivers/frames/python/oneshot_frames.py``). Each scan is written in place into a
loaned shared-memory sample (the frame is 3 MB), sent, and the paired event service
``<service>/event`` is notified so that the daemon's WaitSet wakes up.

    publish_scan.py --prefix oneshot --sensor vlp16 --rate-hz 10 --count 20 scan0.bin scan1.bin

Options mirror the daemon's ``[buffers]`` defaults so that whichever side creates the
service creates it with the same limits.
"""

import argparse
import array
import ctypes
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "frames", "python"))

import iceoryx2 as iox2  # noqa: E402
import oneshot_frames as of  # noqa: E402

SENSORS = {
    "vlp16": (of.SENSOR_VLP16, 16),
    "hdl32": (of.SENSOR_HDL32, 32),
    "hdl64": (of.SENSOR_HDL64, 64),
    "os0-32": (of.SENSOR_OS0_32, 32),
    "os1-64": (of.SENSOR_OS1_64, 64),
    "os1-128": (of.SENSOR_OS1_128, 128),
}


def read_bin(path):
    """A KITTI scan: little-endian float32 x, y, z, intensity per point."""
    values = array.array("f")
    with open(path, "rb") as f:
        values.frombytes(f.read())
    if sys.byteorder != "little":
        values.byteswap()
    if len(values) % 4:
        raise ValueError(f"{path}: {len(values) * 4} bytes is not a multiple of 16")
    return values


def service_name(prefix, service):
    prefix = prefix.rstrip("/")
    return f"{prefix}/{service}" if prefix else service


def fill(scan, sequence, sensor_code, rings, values):
    """Writes one scan frame in place (header and the first point_count points)."""
    n = len(values) // 4
    if n > of.LIDAR_MAX_POINTS:
        raise ValueError(f"{n} points, the frame holds {of.LIDAR_MAX_POINTS}")
    scan.sequence = sequence
    scan.sensor_id = 0
    scan.sensor_model = sensor_code
    scan.point_count = n
    scan.rings = rings
    scan.columns = 0
    scan.layout = 0
    scan.reserved = 0
    points = scan.points
    for i in range(n):
        p = points[i]
        p.x = values[4 * i]
        p.y = values[4 * i + 1]
        p.z = values[4 * i + 2]
        p.intensity = values[4 * i + 3]
        p.ring = 0
        p.column = 0
        p.time_offset_ns = 0
    scan.stamp_ns = time.time_ns()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scans", nargs="+", help="KITTI .bin files, published in turn")
    ap.add_argument("--prefix", default="oneshot", help="service prefix (daemon: service.prefix)")
    ap.add_argument("--sensor", default="vlp16", choices=sorted(SENSORS))
    ap.add_argument("--rate-hz", type=float, default=10.0)
    ap.add_argument("--count", type=int, default=0, help="scans to publish (0: forever)")
    ap.add_argument("--first-sequence", type=int, default=0)
    args = ap.parse_args(argv)

    sensor_code, rings = SENSORS[args.sensor]
    scans = [read_bin(p) for p in args.scans]
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new(f"py-driver-{os.getpid()}"))
        .create(iox2.ServiceType.Ipc)
    )
    node.try_cleanup_dead_nodes()
    name = service_name(args.prefix, of.SERVICE_LIDAR_POINTS)
    service = (
        node.service_builder(iox2.ServiceName.new(name))
        .publish_subscribe(of.LidarScanV1)
        .enable_safe_overflow(True)
        .max_publishers(2)
        .max_subscribers(2)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(2)
        .history_size(0)
        .max_nodes(8)
        .open_or_create()
    )
    publisher = service.publisher_builder().max_loaned_samples(1).create()
    event = (
        node.service_builder(iox2.ServiceName.new(name + of.EVENT_SUFFIX))
        .event()
        .max_notifiers(2)
        .max_listeners(2)
        .max_nodes(8)
        .open_or_create()
    )
    notifier = event.notifier_builder().create()

    sequence = args.first_sequence
    published = 0
    while args.count == 0 or published < args.count:
        sample = publisher.loan_uninit()
        fill(sample.payload().contents, sequence, sensor_code, rings, scans[published % len(scans)])
        sample = sample.assume_init()
        sample.send()
        notifier.notify()
        print(f"published {sequence} ({len(scans[published % len(scans)]) // 4} points) on {name}", flush=True)
        sequence += 1
        published += 1
        time.sleep(1.0 / args.rate_hz)
    return 0


if __name__ == "__main__":
    sys.exit(main())
