//! Boundary particles (Akinci, Ihmsen, Akinci, Solenthaler & Teschner 2012, "Versatile
//! rigid-fluid coupling for incompressible SPH", ACM TOG 31(4)).
//!
//! Each boundary particle b carries ψ_b, its "mass" seen by the fluid (Akinci eq. 4:
//! ψ_b = ρ0 V_b). It contributes
//! - to the fluid density: ρ_i += Σ_b ψ_b W(x_i − x_b)  (Akinci eq. 6);
//! - to the pressure acceleration: a_i −= Σ_b ψ_b · f · p_i/ρ_i² · ∇W(x_i − x_b), with f = 1
//!   as in Akinci eq. (10) (energy-consistent) for mueller2003 and wcsph, and f = 2 (pressure
//!   mirroring p_b = p_i, ρ_b = ρ_i in the symmetric formula) for dfsph; `cpu::mirror` gives
//!   the measured reasons.
//! - the reaction on the boundary particle is the opposite force (Akinci eq. 11), which is
//!   what [`BoundarySet::forces`] holds, for props to sum force and torque.
//!
//! **Sampling choice.** The tank walls are sampled with the fluid spacing in
//! ⌈h/s⌉ = 2 layers behind the wall surface (at depths s/2 and 3s/2, like fluid particles that
//! sit half a spacing inside), edges and corners included, and every boundary particle gets
//! ψ_b = ρ0·s³ — exactly the fluid particle mass. The cubic
//! spline at h = 2s sums to 1 on this lattice (see `kernels` tests), so a fluid particle at the
//! wall sees the same density as in the interior: no deficit near the wall (which makes
//! particles stick) and no excess near edges and corners, where Akinci's single-layer volume
//! ψ_b = ρ0 / Σ_k W(x_b − x_k) (eq. 5) is only an approximation. The single-layer form is
//! provided as [`BoundarySet::compute_akinci_psi`] for surfaces sampled in one layer
//! (moving props later).

use crate::grid::{UniformGrid, permute};
use crate::params::Tank;
use glam::{Quat, Vec3, Vec4};

/// Boundary particles with their neighbour grid. All arrays are in the grid's slot order.
#[derive(Clone, Debug)]
pub struct BoundarySet {
    /// Positions (xyz; w = 0): [`Self::positions`]. Private, so that only the set's own
    /// methods change them, and each renews [`Self::version`].
    positions: Vec<Vec4>,
    /// ψ_b = ρ0·V_b (kg): the boundary particle's mass as seen by the fluid (Akinci eq. 4).
    pub psi: Vec<f32>,
    /// Velocities (xyz; zero for the static tank; moving props set them).
    pub velocities: Vec<Vec4>,
    /// Force of the fluid on each boundary particle (N), filled each substep: every
    /// particle's when `SphParams::compute_boundary_forces` is set, else the bodies' (what
    /// their impulses sum), the tank's walls left at 0.
    pub forces: Vec<Vec4>,
    /// Neighbour grid over the boundary particles.
    pub grid: UniformGrid,
    /// Where each slot's particle comes from: index into the source arrays below.
    pub slot_source: Vec<u32>,
    /// Source particles in insertion order: world positions of static ones, body-frame
    /// positions of rigid-body ones.
    src_points: Vec<Vec3>,
    src_psi: Vec<f32>,
    /// Body of each source particle ([`STATIC`] for the tank).
    src_body: Vec<u32>,
    bodies: Vec<Body>,
    scratch4: Vec<Vec4>,
    impulse_scratch: Vec<BodyForce>,
    /// Renewed whenever the positions change ([`Self::version`]).
    version: u64,
}

/// A version no set has had: what the sets' `version` takes whenever their positions change.
fn new_version() -> u64 {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);
    NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

/// `src_body` of particles that do not move.
pub const STATIC: u32 = u32::MAX;

