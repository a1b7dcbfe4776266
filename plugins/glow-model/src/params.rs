//! The declarative glow vocabulary: what a pattern sets and what the GPU evaluates for it.
//!
//! One table ([`PARAMS`]) names every parameter with its unit, range and default, so the
//! Python API, the scene's `[glow]` section and the error messages all say the same thing.
//! The defaults follow the organism (docs/glow.md); each line cites its source.

/// Largest number of colour-ramp stops (they go to the GPU in a fixed-size uniform).
pub const MAX_RAMP_STOPS: usize = 8;

/// A colour ramp over the light level 0…1: stops `(level, linear RGB)`, sorted by level.
#[derive(Clone, Debug, PartialEq)]
pub struct Ramp {
    stops: Vec<(f32, [f32; 3])>,
}

impl Ramp {
    /// Validates and sorts `stops`: 1…8 stops, levels in [0, 1], channels in [0, 64].
    pub fn new(mut stops: Vec<(f32, [f32; 3])>) -> Result<Self, String> {
        if stops.is_empty() || stops.len() > MAX_RAMP_STOPS {
            return Err(format!(
                "a ramp needs 1 to {MAX_RAMP_STOPS} stops, got {}",
                stops.len()
            ));
        }
        for (i, (t, c)) in stops.iter().enumerate() {
            if !(0.0..=1.0).contains(t) {
                return Err(format!("stop {i}: level {t} is outside [0, 1]"));
            }
            if c.iter()
                .any(|x| !x.is_finite() || !(0.0..=64.0).contains(x))
            {
                return Err(format!(
                    "stop {i}: colour {c:?} needs channels in [0, 64] (linear RGB)"
                ));
            }
        }
        stops.sort_by(|a, b| a.0.total_cmp(&b.0));
        Ok(Ramp { stops })
    }

    /// One colour everywhere.
    pub fn solid(rgb: [f32; 3]) -> Self {
        Ramp {
            stops: vec![(0.0, rgb)],
        }
    }

    pub fn stops(&self) -> &[(f32, [f32; 3])] {
        &self.stops
    }

    /// Piecewise-linear colour at level `t` (clamped at the end stops).
    pub fn sample(&self, t: f32) -> [f32; 3] {
        let s = &self.stops;
        if t <= s[0].0 {
            return s[0].1;
        }
        for w in s.windows(2) {
            let ((t0, c0), (t1, c1)) = (w[0], w[1]);
            if t <= t1 {
                let f = if t1 > t0 { (t - t0) / (t1 - t0) } else { 1.0 };
                return std::array::from_fn(|k| c0[k] + (c1[k] - c0[k]) * f);
            }
        }
        s[s.len() - 1].1
    }

    /// The colours at 8 evenly spaced levels (0, 1/7, …, 1), without allocating: the
    /// form the GPU evaluates.
    pub fn resampled_colours(&self) -> [[f32; 3]; MAX_RAMP_STOPS] {
        let n = MAX_RAMP_STOPS;
        std::array::from_fn(|i| self.sample(i as f32 / (n - 1) as f32))
    }

    /// The ramp resampled at 8 evenly spaced levels: the form two ramps blend in (a
    /// transition between patterns).
    pub fn resampled(&self) -> Ramp {
        let n = MAX_RAMP_STOPS;
        Ramp {
            stops: self
                .resampled_colours()
                .into_iter()
                .enumerate()
                .map(|(i, c)| (i as f32 / (n - 1) as f32, c))
                .collect(),
        }
    }
}

/// Noctiluca's emission peaks at 472–475 nm (docs/glow.md): a saturated blue, whitening
/// towards the brightest flashes. Linear RGB.
pub fn noctiluca_blue() -> Ramp {
    Ramp::new(vec![
        (0.0, [0.0, 0.05, 0.25]),
        (0.6, [0.05, 0.45, 1.0]),
        (1.0, [0.55, 0.85, 1.0]),
    ])
    .expect("valid default ramp")
}

