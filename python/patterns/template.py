"""Template: copy this file to start a pattern, and name it in the scene:

    [glow]
    pattern = "../python/patterns/my_pattern.py"

The installation reloads the file when you save it (within a second). If it has an error,
the last pattern that worked keeps running and the error (with its traceback) is logged
and shown in the window's HUD (press H).
"""
import numpy as np

import noctiluca as nl

# Declarative parameters run on the GPU at no per-frame Python cost. Every one is listed,
# with unit, range, default and source, in `noctiluca.PARAMETERS`.
pattern = nl.Pattern(
    "my pattern",
    threshold=0.1,        # Pa of shear stress that makes a particle flash
    decay=0.1,            # s for a flash to fade (to 1/e)
    flash_cost=0.3,       # fraction of the light budget one full flash uses
    recovery=60.0,        # s for the budget to recover
    colour=nl.Ramp([(0.0, "#000010"), (1.0, "#40a0ff")]),  # by light level 0…1
)


# Optional: a per-frame hook. It sees the particles (by id) as NumPy arrays and writes
# `frame.color` (shape (N, 3), linear RGB, ≥ 0). It must finish within the scene's
# `hook_budget_ms` (20 ms by default) or it is interrupted and the last good pattern runs.
@pattern.on_frame
def hook(frame: nl.Frame) -> None:
    frame.color[:, 0] += 0.2 * frame.light  # a touch of red in the brightest flashes


# Optional: called for each touch (camera, prop) before the frame hook.
@pattern.on_touch
def touched(touch: nl.Touch) -> None:
    pass


# Optional: move on to another pattern after 60 s, blending over 5 s.
# pattern.then("beautiful.py", after=60.0, blend=5.0)
_ = np  # (numpy is there for your hooks)
