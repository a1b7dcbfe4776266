"""The shipped patterns and the pattern API, tested without the engine (the wheel)."""
from pathlib import Path

import numpy as np
import pytest

import noctiluca as nl

PRESETS = ["beautiful", "mystical", "fantastic"]


def synthetic(n: int = 500, seed: int = 0, time: float = 1.0) -> nl.Frame:
    rng = np.random.default_rng(seed)
    return nl.Frame(
        n,
        time=time,
        position=rng.uniform(0.0, 0.5, (n, 3)),
        velocity=rng.normal(0.0, 0.3, (n, 3)),
        light=rng.uniform(0.0, 1.0, n),
    )


@pytest.mark.parametrize("name", PRESETS + ["template"])
def test_every_shipped_pattern_loads_and_its_hooks_write_valid_colours(patterns_dir: Path, name: str) -> None:
    p = nl.load(patterns_dir / f"{name}.py")
    assert isinstance(p, nl.Pattern)
    frame = synthetic()
    frame.color = np.tile(frame.light[:, None], (1, 3)) * 0.5
    p.run_frame(frame)
    c = np.asarray(frame.color)
    assert c.shape == (500, 3)
    assert np.isfinite(c).all() and (c >= 0).all()


def test_the_presets_differ(patterns_dir: Path) -> None:
    ps = {n: nl.load(patterns_dir / f"{n}.py") for n in PRESETS}
    assert ps["mystical"].decay > 4 * ps["beautiful"].decay
    bright = {n: p.colour.sample(1.0) for n, p in ps.items()}
    assert len({tuple(round(x, 3) for x in c) for c in bright.values()}) == 3, bright
    assert "on_frame" not in repr(ps["beautiful"]), "beautiful is declarative only"


def test_mystical_breathes_with_height_and_time(patterns_dir: Path) -> None:
    p = nl.load(patterns_dir / "mystical.py")
    p.flicker = 0.0
    f = nl.Frame(2, time=0.0, position=[[0, 0.05, 0], [0, 0.15, 0]], light=[1, 1])
    p.run_frame(f)
    c = np.asarray(f.color)
    # The same declarative colour, scaled by the wave: 1.0 at 5 cm, 0.3 at 15 cm.
    assert c[0].sum() > 0 and np.allclose(c[1], c[0] * 0.3 / 1.0, rtol=1e-4), c


def test_run_frame_starts_from_the_patterns_declarative_colours(patterns_dir: Path) -> None:
    # Without a hook the frame shows exactly what the tank would: ramp(l)·l·brightness
    # + ambient·ramp(0), here a solid red ramp.
    p = nl.Pattern("red", colour=(1.0, 0.0, 0.0), brightness=2.0, ambient=0.1, flicker=0.0)
    f = nl.Frame(3, light=[0.0, 0.5, 1.0])
    p.run_frame(f)
    np.testing.assert_allclose(
        np.asarray(f.color), [[0.1, 0, 0], [1.1, 0, 0], [2.1, 0, 0]], rtol=1e-5, atol=1e-6
    )
    # A shipped preset is not black offline.
    b = nl.load(patterns_dir / "beautiful.py")
    f = synthetic()
    b.run_frame(f)
    assert np.asarray(f.color).max() > 0.05


def test_an_endless_hook_is_interrupted_offline_as_in_the_engine() -> None:
    import time

    p = nl.Pattern("spin")

    @p.on_frame
    def spin(frame: nl.Frame) -> None:
        while True:
            pass

    f = nl.Frame(10, light=np.full(10, 0.5))
    t0 = time.monotonic()
    with pytest.raises(TimeoutError, match="overran its budget of 100 ms") as e:
        p.run_frame(f, budget_ms=100)
    waited = time.monotonic() - t0
    assert 0.1 <= waited < 2.0, waited
    assert isinstance(e.value.__cause__, TimeoutError)
    # The interrupt never reaches later code: a quick hook then runs normally.
    @p.on_frame
    def quick(frame: nl.Frame) -> None:
        frame.color[:] = 0.5

    p.run_frame(f)
    time.sleep(0.2)
    assert (np.asarray(f.color) == 0.5).all()
    with pytest.raises(ValueError, match="budget_ms"):
        p.run_frame(f, budget_ms=0)


def test_fantastic_colours_follow_the_flow_direction(patterns_dir: Path) -> None:
    p = nl.load(patterns_dir / "fantastic.py")
    f = nl.Frame(2, velocity=[[1, 0, 0], [0, 0, -1]], light=[1, 1])
    p.run_frame(f)
    c = np.asarray(f.color)
    assert c[0, 0] > c[0, 2] and c[1, 2] < c[1, 0]


