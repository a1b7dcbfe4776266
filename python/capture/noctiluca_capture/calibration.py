"""Stereo calibration: intrinsics, distortion, extrinsics and rectification of a camera pair.

`calibrate` takes checkerboard views from both cameras (Zhang's method per camera,
`cv2.calibrateCamera`, then the pair's rotation and translation refined with
`cv2.stereoCalibrate`), and `cv2.stereoRectify` (Bouguet's algorithm) turns the pair into a
rectified one, where a point's two images lie on the same row and its depth is
z = f·B/d (f the rectified focal length in pixels, B the baseline, d the disparity).
The result is a JSON file (`StereoCalibration.save`) that the stereo source reads.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

FORMAT = "noctiluca-stereo-calibration"
VERSION = 1
MIN_PAIRS = 3
# A calibration whose RMS reprojection error passes this (pixels) is refused: the board was
# misdetected, blurred, or the two cameras' images were not taken at the same moment.
MAX_RMS_PX = 2.0


class CalibrationError(Exception):
    """Bad calibration input or file: the message says which file and what."""


def parse_pair(text: str, what: str, expected: str, error=ValueError) -> tuple[int, int]:
    """Two integers written AxB (a board, an image size); `error` says what was expected."""
    try:
        a, b = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise error(f"{what} {text!r}: expected {expected}")
    return a, b


@dataclass
class Checkerboard:
    """A printed checkerboard: `inner` = (columns, rows) of inner corners, `square` in m."""

    inner: tuple[int, int]
    square: float

    @staticmethod
    def parse(text: str, square: float) -> "Checkerboard":
        c, r = parse_pair(text, "board", "inner corners as COLUMNSxROWS, e.g. 9x6", CalibrationError)
        if not (2 <= c <= 64 and 2 <= r <= 64):
            raise CalibrationError(f"board {text!r}: inner corners must be 2…64 each way")
        if not (0 < square <= 1):
            raise CalibrationError(f"square {square}: the square's edge must be in (0, 1] m")
        return Checkerboard((c, r), square)

    def object_points(self) -> np.ndarray:
        c, r = self.inner
        g = np.zeros((c * r, 3), np.float32)
        g[:, :2] = np.mgrid[0:c, 0:r].T.reshape(-1, 2) * self.square
        return g

    def find(self, grey: np.ndarray) -> np.ndarray | None:
        """The inner corners (n, 1, 2) to sub-pixel accuracy, or None when not all are seen."""
        ok, corners = cv2.findChessboardCorners(
            grey, self.inner, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not ok:
            return None
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
        return cv2.cornerSubPix(grey, corners, (7, 7), (-1, -1), crit)


def _mat(d: dict, key: str, shape: tuple, where: str) -> np.ndarray:
    if key not in d:
        raise CalibrationError(f"{where}: missing field {key!r}")
    try:
        a = np.asarray(d[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: field {key!r} is not a matrix of numbers")
    if a.shape != shape:
        raise CalibrationError(f"{where}: field {key!r} has shape {list(a.shape)}, expected {list(shape)}")
    if not np.all(np.isfinite(a)):
        raise CalibrationError(f"{where}: field {key!r} holds a value that is not finite")
    return a


@dataclass
class StereoCalibration:
    """Both cameras' intrinsics (K, D), the right camera's pose in the left's frame (R, T:
    p_right = R p_left + T, metres), and the rectification (R1, R2, P1, P2, Q) for images of
    `size` = (width, height)."""

    size: tuple[int, int]
    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    T: np.ndarray
    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    rms: float = 0.0
    pairs: int = 0

    @staticmethod
    def from_pair(size, K1, D1, K2, D2, R, T, rms: float = 0.0, pairs: int = 0) -> "StereoCalibration":
        """Completes a pair's calibration with its rectification (alpha 0: only valid pixels)."""
        D1 = np.asarray(D1, float).reshape(-1)[:5]
        D2 = np.asarray(D2, float).reshape(-1)[:5]
        R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
            np.asarray(K1, float), D1, np.asarray(K2, float), D2, tuple(size), np.asarray(R, float),
            np.asarray(T, float).reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
        return StereoCalibration(tuple(size), np.asarray(K1, float), D1, np.asarray(K2, float), D2,
                                 np.asarray(R, float), np.asarray(T, float).reshape(3),
                                 R1, R2, P1, P2, Q, float(rms), pairs)

    @staticmethod
    def ideal(f: float, size: tuple[int, int], baseline: float) -> "StereoCalibration":
        """A distortion-free, already rectified pair (the synthetic cameras)."""
        w, h = size
        K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
        return StereoCalibration.from_pair(size, K, np.zeros(5), K, np.zeros(5), np.eye(3),
                                           np.array([-baseline, 0.0, 0.0]))

    @property
    def baseline(self) -> float:
        """The distance between the two optical centres, m."""
        return float(np.linalg.norm(self.T))

    @property
    def focal(self) -> float:
        """The rectified focal length, pixels."""
        return float(self.P1[0, 0])

    def save(self, path: str | Path) -> None:
        d = {"format": FORMAT, "version": VERSION, "image_size": list(self.size),
             "rms_px": self.rms, "pairs": self.pairs, "baseline_m": self.baseline}
        for k in ("K1", "D1", "K2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q"):
            d[k] = np.asarray(getattr(self, k)).tolist()
        tmp = Path(str(path) + ".tmp")
        tmp.write_text(json.dumps(d, indent=1) + "\n")
        tmp.replace(path)

    @staticmethod
    def load(path: str | Path) -> "StereoCalibration":
        where = str(path)
        try:
            if Path(path).stat().st_size > 1 << 20:
                raise CalibrationError(f"{where}: larger than 1 MiB, not a calibration file")
            d = json.loads(Path(path).read_text())
        except OSError as e:
            raise CalibrationError(f"{where}: cannot read: {e.strerror}")
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise CalibrationError(f"{where}: not JSON: {e}")
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise CalibrationError(f"{where}: not a stereo calibration (field 'format' must be {FORMAT!r})")
        if d.get("version") != VERSION:
            raise CalibrationError(f"{where}: version {d.get('version')!r}, this program reads {VERSION}")
        size = d.get("image_size")
        if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and 0 < v <= 16384 for v in size)):
            raise CalibrationError(f"{where}: field 'image_size' must be [width, height] in pixels, not {size!r}")
        m = {k: _mat(d, k, s, where) for k, s in (
            ("K1", (3, 3)), ("D1", (5,)), ("K2", (3, 3)), ("D2", (5,)), ("R", (3, 3)), ("T", (3,)),
            ("R1", (3, 3)), ("R2", (3, 3)), ("P1", (3, 4)), ("P2", (3, 4)), ("Q", (4, 4)))}
        if m["P1"][0, 0] <= 0 or m["P2"][0, 3] >= 0:
            raise CalibrationError(f"{where}: the rectified right camera is not to the right of the left "
                                   "(P2[0][3] must be negative): are the cameras swapped?")
        return StereoCalibration(tuple(size), rms=float(d.get("rms_px", 0.0)), pairs=int(d.get("pairs", 0)), **m)

    def rectify_maps(self):
        """`cv2.remap` maps (left, right) from the cameras' images to the rectified ones."""
        return [cv2.initUndistortRectifyMap(K, D, Rr, P[:, :3], self.size, cv2.CV_16SC2)
                for K, D, Rr, P in ((self.K1, self.D1, self.R1, self.P1), (self.K2, self.D2, self.R2, self.P2))]


