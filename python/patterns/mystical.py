"""Mystical: slow violet light that lingers and breathes.

Flashes rise slowly and take two seconds to fade; a slow wave of brightness climbs
through the water, so old light seems to move on its own. The wave is a per-frame
NumPy hook.
"""
import numpy as np

import noctiluca as nl

pattern = nl.Pattern(
    "mystical",
    threshold=0.03,
    saturation=20.0,
    latency=0.05,
    rise=0.12,
    decay=2.0,
    refractory=0.5,
    flash_cost=0.15,
    recovery=90.0,
    flicker=0.25,
    flicker_rate=3.0,
    brightness=1.6,
    ambient=0.01,
    colour=nl.Ramp([
        (0.0, "#080010"),
        (0.4, "#4a1a9a"),
        (0.8, "#2f7fd8"),
        (1.0, "#c8f0ff"),
    ]),
)


@pattern.on_frame
def breathe(frame: nl.Frame) -> None:
    # A wave of brightness rising at 5 cm/s with a 20 cm wavelength.
    phase = 2.0 * np.pi * (frame.position[:, 1] / 0.2 - 0.25 * frame.time)
    frame.color *= (0.65 + 0.35 * np.sin(phase))[:, None].astype(np.float32)
