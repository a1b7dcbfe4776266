//! Solver parameters, the tank, and the solver kinds.

use glam::Vec3;
use serde::{Deserialize, Serialize};

/// Which fluid solver runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum SolverKind {
    /// The seed paper's method (Müller et al. 2003, with docs/sph.md corrections):
    /// poly6 density, p = k(ρ − ρ0), spiky pressure, visc-Laplacian viscosity.
    Mueller2003,
    /// Weakly compressible SPH (Becker & Teschner 2007): Tait equation of state.
    #[default]
    Wcsph,
    /// Divergence-free SPH (Bender & Koschier 2015): incompressible, iterative.
    Dfsph,
    /// Position-based fluids (Macklin & Müller 2013): a density constraint projected on the
    /// positions a few times per substep; stable at large steps, for real time.
    Pbf,
}

impl SolverKind {
    /// All kinds, in a fixed order.
    pub const ALL: [SolverKind; 4] = [
        SolverKind::Mueller2003,
        SolverKind::Wcsph,
        SolverKind::Dfsph,
        SolverKind::Pbf,
    ];

    /// The scene-file name: "mueller2003", "wcsph" or "dfsph".
    pub fn as_str(self) -> &'static str {
        match self {
            SolverKind::Mueller2003 => "mueller2003",
            SolverKind::Wcsph => "wcsph",
            SolverKind::Dfsph => "dfsph",
            SolverKind::Pbf => "pbf",
        }
    }

    /// Parse a scene-file name (exact, lowercase).
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.as_str() == s)
    }
}

impl std::str::FromStr for SolverKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::parse(s).ok_or_else(|| {
            format!("unknown solver '{s}' (expected one of: mueller2003, wcsph, dfsph, pbf)")
        })
    }
}

impl std::fmt::Display for SolverKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How a frame's time is cut into substeps ([`crate::CpuSolver::advance`],
/// `shaders/sph/plan.wgsl`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum FrameSubsteps {
    /// The frame's time in equal substeps, as few as the step limit allows: Σ dt is the
    /// frame's time exactly. A limit just under half a frame costs a whole third substep.
    #[default]
    Even,
    /// Each substep as long as its limit allows. The last one may end past the frame: the
    /// water's clock then leads the frame clock by less than one substep, and the next frame
    /// owes that much less (a fixed-step loop's accumulator, with the simulation ahead
    /// rather than behind). PBF's default: with its two or three substeps a frame, rounding
    /// up to whole substeps per frame cost 23 % more substeps on the reference dam break
    /// (165 against 134 for its first second, the approach condition at a spacing; 146 at
    /// its default 0.9, which carried substeps need).
    Carry,
}

/// The closed tank, an axis-aligned box in metres (y up): the engine's, shared by every
/// plugin.
pub use noctiluca_engine::scene::Tank;

/// The docs/validation.md reference tank [0,2]×[0,1.5]×[0,0.5] m.
pub fn reference_tank() -> Tank {
    Tank::new(Vec3::ZERO, Vec3::new(2.0, 1.5, 0.5))
}

