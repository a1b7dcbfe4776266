"""Glow patterns for the Noctiluca installation (type stubs for editors).

A pattern file sets ``pattern = noctiluca.Pattern(...)`` at module level.
"""
from os import PathLike
from typing import Callable, Sequence, TypeVar, Union

import numpy as np
import numpy.typing as npt

__version__: str

#: ``{name: (unit, min, max, default, doc)}`` for every numeric parameter.
PARAMETERS: dict[str, tuple[str, float, float, float, str]]

Colour = Union[str, tuple[float, float, float]]
"""``"#rrggbb"`` (sRGB) or three linear floats."""

_F = TypeVar("_F", bound=Callable[..., None])

class Ramp:
    """A colour ramp over the light level 0…1 (at most 8 stops)."""

    def __init__(self, stops: Sequence[tuple[float, Colour]]) -> None: ...
    @staticmethod
    def noctiluca() -> Ramp:
        """The default: Noctiluca's blue (emission peak 472–475 nm)."""
    def sample(self, t: float) -> tuple[float, float, float]: ...
    @property
    def stops(self) -> list[tuple[float, tuple[float, float, float]]]: ...

class Frame:
    """One frame's particles, indexed by particle id (stable over a run)."""

    time: float
    """Simulation time, s."""
    dt: float
    """Length of this frame, s."""
    count: int
    position: npt.NDArray[np.float32]
    """(N, 3) metres, read-only."""
    velocity: npt.NDArray[np.float32]
    """(N, 3) m/s, read-only."""
    light: npt.NDArray[np.float32]
    """(N,) light level of the declarative model (a full flash peaks at 1), read-only."""
    budget: npt.NDArray[np.float32]
    """(N,) remaining light budget 0…1, read-only."""
    color: npt.NDArray[np.float32]
    """(N, 3) linear RGB emission, ≥ 0; starts as the pattern's declarative result (in the
    engine and in ``Pattern.run_frame``; a bare ``Frame(...)`` starts black). Write it."""

    def __init__(
        self,
        count: int,
        *,
        time: float = 0.0,
        dt: float = 1.0 / 60.0,
        position: npt.ArrayLike | None = None,
        velocity: npt.ArrayLike | None = None,
        light: npt.ArrayLike | None = None,
        budget: npt.ArrayLike | None = None,
    ) -> None: ...

class Touch:
    """A touch of the water by the camera, a prop or a script."""

    position: tuple[float, float, float]
    radius: float
    strength: float
    """Stimulus, in multiples of the threshold."""
    source: str
    """``"camera"``, ``"prop"`` or ``"script"``."""
    time: float

    def __init__(
        self,
        position: tuple[float, float, float],
        *,
        radius: float = 0.05,
        strength: float = 1.0,
        source: str = "script",
        time: float = 0.0,
    ) -> None: ...

class Pattern:
    """Declarative glow parameters (run on the GPU) and optional hooks."""

    name: str
    threshold: float
    """Pa of shear stress that triggers a flash."""
    saturation: float
    """Stimulus (× threshold) at which a flash is full."""
    viscosity: float
    """Pa·s turning the shear rate into stress."""
    latency: float
    """s from stimulus to light."""
    rise: float
    """s, rise time constant of a flash."""
    decay: float
    """s, decay time constant of a flash."""
    refractory: float
    """s after a trigger before the next."""
    flash_cost: float
    """Fraction of the budget a full flash uses."""
    recovery: float
    """s, recovery time constant of the budget."""
    flicker: float
    """Fraction of random per-particle modulation."""
    flicker_rate: float
    """Hz."""
    brightness: float
    ambient: float
    colour: Ramp
    color: Ramp
    shear: bool
    """Whether the flow's shear stimulates."""
    touch: bool
    """Whether touches (camera, props) stimulate."""

    def __init__(
        self,
        name: str = "",
        *,
        threshold: float = ...,
        saturation: float = ...,
        viscosity: float = ...,
        latency: float = ...,
        rise: float = ...,
        decay: float = ...,
        refractory: float = ...,
        flash_cost: float = ...,
        recovery: float = ...,
        flicker: float = ...,
        flicker_rate: float = ...,
        brightness: float = ...,
        ambient: float = ...,
        colour: Ramp | Colour | Sequence[tuple[float, Colour]] = ...,
        color: Ramp | Colour | Sequence[tuple[float, Colour]] = ...,
        shear: bool = True,
        touch: bool = True,
    ) -> None: ...
    def on_frame(self, hook: _F) -> _F:
        """Decorator: ``hook(frame: Frame) -> None`` runs every frame within the budget."""
    def on_touch(self, hook: _F) -> _F:
        """Decorator: ``hook(touch: Touch) -> None`` runs for each touch."""
    def then(self, target: Pattern | str, *, after: float, blend: float = 2.0) -> None:
        """After ``after`` s move to ``target`` (a Pattern, or a file relative to this
        one), blending the parameters over ``blend`` s."""
    def run_frame(self, frame: Frame, *, budget_ms: float = 20.0) -> None:
        """Runs the pattern on ``frame`` as the engine does: ``frame.color`` is set to the
        declarative colours for ``frame.light``, then the frame hook runs under
        ``budget_ms`` (the scene's ``glow.hook_budget_ms``) and ``frame.color`` is checked.
        A hook that overruns is interrupted and raises ``TimeoutError``."""
    @property
    def parameters(self) -> dict[str, float | bool]: ...

def load(path: str | PathLike[str]) -> Pattern:
    """The pattern a file defines, loaded as the engine loads it."""
