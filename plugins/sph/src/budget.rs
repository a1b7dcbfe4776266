//! The frame budget: the water keeps simulated time with the clock.
//!
//! In a window and with `--realtime` the engine's clock asks the water for the simulated
//! time that passed on the wall clock. A water that costs more wall time than that falls
//! behind, and the visitor's hand stirs water moving in slow motion. So the water watches
//! its own cost, wall seconds per simulated second, smoothed over frames, against its
//! share of the frame (`[water] realtime_share`, 0.6: the rest is for the glow, the sound
//! and the renderer). While the cost is over the share it gives up accuracy one rung at a
//! time on a ladder that never leaves the solver's stable limits:
//!
//! 1. the CFL number, halfway and then all the way to [`SphParams::max_stable_cfl`] (fewer
//!    substeps where the CFL condition sets the step);
//! 2. then PBF's iterations, one at a time down to [`MIN_PBF_ITERATIONS`], or DFSPH's
//!    tolerance, doubled up to [`MAX_TOLERANCE`] (1 %, beyond which the water bounces);
//! 3. then PBF's guard (`pbf_guard`): its substeps of twice the iterations. At 4
//!    iterations the water is stable without it (it was PBF's default until 2026-12-24);
//!    it gives the worst substeps' compression back (docs/sph.md, "PBF's guard"). At
//!    PBF's defaults, CFL 1, 4 iterations and the guard, this is the only rung.
//!
//! `dt_max` and the viscous, force and approach conditions stay as they are. When the cost
//! has been under half the share for [`RECOVER_FRAMES`] frames it climbs back one rung. At
//! the last rung and still over the share for [`WARN_FRAMES`] frames it warns once, saying
//! whether the water alone falls behind the clock or only leaves the rest of the frame too
//! little; simulated time then falls behind (the clock drops what it cannot cover). The
//! rung and what it gave up go to the HUD and `--stats` (plugin.rs `step_water`).
//!
//! The cost is the wall time of the water's own step. On the GPU backend that call only
//! records and submits, so there the cost is also the GPU's own time for the water, from
//! timestamps at the start and end of each frame's passes that come back with the frame's
//! report a frame late (`StepReport::gpu_seconds`; plugin.rs `water_seconds`), whichever is
//! larger. An adapter without timestamp queries leaves the recording's wall time alone.

use crate::params::{SolverKind, SphParams};

/// PBF keeps at least this many iterations, the fewest that stay stable at the default
/// approach condition ([`crate::params::PBF_APPROACH`], 0.9 spacings per substep). With 3
/// the accuracy report's head-on blobs gained 86 % kinetic energy at level 2 and 49 % at
/// level 3 (4 iterations: none; measured with even substeps and a spacing per substep); 3
/// iterations kept it only at half a spacing per substep, and
/// there `scenes/default.toml` takes 2.85 substeps a frame against 2.15 at 4 iterations,
/// the same 8.6 iterations a frame, so that rung would save nothing. (Before the approach
/// condition, 3 was the floor: the default scene over 3 s reached 6.8 m/s and 3.9 %
/// compression with 3, jets of 37 m/s and 7 % with 2.)
pub const MIN_PBF_ITERATIONS: u32 = 4;
/// DFSPH's loosest tolerance (`SphParams::stability_warnings` warns beyond it).
pub const MAX_TOLERANCE: f32 = 0.01;
/// Frames over the share before giving up a rung.
pub const OVER_FRAMES: u32 = 3;
/// Frames over the share at the last rung before the warning: a start-up or a splash
/// passes without one.
pub const WARN_FRAMES: u32 = 60;
/// Frames under half the share before taking a rung back.
pub const RECOVER_FRAMES: u32 = 120;

/// What the budget trades.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Accuracy {
    pub cfl: f32,
    pub pbf_iterations: u32,
    /// 0: the guard given up (or never asked for).
    pub pbf_guard: f32,
    pub density_tolerance: f32,
}

impl Accuracy {
    pub fn of(p: &SphParams) -> Self {
        Accuracy {
            cfl: p.cfl_factor,
            pbf_iterations: p.pbf_iterations,
            pbf_guard: p.pbf_guard,
            density_tolerance: p.density_tolerance,
        }
    }

    /// `p` with this accuracy.
    pub fn apply(&self, p: &mut SphParams) {
        p.cfl_factor = self.cfl;
        p.pbf_iterations = self.pbf_iterations;
        p.pbf_guard = self.pbf_guard;
        p.density_tolerance = self.density_tolerance;
    }
}