/// All solver parameters. Public fields; `Default` is water in a metre-scale tank.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SphParams {
    pub solver: SolverKind,
    /// Particle spacing 2r (m). The support radius is 2·spacing (docs/validation.md: 4r).
    pub spacing: f32,
    /// Rest density ρ0 (kg/m³).
    pub rest_density: f32,
    /// Kinematic viscosity ν (m²/s). docs/validation.md uses 0.01 (an artificial, numerical value).
    /// `pbf` has no explicit viscosity: it smooths velocities with [`SphParams::xsph`].
    pub kinematic_viscosity: f32,
    /// Gravity (m/s²).
    pub gravity: Vec3,
    /// Gas constant k (J/kg = m²/s²) for `mueller2003`: p = k(ρ − ρ0) (docs/sph.md eq. 6).
    /// Its sound speed is √k; 1000 gives ~1 % compression under 1 m of water.
    pub stiffness: f32,
    /// Tait exponent γ (Becker & Teschner 2007 use 7).
    pub tait_gamma: f32,
    /// Speed of sound c0 (m/s) for the Tait equation. 0 = choose from the fluid height H:
    /// c0 = 10·√(2 g H) (see [`SphParams::sound_speed_for_height`]).
    pub speed_of_sound: f32,
    /// CFL number λ: dt ≤ λ h / (c + v_max).
    pub cfl_factor: f32,
    /// Scales the viscous condition dt ≤ factor · C h²/ν (C of the solver's viscosity:
    /// [`crate::timestep::viscous_dt_coefficient`]).
    pub viscous_dt_factor: f32,
    /// Force condition dt ≤ factor · √(h / a_max) (Monaghan 1992).
    pub force_dt_factor: f32,
    /// Upper bound on dt (s).
    pub dt_max: f32,
    /// At most this many substeps per `advance` call; beyond it the frame simulates less time.
    pub max_substeps_per_frame: u32,
    /// How a frame's time is cut into substeps ([`FrameSubsteps`]; pbf: `Carry` in
    /// [`SphParams::for_solver`]).
    pub frame_substeps: FrameSubsteps,
    /// DFSPH: mean relative density error target per solve (e.g. 0.001 = 0.1 %).
    pub density_tolerance: f32,
    /// DFSPH: iteration cap per solve.
    pub max_iterations: u32,
    /// DFSPH: minimum iterations of the density solve.
    pub min_iterations: u32,
    /// DFSPH: start each solve from half the stiffness κ the particle's previous solve
    /// accumulated (Bender & Koschier 2017 §4.4; SPlisHSPlasH's `TimeStepDFSPH` warm start).
    /// Off by default: it saves iterations, but at the default tolerance (0.1 %) the
    /// pressure field it settles to is under-converged (a resting column's dp/dy 26 % too
    /// steep, against 9 % cold; docs/sph.md); at 0.01 % it agrees with the cold start.
    pub warm_start: bool,
    /// PBF: constraint iterations per substep (Macklin & Müller 2013 use 2–4).
    pub pbf_iterations: u32,
    /// PBF: the constraint-force mixing ε of λ_i = −C_i/(Σ_k |∇_k C_i|² + ε) (Macklin &
    /// Müller 2013 eq. 11), as a fraction of Σ_k |∇_k C_i|² in a full neighbourhood (our
    /// units; the paper gives an absolute ε in its own). Softens the constraint.
    pub pbf_relaxation: f32,
    /// PBF: the artificial pressure s_corr = −k (W(r)/W(Δq))⁴ with Δq = 0.2 h (Macklin &
    /// Müller 2013 eq. 13), k in units of the λ of a fully compressed particle (k = 0.001:
    /// the push of 0.1 % compression at r = Δq). Keeps particles from clumping.
    pub pbf_tensile: f32,
    /// PBF: how far two fluid neighbours may close in on each other in one substep, in
    /// particle spacings: dt ≤ `pbf_approach`·spacing / u, u the fastest approach speed
    /// −(v_i − v_j)·x̂_ij between neighbours of the last substep (`timestep::adaptive_dt`).
    /// A collision of two bodies of water that closes in by a spacing or more in one
    /// substep leaves overlaps its projection throws apart faster than they met: the
    /// accuracy report's head-on blobs gained 25–46 % kinetic energy at the real-time step.
    /// 0 turns the condition off.
    pub pbf_approach: f32,
    /// PBF: a substep that leaves the water compressed by more than this on average (0.015
    /// = 1.5 %) is followed by substeps with twice `pbf_iterations`, until one leaves less
    /// than half of it; 0 turns it off. Without that margin a resting column that sits
    /// near the guard switches it every substep or two and shakes (3 iterations and 1.5 %:
    /// mean speed 0.075 m/s in `tests/hydrostatic.rs`, 0.028 with it). A deep column
    /// at 1/120 s that its iterations cannot hold compresses a little more with each
    /// substep, springs back, and compresses deeper: on the reference dam break with 3
    /// iterations the mean compression grew from 1.7 % to 4.5 % within 0.3 s, and the
    /// spring-back then threw particles out at 100 m/s (the approach condition cut the
    /// step, and a position correction over a shorter step is a faster velocity).
    /// The doubled substeps stop that growth where it starts (docs/sph.md). Default
    /// [`PBF_GUARD`].
    pub pbf_guard: f32,
    /// PBF: XSPH viscosity c in v_i += c Σ_j V0 (v_j − v_i) W_ij, V0 = m/ρ0 (Schechter &
    /// Bridson 2012; Macklin & Müller 2013 eq. 17; `cpu/pbf.rs` step 5), per substep.
    pub xsph: f32,
    /// PBF: vorticity confinement ε (m/s) in Δv_i = dt ε (N × ω_i), N = ∇|ω|/|∇|ω||
    /// (Fedkiw et al. 2001; Macklin & Müller 2013 eq. 16). 0 = off.
    pub vorticity: f32,
    /// `mueller2003` only: clamp p = k(ρ − ρ0) at 0. At a free surface the neighbourhood is
    /// incomplete (ρ ≈ ρ0/2), so the paper's unclamped p ≈ −kρ0/2 is hundreds of times the
    /// hydrostatic pressure for a water-like k and the surface collapses violently (energy
    /// grows). `false` runs the paper exactly (its cohesion included).
    pub clamp_negative_pressure: bool,
    /// Kinematic viscosity against the walls (m²/s). 0 = free slip (walls push, no friction).
    pub boundary_viscosity: f32,
    /// Fill `BoundarySet::forces` every substep (the fluid's force on each wall particle,
    /// `SphBackend::boundary_force`). Off by default: it is a pass over every wall particle
    /// that nothing in a running scene reads; the forces on props (moving bodies) are
    /// computed whenever there are props, whatever this says.
    pub compute_boundary_forces: bool,
}

