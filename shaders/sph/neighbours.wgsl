// The neighbour search of the physics passes (composed after common.wgsl, before the
// pass's own file): group 1 bindings 0–3, the same in every pass that includes it
// (gpu/mod.rs `neighbour_entries`, `Buffers::neighbours`). The pass declares its own
// bindings from 4 on.

@group(1) @binding(0) var<storage, read> cell_start: array<u32>;
@group(1) @binding(1) var<storage, read> bpos: array<vec4<f32>>;   // xyz, w ψ
@group(1) @binding(2) var<storage, read> bvel: array<vec4<f32>>;
@group(1) @binding(3) var<storage, read> bcell_start: array<u32>;

// Slot range [x, y) of the fluid particles in candidate row `row`.
fn fluid_row(r: Rows, row: u32) -> vec2<u32> {
    let c = row_cells(r, row, params.grid.dims);
    return vec2<u32>(cell_start[c.x], cell_start[c.y + 1u]);
}

// Slot range [x, y) of the boundary particles in candidate row `row`.
fn boundary_row(r: Rows, row: u32) -> vec2<u32> {
    let c = row_cells(r, row, params.boundary_grid.dims);
    return vec2<u32>(bcell_start[c.x], bcell_start[c.y + 1u]);
}
