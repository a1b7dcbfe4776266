"""The still background, learned and removed, so only what moves in front of it is sent.

A background model of *disparity*, not of colour: a hand is foreground because it is
nearer than what is usually seen at that pixel, whatever the light does. The model is the
per-pixel median disparity of the first `learn_frames` frames (keep the view clear while
it learns). After that, a pixel is foreground when its disparity d exceeds the background's
d_b by more than a depth margin Δz would: with z = fB/d, a surface Δz nearer has
d − d_b ≈ d_b²·Δz/(fB), and never less than `min_px`. Pixels without a background (too far,
no texture) are foreground whenever they match.

Refreshed slowly: a background pixel follows what it sees with the time constant `refresh`
(s), and a foreground pixel that stays so for `absorb` seconds (a prop left in the view)
joins the background.
"""
from __future__ import annotations

import warnings

import cv2
import numpy as np


class Background:
    def __init__(self, focal_baseline: float, *, learn_frames: int = 30, margin: float = 0.05,
                 min_px: float = 1.0, refresh: float = 10.0, absorb: float = 120.0, fps: float = 30.0):
        if learn_frames < 1:
            raise ValueError(f"learn_frames {learn_frames}: at least 1")
        if margin <= 0 or refresh <= 0 or absorb <= 0 or fps <= 0:
            raise ValueError("margin, refresh, absorb and fps must be > 0")
        self.fb = focal_baseline
        self.learn_frames, self.margin, self.min_px = learn_frames, margin, min_px
        self.refresh_rate = min(1.0, 1.0 / (refresh * fps))
        self.absorb_frames = max(1, int(round(absorb * fps)))
        self._learning: list[np.ndarray] = []
        self.disparity: np.ndarray | None = None  # d_b, NaN where no background is known
        self._age: np.ndarray | None = None  # consecutive foreground frames per pixel
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))

    @property
    def learned(self) -> bool:
        return self.disparity is not None

    def update(self, disparity: np.ndarray) -> np.ndarray:
        """Takes a frame's disparity (NaN: no match); returns its foreground mask (none while
        learning)."""
        if self.disparity is None:
            self._learning.append(disparity.copy())
            if len(self._learning) >= self.learn_frames:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN pixels stay NaN
                    self.disparity = np.nanmedian(np.stack(self._learning), axis=0).astype(np.float32)
                self._age = np.zeros(disparity.shape, np.int32)
                self._learning = []
            return np.zeros(disparity.shape, bool)
        if disparity.shape != self.disparity.shape:
            raise ValueError(f"a {disparity.shape} disparity, the background is {self.disparity.shape}")
        bg = self.disparity
        valid = np.isfinite(disparity)
        with np.errstate(invalid="ignore"):
            threshold = np.maximum(bg * bg * self.margin / self.fb, self.min_px)
            fore = valid & (~np.isfinite(bg) | (disparity > bg + threshold))
        # Isolated pixels are noise, not a hand.
        fore = cv2.morphologyEx(fore.astype(np.uint8), cv2.MORPH_OPEN, self._kernel).astype(bool)
        back = valid & ~fore
        known = np.isfinite(bg)
        follow = back & known
        bg[follow] += self.refresh_rate * (disparity[follow] - bg[follow])
        newly = back & ~known  # matched where no background was known, and not foreground
        bg[newly] = disparity[newly]
        self._age[fore] += 1
        self._age[~fore] = 0
        stale = self._age >= self.absorb_frames
        bg[stale] = disparity[stale]
        self._age[stale] = 0
        return fore