impl Default for SphParams {
    fn default() -> Self {
        Self {
            solver: SolverKind::Wcsph,
            spacing: 0.025,
            rest_density: 1000.0,
            kinematic_viscosity: 0.01,
            gravity: Vec3::new(0.0, -9.81, 0.0),
            stiffness: 1000.0,
            tait_gamma: 7.0,
            speed_of_sound: 0.0,
            cfl_factor: 0.4,
            // Half of C h²/ν: the explicit viscosity update is stable below 0.067 h²/ν
            // (mueller2003) and 0.035 h²/ν (wcsph, dfsph; `viscous_dt_coefficient`).
            viscous_dt_factor: 0.5,
            force_dt_factor: 0.25,
            dt_max: 1.0 / 240.0,
            max_substeps_per_frame: 200,
            frame_substeps: FrameSubsteps::Even,
            density_tolerance: 0.001,
            max_iterations: 100,
            min_iterations: 2,
            warm_start: false,
            pbf_iterations: 4,
            pbf_relaxation: 0.01,
            pbf_tensile: 0.001,
            pbf_approach: PBF_APPROACH,
            pbf_guard: PBF_GUARD,
            xsph: 0.01,
            vorticity: 0.0,
            clamp_negative_pressure: true,
            boundary_viscosity: 0.0,
            compute_boundary_forces: false,
        }
    }
}

/// PBF's dt cap when none is given: two substeps per 60 Hz frame, its real-time setting
/// (Macklin & Müller 2013 run 2–4 substeps per frame). The SPH solvers keep `dt_max` 1/240 s.
pub const PBF_DT_MAX: f32 = 1.0 / 120.0;

/// PBF's [`SphParams::pbf_approach`] when none is given: 0.9 spacings per substep. The
/// accuracy report's head-on blobs (levels 2 and 3, 4 or 5 iterations, substeps carried
/// across frames so that each takes its whole limit) keep their kinetic energy at 0.8 and
/// 0.9 and gain 33–66 % at 1.0 and 1.1: an overlap of a spacing or more is thrown apart
/// faster than it closed (`tests/pbf.rs`). With even substeps, which run below the limit
/// in most frames, 1.0 had kept it.
pub const PBF_APPROACH: f32 = 0.9;

