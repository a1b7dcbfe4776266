//! The luminescence model of one particle (docs/glow.md), on the CPU; `shaders/glow.wgsl`
//! is the same model line for line.
//!
//! A particle stands for many cells. Per particle:
//! - **stimulus** s, in multiples of the threshold: the shear stress τ = μ γ̇ over the
//!   threshold stress, or a touch (camera, prop) of given strength; the larger counts.
//! - **trigger**: when s ≥ 1, the refractory time has passed and no flash is pending, a
//!   flash of amplitude a = r(s)·B is scheduled after the latency, with the log-linear dose
//!   response r(s) = min(1, (1 + ln s)/(1 + ln s_sat)) (Latz et al. 2004: bioluminescence
//!   grows with the logarithm of the stress above threshold), B the light budget. The flash
//!   uses `flash_cost`·a of the budget (fatigue).
//! - **light**: two linear stages, excitation E and light L:
//!   dE/dt = −E/τd, dL/dt = (E − L)/τr, with the flash adding a to E when its latency ends.
//!   Integrated exactly over any dt (no stability limit):
//!   E(t) = E0 e^{−t/τd},
//!   L(t) = L0 e^{−t/τr} + E0 τd/(τd − τr) (e^{−t/τd} − e^{−t/τr})  (τd ≠ τr),
//!   L(t) = (L0 + E0 t/τr) e^{−t/τr}                                 (τd = τr).
//! - **budget** recovers as dB/dt = (1 − B)/τ_rec: B(t) = 1 − (1 − B0) e^{−t/τ_rec}.
//! - **output** level ℓ = L / peak (a full flash on a full budget peaks at ℓ = 1; peak from
//!   [`GlowParams::flash_peak`]), emission = ramp(ℓ)·ℓ·brightness·flicker + ambient·ramp(0).
//!
//! The state is kept per particle id, so the light travels with its particle through the
//! SPH solver's re-sorting.
use crate::params::{GlowParams, MAX_RAMP_STOPS};
use bytemuck::{Pod, Zeroable};
use glam::{Vec3, Vec4};

/// Most touches evaluated per frame (a uniform array on the GPU).
pub const MAX_TOUCHES: usize = 64;

/// One particle's state: `a` = (budget, excitation, light, time since trigger),
/// `b` = (pending amplitude, −, −, −).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct FlashState {
    pub a: Vec4,
    pub b: Vec4,
}

impl FlashState {
    /// A rested particle: full budget, dark, able to trigger.
    pub const RESTED: FlashState = FlashState {
        a: Vec4::new(1.0, 0.0, 0.0, 1.0e6),
        b: Vec4::ZERO,
    };
    pub fn budget(&self) -> f32 {
        self.a.x
    }
    pub fn excitation(&self) -> f32 {
        self.a.y
    }
    pub fn light(&self) -> f32 {
        self.a.z
    }
    pub fn since_trigger(&self) -> f32 {
        self.a.w
    }
    pub fn pending(&self) -> f32 {
        self.b.x
    }
}

/// A touch as the model sees it: particles within `radius` of `center` get stimulus
/// `strength` (× threshold). Where it came from is the glow plugin's business.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TouchSphere {
    pub center: Vec3,
    pub radius: f32,
    pub strength: f32,
}

/// The model's uniform block (`GlowUniform` in glow.wgsl): parameters in the form the
/// per-particle update uses.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct GlowUniform {
    /// μ/threshold (1/(s) · s → multiples of threshold per 1/s of shear rate),
    /// 1 + ln s_sat, latency, refractory.
    pub stim: Vec4,
    /// τr, τd, flash cost, τ_rec.
    pub light: Vec4,
    /// 1/peak, brightness, ambient, flicker.
    pub out: Vec4,
    /// flicker rate (Hz), time (s), dt (s), −.
    pub time: Vec4,
    /// particles, touches, flags (1: shear, 2: touch, 4: hook colours), −.
    pub counts: [u32; 4],
    /// The ramp at 8 evenly spaced levels (rgb).
    pub ramp: [Vec4; MAX_RAMP_STOPS],
}

pub const FLAG_SHEAR: u32 = 1;
pub const FLAG_TOUCH: u32 = 2;
pub const FLAG_HOOK_COLOURS: u32 = 4;

