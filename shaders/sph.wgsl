// SPH water on the GPU (noctiluca-sph, GPU backend).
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

override SOLVER: u32 = 1u;        // 0 mueller2003, 1 wcsph, 2 dfsph (params.rs SolverKind)
const MUELLER: u32 = 0u;
const WCSPH: u32 = 1u;
const DFSPH: u32 = 2u;
const WG: u32 = 64u;              // workgroup size of the particle passes
const SCAN_WG: u32 = 256u;        // workgroup size of the scan and reductions
const SCAN_BLOCK: u32 = 1024u;    // cells per scan block (4 per thread)

struct Params {
    grid_origin: vec4<f32>,  // xyz fluid grid origin, w 1/cell size
    grid_dims: vec4<u32>,    // xyz cells, w total cells
    bgrid_origin: vec4<f32>, // boundary grid (its own, boundary.rs)
    bgrid_dims: vec4<u32>,
    tank_lo: vec4<f32>,      // tank min + safety margin
    tank_hi: vec4<f32>,      // tank max − safety margin
    gravity: vec4<f32>,      // xyz g (m/s²), w particle mass m (kg)
    kern0: vec4<f32>,        // h, h², 1/h, poly6 constant
    kern1: vec4<f32>,        // spiky, visc_lap, cubic_k, cubic_l
    fluid: vec4<f32>,        // ρ0, k (mueller2003), Tait B, γ
    visc: vec4<f32>,         // ν, ν_b, sound speed c, α threshold
    dt_cond: vec4<f32>,      // cfl λ, viscous factor, force factor, dt_max
    solve: vec4<f32>,        // density tolerance, time epsilon, clamp negative p (0/1), wall mirror factor
    counts: vec4<u32>,       // fluid n, boundary n, velocity inputs, scan blocks
    iters: vec4<u32>,        // dfsph min it, max it, max substeps per frame, boundary forces (0/1)
};

// GPU-side step bookkeeping; the CPU reads it back asynchronously for the report.
struct Step {
    frame_dt: f32,           // written by the CPU each frame
    remaining: f32,          // simulated time still owed (carried across frames)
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
};

struct VelocityInput {
    center_radius: vec4<f32>,   // xyz centre, w radius
    velocity_strength: vec4<f32>, // xyz velocity, w strength per substep
};

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read_write> step: Step;

// ---------------------------------------------------------------- sort bind group (1)
@group(1) @binding(0) var<storage, read> src_pos: array<vec4<f32>>;
@group(1) @binding(1) var<storage, read> src_vel: array<vec4<f32>>;
@group(1) @binding(2) var<storage, read> src_id: array<u32>;
@group(1) @binding(3) var<storage, read_write> dst_pos: array<vec4<f32>>;
@group(1) @binding(4) var<storage, read_write> dst_vel: array<vec4<f32>>;
@group(1) @binding(5) var<storage, read_write> dst_id: array<u32>;
@group(1) @binding(6) var<storage, read_write> cell_of: array<u32>;
@group(1) @binding(7) var<storage, read_write> rank: array<u32>;
@group(1) @binding(8) var<storage, read_write> cell_count: array<atomic<u32>>;
@group(1) @binding(9) var<storage, read_write> sort_cell_start: array<u32>;
@group(1) @binding(10) var<storage, read_write> block_sums: array<u32>;

// ---------------------------------------------------------------- physics bind group (2)
@group(2) @binding(0) var<storage, read_write> pos: array<vec4<f32>>;
@group(2) @binding(1) var<storage, read_write> vel: array<vec4<f32>>;
// x ρ, y p, z p/ρ² (mueller2003: p⁺/ρ²; dfsph: κ of the current iteration), w α (dfsph)
@group(2) @binding(2) var<storage, read_write> scal: array<vec4<f32>>;
// xyz acceleration, w κ sum (dfsph)
@group(2) @binding(3) var<storage, read_write> accel: array<vec4<f32>>;
// x neighbour count, y per-particle error, z speed, w shear rate
@group(2) @binding(4) var<storage, read_write> aux: array<vec4<f32>>;
@group(2) @binding(5) var<storage, read_write> partials: array<f32>;
@group(2) @binding(6) var<storage, read> cell_start: array<u32>;
@group(2) @binding(7) var<storage, read> bpos: array<vec4<f32>>;   // xyz, w ψ
@group(2) @binding(8) var<storage, read> bvel: array<vec4<f32>>;
@group(2) @binding(9) var<storage, read> bcell_start: array<u32>;
@group(2) @binding(10) var<storage, read_write> bforce: array<vec4<f32>>;
@group(2) @binding(11) var<storage, read> inputs: array<VelocityInput>;

// ---------------------------------------------------------------- rigid bodies (group 3)
// Boundary particles of props, moved with their body every substep (boundary.rs
// BodyMotion::pose_at), then sorted like the fluid into the boundary grid.

struct BodyGpu {
    position: vec4<f32>,
    rotation: vec4<f32>,   // quaternion xyzw
    linear: vec4<f32>,
    angular: vec4<f32>,    // xyz ω, w seconds since the motion was set, at the frame start
};