/// PBF's [`SphParams::pbf_guard`] when none is given: 2 % mean compression, a net under the
/// default 4 iterations (docs/sph.md, "PBF's guard"). Unguarded, the accuracy report's dam
/// break at level 3 ran ahead of the experiments by 2.1 column widths (0.40 guarded, as at
/// the coarser levels), and the reference dam break's worst substep reached 4.4 %
/// compression (2.2 % guarded, for 5 % more iterations). At 1.5 % the level-3 blob collision's
/// drift rose from 1.3e-3 to 2.2e-3 at dt factor ½; at 2 % it is unchanged.
pub const PBF_GUARD: f32 = 0.02;

/// PBF's CFL number when none is given: a particle may cross the support radius in a
/// substep (its neighbour rows are found at the predicted positions), the largest
/// [`SphParams::max_stable_cfl`] allows.
pub const PBF_CFL: f32 = 1.0;

impl SphParams {
    /// The defaults for `solver`: [`SphParams::default`] with that solver, and for pbf
    /// [`PBF_DT_MAX`], [`PBF_CFL`] and [`FrameSubsteps::Carry`].
    pub fn for_solver(solver: SolverKind) -> Self {
        let d = Self::default();
        if solver == SolverKind::Pbf {
            Self {
                solver,
                dt_max: PBF_DT_MAX,
                cfl_factor: PBF_CFL,
                frame_substeps: FrameSubsteps::Carry,
                ..d
            }
        } else {
            Self { solver, ..d }
        }
    }

    /// Support radius h = 2·spacing (docs/validation.md: support 4r with spacing 2r).
    pub fn support_radius(&self) -> f32 {
        2.0 * self.spacing
    }

    /// Particle mass m = ρ0·spacing³ (one lattice cell of fluid per particle).
    pub fn particle_mass(&self) -> f32 {
        self.rest_density * self.spacing.powi(3)
    }

    /// c0 = 10·√(2 g H): the fastest flow from a column of height H is ≈ √(2gH) (free fall),
    /// and a Mach number ≤ 0.1 keeps density variations ≲ 1 % (Monaghan 1994).
    pub fn sound_speed_for_height(&self, fluid_height: f32) -> f32 {
        10.0 * (2.0 * self.gravity.length() * fluid_height.max(self.spacing)).sqrt()
    }

    /// The sound speed the solver uses: `speed_of_sound` if set, else from the fluid height.
    /// For `mueller2003` it is √k (dp/dρ = k); for `dfsph` it is 0 (incompressible).
    pub fn effective_sound_speed(&self, fluid_height: f32) -> f32 {
        match self.solver {
            SolverKind::Mueller2003 => self.stiffness.max(0.0).sqrt(),
            SolverKind::Wcsph => {
                if self.speed_of_sound > 0.0 {
                    self.speed_of_sound
                } else {
                    self.sound_speed_for_height(fluid_height)
                }
            }
            SolverKind::Dfsph | SolverKind::Pbf => 0.0,
        }
    }

    /// The largest CFL number each solver is known to run stably at (warned beyond):
    /// measured by `noctiluca bench accuracy` (CFL ×2 = 0.8) and the long runs of
    /// `tests/hard_cases.rs` (`long_run_at_the_largest_stable_cfl`).
    pub fn max_stable_cfl(solver: SolverKind) -> f32 {
        match solver {
            SolverKind::Mueller2003 | SolverKind::Wcsph => 0.5,
            SolverKind::Dfsph => 0.6,
            SolverKind::Pbf => 1.0,
        }
    }