impl GlowUniform {
    pub fn new(p: &GlowParams, n: usize, touches: usize, time: f64, dt: f32) -> Self {
        // Resampled in place: a frame's uniform allocates nothing.
        let r = p
            .ramp
            .resampled_colours()
            .map(|c| Vec4::new(c[0], c[1], c[2], 0.0));
        let flags = ((p.shear as u32) * FLAG_SHEAR) | ((p.touch as u32) * FLAG_TOUCH);
        GlowUniform {
            stim: Vec4::new(
                p.viscosity / p.threshold,
                1.0 + p.saturation.ln(),
                p.latency,
                p.refractory,
            ),
            light: Vec4::new(p.rise, p.decay, p.flash_cost, p.recovery),
            out: Vec4::new(1.0 / p.flash_peak(), p.brightness, p.ambient, p.flicker),
            // Time wraps at a day so f32 keeps millisecond resolution in the flicker hash.
            time: Vec4::new(p.flicker_rate, (time % 86_400.0) as f32, dt, 0.0),
            counts: [n as u32, touches as u32, flags, 0],
            ramp: r,
        }
    }

    pub fn shear_on(&self) -> bool {
        self.counts[2] & FLAG_SHEAR != 0
    }

    pub fn touch_on(&self) -> bool {
        self.counts[2] & FLAG_TOUCH != 0
    }
}

/// Stimulus in multiples of the threshold: shear stress and the strongest touch.
pub fn stimulus(u: &GlowUniform, position: Vec3, shear_rate: f32, touches: &[TouchSphere]) -> f32 {
    let mut s = 0.0f32;
    if u.shear_on() {
        s = shear_rate * u.stim.x;
    }
    if u.touch_on() {
        for t in touches {
            if (position - t.center).length_squared() <= t.radius * t.radius {
                s = s.max(t.strength);
            }
        }
    }
    s
}

/// Advances the linear stages and the budget by `t` ≥ 0 seconds (exact).
fn relax(st: &mut FlashState, u: &GlowUniform, t: f32) {
    if t <= 0.0 {
        return;
    }
    let (tr, td) = (u.light.x, u.light.y);
    let (e0, l0) = (st.a.y, st.a.z);
    let ed = (-t / td).exp();
    let er = (-t / tr).exp();
    let l = if ((td - tr) / td).abs() < 1e-4 {
        (l0 + e0 * t / tr) * er
    } else {
        l0 * er + e0 * td / (td - tr) * (ed - er)
    };
    st.a.y = e0 * ed;
    st.a.z = l;
    st.a.x = 1.0 - (1.0 - st.a.x) * (-t / u.light.w).exp();
}

/// One frame of `u.time.z` seconds for one particle under stimulus `s`.
pub fn step(st: &mut FlashState, u: &GlowUniform, s: f32) {
    let dt = u.time.z;
    if dt <= 0.0 {
        return;
    }
    let (latency, refractory) = (u.stim.z, u.stim.w);
    if s >= 1.0 && st.a.w >= refractory && st.b.x <= 0.0 {
        let r = ((1.0 + s.ln()) / u.stim.y).clamp(0.0, 1.0);
        let a = r * st.a.x;
        st.a.x -= u.light.z * a;
        st.b.x = a;
        st.a.w = 0.0;
    }
    if st.b.x > 0.0 && latency - st.a.w <= dt {
        // The flash starts inside this frame: relax to that moment, excite, relax on.
        let t1 = (latency - st.a.w).max(0.0);
        relax(st, u, t1);
        st.a.y += st.b.x;
        st.b.x = 0.0;
        relax(st, u, dt - t1);
    } else {
        relax(st, u, dt);
    }
    st.a.w = (st.a.w + dt).min(1.0e6);
}

/// The light level ℓ (a full flash peaks at 1).
pub fn level(st: &FlashState, u: &GlowUniform) -> f32 {
    st.a.z * u.out.x
}

/// A hash in [0, 1) of a particle id and a time bucket (PCG-style integer mixing;
/// identical in glow.wgsl).
pub fn hash01(id: u32, bucket: u32) -> f32 {
    let mut x = id
        .wrapping_mul(747_796_405)
        .wrapping_add(bucket.wrapping_mul(2_891_336_453));
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    (x >> 8) as f32 / 16_777_216.0
}