@group(3) @binding(0) var<storage, read> bsrc: array<vec4<f32>>;      // body-frame xyz, w ψ
@group(3) @binding(1) var<storage, read> bsrc_body: array<u32>;       // body, or STATIC
@group(3) @binding(2) var<storage, read> bodies: array<BodyGpu>;
@group(3) @binding(3) var<storage, read_write> bworld: array<vec4<f32>>;
@group(3) @binding(4) var<storage, read_write> bworld_vel: array<vec4<f32>>;

@group(3) @binding(5) var<storage, read> bforce_in: array<vec4<f32>>;  // per slot
@group(3) @binding(6) var<storage, read> bslot: array<u32>;            // slot → source
@group(3) @binding(7) var<storage, read_write> bimpulse: array<vec4<f32>>; // per source: ∫ F dt
@group(3) @binding(8) var<storage, read_write> bangular: array<vec4<f32>>; // per source: ∫ (x − c) × F dt

const STATIC: u32 = 0xffffffffu;

fn quat_mul(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(a.w * b.xyz + b.w * a.xyz + cross(a.xyz, b.xyz), a.w * b.w - dot(a.xyz, b.xyz));
}

fn quat_rotate(q: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    let t = 2.0 * cross(q.xyz, v);
    return v + q.w * t + cross(q.xyz, t);
}

fn quat_from_scaled_axis(v: vec3<f32>) -> vec4<f32> {
    let a = length(v);
    if a < 1e-12 { return vec4<f32>(0.0, 0.0, 0.0, 1.0); }
    return vec4<f32>(v / a * sin(0.5 * a), cos(0.5 * a));
}

// World position and rigid-body velocity v + ω × (x − c) of every boundary particle at the
// start of the substep just planned (boundary.rs place_bodies).
@compute @workgroup_size(WG)
fn move_bodies(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x;
    if k >= params.counts.y { return; }
    let src = bsrc[k];
    let b = bsrc_body[k];
    if b == STATIC {
        bworld[k] = src;
        bworld_vel[k] = vec4<f32>(0.0);
        return;
    }
    let body = bodies[b];
    let t = body.angular.w + step.simulated - step.dt;
    let c = body.position.xyz + body.linear.xyz * t;
    let q = quat_mul(quat_from_scaled_axis(body.angular.xyz * t), body.rotation);
    let x = c + quat_rotate(q, src.xyz);
    bworld[k] = vec4<f32>(x, src.w);
    bworld_vel[k] = vec4<f32>(body.linear.xyz + cross(body.angular.xyz, x - c), 0.0);
}

// The substep's fluid force on each body particle times dt, summed per source particle
// (slots change with every re-sort, sources do not); boundary.rs accumulate_impulses.
@compute @workgroup_size(WG)
fn accumulate_impulses(@builtin(global_invocation_id) gid: vec3<u32>) {
    let slot = gid.x;
    if slot >= params.counts.y || step.dt <= 0.0 { return; }
    let k = bslot[slot];
    let b = bsrc_body[k];
    if b == STATIC { return; }
    let body = bodies[b];
    let t = body.angular.w + step.simulated - step.dt;
    let c = body.position.xyz + body.linear.xyz * t;
    let f = bforce_in[slot].xyz * step.dt;
    // w: time with fluid neighbours (BodyForce::wetted).
    bimpulse[k] += vec4<f32>(f, select(0.0, step.dt, any(f != vec3<f32>(0.0))));
    bangular[k] += vec4<f32>(cross(bworld[k].xyz - c, f), 0.0);
}

// ---------------------------------------------------------------- kernels (kernels.rs)

const R_EPS_REL: f32 = 1.0e-6;

fn poly6(r2: f32) -> f32 {
    let h2 = params.kern0.y;
    if r2 >= h2 { return 0.0; }
    let d = h2 - r2;
    return params.kern0.w * d * d * d;
}

fn spiky_grad(r: vec3<f32>, len: f32) -> vec3<f32> {
    let h = params.kern0.x;
    if len >= h || len <= R_EPS_REL * h { return vec3<f32>(0.0); }
    let d = h - len;
    return r * (-params.kern1.y * d * d / len);
}

fn visc_laplacian(r: f32) -> f32 {
    let h = params.kern0.x;
    if r >= h { return 0.0; }
    return params.kern1.y * (h - r);
}

fn cubic(r: f32) -> f32 {
    let q = r * params.kern0.z;
    if q >= 1.0 { return 0.0; }
    if q <= 0.5 {
        let q2 = q * q;
        return params.kern1.z * (6.0 * q2 * q - 6.0 * q2 + 1.0);
    }
    let f = 1.0 - q;
    return params.kern1.z * 2.0 * f * f * f;
}

