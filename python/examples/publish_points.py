"""Publish point clouds to the Noctiluca engine from Python (the stereo contract).

A capture program in Python: here a synthetic hand circling in the water; replace
`frame_points` with your camera's depth → points conversion. Needs `pip install iceoryx2 numpy`.

    python3 python/examples/publish_points.py --frames 300

The layouts, type names and service settings below are the contract (README, "Stereo
contract"); they must match the engine's exactly.
"""
import argparse
import ctypes
import math
import time

import numpy as np
import iceoryx2 as iox2


class StereoPoint(ctypes.Structure):
    """One point, camera coordinates in metres; confidence 0…1."""

    _fields_ = [
        ("x", ctypes.c_float),
        ("y", ctypes.c_float),
        ("z", ctypes.c_float),
        ("confidence", ctypes.c_float),
    ]

    @staticmethod
    def type_name() -> str:
        return "noctiluca::StereoPoint"


class StereoFrameHeader(ctypes.Structure):
    _fields_ = [
        ("version", ctypes.c_uint32),      # 1
        ("sensor_id", ctypes.c_uint32),
        ("frame", ctypes.c_uint64),
        ("capture_ns", ctypes.c_uint64),   # ns since the Unix epoch
        ("point_count", ctypes.c_uint32),  # = number of points in the payload
        ("flags", ctypes.c_uint32),        # 1: confidence is valid
        ("nominal_fps", ctypes.c_float),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "noctiluca::StereoFrameHeader"


def open_publisher(service: str, max_points: int, domain: str = ""):
    # A domain (the scene's stereo.domain) keeps installations on one machine apart: its
    # nodes' files carry the prefix iox2_<domain>_.
    config = iox2.config.default()
    if domain:
        config.global_cfg.prefix = iox2.FileName.new(f"iox2_{domain}_")
    node = (
        iox2.NodeBuilder.new()
        .config(config)
        .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
        .create(iox2.ServiceType.Ipc)
    )
    node.try_cleanup_dead_nodes()
    svc = (
        node.service_builder(iox2.ServiceName.new(service))
        .publish_subscribe(iox2.Slice[StereoPoint])
        .user_header(StereoFrameHeader)
        .max_publishers(4)
        .max_subscribers(4)
        .subscriber_max_buffer_size(2)
        .history_size(1)
        .subscriber_max_borrowed_samples(8)
        .enable_safe_overflow(True)
        .max_nodes(16)
        .open_or_create()
    )
    publisher = (
        svc.publisher_builder()
        .initial_max_slice_len(max_points)
        .allocation_strategy(iox2.AllocationStrategy.PowerOfTwo)
        .create()
    )
    return node, svc, publisher


def frame_points(t: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """A hand-sized blob circling in the default tank; (n, 4) float32 x, y, z, confidence."""
    c = np.array([0.6 + 0.15 * math.cos(math.pi * t), 0.15, 0.2 + 0.08 * math.sin(math.pi * t)])
    p = c + rng.normal(0.0, 1.0, (n, 3)) * np.array([0.04, 0.015, 0.05])
    return np.hstack([p, np.ones((n, 1))]).astype(np.float32)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--service", default="noctiluca/stereo/points")
    ap.add_argument("--domain", default="", help="iceoryx2 domain (the scene's stereo.domain)")
    ap.add_argument("--sensor-id", type=int, default=0)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--points", type=int, default=5000)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--bad-every", type=int, default=0, help="put NaN points in every Nth frame (tests)")
    a = ap.parse_args()
    node, svc, publisher = open_publisher(a.service, a.points, a.domain)
    rng = np.random.default_rng(1)
    start = time.monotonic()
    try:
        for k in range(a.frames):
            pts = frame_points(time.monotonic() - start, a.points, rng)
            if a.bad_every and k % a.bad_every == 0:
                pts[:10, 0] = np.nan
            sample = publisher.loan_slice_uninit(len(pts))
            h = sample.user_header().contents
            h.version, h.sensor_id, h.frame = 1, a.sensor_id, k
            h.capture_ns, h.point_count, h.flags = time.time_ns(), len(pts), 1
            h.nominal_fps = a.fps
            # One copy of the whole frame into shared memory.
            ctypes.memmove(sample.payload_ptr, pts.ctypes.data, pts.nbytes)
            sample.assume_init().send()
            time.sleep(max(0.0, start + (k + 1) / a.fps - time.monotonic()))
    finally:
        # Drop the ports before the node (docs/pitfalls.md).
        del publisher, svc, node


if __name__ == "__main__":
    main()
