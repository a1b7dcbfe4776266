//! The Rust mirrors of the WGSL structs the CPU writes or reads (`shaders/sph/common.wgsl`,
//! `inputs.wgsl`, `bodies.wgsl`): `#[repr(C)]`, Pod, no implicit padding (explicit pad
//! fields where WGSL's layout rules put a gap). Each has the same name and members as its
//! WGSL struct; `tests/gpu_layouts.rs` checks sizes and offsets against naga's layout.

use super::shader::SCAN_BLOCK;
use crate::kernels::KernelConstants;
use crate::params::SolverKind;
use bytemuck::{Pod, Zeroable};
use glam::{UVec3, Vec3};

/// A uniform grid (grid.rs [`crate::grid::UniformGrid`]).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, Default)]
pub(crate) struct GridUniform {
    pub origin: Vec3,
    /// 1/cell size.
    pub inv_cell_size: f32,
    /// Cells per axis.
    pub dims: UVec3,
    /// Total cells.
    pub cells: u32,
}

impl GridUniform {
    fn new(grid: &crate::grid::UniformGrid) -> Self {
        GridUniform {
            origin: grid.origin,
            inv_cell_size: grid.inv_cell_size,
            dims: grid.dims,
            cells: grid.cell_count_total() as u32,
        }
    }
}

/// The tank less a safety margin (cpu.rs advect).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, Default)]
pub(crate) struct TankUniform {
    pub lo: Vec3,
    pub _pad0: f32,
    pub hi: Vec3,
    pub _pad1: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, Default)]
pub(crate) struct FluidUniform {
    /// g (m/s²).
    pub gravity: Vec3,
    /// Particle mass m (kg).
    pub mass: f32,
    /// ρ0.
    pub rest_density: f32,
    /// k (mueller2003).
    pub stiffness: f32,
    /// Tait B = ρ0 c² / γ.
    pub tait_b: f32,
    /// Tait γ.
    pub tait_gamma: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, Default)]
pub(crate) struct ViscosityUniform {
    /// ν.
    pub kinematic: f32,
    /// ν_b.
    pub boundary: f32,
    pub _pad0: f32,
    pub _pad1: f32,
}

/// The time-step conditions (timestep.rs) and what `plan` needs besides.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, Default)]
pub(crate) struct DtConditions {
    /// CFL λ.
    pub cfl: f32,
    pub viscous: f32,
    pub force: f32,
    pub dt_max: f32,
    /// c0.
    pub sound_speed: f32,
    /// Remaining time below this counts as none.
    pub time_epsilon: f32,
    /// Per frame.
    pub max_substeps: u32,
    /// pbf: `pbf_approach` × spacing (m), the approach condition's numerator; 0: off.
    pub approach: f32,
    /// 1: [`crate::FrameSubsteps::Carry`], each substep its whole limit; 0: `Even`.
    pub carry: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}

/// The pressure solve: equation of state options, walls, the DFSPH iteration.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, Default)]
pub(crate) struct SolveUniform {
    pub density_tolerance: f32,
    /// DFSPH: below this α = 0 (cpu.rs density_pass).
    pub alpha_threshold: f32,
    pub min_iterations: u32,
    pub max_iterations: u32,
    /// mueller2003: 0/1.
    pub clamp_negative_pressure: u32,
    /// The fluid–boundary pressure factor ([`crate::cpu::mirror`]).
    pub wall_mirror: f32,
    /// 1: the boundary-force pass computes the walls' forces too
    /// (`SphParams::compute_boundary_forces`); 0: the bodies' only, 0 for the walls.
    pub walls_forces: u32,
    pub _pad1: u32,
}

/// PBF's constants (cpu/pbf.rs `PbfConstants`, [`crate::SphParams`]).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, Default)]
pub(crate) struct PbfUniform {
    /// Constraint iterations per substep.
    pub iterations: u32,
    /// ε of λ (absolute, 1/m²).
    pub relaxation: f32,
    /// k·λ_ref of s_corr.
    pub tensile: f32,
    /// 1/W(Δq).
    pub inv_w_dq: f32,
    /// XSPH c.
    pub xsph: f32,
    /// Vorticity confinement ε (m/s).
    pub vorticity: f32,
    /// The guard's mean compression (`SphParams::pbf_guard`; 0: off).
    pub guard: f32,
    pub _pad1: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, Default)]
