// SPH water on the GPU (noctiluca-sph, GPU backend): what every pass shares.
//
// The same passes, formulas and data layout as the CPU reference backend
// (plugins/sph/src/cpu.rs, whose module docs list the pass sequence and sources):
// one thread per particle, each pass reads what earlier passes wrote and writes only
// its own particle. Specialised per solver with the override constant SOLVER, so no
// particle branches on the solver kind.
//
// Time stepping runs on the GPU too: `plan` picks each substep's dt from the CFL,
// viscous and force conditions (timestep.rs) and the simulated time still owed to the
// frame, so the CPU never waits for a readback; passes after a plan that found no time
// left see dt = 0 and return.
//
// Composition: WGSL has no #include. Each pass's module is composed in Rust
// (plugins/sph/src/gpu/shader.rs `compose`) as
//     the workgroup sizes `const WG`, `const SCAN_WG`, `const SCAN_BLOCK` (defined once, in
//     gpu/shader.rs, and prepended as WGSL const lines),
//     this file,
//     neighbours.wgsl for the passes that search neighbours,
//     the pass's own file (plan.wgsl, sort.wgsl, density.wgsl, ...).
// So this file does not parse alone. Bind group 0 (declared here) is the shared group of
// every pass; group 1 holds the pass's own bindings, declared in its file. Every struct
// here with a Rust mirror (gpu/uniforms.rs) is checked member by member against it by
// plugins/sph/tests/gpu_layouts.rs.
//
// WG: workgroup size of the particle passes; SCAN_WG: of the scan and reductions;
// SCAN_BLOCK: cells per scan block (4 per thread).

override SOLVER: u32 = 1u;        // 0 mueller2003, 1 wcsph, 2 dfsph, 3 pbf (params.rs SolverKind)
const MUELLER: u32 = 0u;
const WCSPH: u32 = 1u;
const DFSPH: u32 = 2u;
const PBF: u32 = 3u;

// A uniform grid (grid.rs UniformGrid).
struct GridUniform {
    origin: vec3<f32>,
    inv_cell_size: f32,      // 1/cell size
    dims: vec3<u32>,         // cells per axis
    cells: u32,              // total cells
};

// The tank less a safety margin (cpu.rs advect).
struct TankUniform {
    lo: vec3<f32>,           // tank min + margin
    _pad0: f32,
    hi: vec3<f32>,           // tank max − margin
    _pad1: f32,
};

// kernels.rs KernelConstants, uploaded as is.
struct KernelConstants {
    h: f32,                  // support radius
    h2: f32,
    inv_h: f32,
    poly6: f32,              // 315/(64 π h⁹)
    spiky: f32,              // 15/(π h⁶)
    visc_lap: f32,           // 45/(π h⁶), ∇²W_visc (and −∇W_spiky) normalisation
    cubic_k: f32,            // 8/(π h³)
    cubic_l: f32,            // 48/(π h³) = 6k
};

struct FluidUniform {
    gravity: vec3<f32>,      // g (m/s²)
    mass: f32,               // particle mass m (kg)
    rest_density: f32,       // ρ0
    stiffness: f32,          // k (mueller2003)
    tait_b: f32,             // Tait B = ρ0 c² / γ
    tait_gamma: f32,         // γ
};

struct ViscosityUniform {
    kinematic: f32,          // ν
    boundary: f32,           // ν_b
    _pad0: f32,
    _pad1: f32,
};

// The time-step conditions (timestep.rs) and what plan needs besides.
struct DtConditions {
    cfl: f32,                // CFL λ
    viscous: f32,            // viscous factor × the solver's coefficient C (timestep.rs)
    force: f32,              // force factor
    dt_max: f32,
    sound_speed: f32,        // c0
    time_epsilon: f32,       // remaining time below this counts as none
    max_substeps: u32,       // per frame
    approach: f32,           // pbf: pbf_approach × spacing (m), 0 = off (timestep.rs)
    carry: u32,              // 1: FrameSubsteps::Carry, each substep its whole limit
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
};

// The pressure solve: equation of state options, walls, the DFSPH iteration.
struct SolveUniform {
    density_tolerance: f32,  // dfsph: mean density error to reach
    alpha_threshold: f32,    // dfsph: below this α = 0 (cpu.rs density_pass)
    min_iterations: u32,     // dfsph density solve
    max_iterations: u32,
    clamp_negative_pressure: u32, // mueller2003: 0/1
    wall_mirror: f32,        // fluid–boundary pressure factor (cpu.rs mirror)
    walls_forces: u32,       // 1: boundary_forces computes the walls' too; 0: bodies' only
    _pad1: u32,
};