def test_parameters_are_checked_with_their_name_and_range() -> None:
    with pytest.raises(ValueError, match=r"decay = -1.*\(s\)"):
        nl.Pattern(decay=-1)
    with pytest.raises(TypeError, match="Pattern.threshold: expected a number"):
        nl.Pattern(threshold="high")
    with pytest.raises(AttributeError, match="glitter"):
        nl.Pattern(glitter=1)
    p = nl.Pattern("x")
    with pytest.raises(ValueError):
        p.flash_cost = 2.0
    assert p.flash_cost == nl.PARAMETERS["flash_cost"][3], "a refused value changes nothing"
    p.decay = 0.5
    assert p.decay == 0.5
    assert set(p.parameters) >= set(nl.PARAMETERS)


def test_the_parameter_table_documents_units_and_sources() -> None:
    unit, lo, hi, default, doc = nl.PARAMETERS["threshold"]
    assert unit == "Pa" and lo < default < hi and "Latz" in doc


def test_ramps_take_hex_and_linear_colours() -> None:
    r = nl.Ramp([(1.0, (1.0, 1.0, 1.0)), (0.0, "#000000")])
    assert r.sample(0.5) == pytest.approx((0.5, 0.5, 0.5))
    with pytest.raises(ValueError, match="outside"):
        nl.Ramp([(1.5, "#ffffff")])
    with pytest.raises(ValueError, match="rrggbb"):
        nl.Ramp([(0.0, "teal")])
    p = nl.Pattern(colour="#ffffff")
    assert p.colour.sample(0.3) == pytest.approx((1.0, 1.0, 1.0))


def test_a_wrong_colour_shape_is_refused_naming_the_shapes() -> None:
    f = nl.Frame(10)
    with pytest.raises(ValueError, match=r"expected shape \(10, 3\), got \(9, 3\)"):
        f.color = np.zeros((9, 3))
    p = nl.Pattern()

    @p.on_frame
    def hook(frame: nl.Frame) -> None:
        frame.color[:] = np.nan

    with pytest.raises(ValueError, match="not finite"):
        p.run_frame(nl.Frame(3))


def test_state_arrays_are_read_only() -> None:
    f = synthetic(4)
    with pytest.raises(ValueError):
        f.position[0, 0] = 1.0
    f.color[0, 0] = 2.0  # colours are the hook's to write
    assert f.color[0, 0] == 2.0


def test_a_transition_accepts_a_pattern_or_a_path() -> None:
    a = nl.Pattern("a")
    a.then("b.py", after=10.0, blend=2.0)
    a.then(nl.Pattern("b"), after=0.0)
    with pytest.raises(ValueError, match="after"):
        a.then("b.py", after=-1.0)
    with pytest.raises(TypeError):
        a.then(42, after=1.0)


def test_touch_events_carry_their_source() -> None:
    t = nl.Touch((0.1, 0.2, 0.3), radius=0.04, strength=3.0, source="camera")
    assert t.position == pytest.approx((0.1, 0.2, 0.3)) and t.source == "camera"


def test_load_reports_a_file_without_a_pattern(tmp_path: Path) -> None:
    f = tmp_path / "empty.py"
    f.write_text("x = 1\n")
    with pytest.raises(AttributeError, match="defines no `pattern`"):
        nl.load(f)


def test_loads_leave_no_module_behind_and_their_hooks_still_run(tmp_path: Path) -> None:
    """A running installation reloads its pattern at every edit: each load's module lives
    as long as its pattern, not in sys.modules for good; the hooks keep their globals."""
    import gc
    import sys

    f = tmp_path / "p.py"
    f.write_text(
        "import sys, weakref\nimport noctiluca as nl\n"
        "class Marker:\n    pass\nMARK = Marker()\nsys._noctiluca_marks.append(weakref.ref(MARK))\n"
        "SCALE = 0.5\npattern = nl.Pattern('p', colour='#ffffff')\n"
        "@pattern.on_frame\ndef paint(frame):\n    frame.color = frame.color * 0.0 + SCALE\n"
    )
    sys._noctiluca_marks = []
    before = {k for k in sys.modules if k.startswith("noctiluca_pattern_")}
    for _ in range(20):
        p = nl.load(f)
    assert {k for k in sys.modules if k.startswith("noctiluca_pattern_")} == before
    gc.collect()
    alive = sum(r() is not None for r in sys._noctiluca_marks)
    assert alive == 1, f"{alive} of 20 loaded modules are still alive"
    # The last one's hook still finds its module's globals.
    frame = synthetic()
    p.run_frame(frame)
    assert np.allclose(np.asarray(frame.color), 0.5)