pub(crate) struct CountsUniform {
    /// Fluid particles n (boundary particles, in the boundary sort's copy).
    pub fluid: u32,
    pub boundary: u32,
    /// Velocity inputs.
    pub inputs: u32,
    /// Blocks of `SCAN_BLOCK` cells.
    pub scan_blocks: u32,
}

/// The uniform of every pass (`struct Params` in common.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(crate) struct Params {
    /// The fluid grid.
    pub grid: GridUniform,
    /// The boundary's own grid (boundary.rs).
    pub boundary_grid: GridUniform,
    pub tank: TankUniform,
    pub kernel: KernelConstants,
    pub fluid: FluidUniform,
    pub viscosity: ViscosityUniform,
    pub dt_conditions: DtConditions,
    pub solve: SolveUniform,
    pub pbf: PbfUniform,
    pub counts: CountsUniform,
}

impl Params {
    /// The constants of a freshly built CPU solver, as the CPU backend uses them.
    pub fn new(cpu: &crate::CpuSolver) -> Self {
        let params = cpu.params();
        let tank = cpu.tank();
        let h = params.support_radius();
        let kc = KernelConstants::new(h);
        let sound_speed = cpu.sound_speed();
        let grid = GridUniform::new(&crate::grid::UniformGrid::new(tank.min, tank.max, h, 0));
        let boundary = cpu.boundary();
        let margin = 1e-3 * params.spacing;
        let gamma = params.tait_gamma;
        let rho0 = params.rest_density;
        Params {
            grid,
            boundary_grid: GridUniform::new(&boundary.grid),
            tank: TankUniform {
                lo: tank.min + Vec3::splat(margin),
                hi: tank.max - Vec3::splat(margin),
                ..Default::default()
            },
            kernel: kc,
            fluid: FluidUniform {
                gravity: params.gravity,
                mass: params.particle_mass(),
                rest_density: rho0,
                stiffness: params.stiffness,
                tait_b: rho0 * sound_speed * sound_speed / gamma,
                tait_gamma: gamma,
            },
            // PBF has no explicit viscosity (XSPH instead), so neither its viscous dt
            // condition nor wall viscosity (timestep.rs, cpu.rs boundary_forces).
            viscosity: if params.solver == SolverKind::Pbf {
                ViscosityUniform::default()
            } else {
                ViscosityUniform {
                    kinematic: params.kinematic_viscosity,
                    boundary: params.boundary_viscosity,
                    ..Default::default()
                }
            },
            dt_conditions: DtConditions {
                cfl: params.cfl_factor,
                viscous: params.viscous_dt_factor
                    * crate::timestep::viscous_dt_coefficient(params.solver),
                force: params.force_dt_factor,
                dt_max: params.dt_max,
                sound_speed,
                time_epsilon: 0.0,
                max_substeps: params.max_substeps_per_frame,
                approach: if params.solver == crate::params::SolverKind::Pbf {
                    params.pbf_approach * params.spacing
                } else {
                    0.0
                },
                carry: (params.frame_substeps == crate::FrameSubsteps::Carry) as u32,
                ..Default::default()
            },
            solve: SolveUniform {
                density_tolerance: params.density_tolerance,
                // cpu.rs density_pass: below this α = 0.
                alpha_threshold: 1e-6 * (params.particle_mass() * kc.cubic_l * kc.inv_h).powi(2),
                min_iterations: params.min_iterations,
                max_iterations: params.max_iterations,
                clamp_negative_pressure: params.clamp_negative_pressure as u32,
                wall_mirror: crate::cpu::mirror(params.solver),
                walls_forces: params.compute_boundary_forces as u32,
                ..Default::default()
            },
            pbf: {
                let c = cpu.pbf_constants();
                PbfUniform {
                    iterations: params.pbf_iterations,
                    relaxation: c.eps,
                    tensile: c.tensile,
                    inv_w_dq: c.inv_w_dq,
                    xsph: params.xsph,
                    vorticity: params.vorticity,
                    guard: params.pbf_guard,
                    ..Default::default()
                }
            },
            counts: CountsUniform {
                fluid: cpu.len() as u32,
                boundary: boundary.len() as u32,
                inputs: 0,
                scan_blocks: grid.cells.div_ceil(SCAN_BLOCK),
            },
        }
    }

