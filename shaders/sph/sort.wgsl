// The counting sort (gpu/sort.rs; grid.rs): cell counts, an exclusive scan of them, the
// scatter. Sorts the fluid every substep and, with the boundary's params copy in group 0,
// the boundary particles of moving bodies.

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

@compute @workgroup_size(SCAN_WG)
fn clear_counts(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x < params.grid.cells { atomicStore(&cell_count[gid.x], 0u); }
}

@compute @workgroup_size(WG)
fn grid_count(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.counts.fluid { return; }
    let p = src_pos[i].xyz;
    let c = cell_coord(p, params.grid);
    let f = floor((p - params.grid.origin) * params.grid.inv_cell_size);
    if any(vec3<f32>(c) != f) { atomicAdd(&step.grid_clamped, 1u); }
    let cell = linear(c, params.grid.dims);
    cell_of[i] = cell;
    rank[i] = atomicAdd(&cell_count[cell], 1u);
}

var<workgroup> scan_tmp: array<u32, SCAN_WG>;

// Exclusive scan of each block of SCAN_BLOCK cell counts; block totals to block_sums.
@compute @workgroup_size(SCAN_WG)
fn scan_blocks(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let cells = params.grid.cells;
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
    let blocks = params.counts.scan_blocks;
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
    let cells = params.grid.cells;
    if c < cells { sort_cell_start[c] += block_sums[c / SCAN_BLOCK]; }
    if c == 0u { sort_cell_start[cells] = params.counts.fluid; }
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
    if i >= params.counts.fluid { return; }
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
    if i >= params.counts.fluid { return; }
    scatter(i);
}