/// The ramp colour at level `l` (piecewise linear over the 8 resampled stops).
pub fn ramp(u: &GlowUniform, l: f32) -> Vec3 {
    let x = l.clamp(0.0, 1.0) * (MAX_RAMP_STOPS - 1) as f32;
    let i = (x.floor() as usize).min(MAX_RAMP_STOPS - 2);
    let f = x - i as f32;
    u.ramp[i].truncate().lerp(u.ramp[i + 1].truncate(), f)
}

/// Emission (linear RGB) of particle `id` at level `l`.
pub fn emission(u: &GlowUniform, id: u32, l: f32) -> Vec3 {
    let bucket = (u.time.y * u.time.x).floor() as u32;
    let flicker = 1.0 + u.out.w * (2.0 * hash01(id, bucket) - 1.0);
    ramp(u, l) * (l * u.out.y * flicker) + ramp(u, 0.0) * u.out.z
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uniform(p: &GlowParams, dt: f32) -> GlowUniform {
        GlowUniform::new(p, 1, 0, 0.0, dt)
    }

    /// Runs one particle for `frames` frames of `dt` with stimulus `s(t)`; returns ℓ(t).
    fn run(p: &GlowParams, dt: f32, frames: usize, s: impl Fn(f32) -> f32) -> Vec<f32> {
        let u = uniform(p, dt);
        let mut st = FlashState::RESTED;
        (0..frames)
            .map(|k| {
                step(&mut st, &u, s(k as f32 * dt));
                level(&st, &u)
            })
            .collect()
    }

    #[test]
    fn below_threshold_nothing_happens() {
        let l = run(&GlowParams::default(), 1e-3, 500, |_| 0.99);
        assert!(l.iter().all(|&x| x == 0.0));
    }

    #[test]
    fn a_saturating_stimulus_flashes_to_one_after_the_latency_then_decays() {
        let p = GlowParams::default();
        let dt = 1e-4;
        let l = run(&p, dt, 20_000, |t| if t < 1e-3 { 100.0 } else { 0.0 });
        // Dark during the latency.
        let lat = (p.latency / dt) as usize;
        assert!(l[..lat - 1].iter().all(|&x| x == 0.0));
        let (k_peak, peak) = l
            .iter()
            .enumerate()
            .fold((0, 0.0f32), |a, (k, &x)| if x > a.1 { (k, x) } else { a });
        assert!((peak - 1.0).abs() < 1e-3, "peak {peak}");
        // Peak at latency + τdτr ln(τd/τr)/(τd−τr).
        let (r, d) = (p.rise, p.decay);
        let t_star = p.latency + d * r * (d / r).ln() / (d - r);
        assert!((k_peak as f32 * dt - t_star).abs() < 2.0 * dt, "{k_peak}");
        // Long after: decays with τd (ratio over one τd ≈ 1/e).
        let k1 = k_peak + (0.5 / dt) as usize;
        let k2 = k1 + (d / dt) as usize;
        assert!((l[k2] / l[k1] - (-1.0f32).exp()).abs() < 0.01);
    }

    #[test]
    fn the_response_is_log_linear_between_threshold_and_saturation() {
        let p = GlowParams::default();
        let peak = |s: f32| {
            run(&p, 1e-3, 400, |t| if t < 1e-3 { s } else { 0.0 })
                .into_iter()
                .fold(0.0, f32::max)
        };
        let (p1, p_sat) = (peak(1.0), peak(p.saturation));
        let expect = 1.0 / (1.0 + p.saturation.ln());
        assert!((p1 - expect).abs() < 0.01, "{p1} vs {expect}");
        assert!((p_sat - 1.0).abs() < 0.01);
        let mid = peak(p.saturation.sqrt());
        assert!((mid - (1.0 + 0.5 * p.saturation.ln()) * expect).abs() < 0.01);
        assert!((peak(1e6) - 1.0).abs() < 0.01, "saturates");
    }

    #[test]
    fn repeated_flashes_deplete_the_budget_and_it_recovers() {
        let p = GlowParams::default();
        let u = uniform(&p, 1e-2);
        let mut st = FlashState::RESTED;
        // Constant strong stimulus: a flash every refractory period, each dimmer.
        let mut peaks = Vec::new();
        let mut cur = 0.0f32;
        for k in 0..300 {
            step(&mut st, &u, 100.0);
            let l = level(&st, &u);
            // Triggered in this frame: the clock restarted at 0 and ran one frame.
            if st.since_trigger() <= 1e-2 + 1e-6 && k > 0 {
                peaks.push(cur);
                cur = 0.0;
            }
            cur = cur.max(l);
        }
        assert!(peaks.len() > 10);
        assert!(peaks.windows(2).skip(1).all(|w| w[1] < w[0]), "{peaks:?}");
        let b = st.budget();
        assert!(b < 0.05, "budget {b}");
        // Rest for one recovery time constant: 1 − (1 − b)/e.
        let rest = GlowUniform::new(&p, 1, 0, 0.0, p.recovery);
        step(&mut st, &rest, 0.0);
        let expect = 1.0 - (1.0 - b) * (-1.0f32).exp();
        assert!((st.budget() - expect).abs() < 1e-4);
    }

    #[test]
    fn exact_integration_does_not_depend_on_the_frame_length() {
        let p = GlowParams {
            latency: 0.0,
            ..GlowParams::default()
        };
        // One flash, then free relaxation sampled at 0.5 s with dt 1 ms and with dt 0.5 s.
        let fine = run(&p, 1e-3, 500, |t| if t < 1e-3 { 50.0 } else { 0.0 });
        let u = uniform(&p, 1e-3);
        let mut st = FlashState::RESTED;
        step(&mut st, &u, 50.0);
        let coarse = GlowUniform::new(&p, 1, 0, 0.0, 0.499);
        step(&mut st, &coarse, 0.0);
        let l = level(&st, &u);
        assert!((l - fine[499]).abs() < 1e-4 * fine.iter().fold(0.0f32, |a, &b| a.max(b)));
    }

    #[test]
    fn extreme_frames_and_equal_time_constants_stay_finite() {
        for (rise, decay) in [(0.1, 0.1), (1e-4, 60.0), (10.0, 1e-4)] {
            let p = GlowParams {
                rise,
                decay,
                ..GlowParams::default()
            };
            for dt in [1e-7, 1e-3, 1.0, 1e4] {
                let l = run(&p, dt, 50, |_| 1e30);
                // Flashes that overlap add up (a frame longer than the refractory time
                // triggers every frame), bounded by the budget they spend.
                assert!(
                    l.iter().all(|x| x.is_finite() && *x >= 0.0 && *x <= 10.0),
                    "{rise} {decay} {dt} {l:?}"
                );
            }
        }
        let mut st = FlashState::RESTED;
        let u = uniform(&GlowParams::default(), 1e-2);
        step(&mut st, &u, f32::NAN);
        step(&mut st, &u, f32::INFINITY);
        assert!(st.a.is_finite() && st.b.is_finite(), "{st:?}");
    }

    #[test]
    fn shear_and_touch_stimuli_follow_the_switches() {
        let mut p = GlowParams::default();
        let touch = [TouchSphere {
            center: Vec3::ZERO,
            radius: 0.1,
            strength: 3.0,
        }];
        let u = uniform(&p, 0.01);
        // τ = μ γ̇: γ̇ = 200/s → 0.2 Pa = 2 × threshold.
        assert!((stimulus(&u, Vec3::ONE, 200.0, &touch) - 2.0).abs() < 1e-5);
        assert_eq!(stimulus(&u, Vec3::splat(0.05), 200.0, &touch), 3.0);
        p.shear = false;
        let u = uniform(&p, 0.01);
        assert_eq!(stimulus(&u, Vec3::ONE, 200.0, &touch), 0.0);
        p.touch = false;
        let u = uniform(&p, 0.01);
        assert_eq!(stimulus(&u, Vec3::ZERO, 200.0, &touch), 0.0);
    }

    #[test]
    fn flicker_modulates_within_its_fraction_and_the_ramp_interpolates() {
        let p = GlowParams {
            flicker: 0.3,
            ramp: crate::params::Ramp::new(vec![(0.0, [0.0; 3]), (1.0, [1.0; 3])]).unwrap(),
            ..GlowParams::default()
        };
        let u = GlowUniform::new(&p, 1, 0, 12.34, 0.01);
        assert!((ramp(&u, 0.5) - Vec3::splat(0.5)).length() < 1e-6);
        let e: Vec<f32> = (0..1000).map(|id| emission(&u, id, 1.0).x).collect();
        let (lo, hi) = e
            .iter()
            .fold((9.0f32, 0.0f32), |a, &x| (a.0.min(x), a.1.max(x)));
        assert!(
            lo >= 0.7 - 1e-6 && hi <= 1.3 + 1e-6 && hi - lo > 0.5,
            "{lo} {hi}"
        );
    }
}