    /// The copy the boundary sort of moving bodies reads: its grid and its count are the
    /// boundary's.
    pub fn for_boundary_sort(&self) -> Self {
        let nb = self.counts.boundary;
        Params {
            grid: self.boundary_grid,
            counts: CountsUniform {
                fluid: nb,
                boundary: nb,
                inputs: 0,
                scan_blocks: self.boundary_grid.cells.div_ceil(SCAN_BLOCK),
            },
            ..*self
        }
    }
}

/// GPU-side step bookkeeping (`struct StepState` in common.wgsl, whose comments say what
/// each field holds); the CPU reads it back asynchronously for the report.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, Default, Debug)]
pub(crate) struct StepState {
    pub frame_dt: f32,
    pub remaining: f32,
    pub dt: f32,
    pub simulated: f32,
    pub dt_min: f32,
    pub dt_max: f32,
    pub max_density_error: f32,
    pub last_error: f32,
    pub substeps: u32,
    pub iterations: u32,
    pub max_it_substep: u32,
    pub it: u32,
    pub converged: u32,
    pub solve_mode: u32,
    pub v_max_bits: u32,
    pub a_max_bits: u32,
    pub clamped: u32,
    pub grid_clamped: u32,
    pub v_max_prev: f32,
    pub a_max_prev: f32,
    pub fixed_dt: f32,
    pub rho_max_bits: u32,
    pub flow_speed_sum: f32,
    pub flow_energy_sum: f32,
    pub flow_speed_max: f32,
    pub flow_valid: u32,
    pub v_approach_bits: u32,
    pub lead: f32,
}

/// A velocity input (`struct GpuVelocityInput` in inputs.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub(crate) struct GpuVelocityInput {
    /// xyz centre, w radius.
    pub center_radius: [f32; 4],
    /// xyz velocity, w strength per substep.
    pub velocity_rate: [f32; 4],
}

impl GpuVelocityInput {
    pub fn new(i: &crate::VelocityInput) -> Self {
        GpuVelocityInput {
            center_radius: i.center.extend(i.radius).to_array(),
            // The shader takes 1 − e^(−rate·dt) with rate·dt capped; ∞ and NaN become finite.
            velocity_rate: i
                .velocity
                .extend(if i.rate.is_nan() {
                    0.0
                } else {
                    i.rate.clamp(0.0, f32::MAX)
                })
                .to_array(),
        }
    }
}

/// A rigid body's motion (`struct BodyGpu` in bodies.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, Default)]
pub(crate) struct BodyGpu {
    pub position: [f32; 4],
    /// Quaternion xyzw.
    pub rotation: [f32; 4],
    pub linear: [f32; 4],
    /// xyz ω, w seconds since the motion was set, at the frame start.
    pub angular: [f32; 4],
}

impl BodyGpu {
    /// `m`, set `t` seconds before the frame start.
    pub fn new(m: crate::BodyMotion, t: f32) -> Self {
        BodyGpu {
            position: m.position.extend(0.0).to_array(),
            rotation: m.rotation.to_array(),
            linear: m.linear_velocity.extend(0.0).to_array(),
            angular: m.angular_velocity.extend(t).to_array(),
        }
    }
}

/// A Rust struct that mirrors a WGSL struct, as the layout test compares them.
#[derive(Clone, Debug)]
pub struct MirroredStruct {
    /// The name of both the Rust and the WGSL struct.
    pub name: &'static str,
    pub size: usize,
    pub members: Vec<MirroredMember>,
}