    /// Settings that run but are known to be unstable or inaccurate, as (scene key, why), for
    /// water `fluid_height` metres deep. [`SphParams::validate`] rejects what cannot run.
    pub fn stability_warnings(&self, fluid_height: f32) -> Vec<(&'static str, String)> {
        let mut w = Vec::new();
        let g = self.gravity.length();
        let max_cfl = Self::max_stable_cfl(self.solver);
        if self.cfl_factor > max_cfl {
            w.push((
                "cfl",
                format!(
                    "{} is above {max_cfl}, the largest CFL number {} is known to stay stable at (dt ≤ λ h/(c + v)): impacts can blow up",
                    self.cfl_factor,
                    self.solver.as_str()
                ),
            ));
        }
        // The explicit visc-Laplacian update is stable for dt < h²/(15ν) (see Default).
        if self.viscous_dt_factor > 0.53 && self.solver != SolverKind::Pbf {
            w.push((
                "viscous_dt_factor",
                format!(
                    "{} lets dt exceed the explicit viscosity update's stable step (h²/(15ν) for mueller2003, 0.035 h²/ν for wcsph and dfsph; ≤ 0.53 is safe)",
                    self.viscous_dt_factor
                ),
            ));
        }
        match self.solver {
            SolverKind::Wcsph if self.speed_of_sound > 0.0 && g > 0.0 => {
                // Compression gH/c0² (Becker & Teschner 2007 ask ≤ 1 %: c0 ≥ 10 √(2gH)).
                let need = 10.0 * (2.0 * g * fluid_height).sqrt();
                if self.speed_of_sound < 0.5 * need {
                    w.push((
                        "speed_of_sound",
                        format!(
                            "{} m/s is under half of 10·√(2gH) = {need:.1} m/s for {fluid_height} m of water: the water compresses by {:.1} % and a splash can outrun the sound speed",
                            self.speed_of_sound,
                            100.0 * g * fluid_height / (self.speed_of_sound * self.speed_of_sound)
                        ),
                    ));
                }
            }
            SolverKind::Mueller2003 => {
                if g > 0.0 && self.stiffness < 100.0 * g * fluid_height {
                    w.push((
                        "stiffness",
                        format!(
                            "k = {} compresses {fluid_height} m of water by {:.1} % (gH/k; k ≥ {:.0} keeps it under 1 %)",
                            self.stiffness,
                            100.0 * g * fluid_height / self.stiffness,
                            100.0 * g * fluid_height
                        ),
                    ));
                }
                if !self.clamp_negative_pressure {
                    w.push((
                        "clamp_negative_pressure",
                        "the paper's unclamped p = k(ρ − ρ0) pulls the free surface together with p ≈ −kρ0/2: the surface collapses and energy grows (9× in the hard cases)".to_string(),
                    ));
                }
            }
            SolverKind::Pbf => {
                let min = crate::budget::MIN_PBF_ITERATIONS;
                if self.pbf_iterations < min {
                    // docs/sph.md ("PBF's guard"; the approach condition).
                    let depth = if self.pbf_guard > 0.0 {
                        String::new()
                    } else {
                        format!(
                            "; deep water breathes deeper with each substep until it blows up (the reference dam break's 1 m column with 3: 100 m/s within 0.3 s; this water is {:.0} layers deep); `pbf_guard` (e.g. 0.015) holds that",
                            fluid_height / self.spacing
                        )
                    };
                    w.push((
                        "pbf_iterations",
                        format!(
                            "{} is under {min}, the fewest that keep colliding water from gaining energy at the default `pbf_approach` (the accuracy report's head-on blobs gained 86 % with 3 at a spacing per substep; 3 hold it only at half a spacing){depth}",
                            self.pbf_iterations
                        ),
                    ));
                }
                if self.pbf_approach == 0.0 || self.pbf_approach > PBF_APPROACH {
                    w.push((
                        "pbf_approach",
                        format!(
                            "{} lets two bodies of water close in by more than {PBF_APPROACH} spacings in a substep: the projection throws them apart faster than they met (the head-on blobs gained 33–66 % kinetic energy at 1.0–1.1, 46 % without the limit)",
                            self.pbf_approach
                        ),
                    ));
                }
            }
            SolverKind::Dfsph if self.density_tolerance > 0.01 => {
                w.push((
                    "density_tolerance",
                    format!(
                        "{} lets the incompressible solve leave more than 1 % compression: the water visibly bounces",
                        self.density_tolerance
                    ),
                ));
            }
            _ => {}
        }
        w
    }