/// Which body each slot's particle belongs to ([`BoundarySet::forces_mut`]).
#[derive(Clone, Copy)]
pub(crate) struct SlotBodies<'a> {
    slot_source: &'a [u32],
    src_body: &'a [u32],
}

impl SlotBodies<'_> {
    /// Whether the particle in `slot` belongs to a body (a prop), not to the tank.
    #[inline]
    pub(crate) fn moves(&self, slot: usize) -> bool {
        self.src_body[self.slot_source[slot] as usize] != STATIC
    }
}

/// A rigid body sampled by boundary particles (a prop), addressed by handle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct BodyHandle(pub u32);

/// A rigid body's motion over the coming frame: pose at the frame start and constant
/// velocities, so each substep places the particles at x(t) = p + v t + R(ω t) q x_local.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyMotion {
    pub position: Vec3,
    pub rotation: Quat,
    pub linear_velocity: Vec3,
    pub angular_velocity: Vec3,
}

impl Default for BodyMotion {
    fn default() -> Self {
        BodyMotion {
            position: Vec3::ZERO,
            rotation: Quat::IDENTITY,
            linear_velocity: Vec3::ZERO,
            angular_velocity: Vec3::ZERO,
        }
    }
}

impl BodyMotion {
    /// Position and rotation `t` seconds after the motion was set.
    pub fn pose_at(&self, t: f32) -> (Vec3, Quat) {
        let spin = Quat::from_scaled_axis(self.angular_velocity * t);
        (
            self.position + self.linear_velocity * t,
            spin * self.rotation,
        )
    }
}

/// The fluid's force on a body (N) and its torque about the body's position (N·m).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BodyForce {
    pub force: Vec3,
    pub torque: Vec3,
    /// Fraction of the body's boundary particles that had fluid neighbours, averaged over
    /// the same time: 0 out of the water, about the submerged share of the surface in it.
    pub wetted: f32,
}

/// What the water did to the bodies over its last `advance` call, a frame or (props
/// coupled) a fixed step ([`crate::Water::body_forces`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BodyForces {
    /// The mean force on each body over that call (index = handle).
    pub bodies: Vec<BodyForce>,
    /// The fastest fluid particle at the end of that frame (m/s), what the props' limiter
    /// holds a driven prop to. On the GPU it comes back with the forces; the frame's
    /// report, read back apart, may still be a frame older.
    pub v_max: f32,
}

#[derive(Clone, Debug)]
struct Body {
    motion: BodyMotion,
    /// Seconds since `motion` was set (advanced by the solver's substeps).
    t: f32,
    /// ∫ F dt and ∫ τ dt since [`BoundarySet::reset_impulses`], and the time they cover.
    impulse: Vec3,
    angular_impulse: Vec3,
    /// ∫ (wetted fraction) dt.
    wet_time: f32,
    duration: f32,
    /// Number of boundary particles of the body.
    particles: u32,
}

/// The tank walls' lattice ([`BoundarySet::tank`]) for a tank of extent `ext`: cells per
/// axis inside the tank, and the layers L behind each wall. Depths (k + ½)s for k < L; the
/// first omitted one, (L + ½)s, is beyond h for L = ⌈h/s⌉, so a fluid particle even on the
/// wall surface has complete support. In f64, so a scene's estimate cannot overflow.
pub fn tank_lattice(ext: glam::DVec3, spacing: f64, h: f64) -> (glam::DVec3, f64) {
    let n = (ext / spacing).round().max(glam::DVec3::ONE);
    (n, layers(spacing, h))
}

/// Layers of boundary particles under a solid's surface, L = ⌈h/s⌉, for a lattice of
/// spacing `spacing` and support radius `h`: the tank's walls and the props' shells.
pub fn layers(spacing: f64, h: f64) -> f64 {
    (h / spacing - 1e-4).ceil().max(1.0)
}

