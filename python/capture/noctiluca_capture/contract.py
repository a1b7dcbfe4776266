"""The stereo contract in Python: what a capture program publishes and how.

The layouts, type names and service settings are those of `plugins/stereo/src/contract.rs`
(README, "Stereo contract"); iceoryx2 refuses a service whose settings differ, and the
engine drops a frame whose header does not fit.
"""
from __future__ import annotations

import ctypes
import time

import numpy as np

CONTRACT_VERSION = 1
FLAG_CONFIDENCE = 1
MAX_POINTS = 1 << 20
DEFAULT_SERVICE = "noctiluca/stereo/points"


class ContractError(Exception):
    """iceoryx2 refused the service (another program opened it with other settings, or the
    shared memory is full); the message says which service."""


class StereoPoint(ctypes.Structure):
    """One point, camera coordinates in metres (x right, y down, z forward); confidence 0…1."""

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
        ("version", ctypes.c_uint32),      # CONTRACT_VERSION
        ("sensor_id", ctypes.c_uint32),
        ("frame", ctypes.c_uint64),
        ("capture_ns", ctypes.c_uint64),   # ns since the Unix epoch
        ("point_count", ctypes.c_uint32),  # = number of points in the payload
        ("flags", ctypes.c_uint32),        # FLAG_CONFIDENCE: confidence is valid
        ("nominal_fps", ctypes.c_float),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "noctiluca::StereoFrameHeader"


def open_publisher(service: str, max_points: int, domain: str = ""):
    """Opens (or creates) the service and a publisher on it; returns (node, service, publisher).

    A domain (the scene's `stereo.domain`) keeps installations on one machine apart: its
    nodes' files carry the prefix `iox2_<domain>_`. Drop the publisher and the service
    before the node (docs/pitfalls.md).
    """
    try:
        return _open_publisher(service, max_points, domain)
    except Exception as e:  # the binding raises its own exception types
        where = f" in domain {domain!r}" if domain else ""
        raise ContractError(f"service {service!r}{where}: iceoryx2 refused it: {e!r}") from e


def _open_publisher(service: str, max_points: int, domain: str):
    import iceoryx2 as iox2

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
        .initial_max_slice_len(max(1, max_points))
        .allocation_strategy(iox2.AllocationStrategy.PowerOfTwo)
        .create()
    )
    return node, svc, publisher


def send_frame(publisher, pts: np.ndarray, *, sensor_id: int, frame: int, capture_ns: int,
               nominal_fps: float) -> None:
    """Publishes one frame: `pts` is an (n, 4) float32 array of x, y, z, confidence."""
    pts = np.ascontiguousarray(pts, dtype=np.float32)
    if pts.ndim != 2 or pts.shape[1] != 4:
        raise ValueError(f"points must be an (n, 4) array, not {pts.shape}")
    if len(pts) > MAX_POINTS:
        raise ValueError(f"{len(pts)} points in a frame, more than the contract's {MAX_POINTS}")
    # A slice length counts points, never bytes (README, "Stereo contract").
    sample = publisher.loan_slice_uninit(len(pts))
    h = sample.user_header().contents
    h.version, h.sensor_id, h.frame = CONTRACT_VERSION, sensor_id, frame
    h.capture_ns, h.point_count, h.flags = capture_ns or time.time_ns(), len(pts), FLAG_CONFIDENCE
    h.nominal_fps = nominal_fps
    if len(pts):
        # One copy of the whole frame into shared memory.
        ctypes.memmove(sample.payload_ptr, pts.ctypes.data, pts.nbytes)
    sample.assume_init().send()


class Publisher:
    """A capture program's end of the contract: one sensor's frames, numbered from 0."""

    def __init__(self, service: str = DEFAULT_SERVICE, *, max_points: int = 65536,
                 domain: str = "", sensor_id: int = 0, nominal_fps: float = 30.0):
        self._node, self._svc, self._publisher = open_publisher(service, max_points, domain)
        self.sensor_id = sensor_id
        self.nominal_fps = nominal_fps
        self.frames = 0

    def send(self, pts: np.ndarray, capture_ns: int = 0) -> None:
        send_frame(self._publisher, pts, sensor_id=self.sensor_id, frame=self.frames,
                   capture_ns=capture_ns, nominal_fps=self.nominal_fps)
        self.frames += 1

    def close(self) -> None:
        # The ports before the node (docs/pitfalls.md).
        self._publisher = None
        self._svc = None
        self._node = None

    def __enter__(self) -> "Publisher":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