def read_grey(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise CalibrationError(f"{path}: not an image OpenCV can read")
    return img


def pair_files(folder: str | Path) -> list[tuple[Path, Path]]:
    """The image pairs of a capture folder: `left/NAME` with `right/NAME`."""
    folder = Path(folder)
    left, right = folder / "left", folder / "right"
    for d in (left, right):
        if not d.is_dir():
            raise CalibrationError(f"{d}: no such folder (a capture folder holds left/ and right/ images of the same names)")
    names = sorted(p.name for p in left.iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"))
    missing = [n for n in names if not (right / n).exists()]
    if missing:
        raise CalibrationError(f"{right}: no image for {', '.join(missing[:5])} of {left}")
    if not names:
        raise CalibrationError(f"{left}: no images")
    return [(left / n, right / n) for n in names]


def calibrate(pairs: list[tuple[np.ndarray, np.ndarray]], board: Checkerboard,
              names: list[str] | None = None) -> tuple[StereoCalibration, list[str]]:
    """Calibrates a camera pair from grey image pairs; returns it and a report line per pair.

    A pair where either camera does not see the whole board is skipped and said; fewer than
    `MIN_PAIRS` usable pairs, images of different sizes, or an RMS error over `MAX_RMS_PX`
    are a `CalibrationError`.
    """
    names = names or [f"pair {i}" for i in range(len(pairs))]
    size = None
    obj, img1, img2, used, report = [], [], [], [], []
    for name, (a, b) in zip(names, pairs):
        if a.shape != b.shape:
            raise CalibrationError(f"{name}: left is {a.shape[1]}×{a.shape[0]}, right {b.shape[1]}×{b.shape[0]}")
        if size is None:
            size = (a.shape[1], a.shape[0])
        elif size != (a.shape[1], a.shape[0]):
            raise CalibrationError(f"{name}: {a.shape[1]}×{a.shape[0]}, the first pair was {size[0]}×{size[1]}")
        ca, cb = board.find(a), board.find(b)
        if ca is None or cb is None:
            side = "either camera" if ca is None and cb is None else ("left" if ca is None else "right")
            report.append(f"{name}: skipped: no {board.inner[0]}×{board.inner[1]} checkerboard in the {side} image")
            continue
        obj.append(board.object_points())
        img1.append(ca)
        img2.append(cb)
        used.append(name)
    if len(used) < MIN_PAIRS:
        raise CalibrationError(
            f"{len(used)} usable pair(s) of {len(pairs)}, at least {MIN_PAIRS} needed (10–20 recommended, "
            "the board whole in both images, at several angles and distances):\n  " + "\n  ".join(report or ["(no pairs)"]))
    flags = cv2.CALIB_FIX_K3
    rms1, K1, D1, _, _ = cv2.calibrateCamera(obj, img1, size, None, None, flags=flags)
    rms2, K2, D2, _, _ = cv2.calibrateCamera(obj, img2, size, None, None, flags=flags)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 200, 1e-9)
    rms, K1, D1, K2, D2, R, T, _, _ = cv2.stereoCalibrate(
        obj, img1, img2, K1, D1, K2, D2, size, flags=cv2.CALIB_USE_INTRINSIC_GUESS | flags, criteria=crit)
    if not np.isfinite(rms) or rms > MAX_RMS_PX:
        raise CalibrationError(
            f"RMS reprojection error {rms:.2f} px over {len(used)} pairs, more than {MAX_RMS_PX} px: check the "
            "board's size (--board, --square), that both cameras were still when each pair was taken, and that "
            "left and right are not swapped")
    report.append(f"left camera alone {rms1:.3f} px, right {rms2:.3f} px, the pair {rms:.3f} px RMS over {len(used)} pairs")
    return StereoCalibration.from_pair(size, K1, D1, K2, D2, R, T, rms, len(used)), report