/// How many particles [`BoundarySet::tank`] places, and the padding of its grid (m).
pub fn tank_wall_count(ext: glam::DVec3, spacing: f64, h: f64) -> (f64, f64) {
    let (n, layers) = tank_lattice(ext, spacing, h);
    let outer = n + 2.0 * layers;
    (
        outer.x * outer.y * outer.z - n.x * n.y * n.z,
        layers * spacing,
    )
}

impl BoundarySet {
    /// Boundary particles from arbitrary points with given ψ, sorted into a grid of cell size
    /// `h` covering `[min, max]` (which should contain all points).
    pub fn from_points(points: &[Vec3], psi: &[f32], min: Vec3, max: Vec3, h: f32) -> Self {
        assert_eq!(points.len(), psi.len());
        let n = points.len();
        let pos: Vec<Vec4> = points.iter().map(|p| p.extend(0.0)).collect();
        let mut grid = UniformGrid::new(min, max, h, n);
        grid.track_blocks();
        grid.build(&pos);
        let mut positions = vec![Vec4::ZERO; n];
        let mut psi_sorted = vec![0.0; n];
        permute(&grid.sorted[..n], &pos, &mut positions);
        permute(&grid.sorted[..n], psi, &mut psi_sorted);
        // The grid's cell ranges now refer to the permuted arrays.
        Self {
            positions,
            psi: psi_sorted,
            velocities: vec![Vec4::ZERO; n],
            forces: vec![Vec4::ZERO; n],
            slot_source: grid.sorted[..n].to_vec(),
            grid,
            src_points: points.to_vec(),
            src_psi: psi.to_vec(),
            src_body: vec![STATIC; n],
            bodies: Vec::new(),
            scratch4: vec![Vec4::ZERO; n],
            impulse_scratch: Vec::new(),
            version: new_version(),
        }
    }

    /// Adds a rigid body whose surface is sampled by `local_points` (body frame) with
    /// boundary masses `psi` (e.g. [`akinci_psi`] of the sampling). Reallocates: call at
    /// set-up, not per frame.
    pub fn add_body(
        &mut self,
        local_points: &[Vec3],
        psi: &[f32],
        motion: BodyMotion,
    ) -> BodyHandle {
        assert_eq!(local_points.len(), psi.len());
        let id = self.bodies.len() as u32;
        self.bodies.push(Body {
            motion,
            t: 0.0,
            impulse: Vec3::ZERO,
            angular_impulse: Vec3::ZERO,
            wet_time: 0.0,
            duration: 0.0,
            particles: local_points.len() as u32,
        });
        self.src_points.extend_from_slice(local_points);
        self.src_psi.extend_from_slice(psi);
        self.src_body
            .extend(std::iter::repeat_n(id, local_points.len()));
        let n = self.src_points.len();
        self.positions.resize(n, Vec4::ZERO);
        self.psi.resize(n, 0.0);
        self.velocities.resize(n, Vec4::ZERO);
        self.forces.resize(n, Vec4::ZERO);
        self.slot_source.resize(n, 0);
        self.scratch4.resize(n, Vec4::ZERO);
        let (min, max) = (
            self.grid.origin + Vec3::splat(self.grid.cell_size),
            self.grid_max(),
        );
        self.grid = UniformGrid::new(min, max, self.grid.cell_size, n);
        self.grid.track_blocks();
        self.place(0.0);
        BodyHandle(id)
    }

    fn grid_max(&self) -> Vec3 {
        self.grid.origin + (self.grid.dims.as_vec3() - Vec3::ONE) * self.grid.cell_size
    }

    pub fn body_count(&self) -> usize {
        self.bodies.len()
    }