    /// Reject values that cannot run (non-finite, non-positive where a positive is needed).
    pub fn validate(&self) -> Result<(), String> {
        fn pos(name: &str, v: f32) -> Result<(), String> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name} must be finite and > 0 (got {v})"))
            }
        }
        fn nonneg(name: &str, v: f32) -> Result<(), String> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(format!("{name} must be finite and >= 0 (got {v})"))
            }
        }
        pos("spacing", self.spacing)?;
        pos("rest_density", self.rest_density)?;
        nonneg("kinematic_viscosity", self.kinematic_viscosity)?;
        nonneg("boundary_viscosity", self.boundary_viscosity)?;
        if !self.gravity.is_finite() {
            return Err(format!("gravity must be finite (got {})", self.gravity));
        }
        if self.solver == SolverKind::Mueller2003 {
            pos("stiffness", self.stiffness)?;
        }
        if !(self.tait_gamma.is_finite() && self.tait_gamma >= 1.0) {
            return Err(format!("tait_gamma must be >= 1 (got {})", self.tait_gamma));
        }
        nonneg("speed_of_sound", self.speed_of_sound)?;
        pos("cfl_factor", self.cfl_factor)?;
        if self.cfl_factor > 1.0 {
            return Err(format!("cfl_factor must be <= 1 (got {})", self.cfl_factor));
        }
        pos("viscous_dt_factor", self.viscous_dt_factor)?;
        pos("force_dt_factor", self.force_dt_factor)?;
        pos("dt_max", self.dt_max)?;
        if self.max_substeps_per_frame == 0 {
            return Err("max_substeps_per_frame must be >= 1".into());
        }
        pos("density_tolerance", self.density_tolerance)?;
        if self.max_iterations == 0 {
            return Err("max_iterations must be >= 1".into());
        }
        if self.pbf_iterations == 0 {
            return Err("pbf_iterations must be >= 1".into());
        }
        nonneg("pbf_relaxation", self.pbf_relaxation)?;
        nonneg("pbf_tensile", self.pbf_tensile)?;
        nonneg("pbf_approach", self.pbf_approach)?;
        nonneg("pbf_guard", self.pbf_guard)?;
        nonneg("xsph", self.xsph)?;
        if self.xsph > 1.0 {
            return Err(format!("xsph must be <= 1 (got {})", self.xsph));
        }
        nonneg("vorticity", self.vorticity)?;
        if self.min_iterations > self.max_iterations {
            return Err(format!(
                "min_iterations ({}) > max_iterations ({})",
                self.min_iterations, self.max_iterations
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for k in SolverKind::ALL {
            assert_eq!(SolverKind::parse(k.as_str()), Some(k));
            assert_eq!(k.as_str().parse::<SolverKind>().unwrap(), k);
        }
        assert_eq!(SolverKind::Mueller2003.as_str(), "mueller2003");
        assert!("WCSPH".parse::<SolverKind>().is_err());
        assert!("pcisph".parse::<SolverKind>().is_err());
    }

    #[test]
    fn derived_quantities_and_validation() {
        let p = SphParams::default();
        p.validate().unwrap();
        assert_eq!(p.support_radius(), 2.0 * p.spacing);
        assert!((p.particle_mass() - 1000.0 * p.spacing.powi(3)).abs() < 1e-9);
        // 10·√(2·9.81·1) ≈ 44.29 m/s.
        assert!((p.sound_speed_for_height(1.0) - 44.294).abs() < 1e-2);
        let bad = [
            SphParams {
                spacing: 0.0,
                ..p.clone()
            },
            SphParams {
                rest_density: f32::NAN,
                ..p.clone()
            },
            SphParams {
                cfl_factor: 2.0,
                ..p.clone()
            },
            SphParams {
                max_substeps_per_frame: 0,
                ..p.clone()
            },
            SphParams {
                min_iterations: 5,
                max_iterations: 2,
                ..p.clone()
            },
            SphParams {
                kinematic_viscosity: -1.0,
                ..p.clone()
            },
        ];
        for b in bad {
            assert!(b.validate().is_err(), "{b:?}");
        }
    }
}