#[derive(Clone, Debug)]
pub struct MirroredMember {
    pub name: &'static str,
    pub offset: usize,
    pub size: usize,
    /// The member's WGSL type (`f32`, `vec3<u32>`, a struct name; `u32` also for `atomic<u32>`).
    pub wgsl_type: &'static str,
}

/// The WGSL type a Rust member type stands for. A member type without one does not compile
/// in [`mirrored_structs`]. `u32` also stands for `atomic<u32>` (the CPU sees the bits).
pub(crate) trait WgslType {
    const WGSL: &'static str;
}

impl WgslType for f32 {
    const WGSL: &'static str = "f32";
}
impl WgslType for u32 {
    const WGSL: &'static str = "u32";
}
impl WgslType for Vec3 {
    const WGSL: &'static str = "vec3<f32>";
}
impl WgslType for UVec3 {
    const WGSL: &'static str = "vec3<u32>";
}
impl WgslType for [f32; 4] {
    const WGSL: &'static str = "vec4<f32>";
}

fn member<S, F: WgslType>(name: &'static str, offset: usize, _: fn(&S) -> &F) -> MirroredMember {
    MirroredMember {
        name,
        offset,
        size: std::mem::size_of::<F>(),
        wgsl_type: F::WGSL,
    }
}

/// The WGSL spelling of each struct, and [`mirrored_structs`] listing them.
macro_rules! mirrored {
    ($($ty:ident { $($field:ident),* $(,)? }),* $(,)?) => {
        $(impl WgslType for $ty {
            const WGSL: &'static str = stringify!($ty);
        })*

        /// Every struct with a WGSL twin: size, and each member's name, offset, size and type.
        pub fn mirrored_structs() -> Vec<MirroredStruct> {
            vec![$({
                // Exhaustive: a field of the Rust struct not listed here does not compile.
                let $ty { $($field: _),* } = <$ty as Zeroable>::zeroed();
                MirroredStruct {
                    name: stringify!($ty),
                    size: std::mem::size_of::<$ty>(),
                    members: vec![$(member(
                        stringify!($field),
                        std::mem::offset_of!($ty, $field),
                        |s: &$ty| &s.$field,
                    )),*],
                }
            }),*]
        }
    };
}

mirrored! {
    GridUniform { origin, inv_cell_size, dims, cells },
    TankUniform { lo, _pad0, hi, _pad1 },
    KernelConstants { h, h2, inv_h, poly6, spiky, visc_lap, cubic_k, cubic_l },
    FluidUniform { gravity, mass, rest_density, stiffness, tait_b, tait_gamma },
    ViscosityUniform { kinematic, boundary, _pad0, _pad1 },
    DtConditions {
        cfl, viscous, force, dt_max, sound_speed, time_epsilon, max_substeps, approach, carry,
        _pad0, _pad1, _pad2,
    },
    SolveUniform {
        density_tolerance, alpha_threshold, min_iterations, max_iterations,
        clamp_negative_pressure, wall_mirror, walls_forces, _pad1,
    },
    PbfUniform { iterations, relaxation, tensile, inv_w_dq, xsph, vorticity, guard, _pad1 },
    CountsUniform { fluid, boundary, inputs, scan_blocks },
    Params { grid, boundary_grid, tank, kernel, fluid, viscosity, dt_conditions, solve, pbf, counts },
    StepState {
        frame_dt, remaining, dt, simulated, dt_min, dt_max, max_density_error, last_error,
        substeps, iterations, max_it_substep, it, converged, solve_mode, v_max_bits, a_max_bits,
        clamped, grid_clamped, v_max_prev, a_max_prev, fixed_dt, rho_max_bits,
        flow_speed_sum, flow_energy_sum, flow_speed_max, flow_valid, v_approach_bits, lead,
    },
    GpuVelocityInput { center_radius, velocity_rate },
    BodyGpu { position, rotation, linear, angular },
}