    /// Number of boundary particles of each body.
    pub fn body_particle_counts(&self) -> impl Iterator<Item = u32> + '_ {
        self.bodies.iter().map(|b| b.particles)
    }

    /// True when some particles move, so the set is re-sorted every substep.
    pub fn is_dynamic(&self) -> bool {
        !self.bodies.is_empty()
    }

    /// Sets a body's motion for the coming frame; its clock restarts at `t0` (s), where the
    /// water's clock is past the frame's start (the solver's lead, 0 but with
    /// [`crate::FrameSubsteps::Carry`]).
    pub fn set_body_motion(&mut self, body: BodyHandle, motion: BodyMotion, t0: f32) {
        if let Some(b) = self.bodies.get_mut(body.0 as usize) {
            b.motion = motion;
            b.t = t0;
        }
    }

    /// The body's motion and the seconds since it was set.
    pub fn body_motion(&self, body: BodyHandle) -> Option<(BodyMotion, f32)> {
        self.bodies.get(body.0 as usize).map(|b| (b.motion, b.t))
    }

    /// Places the bodies' particles where their motions put them at the bodies' clocks,
    /// with their rigid-body velocities, and re-sorts the set (no allocation). The solver
    /// calls it at the start of every substep; without bodies it does nothing.
    pub fn place_bodies(&mut self) {
        if !self.bodies.is_empty() {
            self.place(0.0);
        }
    }

    /// Advances the bodies' clocks (after a substep of `dt`).
    pub fn advance_clocks(&mut self, dt: f32) {
        for b in &mut self.bodies {
            b.t += dt;
        }
    }

    /// Puts every source particle at its world position `extra` seconds after the bodies'
    /// clocks, with its rigid-body velocity v + ω × (x − c), and sorts into the grid.
    fn place(&mut self, extra: f32) {
        let n = self.src_points.len();
        // World positions (unsorted) into `forces` as scratch would alias; use scratch4.
        for k in 0..n {
            let b = self.src_body[k];
            let x = if b == STATIC {
                self.src_points[k]
            } else {
                let body = &self.bodies[b as usize];
                let (c, q) = body.motion.pose_at(body.t + extra);
                c + q * self.src_points[k]
            };
            self.scratch4[k] = x.extend(self.src_psi[k]);
        }
        self.grid.build(&self.scratch4[..n]);
        for slot in 0..n {
            let k = self.grid.sorted[slot] as usize;
            let p = self.scratch4[k];
            self.positions[slot] = p.truncate().extend(0.0);
            self.psi[slot] = p.w;
            self.slot_source[slot] = k as u32;
            let b = self.src_body[k];
            self.velocities[slot] = if b == STATIC {
                Vec4::ZERO
            } else {
                let body = &self.bodies[b as usize];
                let (c, _) = body.motion.pose_at(body.t + extra);
                let m = &body.motion;
                (m.linear_velocity + m.angular_velocity.cross(p.truncate() - c)).extend(0.0)
            };
        }
        self.version = new_version();
    }

    /// The positions (xyz; w = 0), in slot order.
    pub fn positions(&self) -> &[Vec4] {
        &self.positions
    }

    /// The forces to write, beside the positions, ψ and velocities they follow from, and
    /// which slots belong to bodies.
    pub(crate) fn forces_mut(&mut self) -> (&mut [Vec4], &[Vec4], &[f32], &[Vec4], SlotBodies<'_>) {
        (
            &mut self.forces,
            &self.positions,
            &self.psi,
            &self.velocities,
            SlotBodies {
                slot_source: &self.slot_source,
                src_body: &self.src_body,
            },
        )
    }

    /// Changes whenever the positions do (a body placed, a body added): a copy of the
    /// positions taken at one version holds as long as the set keeps it.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// The fluid's mean force and torque on each body since the last
    /// [`Self::reset_impulses`] (the solvers reset at each `advance`/`step`). A per-substep
    /// pressure force fluctuates strongly (a DFSPH solve may stop after zero or several
    /// iterations), so a rigid-body integrator wants the impulse over its own step.
    pub fn body_forces(&self) -> Vec<BodyForce> {
        self.bodies
            .iter()
            .map(|b| {
                let d = b.duration.max(f32::MIN_POSITIVE);
                BodyForce {
                    force: b.impulse / d,
                    torque: b.angular_impulse / d,
                    wetted: b.wet_time / d,
                }
            })
            .collect()
    }

    /// Restarts the impulse sums behind [`Self::body_forces`].
    pub fn reset_impulses(&mut self) {
        for b in &mut self.bodies {
            b.impulse = Vec3::ZERO;
            b.angular_impulse = Vec3::ZERO;
            b.wet_time = 0.0;
            b.duration = 0.0;
        }
    }

    /// Adds this substep's forces (per slot, [`Self::forces`]) times `dt` to the bodies'
    /// impulses; torque about each body's position at its clock (the substep's start).
    pub fn accumulate_impulses(&mut self, dt: f32) {
        if self.bodies.is_empty() {
            return;
        }
        let mut sums = std::mem::take(&mut self.impulse_scratch);
        sums.clear();
        sums.resize(self.bodies.len(), BodyForce::default());
        self.accumulate_body_forces(&self.positions, &self.forces, &self.slot_source, &mut sums);
        for (b, f) in self.bodies.iter_mut().zip(&sums) {
            b.impulse += f.force * dt;
            b.angular_impulse += f.torque * dt;
            b.wet_time += f.wetted / b.particles.max(1) as f32 * dt;
            b.duration += dt;
        }
        self.impulse_scratch = sums;
    }

    /// Sums per-slot forces into per-body force and torque (about the body's position at
    /// its clock); `positions`, `forces` and `slot_source` are per slot, from the same
    /// substep. `wetted` counts the particles with a non-zero force.
    pub fn accumulate_body_forces(
        &self,
        positions: &[Vec4],
        forces: &[Vec4],
        slot_source: &[u32],
        out: &mut [BodyForce],
    ) {
        for ((x, f), &k) in positions.iter().zip(forces).zip(slot_source) {
            let b = self.src_body[k as usize];
            if b == STATIC {
                continue;
            }
            let body = &self.bodies[b as usize];
            let (c, _) = body.motion.pose_at(body.t);
            let f = f.truncate();
            out[b as usize].force += f;
            out[b as usize].torque += (x.truncate() - c).cross(f);
            if f != Vec3::ZERO {
                out[b as usize].wetted += 1.0;
            }
        }
    }

    /// Source arrays for the GPU backend: body-frame (or world, static) positions with ψ
    /// in w, and the body index of each (as f32 bits in the GPU layout; here as u32).
    pub fn sources(&self) -> (&[Vec3], &[f32], &[u32]) {
        (&self.src_points, &self.src_psi, &self.src_body)
    }

    /// Current motions and clocks of the bodies.
    pub fn motions(&self) -> impl Iterator<Item = (BodyMotion, f32)> + '_ {
        self.bodies.iter().map(|b| (b.motion, b.t))
    }

    /// The tank walls: a hollow lattice of ⌈h/s⌉ layers behind each wall surface, at depths
    /// s/2, 3s/2, … (edges and corners included), spacing ≈ `spacing` (adjusted per axis so
    /// the lattice fits the tank exactly), ψ = ρ0·(cell volume). Each boundary particle stands
    /// for one lattice cell outside the tank, just as a fluid particle stands for one inside,
    /// so fluid filling the tank from half a spacing off the walls continues the lattice.
    pub fn tank(tank: &Tank, spacing: f32, h: f32, rest_density: f32) -> Self {
        let ext = tank.size();
        let (n, layers) = tank_lattice(ext.as_dvec3(), spacing as f64, h as f64);
        let (n, layers) = (n.as_ivec3(), layers as i32);
        let s = ext / n.as_vec3();
        let mut pts = Vec::new();
        for k in -layers..n.z + layers {
            for j in -layers..n.y + layers {
                for i in -layers..n.x + layers {
                    let interior = i >= 0 && i < n.x && j >= 0 && j < n.y && k >= 0 && k < n.z;
                    if !interior {
                        let c = Vec3::new(i as f32, j as f32, k as f32) + Vec3::splat(0.5);
                        pts.push(tank.min + c * s);
                    }
                }
            }
        }
        let psi = vec![rest_density * s.x * s.y * s.z; pts.len()];
        let pad = Vec3::splat(layers as f32 * spacing);
        Self::from_points(&pts, &psi, tank.min - pad, tank.max + pad, h)
    }

    /// Akinci eq. (5): ψ_b = ρ0 / Σ_k W(x_b − x_k) over boundary neighbours k (b included),
    /// for surfaces sampled in a single layer. `w(r)` is the density kernel.
    pub fn compute_akinci_psi(&mut self, rest_density: f32, h: f32, w: impl Fn(f32) -> f32) {
        for b in 0..self.positions.len() {
            let mut sum = 0.0;
            self.grid.for_each_neighbor(
                self.positions[b].truncate(),
                &self.positions,
                h,
                |_, _, r| sum += w(r),
            );
            self.psi[b] = if sum > 0.0 { rest_density / sum } else { 0.0 };
        }
    }

    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Σ_b F_b: the fluid's total force on the boundary (N).
    pub fn total_force(&self) -> Vec3 {
        self.forces.iter().map(|f| f.truncate()).sum()
    }

    /// Σ_b (x_b − c) × F_b: the fluid's torque about `c` (N·m).
    pub fn torque_about(&self, c: Vec3) -> Vec3 {
        self.positions
            .iter()
            .zip(&self.forces)
            .map(|(p, f)| (p.truncate() - c).cross(f.truncate()))
            .sum()
    }
}

