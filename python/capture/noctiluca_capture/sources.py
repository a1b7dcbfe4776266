"""Where stereo pairs come from: two cameras, one side-by-side camera, a folder, or a
synthetic scene. Each source's `read()` returns (left, right, capture_ns) or None at its end.
"""
from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np

from .calibration import pair_files, read_grey, CalibrationError


class SourceError(Exception):
    """A camera or folder that cannot be used; the message says which and why."""


def is_file(device: str) -> bool:
    """A video file (a recording replayed), not a camera: neither /dev/… nor an index."""
    return not (device.isdigit() or device.startswith("/dev/"))


def _open(device: str, size: tuple[int, int] | None, fps: float | None) -> cv2.VideoCapture:
    if is_file(device):
        if not Path(device).is_file():
            raise SourceError(f"{device}: no such video file (a camera is /dev/videoN or its index)")
        cap = cv2.VideoCapture(device)
        if not cap.isOpened():
            raise SourceError(f"{device}: not a video OpenCV can read")
        return cap
    spec: int | str = int(device) if device.isdigit() else device
    if isinstance(spec, str) and not Path(spec).exists():
        raise SourceError(f"{device}: no such device (`v4l2-ctl --list-devices` lists the cameras)")
    cap = cv2.VideoCapture(spec, cv2.CAP_V4L2)
    if not cap.isOpened():
        raise SourceError(f"{device}: cannot open the camera (is another program using it?)")
    if size:
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, size[0])
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, size[1])
    if fps:
        cap.set(cv2.CAP_PROP_FPS, fps)
    cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # the newest frame, not a queue of old ones
    return cap


def _grey(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img


class TwoCameras:
    """Two V4L2 cameras (or two video files recorded from them, which end). Both are
    grabbed first and decoded after, so the pair is as close in time as two unsynchronised
    cameras allow (cameras with a sync cable do better)."""

    def __init__(self, left: str, right: str, size=None, fps=None):
        self.names = (left, right)
        self.caps = [_open(left, size, fps), _open(right, size, fps)]

    def read(self):
        t = time.time_ns()
        for cap, name in zip(self.caps, self.names):
            if not cap.grab():
                if is_file(name):
                    return None
                raise SourceError(f"{name}: the camera stopped delivering frames")
        frames = []
        for cap, name in zip(self.caps, self.names):
            ok, img = cap.retrieve()
            if not ok:
                raise SourceError(f"{name}: a frame could not be decoded")
            frames.append(_grey(img))
        return frames[0], frames[1], t

    def close(self):
        for c in self.caps:
            c.release()


class OneCamera:
    """One camera's grey frames as (frame, None, capture_ns): what `align` reads a board from."""

    def __init__(self, device: str, size=None, fps=None):
        self.name = device
        self.cap = _open(device, size, fps)

    def read(self):
        t = time.time_ns()
        ok, img = self.cap.read()
        if not ok:
            if is_file(self.name):
                return None
            raise SourceError(f"{self.name}: the camera stopped delivering frames")
        return _grey(img), None, t

    def close(self):
        self.cap.release()


class SideBySide(OneCamera):
    """One camera whose frame holds the left view in its left half and the right in its right
    (most USB stereo cameras), or a video file recorded from one."""

    def read(self):
        got = super().read()
        if got is None:
            return None
        img, _, t = got
        half = img.shape[1] // 2
        return img[:, :half], img[:, half:2 * half], t


class PairFolder:
    """`left/NAME` and `right/NAME` images, replayed in name order at `fps` (looping)."""

    def __init__(self, folder: str, fps: float = 30.0, loop: bool = True):
        try:
            files = pair_files(folder)
            self.pairs = [(read_grey(a), read_grey(b)) for a, b in files]
        except CalibrationError as e:
            raise SourceError(str(e))
        self.fps, self.loop, self.k = fps, loop, 0
        self.next_t = time.monotonic()

    def read(self):
        if self.k >= len(self.pairs):
            if not self.loop:
                return None
            self.k = 0
        time.sleep(max(0.0, self.next_t - time.monotonic()))
        self.next_t = max(self.next_t + 1.0 / self.fps, time.monotonic())
        a, b = self.pairs[self.k]
        self.k += 1
        return a, b, time.time_ns()

    def close(self):
        pass


class SyntheticPair:
    """A rectified synthetic camera pair watching a textured wall, with a hand-sized ball
    circling in front of it (`synthetic.Scene`); `frames` views are rendered at start and
    replayed at `fps`. What the benchmark and the tests without cameras match."""

    def __init__(self, f: float = 600.0, size=(640, 480), baseline: float = 0.1, wall: float = 2.0,
                 frames: int = 24, fps: float = 30.0, noise: float = 2.0, ball=(0.0, 0.05, 1.0),
                 radius: float = 0.08, orbit: float = 0.15, empty_frames: int = 0):
        from .synthetic import Scene, Sphere, stereo_pair

        left, right = stereo_pair(f, size, baseline)
        rng = np.random.default_rng(3)
        self.views = []
        self.depths = []
        centre = np.asarray(ball, float)
        for k in range(empty_frames + frames):
            spheres = []
            if k >= empty_frames:
                a = 2 * np.pi * (k - empty_frames) / frames
                spheres = [Sphere(centre + orbit * np.array([np.cos(a), 0.3 * np.sin(a), np.sin(a)]), radius)]
            scene = Scene(wall=wall, spheres=spheres)
            a_img, depth = scene.render(left, noise, rng)
            b_img, _ = scene.render(right, noise, rng)
            self.views.append((a_img, b_img))
            self.depths.append(depth)
        self.empty_frames = empty_frames
        self.fps, self.k = fps, 0
        self.next_t = time.monotonic()

    def read(self):
        if self.fps > 0:
            time.sleep(max(0.0, self.next_t - time.monotonic()))
            self.next_t = max(self.next_t + 1.0 / self.fps, time.monotonic())
        k = self.k
        if k >= len(self.views):
            k = self.empty_frames + (k - self.empty_frames) % (len(self.views) - self.empty_frames)
        self.k += 1
        a, b = self.views[k]
        return a, b, time.time_ns()

    def close(self):
        pass
