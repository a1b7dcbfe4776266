//! Prop shapes: the parry shape rapier collides, its boundary-particle sampling for the
//! fluid, and convex hulls read from mesh files.

use glam::Vec3;
use parry3d::shape::{Shape, SharedShape};
use std::path::Path;

/// The shape of a prop, in its body frame (centred on the body's origin).
#[derive(Clone, Debug)]
pub enum PropShape {
    Ball {
        radius: f32,
    },
    Cuboid {
        half_extents: Vec3,
    },
    /// Along the body's y axis: a cylinder of `half_height` with hemispherical caps.
    Capsule {
        half_height: f32,
        radius: f32,
    },
    /// Along the body's y axis.
    Cylinder {
        half_height: f32,
        radius: f32,
    },
    /// The convex hull of these points (a mesh file's vertices).
    Hull {
        points: Vec<Vec3>,
    },
}

impl PropShape {
    /// The parry shape (for rapier and for the point queries below).
    pub fn to_shared(&self) -> Result<SharedShape, String> {
        Ok(match self {
            PropShape::Ball { radius } => SharedShape::ball(*radius),
            PropShape::Cuboid { half_extents: h } => SharedShape::cuboid(h.x, h.y, h.z),
            PropShape::Capsule {
                half_height,
                radius,
            } => SharedShape::capsule_y(*half_height, *radius),
            PropShape::Cylinder {
                half_height,
                radius,
            } => SharedShape::cylinder(*half_height, *radius),
            PropShape::Hull { points } => {
                let degenerate = || {
                    format!(
                        "the convex hull of {} points is degenerate (all on a plane or a line?)",
                        points.len()
                    )
                };
                let hull = SharedShape::convex_hull(points).ok_or_else(degenerate)?;
                if volume(&*hull.0) <= 1e-12 {
                    return Err(degenerate());
                }
                hull
            }
        })
    }
}

/// Volume (m³) of a shape: its mass at unit density.
pub fn volume(shape: &dyn Shape) -> f32 {
    shape.mass_properties(1.0).mass()
}

/// Radius of the smallest ball about the body origin that holds the shape.
pub fn bounding_radius(shape: &dyn Shape) -> f32 {
    let aabb = shape.compute_local_aabb();
    aabb.mins.abs().max(aabb.maxs.abs()).length()
}

/// Boundary particles of a prop in its body frame: the cell centres of a lattice of the
/// fluid spacing `s` that lie inside the shape no deeper than `layers`·s below its surface.
///
/// This is the tank walls' model (`noctiluca_sph::boundary`, Akinci et al. 2012 with
/// ψ_b = ρ0·s³): each boundary particle stands for one lattice cell of the solid, like a
/// fluid particle for one of water, so the fluid next to the prop sees the density of the
/// interior, and `layers` = ⌈h/s⌉ gives a fluid particle at the surface full kernel
/// support. Deeper cells are never within h of the fluid and are left out. A shape
/// thinner than a spacing still gets the cells its surface passes through, so a thin
/// paddle does not leak.
pub fn sample_boundary(shape: &dyn Shape, s: f32, layers: u32) -> Vec<Vec3> {
    let aabb = shape.compute_local_aabb();
    let lo = aabb.mins;
    let n = ((aabb.maxs - lo) / s).ceil().max(Vec3::ONE).as_ivec3();
    // Centre the lattice on the box so symmetric shapes get symmetric samples.
    let offset = lo + 0.5 * ((aabb.maxs - lo) - n.as_vec3() * s);
    let depth_max = layers as f32 * s;
    // A shape under two spacings thick (a paddle, a sheet) also keeps the cells its
    // surface passes through whose centres lie just outside, or it would have no layer.
    let thin = (aabb.maxs - aabb.mins).min_element() < 2.0 * s;
    let mut pts = Vec::new();
    for k in 0..n.z {
        for j in 0..n.y {
            for i in 0..n.x {
                let p = offset + (Vec3::new(i as f32, j as f32, k as f32) + 0.5) * s;
                let proj = shape.project_local_point(p, false);
                let d = (proj.point - p).length();
                if (proj.is_inside && d <= depth_max) || (thin && !proj.is_inside && d <= 0.5 * s) {
                    pts.push(p);
                }
            }
        }
    }
    if pts.is_empty() {
        // Smaller than a cell: one particle at the centre keeps it visible to the fluid.
        pts.push(Vec3::ZERO);
    }
    pts
}