/// Akinci eq. (5) for one surface on its own: ψ_k = ρ0 / Σ_l W(x_k − x_l) over the
/// surface's particles (k included), `w(r)` the density kernel with support `h`.
pub fn akinci_psi(points: &[Vec3], rest_density: f32, h: f32, w: impl Fn(f32) -> f32) -> Vec<f32> {
    points
        .iter()
        .map(|&x| {
            let sum: f32 = points
                .iter()
                .map(|&y| x.distance(y))
                .filter(|&r| r < h)
                .map(&w)
                .sum();
            if sum > 0.0 { rest_density / sum } else { 0.0 }
        })
        .collect()
}

/// Points on the surface of a box of half extents `half` (body frame, centred), spaced
/// about `spacing` apart: one layer, edges and corners included, for [`akinci_psi`].
pub fn sample_box_surface(half: Vec3, spacing: f32) -> Vec<Vec3> {
    let n = (2.0 * half / spacing).round().max(Vec3::ONE).as_ivec3();
    let step = 2.0 * half / n.as_vec3();
    let mut pts = Vec::new();
    for k in 0..=n.z {
        for j in 0..=n.y {
            for i in 0..=n.x {
                if i == 0 || j == 0 || k == 0 || i == n.x || j == n.y || k == n.z {
                    pts.push(-half + Vec3::new(i as f32, j as f32, k as f32) * step);
                }
            }
        }
    }
    pts
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::KernelConstants;

    #[test]
    fn the_version_moves_with_the_positions_and_only_with_them() {
        let tank = Tank::new(Vec3::ZERO, Vec3::new(0.4, 0.3, 0.2));
        let mut b = BoundarySet::tank(&tank, 0.05, 0.1, 1000.0);
        let other = BoundarySet::tank(&tank, 0.05, 0.1, 1000.0);
        assert_ne!(b.version(), other.version(), "two sets, two versions");
        // A static tank: placing the (no) bodies changes nothing.
        let v = b.version();
        b.place_bodies();
        b.advance_clocks(0.01);
        assert_eq!(b.version(), v);
        let moving = BodyMotion {
            position: Vec3::new(0.2, 0.15, 0.1),
            linear_velocity: Vec3::X,
            ..Default::default()
        };
        b.add_body(&[Vec3::ZERO], &[1.0], moving);
        let added = b.version();
        assert_ne!(added, v, "a body added");
        let before = b.positions.clone();
        b.advance_clocks(0.01);
        b.place_bodies();
        assert_ne!(b.positions, before);
        assert_ne!(b.version(), added, "a body moved");
    }

    #[test]
    fn tank_shell_counts_and_psi() {
        let tank = Tank::new(Vec3::ZERO, Vec3::new(0.4, 0.3, 0.2));
        let s = 0.05;
        let b = BoundarySet::tank(&tank, s, 2.0 * s, 1000.0);
        // 2 layers: cell centres −2..N+2 per axis minus the N interior cells.
        let (nx, ny, nz) = (8, 6, 4);
        let full = (nx + 4) * (ny + 4) * (nz + 4);
        let inner = nx * ny * nz;
        assert_eq!(b.len(), full - inner);
        assert!(b.psi.iter().all(|&p| (p - 1000.0 * s * s * s).abs() < 1e-6));
        // Every boundary particle is outside the tank, by s/2 or 3s/2 along some axis.
        for p in &b.positions {
            let p = p.truncate();
            let out = (tank.min - p).max(p - tank.max).max_element();
            assert!(
                (out - 0.5 * s).abs() < 1e-5 || (out - 1.5 * s).abs() < 1e-5,
                "{p}"
            );
        }
    }

    #[test]
    fn wall_completes_the_density_of_a_fluid_particle_on_the_lattice() {
        // A fluid lattice from half a spacing above the floor: boundary + fluid density ≈ ρ0
        // (lattice sum of the cubic at h = 2s is 1, module docs), here at the first layer.
        let tank = Tank::new(Vec3::ZERO, Vec3::new(0.5, 0.5, 0.5));
        let s = 0.05f32;
        let h = 2.0 * s;
        let k = KernelConstants::new(h);
        let b = BoundarySet::tank(&tank, s, h, 1000.0);
        let x = Vec3::new(0.275, 0.5 * s, 0.275);
        let mut rho = 0.0;
        b.grid
            .for_each_neighbor(x, &b.positions, h, |j, _, r| rho += b.psi[j] * k.cubic(r));
        // Fluid neighbours: the lattice at y ≥ s/2 (the half space above and including x's layer).
        for dx in -2..=2 {
            for dy in 0..=2 {
                for dz in -2..=2 {
                    let r = (Vec3::new(dx as f32, dy as f32, dz as f32) * s).length();
                    rho += 1000.0 * s * s * s * k.cubic(r);
                }
            }
        }
        assert!((rho / 1000.0 - 1.0).abs() < 2e-3, "rho {rho}");
    }

    #[test]
    fn akinci_psi_of_a_plane_is_larger_than_the_layer_mass() {
        // One layer sees fewer neighbours than a 3D lattice, so ψ compensates (Akinci eq. 5).
        let s = 0.05f32;
        let h = 2.0 * s;
        let k = KernelConstants::new(h);
        let mut pts = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                pts.push(Vec3::new(i as f32 * s, 0.0, j as f32 * s));
            }
        }
        let psi = vec![0.0; pts.len()];
        let mut b = BoundarySet::from_points(&pts, &psi, Vec3::ZERO, Vec3::new(0.5, 0.1, 0.5), h);
        b.compute_akinci_psi(1000.0, h, |r| k.cubic(r));
        let m = 1000.0 * s * s * s;
        let centre = b
            .positions
            .iter()
            .position(|p| (p.truncate() - Vec3::new(0.25, 0.0, 0.25)).length() < 1e-4)
            .unwrap();
        // In-plane sum: W(0) + 4W(s) + 4W(√2 s) = (1 + 4·0.25 + 4·0.050253)/(π s³),
        // so ψ/m = π/2.20101 ≈ 1.4273.
        let expect = std::f32::consts::PI / 2.20101;
        assert!(
            (b.psi[centre] / m - expect).abs() < 1e-3 * expect,
            "{}",
            b.psi[centre] / m
        );
    }
}
