//! Where the points touch the water, and how each touching region moves.
//!
//! Seed §4.1: the tank is divided into grid cells; a particle in a cell that holds camera
//! points is "collided". Here a cell counts as touched when it holds at least
//! `min_points` points (a lone point is noise).
//!
//! Seed §4.2 estimates one motion for the whole point cloud, so two hands moving apart
//! cancel out. Corrected here: the touched cells are grouped into regions (26-connected
//! components: one region per hand or stick) and each region's velocity is the motion of
//! its centroid between frames, v = (c_now − c_prev) / Δt (Δt from the capture
//! timestamps), matched to the nearest region of the previous frame within `max_jump`,
//! and smoothed as v ← α v_new + (1 − α) v_old. A new region starts at rest.
use glam::{UVec3, Vec3};
use noctiluca_engine::scene::Tank;

/// One touching region (a hand, a stick).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Region {
    pub centroid: Vec3,
    pub velocity: Vec3,
    pub points: u32,
    /// Index range into [`TouchGrid::cells`].
    pub cells: (usize, usize),
}

/// A touched cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cell {
    pub index: u32,
    /// Mean of the cell's points.
    pub centroid: Vec3,
    pub points: u32,
}

/// Settings of the estimate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TouchSettings {
    /// Edge of a grid cell (m).
    pub cell: f32,
    pub min_points: u32,
    /// Farthest a region may move between frames and still be the same region (m).
    pub max_jump: f32,
    /// Smoothing weight α of a new velocity.
    pub smoothing: f32,
    /// Velocities are clamped to this speed (m/s).
    pub max_speed: f32,
}

impl Default for TouchSettings {
    fn default() -> Self {
        TouchSettings {
            cell: 0.04,
            min_points: 3,
            max_jump: 0.25,
            smoothing: 0.6,
            max_speed: 5.0,
        }
    }
}

/// Bytes a touch-grid cell holds (its count, point sum and label).
pub const BYTES_PER_CELL: usize = 4 + 12 + 4;

/// The grid over the tank, reused every frame (no allocation once warm).
pub struct TouchGrid {
    settings: TouchSettings,
    origin: Vec3,
    dims: UVec3,
    count: Vec<u32>,
    sum: Vec<Vec3>,
    /// Region label + 1 of each cell (0: none), valid for cells listed in `touched`.
    label: Vec<u32>,
    touched: Vec<u32>,
    cells: Vec<Cell>,
    regions: Vec<Region>,
    previous: Vec<Region>,
    stack: Vec<u32>,
}

impl TouchGrid {
    /// Cells a grid of `cell` metres over `tank` has (f64: a bad scene may overflow u32).
    pub fn cell_count(tank: &Tank, cell: f32) -> f64 {
        let d = (tank.size().as_dvec3() / cell as f64)
            .ceil()
            .max(glam::DVec3::ONE);
        d.x * d.y * d.z
    }

    pub fn new(tank: &Tank, settings: TouchSettings) -> Self {
        let size = tank.size();
        let dims = (size / settings.cell).ceil().as_uvec3().max(UVec3::ONE);
        let n = (dims.x * dims.y * dims.z) as usize;
        TouchGrid {
            settings,
            origin: tank.min,
            dims,
            count: vec![0; n],
            sum: vec![Vec3::ZERO; n],
            label: vec![0; n],
            touched: Vec::new(),
            cells: Vec::new(),
            regions: Vec::new(),
            previous: Vec::new(),
            stack: Vec::new(),
        }
    }

    pub fn settings(&self) -> &TouchSettings {
        &self.settings
    }

    /// The touched cells of the last update, grouped by region.
    pub fn cells(&self) -> &[Cell] {
        &self.cells
    }

    pub fn regions(&self) -> &[Region] {
        &self.regions
    }

    fn cell_of(&self, p: Vec3) -> Option<u32> {
        let c = ((p - self.origin) / self.settings.cell).floor();
        if c.min_element() < 0.0 {
            return None;
        }
        let c = c.as_uvec3();
        if c.x >= self.dims.x || c.y >= self.dims.y || c.z >= self.dims.z {
            return None;
        }
        Some(c.x + self.dims.x * (c.y + self.dims.y * c.z))
    }