/// The rungs from the scene's own settings (first) to the cheapest stable ones (last).
pub fn ladder(p: &SphParams) -> Vec<Accuracy> {
    let mut rungs = vec![Accuracy::of(p)];
    let mut a = rungs[0];
    let max_cfl = SphParams::max_stable_cfl(p.solver);
    if a.cfl < max_cfl {
        a.cfl = 0.5 * (a.cfl + max_cfl);
        rungs.push(a);
        a.cfl = max_cfl;
        rungs.push(a);
    }
    match p.solver {
        SolverKind::Pbf => {
            while a.pbf_iterations > MIN_PBF_ITERATIONS {
                a.pbf_iterations -= 1;
                rungs.push(a);
            }
            if a.pbf_guard > 0.0 {
                a.pbf_guard = 0.0;
                rungs.push(a);
            }
        }
        SolverKind::Dfsph => {
            while a.density_tolerance < MAX_TOLERANCE {
                a.density_tolerance = (2.0 * a.density_tolerance).min(MAX_TOLERANCE);
                rungs.push(a);
            }
        }
        SolverKind::Mueller2003 | SolverKind::Wcsph => {}
    }
    rungs
}

/// The budget's state over the frames.
#[derive(Clone, Debug)]
pub struct FrameBudget {
    share: f32,
    rungs: Vec<Accuracy>,
    rung: usize,
    /// Smoothed wall seconds per simulated second of the water.
    cost: f32,
    over: u32,
    under: u32,
    warned: bool,
    /// What the warning suggests.
    cure: &'static str,
}

/// What one frame's observation changed.
#[derive(Clone, Debug, PartialEq)]
pub enum Change {
    /// Step with this accuracy from now on.
    Rung(Accuracy),
    /// The last rung is not cheap enough (said once).
    CannotKeepUp(String),
}

impl FrameBudget {
    /// A budget for water with `params` that may take `share` (0–1) of the wall time.
    pub fn new(params: &SphParams, share: f32) -> Self {
        FrameBudget {
            share,
            rungs: ladder(params),
            rung: 0,
            cost: 0.0,
            over: 0,
            under: 0,
            warned: false,
            cure: "fewer particles, a larger spacing or the GPU backend keep up",
        }
    }

    /// The same for water on the GPU backend, whose warning does not suggest it.
    pub fn on_the_gpu(self) -> Self {
        FrameBudget {
            cure: "fewer particles or a larger spacing keep up",
            ..self
        }
    }

    /// The water took `wall` seconds for `sim` simulated seconds this frame.
    pub fn observe(&mut self, wall: f32, sim: f32) -> Option<Change> {
        if !(sim > 0.0 && wall >= 0.0 && wall.is_finite()) {
            return None;
        }
        let c = wall / sim;
        self.cost = if self.cost == 0.0 {
            c
        } else {
            0.7 * self.cost + 0.3 * c
        };
        if self.cost > self.share {
            self.under = 0;
            self.over += 1;
            if self.rung + 1 < self.rungs.len() {
                if self.over < OVER_FRAMES {
                    return None;
                }
                self.over = 0;
                self.rung += 1;
                return Some(Change::Rung(self.rungs[self.rung]));
            }
            if self.over >= WARN_FRAMES && !self.warned {
                self.warned = true;
                let (at, cost, share, cure) = (self.describe(), self.cost, self.share, self.cure);
                return Some(Change::CannotKeepUp(if cost >= 1.0 {
                    format!(
                        "the water cannot keep up with the clock: at its cheapest stable settings ({at}) it takes {cost:.2} s per simulated second; simulated time falls behind ({cure})"
                    )
                } else {
                    format!(
                        "the water takes more than its share of the wall clock: at its cheapest stable settings ({at}) it takes {cost:.2} s per simulated second, over its share of {share:.2}; simulated time falls behind unless the rest of the frame fits in the other {:.2} ({cure})",
                        1.0 - cost
                    )
                }));
            }
        } else if self.cost < 0.5 * self.share && self.rung > 0 {
            self.over = 0;
            self.under += 1;
            if self.under >= RECOVER_FRAMES {
                self.under = 0;
                self.rung -= 1;
                return Some(Change::Rung(self.rungs[self.rung]));
            }
        } else {
            self.over = 0;
            self.under = 0;
        }
        None
    }

