"""Fantastic: the flow painted in colour.

Every flash takes the hue of the direction its water moves in (left and right, up and
down, towards and away), and a touch leaves a brief white-hot burst. The hue is a
per-frame NumPy hook; the bursts an on_touch hook.
"""
import numpy as np

import noctiluca as nl

pattern = nl.Pattern(
    "fantastic",
    threshold=0.02,
    saturation=5.0,
    latency=0.01,
    rise=0.008,
    decay=0.6,
    refractory=0.08,
    flash_cost=0.2,
    recovery=20.0,
    brightness=2.0,
    colour="#ffffff",
)

_bursts: list[tuple[np.ndarray, float, float]] = []


@pattern.on_touch
def burst(touch: nl.Touch) -> None:
    _bursts.append((np.array(touch.position, dtype=np.float32), touch.radius, touch.time))


@pattern.on_frame
def paint(frame: nl.Frame) -> None:
    v = frame.velocity
    speed = np.linalg.norm(v, axis=1, keepdims=True) + 1e-6
    hue = np.clip(0.5 + 0.8 * (v / speed), 0.0, 1.0)  # direction → RGB, each channel 0…1
    light = frame.light[:, None]
    frame.color = (hue * light * 0.7).astype(np.float32)
    # Touches of the last half second glow white around where they happened.
    _bursts[:] = [b for b in _bursts if frame.time - b[2] < 0.5]
    for centre, radius, t0 in _bursts:
        d = np.linalg.norm(frame.position - centre, axis=1)
        fade = 1.0 - (frame.time - t0) / 0.5
        frame.color += (np.exp(-(d / radius) ** 2) * fade)[:, None].astype(np.float32)