/// The layers of boundary particles under a prop's surface for water of spacing `s` and
/// support radius `h`: ⌈h/s⌉ as for the tank's walls, so a fluid particle at the surface
/// has full support.
pub fn boundary_layers(s: f32, h: f32) -> u32 {
    noctiluca_sph::boundary::layers(s as f64, h as f64) as u32
}

/// Beyond this many lattice cells in one prop's box [`sample_boundary`] would take
/// seconds at start (it visits each): a prop far larger than the water's spacing.
pub const MAX_PROP_LATTICE_CELLS: f64 = 32e6;

/// What [`sample_boundary`] will make of `shape` at spacing `s` with `layers`, known
/// before sampling (in f64, as a bad scene may overflow any integer): the lattice cells of
/// its box it visits, and at most about how many boundary particles it keeps, a shell
/// `layers + 1` cells deep under the surface (for a hull, the box's surface, which is
/// larger than any convex shape's inside it).
pub fn boundary_estimate(shape: &PropShape, s: f32, layers: u32) -> (f64, f64) {
    use std::f64::consts::PI;
    let Ok(shared) = shape.to_shared() else {
        return (0.0, 0.0);
    };
    let aabb = shared.compute_local_aabb();
    let size = (aabb.maxs - aabb.mins).as_dvec3();
    let s = s as f64;
    let n = (size / s).ceil().max(glam::DVec3::ONE);
    let cells = n.x * n.y * n.z;
    let area = match *shape {
        PropShape::Ball { radius } => 4.0 * PI * (radius as f64).powi(2),
        PropShape::Cuboid { half_extents: h } => {
            let h = h.as_dvec3();
            8.0 * (h.x * h.y + h.y * h.z + h.z * h.x)
        }
        PropShape::Capsule {
            half_height,
            radius,
        } => {
            let (h, r) = (half_height as f64, radius as f64);
            4.0 * PI * r * r + 4.0 * PI * r * h
        }
        PropShape::Cylinder {
            half_height,
            radius,
        } => {
            let (h, r) = (half_height as f64, radius as f64);
            2.0 * PI * r * r + 4.0 * PI * r * h
        }
        PropShape::Hull { .. } => 2.0 * (size.x * size.y + size.y * size.z + size.z * size.x),
    };
    let shell = area * (layers as f64 + 1.0) / (s * s);
    (cells, shell.min(cells).max(1.0))
}

/// The largest mesh file read.
pub const MAX_MESH_BYTES: u64 = 32 << 20;
/// Vertices a mesh may declare at most.
pub const MAX_MESH_VERTICES: usize = 1_000_000;

/// Vertices of a mesh file for a convex hull: Wavefront OBJ (`v x y z` lines) or ASCII
/// PLY (the `vertex` element's x, y, z), scaled by `scale`. Errors name the file and line.
pub fn load_mesh_points(path: &Path, scale: f32) -> Result<Vec<Vec3>, String> {
    let cannot =
        |e: &dyn std::fmt::Display| format!("cannot read mesh file {}: {e}", path.display());
    let meta = std::fs::metadata(path).map_err(|e| cannot(&e))?;
    if !meta.is_file() {
        return Err(cannot(&"not a regular file"));
    }
    if meta.len() > MAX_MESH_BYTES {
        return Err(cannot(&format!(
            "{} bytes; a mesh file has at most {MAX_MESH_BYTES} (32 MiB; a convex hull needs few vertices)",
            meta.len()
        )));
    }
    let text = std::fs::read_to_string(path).map_err(|e| cannot(&e))?;
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let pts = match ext.as_str() {
        "obj" => parse_obj(&text),
        "ply" => parse_ply(&text),
        _ => Err((
            0,
            format!("unknown mesh format {ext:?} (use .obj or an ASCII .ply)"),
        )),
    }
    .map_err(|(line, e)| {
        if line > 0 {
            format!("{}:{line}: {e}", path.display())
        } else {
            format!("{}: {e}", path.display())
        }
    })?;
    if pts.len() < 4 {
        return Err(format!(
            "{}: {} vertices; a convex hull needs at least 4",
            path.display(),
            pts.len()
        ));
    }
    Ok(pts.into_iter().map(|p| p * scale).collect())
}