/// The declarative glow model's parameters (all SI; see [`PARAMS`] for units and sources).
#[derive(Clone, Debug, PartialEq)]
pub struct GlowParams {
    pub threshold: f32,
    pub saturation: f32,
    pub viscosity: f32,
    pub latency: f32,
    pub rise: f32,
    pub decay: f32,
    pub refractory: f32,
    pub flash_cost: f32,
    pub recovery: f32,
    pub flicker: f32,
    pub flicker_rate: f32,
    pub brightness: f32,
    pub ambient: f32,
    pub shear: bool,
    pub touch: bool,
    pub ramp: Ramp,
}

/// One numeric parameter: name, unit, allowed range, default, meaning and source.
pub struct ParamSpec {
    pub name: &'static str,
    pub unit: &'static str,
    pub min: f32,
    pub max: f32,
    /// Whether `min` itself is allowed.
    pub min_inclusive: bool,
    pub default: f32,
    pub doc: &'static str,
    get: fn(&GlowParams) -> f32,
    set: fn(&mut GlowParams, f32),
}

macro_rules! param {
    ($name:ident, $unit:expr, $min:expr, $incl:expr, $max:expr, $default:expr, $doc:expr) => {
        ParamSpec {
            name: stringify!($name),
            unit: $unit,
            min: $min,
            min_inclusive: $incl,
            max: $max,
            default: $default,
            doc: $doc,
            get: |p| p.$name,
            set: |p, v| p.$name = v,
        }
    };
}

/// Every numeric parameter. Defaults are order-of-magnitude values for the organism;
/// artists tune them (the point of the Python API).
pub const PARAMS: &[ParamSpec] = &[
    param!(
        threshold,
        "Pa",
        0.0,
        false,
        1e4,
        0.1,
        "shear stress that triggers a flash (dinoflagellates: roughly 0.02–0.3 Pa, Latz et al. 2004, J. Plankton Res. 26:1529; docs/glow.md)"
    ),
    param!(
        saturation,
        "× threshold",
        1.0,
        false,
        1e4,
        10.0,
        "stimulus (as a multiple of the threshold) at which the flash is full; the response grows with the logarithm of the stimulus in between (Latz et al. 2004: log-linear dose response)"
    ),
    param!(
        viscosity,
        "Pa·s",
        0.0,
        false,
        10.0,
        1.0e-3,
        "dynamic viscosity that turns the water's shear rate into stress, τ = μ γ̇ (sea water at 20 °C: 1.08e-3)"
    ),
    param!(
        latency,
        "s",
        0.0,
        true,
        10.0,
        0.015,
        "delay from stimulus to light (Noctiluca: the flash follows the action potential by milliseconds, Eckert 1965, Science 147:1140; 10–20 ms from mechanical stimulus)"
    ),
    param!(
        rise,
        "s",
        1e-4,
        true,
        10.0,
        0.01,
        "rise time constant of a flash (tens of ms to the peak, Eckert 1965)"
    ),
    param!(
        decay,
        "s",
        1e-4,
        true,
        60.0,
        0.1,
        "decay time constant of a flash (a Noctiluca flash lasts about 0.1 s, Eckert 1965)"
    ),
    param!(
        refractory,
        "s",
        0.0,
        true,
        60.0,
        0.05,
        "time after a trigger during which the cell cannot trigger again"
    ),
    param!(
        flash_cost,
        "fraction",
        0.0,
        true,
        1.0,
        0.3,
        "fraction of the remaining light budget one full flash uses (fatigue under repeated stimulation)"
    ),
    param!(
        recovery,
        "s",
        1e-3,
        true,
        1e6,
        60.0,
        "time constant over which the light budget recovers (minutes for dinoflagellates)"
    ),
    param!(
        flicker,
        "fraction",
        0.0,
        true,
        1.0,
        0.0,
        "random per-particle modulation of the light"
    ),
    param!(
        flicker_rate,
        "Hz",
        0.0,
        true,
        1000.0,
        8.0,
        "how often the flicker changes"
    ),
    param!(
        brightness,
        "",
        0.0,
        true,
        1e4,
        1.0,
        "emission of a full flash, before the renderer's exposure"
    ),
    param!(
        ambient,
        "",
        0.0,
        true,
        1e4,
        0.0,
        "light every particle gives even at rest (the faint glow of still water)"
    ),
];