    /// A new frame of points (tank coordinates), `dt` seconds of capture time after the
    /// previous one (0: unknown; velocities are then kept).
    pub fn update(&mut self, points: &[Vec3], dt: f32) {
        for &i in &self.touched {
            self.count[i as usize] = 0;
            self.sum[i as usize] = Vec3::ZERO;
            self.label[i as usize] = 0;
        }
        self.touched.clear();
        for &p in points {
            if let Some(i) = self.cell_of(p) {
                let k = i as usize;
                if self.count[k] == 0 {
                    self.touched.push(i);
                }
                self.count[k] += 1;
                self.sum[k] += p;
            }
        }
        std::mem::swap(&mut self.previous, &mut self.regions);
        self.regions.clear();
        self.cells.clear();
        let min = self.settings.min_points;
        let d = self.dims.as_ivec3();
        for t in 0..self.touched.len() {
            let seed = self.touched[t];
            if self.count[seed as usize] < min || self.label[seed as usize] != 0 {
                continue;
            }
            // Flood fill over 26-neighbours that are touched enough.
            let label = self.regions.len() as u32 + 1;
            let first = self.cells.len();
            let (mut sum, mut pts) = (Vec3::ZERO, 0u32);
            self.label[seed as usize] = label;
            self.stack.clear();
            self.stack.push(seed);
            while let Some(i) = self.stack.pop() {
                let k = i as usize;
                sum += self.sum[k];
                pts += self.count[k];
                self.cells.push(Cell {
                    index: i,
                    centroid: self.sum[k] / self.count[k] as f32,
                    points: self.count[k],
                });
                let c = glam::IVec3::new(
                    (i % self.dims.x) as i32,
                    ((i / self.dims.x) % self.dims.y) as i32,
                    (i / (self.dims.x * self.dims.y)) as i32,
                );
                for dz in -1..=1 {
                    for dy in -1..=1 {
                        for dx in -1..=1 {
                            let n = c + glam::IVec3::new(dx, dy, dz);
                            if n.min_element() < 0 || n.x >= d.x || n.y >= d.y || n.z >= d.z {
                                continue;
                            }
                            let j = (n.x + d.x * (n.y + d.y * n.z)) as usize;
                            if self.count[j] >= min && self.label[j] == 0 {
                                self.label[j] = label;
                                self.stack.push(j as u32);
                            }
                        }
                    }
                }
            }
            let centroid = sum / pts as f32;
            // Match to the nearest previous region.
            let prev = self
                .previous
                .iter()
                .map(|r| (r, r.centroid.distance(centroid)))
                .filter(|(_, dist)| *dist <= self.settings.max_jump)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let velocity = match prev {
                Some((r, _)) if dt > 0.0 => {
                    let v = (centroid - r.centroid) / dt;
                    let a = self.settings.smoothing;
                    (a * v + (1.0 - a) * r.velocity).clamp_length_max(self.settings.max_speed)
                }
                Some((r, _)) => r.velocity,
                None => Vec3::ZERO,
            };
            self.regions.push(Region {
                centroid,
                velocity,
                points: pts,
                cells: (first, self.cells.len()),
            });
        }
    }

    /// Forgets everything (the camera is gone).
    pub fn clear(&mut self) {
        self.update(&[], 0.0);
        self.previous.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blob(c: Vec3, n: usize) -> Vec<Vec3> {
        // A 6 cm cube of points around c.
        (0..n)
            .map(|i| {
                let f = |k: usize| ((i * (k * 7 + 3)) % 13) as f32 / 13.0 - 0.5;
                c + Vec3::new(f(1), f(2), f(3)) * 0.06
            })
            .collect()
    }

    fn grid() -> TouchGrid {
        TouchGrid::new(
            &Tank::new(Vec3::ZERO, Vec3::new(1.2, 0.8, 0.4)),
            TouchSettings::default(),
        )
    }

    #[test]
    fn two_hands_apart_are_two_regions_with_their_own_velocity() {
        let mut g = grid();
        let (a, b) = (Vec3::new(0.3, 0.2, 0.2), Vec3::new(0.9, 0.2, 0.2));
        let frame = |t: f32| {
            [
                blob(a + Vec3::X * (-0.5 * t), 200),
                blob(b + Vec3::X * (0.5 * t), 200),
            ]
            .concat()
        };
        let dt = 1.0 / 30.0;
        for k in 0..10 {
            g.update(&frame(k as f32 * dt), dt);
        }
        let r = g.regions();
        assert_eq!(r.len(), 2, "{r:?}");
        let (left, right) = if r[0].centroid.x < r[1].centroid.x {
            (r[0], r[1])
        } else {
            (r[1], r[0])
        };
        assert!(
            (left.velocity - Vec3::new(-0.5, 0.0, 0.0)).length() < 0.02,
            "{left:?}"
        );
        assert!(
            (right.velocity - Vec3::new(0.5, 0.0, 0.0)).length() < 0.02,
            "{right:?}"
        );
        // The paper's single global estimate would be their mean: zero.
        assert!(left.velocity.x < -0.4 && right.velocity.x > 0.4);
        assert!(g.cells().len() >= 2 && left.points == 200);
    }

    #[test]
    fn sparse_noise_touches_nothing_and_speed_is_clamped() {
        let mut g = grid();
        let noise: Vec<Vec3> = (0..30)
            .map(|i| Vec3::new(0.04 * i as f32 + 0.01, 0.3, 0.2))
            .collect();
        g.update(&noise, 0.03);
        assert!(g.regions().is_empty(), "one point per cell is noise");
        let c = Vec3::new(0.3, 0.2, 0.2);
        g.update(&blob(c, 100), 0.03);
        g.update(&blob(c + Vec3::new(0.2, 0.0, 0.0), 100), 0.001);
        assert!(g.regions()[0].velocity.length() <= 5.0 + 1e-4);
        g.clear();
        assert!(g.regions().is_empty());
    }

    #[test]
    fn points_outside_the_grid_are_ignored() {
        let mut g = grid();
        g.update(
            &[
                Vec3::splat(-1.0),
                Vec3::splat(5.0),
                Vec3::new(1.2, 0.8, 0.4),
            ],
            0.03,
        );
        assert!(g.regions().is_empty());
    }
}