fn parse_xyz(words: &[&str], line: usize) -> Result<Vec3, (usize, String)> {
    if words.len() < 3 {
        return Err((
            line,
            format!("a vertex needs x y z, found {:?}", words.join(" ")),
        ));
    }
    let mut v = [0f32; 3];
    for (k, w) in words[..3].iter().enumerate() {
        v[k] = w
            .parse::<f32>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| {
                (
                    line,
                    format!("vertex coordinate {w:?} is not a finite number"),
                )
            })?;
    }
    Ok(Vec3::from_array(v))
}

fn parse_obj(text: &str) -> Result<Vec<Vec3>, (usize, String)> {
    let mut pts = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        if words.next() == Some("v") {
            let rest: Vec<&str> = words.collect();
            pts.push(parse_xyz(&rest, i + 1)?);
        }
    }
    Ok(pts)
}

fn parse_ply(text: &str) -> Result<Vec<Vec3>, (usize, String)> {
    let mut lines = text.lines().enumerate();
    if lines.next().map(|(_, l)| l.trim()) != Some("ply") {
        return Err((1, "not a PLY file (the first line must be `ply`)".into()));
    }
    let mut vertices = None;
    let mut in_vertex = false;
    let mut props: Vec<String> = Vec::new();
    let mut header_end = 0;
    for (i, line) in lines.by_ref() {
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.as_slice() {
            ["format", f, ..] if *f != "ascii" => {
                return Err((i + 1, format!("PLY format {f:?}: only ascii is read")));
            }
            ["element", "vertex", n] => {
                vertices = Some(
                    n.parse::<usize>()
                        .map_err(|_| (i + 1, format!("vertex count {n:?}")))?,
                );
                in_vertex = true;
            }
            ["element", ..] => in_vertex = false,
            ["property", .., name] if in_vertex => props.push(name.to_string()),
            ["end_header"] => {
                header_end = i + 1;
                break;
            }
            _ => {}
        }
    }
    let n = vertices.ok_or((header_end, "no `element vertex` in the header".to_string()))?;
    let col = |name: &str| {
        props.iter().position(|p| p == name).ok_or((
            header_end,
            format!("the vertex element has no property {name}"),
        ))
    };
    let (cx, cy, cz) = (col("x")?, col("y")?, col("z")?);
    if n > MAX_MESH_VERTICES {
        return Err((
            header_end,
            format!("element vertex {n}: at most {MAX_MESH_VERTICES} vertices"),
        ));
    }
    let mut pts = Vec::with_capacity(n);
    for (i, line) in lines.take(n) {
        let w: Vec<&str> = line.split_whitespace().collect();
        let need = cx.max(cy).max(cz);
        if w.len() <= need {
            return Err((i + 1, format!("vertex line has {} values", w.len())));
        }
        pts.push(parse_xyz(&[w[cx], w[cy], w[cz]], i + 1)?);
    }
    if pts.len() < n {
        return Err((0, format!("{} of {n} vertices present", pts.len())));
    }
    Ok(pts)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ball_samples_are_inside_and_near_the_surface() {
        let s = 0.01;
        let shape = SharedShape::ball(0.05);
        let pts = sample_boundary(&*shape.0, s, 2);
        assert!(!pts.is_empty());
        for p in &pts {
            let r = p.length();
            assert!(
                r <= 0.05 + 1e-6 && r >= 0.05 - 2.0 * s - 1e-6,
                "{p} at r = {r}"
            );
        }
        // Symmetric: the centroid is the centre.
        let c: Vec3 = pts.iter().sum::<Vec3>() / pts.len() as f32;
        assert!(c.length() < 1e-4, "{c}");
        // A shell of 2 s from r = 0.05 holds (r³ − (r − 2s)³)·4π/3 / s³ cells.
        let expect =
            (0.05f32.powi(3) - 0.03f32.powi(3)) * 4.0 / 3.0 * std::f32::consts::PI / (s * s * s);
        let ratio = pts.len() as f32 / expect;
        assert!(
            (0.85..1.15).contains(&ratio),
            "{} cells, {expect} expected",
            pts.len()
        );
    }

    #[test]
    fn the_estimate_before_sampling_bounds_what_sampling_makes() {
        let s = 0.01;
        let layers = boundary_layers(s, 2.0 * s);
        let hull = PropShape::Hull {
            points: (0..64)
                .map(|i| {
                    let (a, b) = (i as f32 * 0.7, i as f32 * 1.3);
                    Vec3::new(a.cos() * b.sin(), b.cos(), a.sin() * b.sin()) * 0.08
                })
                .collect(),
        };
        for shape in [
            PropShape::Ball { radius: 0.1 },
            PropShape::Cuboid {
                half_extents: Vec3::new(0.2, 0.05, 0.1),
            },
            PropShape::Cuboid {
                half_extents: Vec3::new(0.003, 0.1, 0.05),
            },
            PropShape::Capsule {
                half_height: 0.1,
                radius: 0.03,
            },
            PropShape::Cylinder {
                half_height: 0.02,
                radius: 0.15,
            },
            hull,
        ] {
            let sampled = sample_boundary(&*shape.to_shared().unwrap().0, s, layers).len() as f64;
            let (cells, estimate) = boundary_estimate(&shape, s, layers);
            assert!(estimate >= sampled, "{shape:?}: {estimate} < {sampled}");
            assert!(
                estimate <= 4.0 * sampled,
                "{shape:?}: {estimate} ≫ {sampled}"
            );
            assert!(cells >= estimate);
        }
    }

    #[test]
    fn thin_paddle_keeps_a_layer() {
        let s = 0.02;
        let shape = SharedShape::cuboid(0.004, 0.1, 0.05);
        let pts = sample_boundary(&*shape.0, s, 2);
        // A sheet of cells covering the paddle's face: about (0.2/s)·(0.1/s) of them.
        assert!(pts.len() >= 40, "{}", pts.len());
        assert!(pts.iter().all(|p| p.x.abs() <= 0.5 * s + 0.004));
    }

    #[test]
    fn volume_and_radius() {
        let b = SharedShape::cuboid(0.1, 0.2, 0.3);
        assert!((volume(&*b.0) - 0.048).abs() < 1e-6);
        assert!((bounding_radius(&*b.0) - (0.14f32).sqrt()).abs() < 1e-5);
    }

    #[test]
    fn meshes_load_and_errors_name_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let obj = dir.path().join("tetra.obj");
        std::fs::write(
            &obj,
            "# tetra\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\n",
        )
        .unwrap();
        let pts = load_mesh_points(&obj, 0.1).unwrap();
        assert_eq!(pts.len(), 4);
        assert!((pts[1] - Vec3::new(0.1, 0.0, 0.0)).length() < 1e-6);
        let hull = PropShape::Hull { points: pts }.to_shared().unwrap();
        assert!((volume(&*hull.0) - 1e-3 / 6.0).abs() < 1e-7);

        let bad = dir.path().join("bad.obj");
        std::fs::write(&bad, "v 0 0 0\nv 1 nan 0\n").unwrap();
        let e = load_mesh_points(&bad, 1.0).unwrap_err();
        assert!(e.contains("bad.obj:2") && e.contains("nan"), "{e}");

        let ply = dir.path().join("cube.ply");
        let mut t = String::from(
            "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n",
        );
        for i in 0..8 {
            t += &format!("{} {} {}\n", i & 1, (i >> 1) & 1, (i >> 2) & 1);
        }
        std::fs::write(&ply, t).unwrap();
        assert_eq!(load_mesh_points(&ply, 1.0).unwrap().len(), 8);

        let flat = PropShape::Hull {
            points: vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::X + Vec3::Y],
        };
        assert!(flat.to_shared().unwrap_err().contains("degenerate"));
        let e = load_mesh_points(&dir.path().join("none.stl"), 1.0).unwrap_err();
        assert!(e.contains("cannot read"), "{e}");
    }
}