impl Default for GlowParams {
    fn default() -> Self {
        let mut p = GlowParams {
            threshold: 0.0,
            saturation: 0.0,
            viscosity: 0.0,
            latency: 0.0,
            rise: 0.0,
            decay: 0.0,
            refractory: 0.0,
            flash_cost: 0.0,
            recovery: 0.0,
            flicker: 0.0,
            flicker_rate: 0.0,
            brightness: 0.0,
            ambient: 0.0,
            shear: true,
            touch: true,
            ramp: noctiluca_blue(),
        };
        for s in PARAMS {
            (s.set)(&mut p, s.default);
        }
        p
    }
}

impl ParamSpec {
    pub fn find(name: &str) -> Option<&'static ParamSpec> {
        PARAMS.iter().find(|s| s.name == name)
    }

    pub fn get(&self, p: &GlowParams) -> f32 {
        (self.get)(p)
    }

    /// Sets the value after checking it; the error names the parameter, value and range.
    pub fn set(&self, p: &mut GlowParams, v: f64) -> Result<(), String> {
        let ok_min = if self.min_inclusive {
            v >= self.min as f64
        } else {
            v > self.min as f64
        };
        if !v.is_finite() || !ok_min || v > self.max as f64 {
            return Err(format!(
                "{} = {v}: must be {} {} and ≤ {}{}",
                self.name,
                if self.min_inclusive { "≥" } else { ">" },
                self.min,
                self.max,
                if self.unit.is_empty() {
                    String::new()
                } else {
                    format!(" ({})", self.unit)
                }
            ));
        }
        (self.set)(p, v as f32);
        Ok(())
    }
}

impl GlowParams {
    /// `a` blended towards `b` by `t` in [0, 1] (a transition between patterns): numbers
    /// linearly, ramps stop by stop after resampling, switches at the midpoint.
    pub fn blend(a: &GlowParams, b: &GlowParams, t: f32) -> GlowParams {
        let t = t.clamp(0.0, 1.0);
        let mut out = if t < 0.5 { a.clone() } else { b.clone() };
        for s in PARAMS {
            let v = s.get(a) + (s.get(b) - s.get(a)) * t;
            (s.set)(&mut out, v);
        }
        let (ra, rb) = (a.ramp.resampled(), b.ramp.resampled());
        out.ramp = Ramp {
            stops: ra
                .stops
                .iter()
                .zip(&rb.stops)
                .map(|(x, y)| (x.0, std::array::from_fn(|k| x.1[k] + (y.1[k] - x.1[k]) * t)))
                .collect(),
        };
        out
    }

    /// Peak of a flash of amplitude 1: the light ODE's impulse response
    /// τd/(τd−τr)·(e^{−t/τd} − e^{−t/τr}) peaks at t* = τd τr ln(τd/τr)/(τd − τr)
    /// (τd = τr: at t* = τ, value 1/e). The GPU divides by it so a full flash peaks at 1.
    pub fn flash_peak(&self) -> f32 {
        let (r, d) = (self.rise as f64, self.decay as f64);
        let peak = if ((d - r) / d).abs() < 1e-4 {
            (-1.0f64).exp()
        } else {
            let t = d * r * (d / r).ln() / (d - r);
            d / (d - r) * ((-t / d).exp() - (-t / r).exp())
        };
        peak as f32
    }
}