// PBF's constants (cpu/pbf.rs PbfConstants, SphParams).
struct PbfUniform {
    iterations: u32,         // constraint iterations per substep
    relaxation: f32,         // ε of λ (absolute, 1/m²)
    tensile: f32,            // k·λ_ref of s_corr
    inv_w_dq: f32,           // 1/W(Δq)
    xsph: f32,               // XSPH c
    vorticity: f32,          // vorticity confinement ε (m/s)
    guard: f32,              // the guard's mean compression (0: off)
    _pad1: u32,
};

struct CountsUniform {
    fluid: u32,              // fluid particles n (boundary particles, for the boundary sort)
    boundary: u32,           // boundary particles
    inputs: u32,             // velocity inputs
    scan_blocks: u32,        // blocks of SCAN_BLOCK cells
};

struct Params {
    grid: GridUniform,          // the fluid grid
    boundary_grid: GridUniform, // the boundary's own grid (boundary.rs)
    tank: TankUniform,
    kernel: KernelConstants,
    fluid: FluidUniform,
    viscosity: ViscosityUniform,
    dt_conditions: DtConditions,
    solve: SolveUniform,
    pbf: PbfUniform,
    counts: CountsUniform,
};

// GPU-side step bookkeeping; the CPU reads it back asynchronously for the report.
struct StepState {
    frame_dt: f32,           // written by the CPU each frame
    remaining: f32,          // simulated time still owed (carried across frames; < 0: ahead)
    dt: f32,                 // this substep's dt; 0 = nothing to do
    simulated: f32,          // this frame
    dt_min: f32,
    dt_max: f32,
    max_density_error: f32,
    last_error: f32,
    substeps: u32,           // this frame
    iterations: u32,         // dfsph, this frame
    max_it_substep: u32,
    it: u32,                 // dfsph, current solve
    converged: u32,          // dfsph, current solve
    solve_mode: u32,         // 0 density error report, 1 divergence solve, 2 density solve
    v_max_bits: atomic<u32>, // max |v| of the last advect (non-negative f32 bits order as u32)
    a_max_bits: atomic<u32>, // max |a| of the last force pass
    clamped: atomic<u32>,    // particles clamped into the tank, this frame
    grid_clamped: atomic<u32>,
    v_max_prev: f32,         // what plan used
    a_max_prev: f32,
    fixed_dt: f32,           // > 0: every substep takes exactly this dt (CpuSolver::step)
    rho_max_bits: atomic<u32>, // max ρ of the last density pass (wcsph: the Tait sound speed in plan)
    flow_speed_sum: f32,     // Σ|v| over the fluid at the frame's end (flow.wgsl, when asked)
    flow_energy_sum: f32,    // Σ½|v|²
    flow_speed_max: f32,     // max |v|
    flow_valid: u32,         // 1: the flow fields are this frame's
    v_approach_bits: atomic<u32>, // pbf: the fastest approach of two neighbours, last substep
    lead: f32,               // how far the water's clock was ahead at the frame's start (Carry)
};

// ---------------------------------------------------------------- shared bind group (0)
@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read_write> step: StepState;

// ---------------------------------------------------------------- kernels (kernels.rs)

const R_EPS_REL: f32 = 1.0e-6;

fn poly6(r2: f32) -> f32 {
    let h2 = params.kernel.h2;
    if r2 >= h2 { return 0.0; }
    let d = h2 - r2;
    return params.kernel.poly6 * d * d * d;
}

// ∇W_spiky: its normalisation 45/(π h⁶) is the viscosity Laplacian's (kernels.rs spiky_grad).
fn spiky_grad(r: vec3<f32>, len: f32) -> vec3<f32> {
    let h = params.kernel.h;
    if len >= h || len <= R_EPS_REL * h { return vec3<f32>(0.0); }
    let d = h - len;
    return r * (-params.kernel.visc_lap * d * d / len);
}

fn visc_laplacian(r: f32) -> f32 {
    let h = params.kernel.h;
    if r >= h { return 0.0; }
    return params.kernel.visc_lap * (h - r);
}

fn cubic(r: f32) -> f32 {
    let q = r * params.kernel.inv_h;
    if q >= 1.0 { return 0.0; }
    if q <= 0.5 {
        let q2 = q * q;
        return params.kernel.cubic_k * (6.0 * q2 * q - 6.0 * q2 + 1.0);
    }
    let f = 1.0 - q;
    return params.kernel.cubic_k * 2.0 * f * f * f;
}

