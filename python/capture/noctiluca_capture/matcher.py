"""Rectified stereo pair → disparity → points in the rectified left camera's frame.

Matching is OpenCV's semi-global block matching (`cv2.StereoSGBM`, Hirschmüller 2008:
block costs aggregated along 8 (or 5, in the 3-way mode) image paths with a smoothness
penalty P1 for a disparity change of 1 and P2 for larger ones). Its uniqueness test drops a
pixel whose best cost is not `uniqueness` % better than the next, its left-right check
drops one whose two matches disagree by more than a pixel, and its speckle filter drops
small islands of disparity. What survives becomes a point:

    z = f·B / d,   x = (u − c_x)·z / f,   y = (v − c_y)·z / f

(the rectified projection P1 = [f 0 c_x 0; 0 f c_y 0; 0 0 1 0] and P2 = P1 with
P2[0][3] = −f·B), so x right, y down, z forward, in metres: the contract's camera frame.
A point's confidence is the texture under its block (the grey-level standard deviation,
1 at `texture` levels and more): SGBM's costs are reliable where the image has contrast.

`step` matches at 1/step of the camera's resolution (the rectified images are
area-averaged first): the matching cost falls about as step³ (pixels × disparities), the
depth resolution as 1/step.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .calibration import StereoCalibration

MODES = {"sgbm": cv2.STEREO_SGBM_MODE_SGBM, "sgbm3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
         "hh": cv2.STEREO_SGBM_MODE_HH}


@dataclass
class MatchSettings:
    min_depth: float = 0.4   # m: the nearest a surface is matched (sets the disparity range)
    max_depth: float = 2.5   # m: the farthest
    block: int = 5           # px: SGBM's block (odd, 1…11)
    uniqueness: int = 10     # %: best cost this much better than the second
    speckle_window: int = 100  # px: disparity islands smaller than this are dropped
    speckle_range: int = 2   # px: the disparity change within an island
    texture: float = 6.0     # grey levels of standard deviation at which confidence is 1
    mode: str = "sgbm3way"

    def check(self) -> None:
        if not (0 < self.min_depth < self.max_depth <= 100):
            raise ValueError(f"depth range {self.min_depth}…{self.max_depth} m: need 0 < min < max ≤ 100")
        if self.block % 2 == 0 or not (1 <= self.block <= 11):
            raise ValueError(f"block {self.block}: must be odd, 1…11")
        if not (0 <= self.uniqueness <= 100):
            raise ValueError(f"uniqueness {self.uniqueness}: must be 0…100 %")
        if self.texture <= 0:
            raise ValueError(f"texture {self.texture}: must be > 0")
        if self.mode not in MODES:
            raise ValueError(f"mode {self.mode!r}: one of {', '.join(MODES)}")


class StereoMatcher:
    """Rectifies a camera pair's images and matches them at 1/`step` resolution."""

    def __init__(self, calib: StereoCalibration, settings: MatchSettings | None = None, step: int = 1):
        settings = settings or MatchSettings()
        settings.check()
        if step not in (1, 2, 3, 4, 6, 8):
            raise ValueError(f"step {step}: one of 1, 2, 3, 4, 6, 8")
        self.calib, self.settings, self.step = calib, settings, step
        self.maps = calib.rectify_maps()
        w, h = calib.size
        self.size = (w // step, h // step)
        # The rectified intrinsics at this resolution (pixel centres stay pixel centres).
        self.f = calib.focal / step
        self.cx = (calib.P1[0, 2] + 0.5) / step - 0.5
        self.cy = (calib.P1[1, 2] + 0.5) / step - 0.5
        self.baseline = -calib.P2[0, 3] / calib.P2[0, 0]
        fb = self.f * self.baseline
        self.min_disparity = max(0, int(math.floor(fb / settings.max_depth)))
        span = fb / settings.min_depth - self.min_disparity
        self.num_disparities = max(16, int(math.ceil(span / 16.0)) * 16)
        if self.min_disparity + self.num_disparities >= self.size[0] // 2:
            raise ValueError(
                f"a surface at {settings.min_depth} m is {fb / settings.min_depth:.0f} px apart in the two "
                f"{self.size[0]}-px images: more than half their width; raise --min-depth or --step")
        b = settings.block
        self.sgbm = cv2.StereoSGBM_create(
            minDisparity=self.min_disparity, numDisparities=self.num_disparities, blockSize=b,
            P1=8 * b * b, P2=32 * b * b, disp12MaxDiff=1, preFilterCap=31,
            uniquenessRatio=settings.uniqueness, speckleWindowSize=settings.speckle_window,
            speckleRange=settings.speckle_range, mode=MODES[settings.mode])
        v, u = np.mgrid[0:self.size[1], 0:self.size[0]].astype(np.float32)
        self._ray_x = (u - self.cx) / self.f
        self._ray_y = (v - self.cy) / self.f

    @property
    def focal_baseline(self) -> float:
        """f·B at the matching resolution, px·m: depth = f·B / disparity."""
        return self.f * self.baseline

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Grey camera images → rectified grey images at the matching resolution."""
        out = []
        for img, (m1, m2) in zip((left, right), self.maps):
            if img.ndim == 3:
                img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            if (img.shape[1], img.shape[0]) != tuple(self.calib.size):
                raise ValueError(f"a {img.shape[1]}×{img.shape[0]} image, the calibration is for "
                                 f"{self.calib.size[0]}×{self.calib.size[1]}")
            r = cv2.remap(img, m1, m2, cv2.INTER_LINEAR)
            if self.step > 1:
                r = cv2.resize(r, self.size, interpolation=cv2.INTER_AREA)
            out.append(r)
        return out[0], out[1]

    def disparity(self, left_rect: np.ndarray, right_rect: np.ndarray) -> np.ndarray:
        """Disparity in pixels (float32), NaN where SGBM found no reliable match."""
        raw = self.sgbm.compute(left_rect, right_rect)
        d = raw.astype(np.float32) * (1.0 / 16.0)
        d[raw < self.min_disparity * 16] = np.nan
        d[d <= 0] = np.nan
        return d

    def confidence(self, left_rect: np.ndarray) -> np.ndarray:
        """0…1 per pixel: the grey-level standard deviation under the block over `texture`."""
        g = left_rect.astype(np.float32)
        b = (self.settings.block, self.settings.block)
        mean = cv2.boxFilter(g, -1, b)
        var = np.maximum(cv2.boxFilter(g * g, -1, b) - mean * mean, 0)
        return np.minimum(np.sqrt(var) / self.settings.texture, 1.0)

    def depth(self, disparity: np.ndarray) -> np.ndarray:
        """Camera z per pixel, m (NaN where there is no disparity)."""
        return self.focal_baseline / disparity

    def points(self, disparity: np.ndarray, confidence: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """(n, 4) float32 x, y, z, confidence of the pixels with a disparity (and in `mask`)."""
        keep = np.isfinite(disparity)
        if mask is not None:
            keep &= mask
        z = self.focal_baseline / disparity[keep]
        out = np.empty((z.size, 4), np.float32)
        out[:, 0] = self._ray_x[keep] * z
        out[:, 1] = self._ray_y[keep] * z
        out[:, 2] = z
        out[:, 3] = confidence[keep]
        return out
