//! Initial particle lattices: blocks of fluid, and the docs/validation.md reference dam break.

use crate::params::{SolverKind, SphParams, Tank};
use glam::Vec3;

/// Positions on a cubic lattice of `spacing` filling the box `[min, max]`, the first point
/// `inset` inside the `min` faces and no point closer than `inset` to the `max` faces
/// (up to 1e-4 spacing of rounding slack). x runs fastest, then y, then z.
pub fn lattice_block(min: Vec3, max: Vec3, spacing: f32, inset: f32) -> Vec<Vec3> {
    let count = |lo: f32, hi: f32| -> u32 {
        let span = hi - lo - 2.0 * inset;
        if span < -1e-4 * spacing {
            0
        } else {
            (span / spacing + 1e-4).floor().max(0.0) as u32 + 1
        }
    };
    let (nx, ny, nz) = (
        count(min.x, max.x),
        count(min.y, max.y),
        count(min.z, max.z),
    );
    let mut out = Vec::with_capacity((nx * ny * nz) as usize);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                out.push(
                    min + Vec3::splat(inset) + Vec3::new(i as f32, j as f32, k as f32) * spacing,
                );
            }
        }
    }
    out
}

/// A tank with fluid particles: what `CpuSolver::new` takes.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub tank: Tank,
    pub params: SphParams,
    pub positions: Vec<Vec3>,
    pub velocities: Vec<Vec3>,
}

impl Scenario {
    /// A water backend of `kind` starting from this scenario (no bodies); `gpu` is needed
    /// for [`Backend::Gpu`].
    pub fn backend(
        &self,
        kind: crate::Backend,
        gpu: Option<&noctiluca_engine::gpu::GpuContext>,
    ) -> Result<Box<dyn crate::SphBackend>, String> {
        crate::new_backend(
            kind,
            gpu,
            self.params.clone(),
            self.tank,
            &self.positions,
            &self.velocities,
            &[],
        )
    }

    /// An empty tank with these parameters.
    pub fn new(tank: Tank, params: SphParams) -> Self {
        Self {
            tank,
            params,
            positions: Vec::new(),
            velocities: Vec::new(),
        }
    }

    /// Add a block of fluid on the lattice of `params.spacing`, starting half a spacing inside
    /// each face (so a block touching a wall keeps the lattice distance to it), at `velocity`.
    pub fn block(mut self, min: Vec3, max: Vec3, velocity: Vec3) -> Self {
        let s = self.params.spacing;
        let pts = lattice_block(min, max, s, 0.5 * s);
        self.velocities
            .extend(std::iter::repeat_n(velocity, pts.len()));
        self.positions.extend(pts);
        self
    }

    /// Add single particles.
    pub fn particles(mut self, positions: &[Vec3], velocity: Vec3) -> Self {
        self.positions.extend_from_slice(positions);
        self.velocities
            .extend(std::iter::repeat_n(velocity, positions.len()));
        self
    }

    pub fn with_solver(mut self, solver: SolverKind) -> Self {
        self.params.solver = solver;
        self
    }

    /// The docs/validation.md reference dam break with resolution `n` and the given solver: tank
    /// [0,2]×[0,1.5]×[0,0.5], block [0,0.5]×[0,1]×[0,0.5], r = 0.25/(n+2), spacing 2r,
    /// lattice starting 3r inside each block face, n × (2n+2) × n particles, ν = 0.01 m²/s.
    pub fn dam_break(n: u32, solver: SolverKind) -> Self {
        let r = 0.25 / (n as f32 + 2.0);
        let params = SphParams {
            spacing: 2.0 * r,
            kinematic_viscosity: 0.01,
            rest_density: 1000.0,
            gravity: Vec3::new(0.0, -9.81, 0.0),
            ..SphParams::for_solver(solver)
        };
        let positions = lattice_block(Vec3::ZERO, Vec3::new(0.5, 1.0, 0.5), 2.0 * r, 3.0 * r);
        let velocities = vec![Vec3::ZERO; positions.len()];
        Self {
            tank: crate::params::reference_tank(),
            params,
            positions,
            velocities,
        }
    }

    /// Height of the fluid (max y − min y + one spacing), for the sound-speed choice.
    pub fn fluid_height(&self) -> f32 {
        fluid_height(&self.positions, self.params.spacing)
    }
}

/// Height spanned by the particles plus one spacing (each represents a cell of size s).
pub fn fluid_height(positions: &[Vec3], spacing: f32) -> f32 {
    let (lo, hi) = positions
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.y), hi.max(p.y))
        });
    if lo > hi { spacing } else { hi - lo + spacing }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dam_break_counts() {
        for (n, expect) in [(17u32, 10_404usize), (27, 40_824), (37, 104_044)] {
            let s = Scenario::dam_break(n, SolverKind::Wcsph);
            assert_eq!(s.positions.len(), expect, "n={n}");
            assert_eq!(s.positions.len(), (n * n * (2 * n + 2)) as usize);
            let r = 0.25 / (n as f32 + 2.0);
            // First point 3r inside the min faces, last 3r inside the max faces.
            let lo = s.positions.iter().fold(Vec3::INFINITY, |a, p| a.min(*p));
            let hi = s
                .positions
                .iter()
                .fold(Vec3::NEG_INFINITY, |a, p| a.max(*p));
            assert!((lo - Vec3::splat(3.0 * r)).abs().max_element() < 1e-5);
            assert!(
                (Vec3::new(0.5, 1.0, 0.5) - hi - Vec3::splat(3.0 * r))
                    .abs()
                    .max_element()
                    < 1e-5
            );
            assert!((s.params.support_radius() - 4.0 * r).abs() < 1e-7);
            assert!(s.positions.iter().all(|p| s.tank.contains(*p)));
        }
    }

    #[test]
    fn block_fills_with_half_spacing_inset() {
        let p = SphParams {
            spacing: 0.1,
            ..Default::default()
        };
        let s = Scenario::new(Tank::new(Vec3::ZERO, Vec3::ONE), p).block(
            Vec3::ZERO,
            Vec3::new(0.5, 0.3, 0.2),
            Vec3::X,
        );
        assert_eq!(s.positions.len(), 5 * 3 * 2);
        assert!((s.positions[0] - Vec3::splat(0.05)).length() < 1e-6);
        assert_eq!(s.velocities.len(), s.positions.len());
        assert!((s.fluid_height() - 0.3).abs() < 1e-6);
    }
}