    /// 0 = the scene's settings.
    pub fn rung(&self) -> usize {
        self.rung
    }

    pub fn rungs(&self) -> &[Accuracy] {
        &self.rungs
    }

    /// Smoothed wall seconds per simulated second.
    pub fn cost(&self) -> f32 {
        self.cost
    }

    /// What the current rung gave up against the scene's settings, for the HUD.
    pub fn describe(&self) -> String {
        let (asked, now) = (self.rungs[0], self.rungs[self.rung]);
        let mut parts = Vec::new();
        if now.cfl != asked.cfl {
            parts.push(format!("CFL {:.2} (asked {:.2})", now.cfl, asked.cfl));
        }
        if now.pbf_iterations != asked.pbf_iterations {
            parts.push(format!(
                "{} iterations (asked {})",
                now.pbf_iterations, asked.pbf_iterations
            ));
        }
        if now.pbf_guard != asked.pbf_guard {
            parts.push(format!(
                "guard off (asked {:.1} %)",
                100.0 * asked.pbf_guard
            ));
        }
        if now.density_tolerance != asked.density_tolerance {
            parts.push(format!(
                "tolerance {:.2} % (asked {:.2} %)",
                100.0 * now.density_tolerance,
                100.0 * asked.density_tolerance
            ));
        }
        if parts.is_empty() {
            "the scene's settings".into()
        } else {
            parts.join(", ")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(solver: SolverKind) -> SphParams {
        SphParams::for_solver(solver)
    }

    #[test]
    fn every_rung_is_cheaper_and_within_the_stable_limits() {
        for solver in SolverKind::ALL {
            let p = params(solver);
            let rungs = ladder(&p);
            assert_eq!(rungs[0], Accuracy::of(&p));
            for w in rungs.windows(2) {
                let (a, b) = (w[0], w[1]);
                assert!(b.cfl >= a.cfl && b.pbf_iterations <= a.pbf_iterations);
                assert!(b.pbf_guard == a.pbf_guard || b.pbf_guard == 0.0);
                assert!(b.density_tolerance >= a.density_tolerance);
                assert_ne!(a, b, "{solver}: a rung that gives up nothing");
            }
            for r in &rungs {
                assert!(
                    r.cfl <= SphParams::max_stable_cfl(solver),
                    "{solver}: {r:?}"
                );
                assert!(r.pbf_iterations >= MIN_PBF_ITERATIONS.min(p.pbf_iterations));
                assert!(r.density_tolerance <= MAX_TOLERANCE.max(p.density_tolerance));
            }
        }
        // pbf (CFL 1, 4 iterations, the guard): the guard alone; asking 6: 6 → 5 → 4, then
        // the guard; unguarded at 4, nothing. dfsph: CFL 0.4 → 0.5 → 0.6, then 0.1 % → 0.2
        // → 0.4 → 0.8 → 1 %.
        let pbf = params(SolverKind::Pbf);
        let rungs = ladder(&pbf);
        assert_eq!(rungs.len(), 2);
        assert_eq!((rungs[1].pbf_iterations, rungs[1].pbf_guard), (4, 0.0));
        let six = SphParams {
            pbf_iterations: 6,
            ..pbf.clone()
        };
        let rungs = ladder(&six);
        assert_eq!(rungs.len(), 4);
        assert_eq!(rungs[2].pbf_iterations, MIN_PBF_ITERATIONS);
        assert_eq!(rungs[2].pbf_guard, pbf.pbf_guard);
        assert_eq!(rungs[3].pbf_guard, 0.0);
        let unguarded = SphParams {
            pbf_guard: 0.0,
            ..pbf
        };
        assert_eq!(ladder(&unguarded).len(), 1);
        assert_eq!(ladder(&params(SolverKind::Dfsph)).len(), 7);
    }

    #[test]
    fn an_expensive_water_climbs_down_the_ladder_then_warns_once() {
        let p = params(SolverKind::Dfsph);
        let mut b = FrameBudget::new(&p, 0.6);
        let mut changes = Vec::new();
        for _ in 0..100 {
            // 50 ms of water per 16.7 ms frame: 3 s per simulated second.
            if let Some(c) = b.observe(0.05, 1.0 / 60.0) {
                changes.push(c);
            }
        }
        let rungs = b.rungs().len();
        assert_eq!(b.rung(), rungs - 1);
        assert_eq!(changes.len(), rungs, "{changes:?}");
        assert!(
            matches!(changes.last(), Some(Change::CannotKeepUp(w)) if w.contains("cannot keep up with the clock")),
            "{changes:?}"
        );
        assert!(
            b.describe().contains("CFL 0.60 (asked 0.40)"),
            "{}",
            b.describe()
        );
    }

    #[test]
    fn a_water_over_its_share_but_under_the_clock_says_what_is_left_for_the_rest() {
        let p = params(SolverKind::Pbf);
        let mut b = FrameBudget::new(&p, 0.6);
        let mut warnings = Vec::new();
        for _ in 0..100 {
            // 14 ms of water per 16.7 ms frame: 0.84 s per simulated second.
            if let Some(Change::CannotKeepUp(w)) = b.observe(0.014, 1.0 / 60.0) {
                warnings.push(w);
            }
        }
        assert_eq!(warnings.len(), 1, "{warnings:?}");
        let w = &warnings[0];
        assert!(
            w.contains("more than its share") && w.contains("other 0.16"),
            "{w}"
        );
        assert!(!w.contains("cannot keep up"), "{w}");
    }

    #[test]
    fn on_the_gpu_the_warning_does_not_suggest_the_gpu_backend() {
        let p = params(SolverKind::Pbf);
        for (b, gpu) in [
            (FrameBudget::new(&p, 0.6), false),
            (FrameBudget::new(&p, 0.6).on_the_gpu(), true),
        ] {
            let mut b = b;
            let w: Vec<_> = (0..100)
                .filter_map(|_| match b.observe(0.05, 1.0 / 60.0) {
                    Some(Change::CannotKeepUp(w)) => Some(w),
                    _ => None,
                })
                .collect();
            assert_eq!(w.len(), 1, "{w:?}");
            assert!(w[0].contains("cannot keep up") && w[0].contains("fewer particles"));
            assert_eq!(w[0].contains("GPU backend"), !gpu, "{}", w[0]);
        }
    }

    #[test]
    fn a_start_up_over_the_share_passes_without_a_warning() {
        let p = params(SolverKind::Pbf);
        let mut b = FrameBudget::new(&p, 0.6);
        let warning = |c: Option<Change>| c.filter(|c| matches!(c, Change::CannotKeepUp(_)));
        // The first frames build the neighbour rows from nothing and catch up (giving up
        // the guard on the way).
        let mut warnings: Vec<_> = (0..10)
            .filter_map(|_| warning(b.observe(0.03, 1.0 / 60.0)))
            .collect();
        warnings.extend((0..300).filter_map(|_| warning(b.observe(0.005, 1.0 / 60.0))));
        assert!(warnings.is_empty(), "{warnings:?}");
        // Over the share for good: one warning, after WARN_FRAMES.
        let over: Vec<_> = (0..WARN_FRAMES + 10)
            .map(|_| warning(b.observe(0.03, 1.0 / 60.0)))
            .collect();
        let at: Vec<_> = (0..over.len()).filter(|&k| over[k].is_some()).collect();
        assert_eq!(at.len(), 1, "{over:?}");
        assert!(at[0] as u32 >= WARN_FRAMES - 1, "{at:?}");
    }

    #[test]
    fn a_cheap_water_keeps_the_scene_settings_and_recovers_after_a_hitch() {
        let p = params(SolverKind::Dfsph);
        let mut b = FrameBudget::new(&p, 0.6);
        for _ in 0..200 {
            assert_eq!(b.observe(0.002, 1.0 / 60.0), None);
        }
        assert_eq!(b.rung(), 0);
        // A second of slow frames (a splash), then cheap again.
        for _ in 0..OVER_FRAMES * 3 {
            b.observe(0.05, 1.0 / 60.0);
        }
        assert!(b.rung() > 0);
        // The smoothed cost falls within a few frames (and may give up a rung more on the
        // way); then a rung per RECOVER_FRAMES.
        for _ in 0..20 {
            b.observe(0.002, 1.0 / 60.0);
        }
        assert!(b.cost() < 0.3, "{}", b.cost());
        for _ in 0..RECOVER_FRAMES * b.rung() as u32 {
            b.observe(0.002, 1.0 / 60.0);
        }
        assert_eq!(b.rung(), 0, "it climbs back");
        assert_eq!(b.describe(), "the scene's settings");
    }
}