/// Parses a colour: `"#rrggbb"` (sRGB, converted to linear) or three linear floats.
pub fn parse_hex_colour(s: &str) -> Result<[f32; 3], String> {
    let h = s.strip_prefix('#').unwrap_or(s);
    if h.len() != 6 || !h.chars().all(|c| c.is_ascii_hexdigit()) {
        return Err(format!("colour {s:?}: expected \"#rrggbb\""));
    }
    let byte = |i: usize| u8::from_str_radix(&h[i..i + 2], 16).expect("hex digits");
    Ok([byte(0), byte(2), byte(4)].map(|b| srgb_to_linear(b as f32 / 255.0)))
}

/// The sRGB transfer function inverted (IEC 61966-2-1).
fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_come_from_the_table_and_are_in_range() {
        let p = GlowParams::default();
        for s in PARAMS {
            assert_eq!(s.get(&p), s.default, "{}", s.name);
            let mut q = p.clone();
            assert!(s.set(&mut q, s.default as f64).is_ok(), "{}", s.name);
        }
        assert_eq!(p.threshold, 0.1);
    }

    #[test]
    fn out_of_range_values_name_the_parameter_and_range() {
        let mut p = GlowParams::default();
        let e = ParamSpec::find("decay")
            .unwrap()
            .set(&mut p, -1.0)
            .unwrap_err();
        assert!(e.contains("decay = -1") && e.contains("(s)"), "{e}");
        let e = ParamSpec::find("threshold")
            .unwrap()
            .set(&mut p, f64::NAN)
            .unwrap_err();
        assert!(e.contains("threshold"), "{e}");
        assert_eq!(p, GlowParams::default(), "a refused value changes nothing");
    }

    #[test]
    fn flash_peak_is_the_maximum_of_the_impulse_response() {
        for (r, d) in [(0.01, 0.1), (0.05, 0.05), (0.1, 0.01), (0.02, 0.3)] {
            let p = GlowParams {
                rise: r,
                decay: d,
                ..GlowParams::default()
            };
            let (r, d) = (r as f64, d as f64);
            let f = |t: f64| {
                if (d - r).abs() < 1e-9 {
                    t / r * (-t / r).exp()
                } else {
                    d / (d - r) * ((-t / d).exp() - (-t / r).exp())
                }
            };
            let max = (1..200_000).map(|i| f(i as f64 * 1e-5)).fold(0.0, f64::max);
            assert!(((p.flash_peak() as f64) - max).abs() < 1e-4, "{r} {d}");
        }
    }

    #[test]
    fn ramps_sample_piecewise_linearly_and_blend() {
        let r = Ramp::new(vec![(1.0, [1.0, 1.0, 1.0]), (0.0, [0.0, 0.0, 0.0])]).unwrap();
        assert_eq!(r.sample(0.25), [0.25; 3]);
        assert_eq!(r.sample(2.0), [1.0; 3]);
        let a = GlowParams::default();
        let b = GlowParams {
            decay: 1.1,
            ramp: Ramp::solid([1.0, 0.0, 0.0]),
            ..GlowParams::default()
        };
        let m = GlowParams::blend(&a, &b, 0.5);
        assert!((m.decay - 0.6).abs() < 1e-6);
        let c = m.ramp.sample(1.0);
        let ca = a.ramp.sample(1.0);
        assert!((c[0] - (ca[0] + 1.0) / 2.0).abs() < 1e-6);
        assert!(Ramp::new(vec![]).is_err());
        assert!(Ramp::new(vec![(0.5, [f32::NAN, 0.0, 0.0])]).is_err());
    }

    #[test]
    fn hex_colours_are_linearised() {
        assert_eq!(parse_hex_colour("#ffffff").unwrap(), [1.0; 3]);
        let c = parse_hex_colour("#808080").unwrap()[0];
        assert!((c - 0.2159).abs() < 1e-3, "{c}");
        assert!(parse_hex_colour("blue").is_err());
    }
}
