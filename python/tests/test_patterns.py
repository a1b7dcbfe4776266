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
    f = nl.Frame(2, time=0.0, position=[[0, 0.05, 0], [0, 0.15, 0]], light=[1, 1])
    f.color[:] = 1.0
    p.run_frame(f)
    c = np.asarray(f.color)
    assert c[0, 0] > 0.9 and c[1, 0] < 0.4, c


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
