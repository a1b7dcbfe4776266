"""One stereo frame, end to end: rectify → match → remove the background → points."""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .background import Background
from .matcher import StereoMatcher


@dataclass
class StageTimes:
    """Seconds spent per stage, summed over `frames`."""

    frames: int = 0
    seconds: dict = field(default_factory=lambda: {"rectify": 0.0, "match": 0.0, "background": 0.0, "points": 0.0})

    def add(self, stage: str, dt: float) -> None:
        self.seconds[stage] += dt

    def mean_ms(self) -> dict:
        n = max(self.frames, 1)
        return {k: 1e3 * v / n for k, v in self.seconds.items()}


class StereoPipeline:
    def __init__(self, matcher: StereoMatcher, background: Background | None):
        self.matcher, self.background = matcher, background
        self.times = StageTimes()

    def process(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """The frame's points (n, 4): only the foreground once the background is learned
        (none while it learns), every matched pixel without a background model."""
        t0 = time.perf_counter()
        lr, rr = self.matcher.rectify(left, right)
        t1 = time.perf_counter()
        disparity = self.matcher.disparity(lr, rr)
        t2 = time.perf_counter()
        mask = self.background.update(disparity) if self.background else None
        t3 = time.perf_counter()
        pts = self.matcher.points(disparity, self.matcher.confidence(lr), mask)
        t4 = time.perf_counter()
        for stage, dt in (("rectify", t1 - t0), ("match", t2 - t1), ("background", t3 - t2), ("points", t4 - t3)):
            self.times.add(stage, dt)
        self.times.frames += 1
        return pts