fn cubic_grad(r: vec3<f32>, len: f32) -> vec3<f32> {
    let h = params.kernel.h;
    if len >= h || len <= R_EPS_REL * h { return vec3<f32>(0.0); }
    let q = len * params.kernel.inv_h;
    let grad_q = r * (params.kernel.inv_h / len);
    var d: f32;
    if q <= 0.5 {
        d = params.kernel.cubic_l * q * (3.0 * q - 2.0);
    } else {
        let f = 1.0 - q;
        d = -params.kernel.cubic_l * f * f;
    }
    return grad_q * d;
}

fn w_density(r: f32) -> f32 {
    if SOLVER == MUELLER { return poly6(r * r); }
    return cubic(r);
}

fn w_grad(x: vec3<f32>, r: f32) -> vec3<f32> {
    if SOLVER == MUELLER { return spiky_grad(x, r); }
    return cubic_grad(x, r);
}

// The fluid–boundary pressure factor (cpu.rs mirror), set by the host.
fn mirror() -> f32 {
    return params.solve.wall_mirror;
}

// ---------------------------------------------------------------- grid (grid.rs)

fn cell_coord(p: vec3<f32>, g: GridUniform) -> vec3<u32> {
    let f = floor((p - g.origin) * g.inv_cell_size);
    let hi = vec3<f32>(g.dims - vec3<u32>(1u));
    // NaN fails every comparison: select maps it to 0 (grid.rs does the same).
    let fin = select(vec3<f32>(0.0), f, f == f);
    return vec3<u32>(clamp(fin, vec3<f32>(0.0), hi));
}

fn linear(c: vec3<u32>, dims: vec3<u32>) -> u32 {
    return c.x + dims.x * (c.y + dims.y * c.z);
}

// Neighbour candidates: up to 9 rows of 3 x-consecutive cells around a point, each row one
// contiguous slot range, as UniformGrid::for_each_candidate_range. A pass loops
// `for row < rows.count` over the slot ranges `fluid_row(rows, row)` (or `boundary_row`,
// both in neighbours.wgsl).
struct Rows {
    lo: vec3<u32>,
    hi: vec3<u32>,
    ny: u32,
    count: u32,
};

fn rows_around(p: vec3<f32>, g: GridUniform) -> Rows {
    let c = cell_coord(p, g);
    let lo = select(c - vec3<u32>(1u), vec3<u32>(0u), c == vec3<u32>(0u));
    let hi = min(c + vec3<u32>(1u), g.dims - vec3<u32>(1u));
    let ny = hi.y - lo.y + 1u;
    return Rows(lo, hi, ny, ny * (hi.z - lo.z + 1u));
}

// First and last cell of candidate row `row`.
fn row_cells(r: Rows, row: u32, dims: vec3<u32>) -> vec2<u32> {
    let y = r.lo.y + row % r.ny;
    let z = r.lo.z + row / r.ny;
    return vec2<u32>(linear(vec3<u32>(r.lo.x, y, z), dims), linear(vec3<u32>(r.hi.x, y, z), dims));
}

// ---------------------------------------------------------------- particle passes

fn live(i: u32) -> bool {
    return i < params.counts.fluid && step.dt > 0.0;
}

// A particle moved to `to` at velocity `v`, after the safety net (cpu.rs clamp_into): the
// position clamped into the tank, the outward velocity dropped where a face was hit, the
// clamp counted. One rule for every solver's advection (forces.wgsl advect, pbf.wgsl).
struct Clamped {
    x: vec3<f32>,
    v: vec3<f32>,
};

fn clamp_into_tank(to: vec3<f32>, v: vec3<f32>) -> Clamped {
    let lo = params.tank.lo;
    let hi = params.tank.hi;
    var vi = v;
    let xc = clamp(to, lo, hi);
    if any(xc != to) {
        let out_lo = (to < lo) & (vi < vec3<f32>(0.0));
        let out_hi = (to > hi) & (vi > vec3<f32>(0.0));
        vi = select(vi, vec3<f32>(0.0), out_lo | out_hi);
        atomicAdd(&step.clamped, 1u);
    }
    return Clamped(xc, vi);
}

// The fraction 1 − e^(−rate·dt) of the difference to a velocity input's velocity closed in a
// substep (signals VelocityInput::blend); rate·dt is capped where e^(−x) is 0 in f32.
fn input_blend(rate: f32, dt: f32) -> f32 {
    return 1.0 - exp(-min(max(rate, 0.0) * dt, 80.0));
}

// Positive IEEE floats order like their bit patterns, so atomicMax on the bits is a
// float maximum. NaN and −0 (which compares ≥ 0 but whose bits, 0x80000000, exceed every
// positive float's) count as 0.
fn float_bits(x: f32) -> u32 {
    if x > 0.0 { return bitcast<u32>(min(x, 3.0e38)); }
    return 0u;
}
