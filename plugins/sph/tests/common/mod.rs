//! Helpers shared by the integration tests.
#![allow(dead_code)]

use glam::{Vec3, Vec4};
use noctiluca_sph::cpu::CpuSolver;
use noctiluca_sph::params::{SolverKind, SphParams, Tank};
use noctiluca_sph::setup::Scenario;

/// Test parameters: coarse spacing so a test is a few hundred to a few thousand particles.
pub fn params(solver: SolverKind, spacing: f32) -> SphParams {
    SphParams {
        solver,
        spacing,
        kinematic_viscosity: 0.01,
        ..Default::default()
    }
}

pub fn build(s: &Scenario) -> CpuSolver {
    CpuSolver::new(s.params.clone(), s.tank, &s.positions, &s.velocities).expect("valid scenario")
}

/// (kinetic, potential) energy in J; potential measured from the tank floor (y = tank.min.y).
pub fn energy(s: &CpuSolver) -> (f64, f64) {
    let m = s.particle_mass() as f64;
    let g = -s.params().gravity;
    let floor = s.tank().min;
    let mut ke = 0.0f64;
    let mut pe = 0.0f64;
    for (x, v) in s.positions().iter().zip(s.velocities()) {
        ke += 0.5 * m * v.truncate().length_squared() as f64;
        pe += m * g.dot(x.truncate() - floor) as f64;
    }
    (ke, pe)
}

/// Asserts the invariants every test shares: finite state, every particle in the tank, the
/// particle count and the set of ids conserved.
pub fn assert_sane(s: &CpuSolver, n0: usize, what: &str) {
    assert_eq!(s.len(), n0, "{what}: particle count");
    let t = s.tank();
    for (k, (x, v)) in s.positions().iter().zip(s.velocities()).enumerate() {
        assert!(
            x.is_finite() && v.is_finite(),
            "{what}: slot {k} x={x} v={v}"
        );
        assert!(
            t.contains(x.truncate()),
            "{what}: slot {k} at {x} left the tank"
        );
    }
    assert!(
        s.densities().iter().all(|d| d.is_finite() && *d > 0.0),
        "{what}: density"
    );
    let mut ids: Vec<u32> = s.particle_ids().to_vec();
    ids.sort_unstable();
    assert!(
        ids.iter().enumerate().all(|(i, &id)| i as u32 == id),
        "{what}: ids not a permutation"
    );
}

pub fn max_speed(s: &CpuSolver) -> f32 {
    s.velocities()
        .iter()
        .map(|v| v.truncate().length())
        .fold(0.0, f32::max)
}

pub fn mean_speed(s: &CpuSolver) -> f32 {
    s.velocities()
        .iter()
        .map(|v| v.truncate().length())
        .sum::<f32>()
        / s.len().max(1) as f32
}

pub fn v4(v: Vec4) -> Vec3 {
    v.truncate()
}

pub fn tank(x: f32, y: f32, z: f32) -> Tank {
    Tank::new(Vec3::ZERO, Vec3::new(x, y, z))
}

/// Σ m e(ρ_i): the elastic energy the equation of state stores in compressed particles (J),
/// e(ρ) = ∫_{ρ0}^{ρ} p(ρ')/ρ'² dρ' (the SPH Lagrangian's internal energy; Monaghan 2005 §3).
/// Tait: e = (B/ρ0)[(x^{γ−1} − 1)/(γ−1) + 1/x − 1]; mueller2003 (clamped): e = k[ln x + 1/x − 1];
/// x = ρ/ρ0 > 1, 0 otherwise (pressures clamped at 0). DFSPH is incompressible: 0.
pub fn internal_energy(s: &CpuSolver) -> f64 {
    let p = s.params();
    let rho0 = p.rest_density as f64;
    let m = s.particle_mass() as f64;
    let e = |x: f64| -> f64 {
        if x <= 1.0 {
            return 0.0;
        }
        match p.solver {
            SolverKind::Wcsph => {
                let g = p.tait_gamma as f64;
                let c = s.sound_speed() as f64;
                let b = rho0 * c * c / g;
                b / rho0 * ((x.powf(g - 1.0) - 1.0) / (g - 1.0) + 1.0 / x - 1.0)
            }
            SolverKind::Mueller2003 => p.stiffness as f64 * (x.ln() + 1.0 / x - 1.0),
            SolverKind::Dfsph => 0.0,
        }
    };
    s.densities().iter().map(|&d| m * e(d as f64 / rho0)).sum()
}

/// Mechanical + internal energy (J).
pub fn total_energy(s: &CpuSolver) -> f64 {
    let (k, p) = energy(s);
    k + p + internal_energy(s)
}

/// Least-squares slope of y ↦ value.
pub fn slope(samples: &[(f32, f32)]) -> f32 {
    let n = samples.len() as f64;
    let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
    for &(x, y) in samples {
        let (x, y) = (x as f64, y as f64);
        sx += x;
        sy += y;
        sxx += x * x;
        sxy += x * y;
    }
    ((n * sxy - sx * sy) / (n * sxx - sx * sx)) as f32
}