fn cubic_grad(r: vec3<f32>, len: f32) -> vec3<f32> {
    let h = params.kern0.x;
    if len >= h || len <= R_EPS_REL * h { return vec3<f32>(0.0); }
    let q = len * params.kern0.z;
    let grad_q = r * (params.kern0.z / len);
    var d: f32;
    if q <= 0.5 {
        d = params.kern1.w * q * (3.0 * q - 2.0);
    } else {
        let f = 1.0 - q;
        d = -params.kern1.w * f * f;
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

// (ρ/ρ0)^γ. For the usual γ = 7 by multiplication: a GPU's pow is exp2(γ log2 x), whose
// error, multiplied by the stiffness B, would differ from the CPU's powf far more than
// the summation order does.
fn tait_power(x: f32) -> f32 {
    if params.fluid.w == 7.0 {
        let x2 = x * x;
        return x2 * x2 * x2 * x;
    }
    return pow(x, params.fluid.w);
}

// The fluid–boundary pressure factor (cpu.rs mirror), set by the host.
fn mirror() -> f32 {
    return params.solve.w;
}

// Monaghan 2005 viscosity (cpu.rs visc_monaghan).
fn visc_monaghan(nu: f32, vol: f32, vij: vec3<f32>, xij: vec3<f32>, r: f32, grad: vec3<f32>) -> vec3<f32> {
    return grad * (10.0 * nu * vol * dot(vij, xij) / (r * r + 0.01 * params.kern0.y));
}

// Acceleration of fluid particle i by boundary particle b (cpu.rs boundary_accel).
fn boundary_accel(xib: vec3<f32>, r: f32, psi: f32, vib: vec3<f32>, rho_i: f32, p_rho2: f32) -> vec3<f32> {
    let grad = w_grad(xib, r);
    var a = grad * (-psi * mirror() * p_rho2);
    let nu_b = params.visc.y;
    if nu_b > 0.0 {
        if SOLVER == MUELLER {
            a += -vib * (nu_b * psi / rho_i * visc_laplacian(r));
        } else {
            a += visc_monaghan(nu_b, psi / params.fluid.x, vib, xib, r, grad);
        }
    }
    return a;
}

// ---------------------------------------------------------------- grid (grid.rs)

fn cell_coord(p: vec3<f32>, origin: vec4<f32>, dims: vec4<u32>) -> vec3<u32> {
    let f = floor((p - origin.xyz) * origin.w);
    let hi = vec3<f32>(dims.xyz - vec3<u32>(1u));
    // NaN fails every comparison: select maps it to 0 (grid.rs does the same).
    let fin = select(vec3<f32>(0.0), f, f == f);
    return vec3<u32>(clamp(fin, vec3<f32>(0.0), hi));
}

fn linear(c: vec3<u32>, dims: vec4<u32>) -> u32 {
    return c.x + dims.x * (c.y + dims.y * c.z);
}

fn fluid_cell_of(p: vec3<f32>) -> u32 {
    return linear(cell_coord(p, params.grid_origin, params.grid_dims), params.grid_dims);
}

// Neighbour candidates: up to 9 rows of 3 x-consecutive cells around a point, each row one
// contiguous slot range, as UniformGrid::for_each_candidate_range. A pass loops
// `for row < rows.count` over the slot ranges `fluid_row(rows, row)` (or `boundary_row`).
struct Rows {
    lo: vec3<u32>,
    hi: vec3<u32>,
    ny: u32,
    count: u32,
};

fn rows_around(p: vec3<f32>, origin: vec4<f32>, dims: vec4<u32>) -> Rows {
    let c = cell_coord(p, origin, dims);
    let lo = select(c - vec3<u32>(1u), vec3<u32>(0u), c == vec3<u32>(0u));
    let hi = min(c + vec3<u32>(1u), dims.xyz - vec3<u32>(1u));
    let ny = hi.y - lo.y + 1u;
    return Rows(lo, hi, ny, ny * (hi.z - lo.z + 1u));
}

// First and last cell of candidate row `row`.
fn row_cells(r: Rows, row: u32, dims: vec4<u32>) -> vec2<u32> {
    let y = r.lo.y + row % r.ny;
    let z = r.lo.z + row / r.ny;
    return vec2<u32>(linear(vec3<u32>(r.lo.x, y, z), dims), linear(vec3<u32>(r.hi.x, y, z), dims));
}

// Slot range [x, y) of the fluid particles in candidate row `row`.
fn fluid_row(r: Rows, row: u32) -> vec2<u32> {
    let c = row_cells(r, row, params.grid_dims);
    return vec2<u32>(cell_start[c.x], cell_start[c.y + 1u]);
}

// Slot range [x, y) of the boundary particles in candidate row `row`.
fn boundary_row(r: Rows, row: u32) -> vec2<u32> {
    let c = row_cells(r, row, params.bgrid_dims);
    return vec2<u32>(bcell_start[c.x], bcell_start[c.y + 1u]);
}

// ---------------------------------------------------------------- frame and substep plan

@compute @workgroup_size(1)
fn begin_frame() {
    step.remaining += step.frame_dt;
    step.simulated = 0.0;
    step.substeps = 0u;
    step.iterations = 0u;
    step.max_it_substep = 0u;
    step.dt_min = 3.4e38;
    step.dt_max = 0.0;
    step.max_density_error = 0.0;
    atomicStore(&step.clamped, 0u);
    atomicStore(&step.grid_clamped, 0u);
}

// timestep.rs adaptive_dt + substeps_for_frame, one substep at a time.
@compute @workgroup_size(1)
fn plan() {
    let v_max = bitcast<f32>(atomicLoad(&step.v_max_bits));
    let a_max = bitcast<f32>(atomicLoad(&step.a_max_bits));
    let rho_max = bitcast<f32>(atomicLoad(&step.rho_max_bits));
    step.v_max_prev = v_max;
    step.a_max_prev = a_max;
    step.it = 0u;
    step.converged = 0u;
    let eps = params.solve.y;
    let left = params.iters.z - min(step.substeps, params.iters.z);
    if step.remaining <= eps || left == 0u {
        step.dt = 0.0;
        return;
    }
    if step.fixed_dt > 0.0 {
        commit_dt(min(step.fixed_dt, step.remaining));
        return;
    }
    let h = params.kern0.x;
    var dt = params.dt_cond.w;
    // Tait: the local sound speed grows with compression, c = c0 (ρ/ρ0)^((γ−1)/2); use the
    // most compressed particle (cpu.rs dt_limit).
    var c = params.visc.z;
    if SOLVER == WCSPH {
        let x = max(rho_max / params.fluid.x, 1.0);
        if params.fluid.w == 7.0 {
            c *= x * x * x;
        } else {
            c *= pow(x, 0.5 * (params.fluid.w - 1.0));
        }
    }
    let speed = c + v_max;
    if speed > 0.0 { let c = params.dt_cond.x * h / speed; if c > 0.0 && c < dt { dt = c; } }
    let nu = max(params.visc.x, params.visc.y);
    if nu > 0.0 { let c = params.dt_cond.y * 0.125 * h * h / nu; if c > 0.0 && c < dt { dt = c; } }
    if a_max > 0.0 { let c = params.dt_cond.z * sqrt(h / a_max); if c > 0.0 && c < dt { dt = c; } }
    let n = max(ceil(step.remaining / dt), 1.0);
    if n <= f32(left) {
        dt = step.remaining / n;
    }
    commit_dt(dt);
}

fn commit_dt(dt: f32) {
    let eps = params.solve.y;
    step.dt = dt;
    step.remaining -= dt;
    if step.remaining < eps { step.remaining = 0.0; }
    step.simulated += dt;
    step.substeps += 1u;
    step.dt_min = min(step.dt_min, dt);
    step.dt_max = max(step.dt_max, dt);
    atomicStore(&step.v_max_bits, 0u);
    atomicStore(&step.a_max_bits, 0u);
    atomicStore(&step.rho_max_bits, 0u);
}

// ---------------------------------------------------------------- sort passes

@compute @workgroup_size(SCAN_WG)
fn clear_counts(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x < params.grid_dims.w { atomicStore(&cell_count[gid.x], 0u); }
}

@compute @workgroup_size(WG)
fn grid_count(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.counts.x { return; }
    let p = src_pos[i].xyz;
    let c = cell_coord(p, params.grid_origin, params.grid_dims);
    let f = floor((p - params.grid_origin.xyz) * params.grid_origin.w);
    if any(vec3<f32>(c) != f) { atomicAdd(&step.grid_clamped, 1u); }
    let cell = linear(c, params.grid_dims);
    cell_of[i] = cell;
    rank[i] = atomicAdd(&cell_count[cell], 1u);
}

var<workgroup> scan_tmp: array<u32, SCAN_WG>;

// Exclusive scan of each block of SCAN_BLOCK cell counts; block totals to block_sums.
@compute @workgroup_size(SCAN_WG)
fn scan_blocks(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let cells = params.grid_dims.w;
    let base = wid.x * SCAN_BLOCK + lid.x * 4u;
    var v: array<u32, 4>;
    var sum = 0u;
    for (var k = 0u; k < 4u; k++) {
        let c = base + k;
        var x = 0u;
        if c < cells { x = atomicLoad(&cell_count[c]); }
        v[k] = sum;
        sum += x;
    }
    scan_tmp[lid.x] = sum;
    workgroupBarrier();
    // Hillis–Steele inclusive scan of the per-thread sums.
    for (var off = 1u; off < SCAN_WG; off <<= 1u) {
        var add = 0u;
        if lid.x >= off { add = scan_tmp[lid.x - off]; }
        workgroupBarrier();
        scan_tmp[lid.x] += add;
        workgroupBarrier();
    }
    let before = scan_tmp[lid.x] - sum;
    for (var k = 0u; k < 4u; k++) {
        let c = base + k;
        if c < cells { sort_cell_start[c] = before + v[k]; }
    }
    if lid.x == SCAN_WG - 1u { block_sums[wid.x] = scan_tmp[lid.x]; }
}

// Exclusive scan of the block totals, in one workgroup, chunk by chunk.
@compute @workgroup_size(SCAN_WG)
fn scan_block_sums(@builtin(local_invocation_id) lid: vec3<u32>) {
    let blocks = params.counts.w;
    var carry = 0u;
    for (var base = 0u; base < blocks; base += SCAN_WG) {
        let b = base + lid.x;
        var x = 0u;
        if b < blocks { x = block_sums[b]; }
        scan_tmp[lid.x] = x;
        workgroupBarrier();
        for (var off = 1u; off < SCAN_WG; off <<= 1u) {
            var add = 0u;
            if lid.x >= off { add = scan_tmp[lid.x - off]; }
            workgroupBarrier();
            scan_tmp[lid.x] += add;
            workgroupBarrier();
        }
        if b < blocks { block_sums[b] = carry + scan_tmp[lid.x] - x; }
        carry += scan_tmp[SCAN_WG - 1u];
        workgroupBarrier();
    }
}

@compute @workgroup_size(SCAN_WG)
fn scan_add(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    let cells = params.grid_dims.w;
    if c < cells { sort_cell_start[c] += block_sums[c / SCAN_BLOCK]; }
    if c == 0u { sort_cell_start[cells] = params.counts.x; }
}

// Counting-sort scatter: slot = start of the cell + rank within it; permutes pos, vel, id.
fn scatter(i: u32) {
    let slot = sort_cell_start[cell_of[i]] + rank[i];
    dst_pos[slot] = src_pos[i];
    dst_vel[slot] = src_vel[i];
    dst_id[slot] = src_id[i];
}

// A substep's sort. When the plan found no time left the particles keep their slots (an
// identity copy keeps the ping-pong parity), so per-particle results of the last real
// substep (densities, pressures) still belong to the particles in those slots.
@compute @workgroup_size(WG)
fn reorder(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.counts.x { return; }
    if step.dt > 0.0 {
        scatter(i);
    } else {
        dst_pos[i] = src_pos[i];
        dst_vel[i] = src_vel[i];
        dst_id[i] = src_id[i];
    }
}

// A sort whatever the plan said (derived fields after the frame; boundary bodies).
@compute @workgroup_size(WG)
fn reorder_always(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.counts.x { return; }
    scatter(i);
}

// ---------------------------------------------------------------- physics passes

fn live(i: u32) -> bool {
    return i < params.counts.x && step.dt > 0.0;
}

// ρ_i = Σ_j m W + Σ_b ψ_b W (seed eq. 5 corrected; Akinci eq. 6), the equation of state,
// and for dfsph α_i and the neighbour count (cpu.rs density_pass).
fn density_at(i: u32) {
    let xi = pos[i].xyz;
    let m = params.gravity.w;
    let h2 = params.kern0.y;
    var d = 0.0;
    var count = 0u;
    var g_sum = vec3<f32>(0.0);
    var g2 = 0.0;
    let fr = rows_around(xi, params.grid_origin, params.grid_dims);
    for (var row = 0u; row < fr.count; row++) {
        let slots = fluid_row(fr, row);
        for (var j = slots.x; j < slots.y; j++) {
            let x = xi - pos[j].xyz;
            let r2 = dot(x, x);
            if r2 < h2 {
                let r = sqrt(r2);
                d += m * w_density(r);
                count += 1u;
                if SOLVER == DFSPH {
                    let g = cubic_grad(x, r) * m;
                    g_sum += g;
                    g2 += dot(g, g);
                }
            }
        }
    }
    let br = rows_around(xi, params.bgrid_origin, params.bgrid_dims);
    for (var row = 0u; row < br.count; row++) {
        let slots = boundary_row(br, row);
        for (var k = slots.x; k < slots.y; k++) {
            let x = xi - bpos[k].xyz;
            let r2 = dot(x, x);
            if r2 < h2 {
                let r = sqrt(r2);
                d += bpos[k].w * w_density(r);
                count += 1u;
                if SOLVER == DFSPH { g_sum += cubic_grad(x, r) * bpos[k].w; }
            }
        }
    }
    let rho0 = params.fluid.x;
    var s = scal[i];
    s.x = d;
    aux[i].x = f32(count);
    if SOLVER == MUELLER {
        var p = params.fluid.y * (d - rho0);
        if params.solve.z > 0.0 { p = max(p, 0.0); }
        s.y = p;
        s.z = max(p, 0.0) / (d * d);
    } else if SOLVER == WCSPH {
        let p = max(params.fluid.z * (tait_power(d / rho0) - 1.0), 0.0);
        s.y = p;
        s.z = p / (d * d);
    } else {
        let denom = dot(g_sum, g_sum) + g2;
        s.w = select(0.0, 1.0 / denom, denom > params.visc.w);
    }
    scal[i] = s;
    // Mean compression ⟨max(ρ − ρ0, 0)⟩/ρ0 for the report (reduced by partial_sums).
    aux[i].y = max(d - rho0, 0.0) / rho0;
}

@compute @workgroup_size(WG)
fn density(@builtin(global_invocation_id) gid: vec3<u32>) {
    if !live(gid.x) { return; }
    density_at(gid.x);
    atomicMax(&step.rho_max_bits, float_bits(scal[gid.x].x));
}

// Density for the derived fields after the frame's last substep (whatever dt was).
@compute @workgroup_size(WG)
fn density_for_derived(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x >= params.counts.x { return; }
    density_at(gid.x);
}

// Non-negative IEEE floats order like their bit patterns, so atomicMax on the bits
// is a float maximum (NaN is left out).
fn float_bits(x: f32) -> u32 {
    if x == x && x >= 0.0 { return bitcast<u32>(min(x, 3.0e38)); }
    return 0u;
}

// mueller2003 and wcsph: a_i from pressure, viscosity, walls and gravity (cpu.rs explicit_forces).
@compute @workgroup_size(WG)
fn explicit_forces(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let xi = pos[i].xyz;
    let vi = vel[i].xyz;
    let si = scal[i];
    let m = params.gravity.w;
    let h2 = params.kern0.y;
    let nu = params.visc.x;
    let mu = params.fluid.x * nu;
    var a = vec3<f32>(0.0);
    var f = vec3<f32>(0.0);
    let fr = rows_around(xi, params.grid_origin, params.grid_dims);
    for (var row = 0u; row < fr.count; row++) {
        let slots = fluid_row(fr, row);
        for (var j = slots.x; j < slots.y; j++) {
            let x = xi - pos[j].xyz;
            let r2 = dot(x, x);
            if r2 < h2 {
                let r = sqrt(r2);
                let sj = scal[j];
                if SOLVER == MUELLER {
                    // Seed eqs. (7), (8) corrected (docs/sph.md), divided by ρ_i (eq. 12).
                    let mj = m / sj.x;
                    f -= spiky_grad(x, r) * (mj * (si.y + sj.y) * 0.5);
                    f += (vel[j].xyz - vi) * (mu * mj * visc_laplacian(r));
                } else {
                    let grad = cubic_grad(x, r);
                    a -= grad * (m * (si.z + sj.z));
                    a += visc_monaghan(nu, m / sj.x, vi - vel[j].xyz, x, r, grad);
                }
            }
        }
    }
    if SOLVER == MUELLER { a += f / si.x; }
    let br = rows_around(xi, params.bgrid_origin, params.bgrid_dims);
    for (var row = 0u; row < br.count; row++) {
        let slots = boundary_row(br, row);
        for (var k = slots.x; k < slots.y; k++) {
            let x = xi - bpos[k].xyz;
            let r2 = dot(x, x);
            if r2 < h2 {
                a += boundary_accel(x, sqrt(r2), bpos[k].w, vi - bvel[k].xyz, si.x, si.z);
            }
        }
    }
    a += params.gravity.xyz;
    accel[i] = vec4<f32>(a, accel[i].w);
    atomicMax(&step.a_max_bits, float_bits(length(a)));
}

// dfsph: gravity and viscosity (cpu.rs nonpressure_accel).
@compute @workgroup_size(WG)
fn nonpressure_accel(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let xi = pos[i].xyz;
    let vi = vel[i].xyz;
    let m = params.gravity.w;
    let h2 = params.kern0.y;
    let nu = params.visc.x;
    var a = params.gravity.xyz;
    if nu > 0.0 {
        let fr = rows_around(xi, params.grid_origin, params.grid_dims);
        for (var row = 0u; row < fr.count; row++) {
            let slots = fluid_row(fr, row);
            for (var j = slots.x; j < slots.y; j++) {
                let x = xi - pos[j].xyz;
                let r2 = dot(x, x);
                if r2 < h2 {
                    let r = sqrt(r2);
                    a += visc_monaghan(nu, m / scal[j].x, vi - vel[j].xyz, x, r, cubic_grad(x, r));
                }
            }
        }
    }
    if params.visc.y > 0.0 {
        let br = rows_around(xi, params.bgrid_origin, params.bgrid_dims);
        for (var row = 0u; row < br.count; row++) {
            let slots = boundary_row(br, row);
            for (var k = slots.x; k < slots.y; k++) {
                let x = xi - bpos[k].xyz;
                let r2 = dot(x, x);
                if r2 < h2 {
                    a += boundary_accel(x, sqrt(r2), bpos[k].w, vi - bvel[k].xyz, scal[i].x, 0.0);
                }
            }
        }
    }
    accel[i] = vec4<f32>(a, accel[i].w);
    atomicMax(&step.a_max_bits, float_bits(length(a)));
    // κ sums restart each substep (cpu.rs substep: kappa_sum.fill(0) before the solves).
}

// v += dt a, then the velocity inputs (cpu.rs integrate_velocity).
@compute @workgroup_size(WG)
fn integrate(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let dt = step.dt;
    var vi = vel[i].xyz + accel[i].xyz * dt;
    let xi = pos[i].xyz;
    for (var k = 0u; k < params.counts.z; k++) {
        let inp = inputs[k];
        let d = xi - inp.center_radius.xyz;
        if dot(d, d) < inp.center_radius.w * inp.center_radius.w {
            vi += (inp.velocity_strength.xyz - vi) * clamp(inp.velocity_strength.w, 0.0, 1.0);
        }
    }
    vel[i] = vec4<f32>(vi, 0.0);
}

// x += dt v (seed eq. 13), then the safety net: clamp into the tank, drop the outward
// normal velocity (cpu.rs advect).
@compute @workgroup_size(WG)
fn advect(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let lo = params.tank_lo.xyz;
    let hi = params.tank_hi.xyz;
    var vi = vel[i].xyz;
    let xn = pos[i].xyz + vi * step.dt;
    let xc = clamp(xn, lo, hi);
    if any(xc != xn) {
        let out_lo = (xn < lo) & (vi < vec3<f32>(0.0));
        let out_hi = (xn > hi) & (vi > vec3<f32>(0.0));
        vi = select(vi, vec3<f32>(0.0), out_lo | out_hi);
        vel[i] = vec4<f32>(vi, 0.0);
        atomicAdd(&step.clamped, 1u);
    }
    pos[i] = vec4<f32>(xc, 0.0);
    atomicMax(&step.v_max_bits, float_bits(length(vi)));
}

// DFSPH (Bender & Koschier 2015/2017) (a): density change predicted from the current
// velocities → κ_i and the per-particle error (cpu.rs dfsph_solve).
fn dfsph_kappa(i: u32, divergence: bool) {
    let xi = pos[i].xyz;
    let vi = vel[i].xyz;
    let m = params.gravity.w;
    let h2 = params.kern0.y;
    let dt = step.dt;
    var drho = 0.0;
    let fr = rows_around(xi, params.grid_origin, params.grid_dims);
    for (var row = 0u; row < fr.count; row++) {
        let slots = fluid_row(fr, row);
        for (var j = slots.x; j < slots.y; j++) {
            let x = xi - pos[j].xyz;
            let r2 = dot(x, x);
            if r2 < h2 { drho += m * dot(vi - vel[j].xyz, cubic_grad(x, sqrt(r2))); }
        }
    }
    let br = rows_around(xi, params.bgrid_origin, params.bgrid_dims);
    for (var row = 0u; row < br.count; row++) {
        let slots = boundary_row(br, row);
        for (var k = slots.x; k < slots.y; k++) {
            let x = xi - bpos[k].xyz;
            let r2 = dot(x, x);
            if r2 < h2 { drho += bpos[k].w * dot(vi - bvel[k].xyz, cubic_grad(x, sqrt(r2))); }
        }
    }
    let rho0 = params.fluid.x;
    let alpha = scal[i].w;
    var e: f32;
    if divergence {
        // Only compression, and not at a sparse free surface (< 20 neighbours in 3D).
        var d = max(drho, 0.0);
        if aux[i].x < 20.0 { d = 0.0; }
        scal[i].z = d / dt * alpha;
        e = d * dt;
    } else {
        e = max(scal[i].x + dt * drho - rho0, 0.0);
        scal[i].z = e / (dt * dt) * alpha;
    }
    aux[i].y = e / rho0;
}

fn solving() -> bool {
    return step.dt > 0.0 && step.converged == 0u;
}

@compute @workgroup_size(WG)
fn dfsph_kappa_divergence(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x == 0u { step.solve_mode = 1u; }
    if !live(gid.x) || step.converged != 0u { return; }
    dfsph_kappa(gid.x, true);
}

@compute @workgroup_size(WG)
fn dfsph_kappa_density(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x == 0u { step.solve_mode = 2u; }
    if !live(gid.x) || step.converged != 0u { return; }
    dfsph_kappa(gid.x, false);
}

// (b) v_i −= dt (Σ_j m (κ_i + κ_j)∇W_ij + Σ_b ψ_b · mirror · κ_i ∇W_ib); κ sums for output.
@compute @workgroup_size(WG)
fn dfsph_update_velocity(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.counts.x || !solving() { return; }
    let xi = pos[i].xyz;
    let m = params.gravity.w;
    let h2 = params.kern0.y;
    let ki = scal[i].z;
    var dv = vec3<f32>(0.0);
    let fr = rows_around(xi, params.grid_origin, params.grid_dims);
    for (var row = 0u; row < fr.count; row++) {
        let slots = fluid_row(fr, row);
        for (var j = slots.x; j < slots.y; j++) {
            let x = xi - pos[j].xyz;
            let r2 = dot(x, x);
            if r2 < h2 { dv += cubic_grad(x, sqrt(r2)) * (m * (ki + scal[j].z)); }
        }
    }
    if ki != 0.0 {
        let br = rows_around(xi, params.bgrid_origin, params.bgrid_dims);
        for (var row = 0u; row < br.count; row++) {
            let slots = boundary_row(br, row);
            for (var k = slots.x; k < slots.y; k++) {
                let x = xi - bpos[k].xyz;
                let r2 = dot(x, x);
                if r2 < h2 { dv += cubic_grad(x, sqrt(r2)) * (bpos[k].w * mirror() * ki); }
            }
        }
    }
    vel[i] = vec4<f32>(vel[i].xyz - dv * step.dt, 0.0);
    accel[i].w += ki;
}

@compute @workgroup_size(WG)
fn dfsph_begin_substep(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    accel[i].w = 0.0;
}

// Equivalent pressure for output and boundary forces: κ ≡ p/ρ² (cpu.rs substep).
@compute @workgroup_size(WG)
fn dfsph_pressure(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let ks = accel[i].w;
    let rho = scal[i].x;
    scal[i].z = ks;
    scal[i].y = ks * rho * rho;
}

var<workgroup> red_tmp: array<f32, SCAN_WG>;

// Per-workgroup sums of aux.y (the per-particle error) into partials.
@compute @workgroup_size(SCAN_WG)
fn partial_sums(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>,
                @builtin(global_invocation_id) gid: vec3<u32>) {
    var x = 0.0;
    if gid.x < params.counts.x { x = aux[gid.x].y; }
    red_tmp[lid.x] = x;
    workgroupBarrier();
    for (var off = SCAN_WG / 2u; off > 0u; off >>= 1u) {
        if lid.x < off { red_tmp[lid.x] += red_tmp[lid.x + off]; }
        workgroupBarrier();
    }
    if lid.x == 0u { partials[wid.x] = red_tmp[0]; }
}

// Mean error from the partials; the dfsph convergence test; the report's maximum.
@compute @workgroup_size(SCAN_WG)
fn finish_error(@builtin(local_invocation_id) lid: vec3<u32>) {
    let groups = (params.counts.x + SCAN_WG - 1u) / SCAN_WG;
    var x = 0.0;
    for (var g = lid.x; g < groups; g += SCAN_WG) { x += partials[g]; }
    red_tmp[lid.x] = x;
    workgroupBarrier();
    for (var off = SCAN_WG / 2u; off > 0u; off >>= 1u) {
        if lid.x < off { red_tmp[lid.x] += red_tmp[lid.x + off]; }
        workgroupBarrier();
    }
    if lid.x != 0u || step.dt <= 0.0 { return; }
    let err = red_tmp[0] / f32(max(params.counts.x, 1u));
    let mode = step.solve_mode;
    if mode == 0u {
        step.max_density_error = max(step.max_density_error, err);
        return;
    }
    if step.converged != 0u { return; }
    let min_it = select(params.iters.x, 0u, mode == 1u);
    step.last_error = err;
    if (step.it >= min_it && err <= params.solve.x) || step.it >= params.iters.y {
        step.converged = 1u;
        step.iterations += step.it;
        if mode == 2u {
            step.max_it_substep = max(step.max_it_substep, step.it);
            step.max_density_error = max(step.max_density_error, err);
        }
    } else {
        step.it += 1u;
    }
}

// Between the divergence and the density solve: a fresh convergence flag.
@compute @workgroup_size(1)
fn reset_solve() {
    if step.converged == 0u && step.dt > 0.0 {
        // The dispatched iterations ran out before convergence: count them anyway.
        step.iterations += step.it;
        if step.solve_mode == 2u {
            step.max_it_substep = max(step.max_it_substep, step.it);
            step.max_density_error = max(step.max_density_error, step.last_error);
        }
    }
    step.converged = 0u;
    step.it = 0u;
    step.solve_mode = 0u;
}

// The report's density error for the explicit solvers.
@compute @workgroup_size(1)
fn mode_report() {
    step.solve_mode = 0u;
}

// Fluid force on each boundary particle, F_b = −Σ_i m a_{i←b} (Akinci eq. 11).
@compute @workgroup_size(WG)
fn boundary_forces(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if b >= params.counts.y || step.dt <= 0.0 { return; }
    let xb = bpos[b].xyz;
    let psi = bpos[b].w;
    let vb = bvel[b].xyz;
    let m = params.gravity.w;
    let h2 = params.kern0.y;
    var sum = vec3<f32>(0.0);
    let fr = rows_around(xb, params.grid_origin, params.grid_dims);
    for (var row = 0u; row < fr.count; row++) {
        let slots = fluid_row(fr, row);
        for (var i = slots.x; i < slots.y; i++) {
            let x = xb - pos[i].xyz;
            let r2 = dot(x, x);
            if r2 < h2 {
                sum -= boundary_accel(-x, sqrt(r2), psi, vel[i].xyz - vb, scal[i].x, scal[i].z) * m;
            }
        }
    }
    bforce[b] = vec4<f32>(sum, 0.0);
}

// Derived fields for consumers that asked (cpu.rs update_derived): speed and shear rate
// γ̇ = √(2 D:D), D = ½(∇v + ∇vᵀ), ∇v_i ≈ Σ_j V_j (v_j − v_i) ⊗ ∇W_ij.
override DERIVED_SHEAR: bool = false;

@compute @workgroup_size(WG)
fn derived(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.counts.x { return; }
    let vi = vel[i].xyz;
    aux[i].z = length(vi);
    if !DERIVED_SHEAR { return; }
    let xi = pos[i].xyz;
    let m = params.gravity.w;
    let h2 = params.kern0.y;
    var l = mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    let fr = rows_around(xi, params.grid_origin, params.grid_dims);
    for (var row = 0u; row < fr.count; row++) {
        let slots = fluid_row(fr, row);
        for (var j = slots.x; j < slots.y; j++) {
            let x = xi - pos[j].xyz;
            let r2 = dot(x, x);
            if r2 < h2 {
                let g = w_grad(x, sqrt(r2));
                let dv = (vel[j].xyz - vi) * (m / scal[j].x);
                l += mat3x3<f32>(dv * g.x, dv * g.y, dv * g.z);
            }
        }
    }
    let br = rows_around(xi, params.bgrid_origin, params.bgrid_dims);
    for (var row = 0u; row < br.count; row++) {
        let slots = boundary_row(br, row);
        for (var k = slots.x; k < slots.y; k++) {
            let x = xi - bpos[k].xyz;
            let r2 = dot(x, x);
            if r2 < h2 {
                let g = w_grad(x, sqrt(r2));
                let dv = (bvel[k].xyz - vi) * (bpos[k].w / params.fluid.x);
                l += mat3x3<f32>(dv * g.x, dv * g.y, dv * g.z);
            }
        }
    }
    let d = (l + transpose(l)) * 0.5;
    let dd = dot(d[0], d[0]) + dot(d[1], d[1]) + dot(d[2], d[2]);
    aux[i].w = sqrt(2.0 * dd);
}
