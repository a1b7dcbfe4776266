"""Beautiful: the organism as it is.

Sharp blue flashes where the water is stirred, fading in a quarter of a second and
whitening at their brightest; cells tire under repeated stirring and recover in half a
minute. Declarative only: it runs entirely on the GPU, with no Python per frame.
"""
import noctiluca as nl

pattern = nl.Pattern(
    "beautiful",
    threshold=0.02,      # Pa: sensitive, the lower end of the range in Latz et al. 2004
    saturation=8.0,
    latency=0.015,       # s
    rise=0.01,           # s
    decay=0.25,          # s
    refractory=0.1,      # s
    flash_cost=0.25,
    recovery=30.0,       # s
    flicker=0.05,
    brightness=1.2,
    colour=nl.Ramp([
        (0.0, "#00081c"),
        (0.5, "#0a50ff"),
        (1.0, "#b8e4ff"),
    ]),
)
