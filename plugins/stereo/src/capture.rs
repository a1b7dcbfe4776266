//! The sources of the capture process (`noctiluca-capture`): synthetic hands and sticks on
//! scripted paths, replay of PLY recordings at their recorded timing, and recording; plus
//! the publisher they all feed.
use std::path::{Path, PathBuf};

use glam::Vec3;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;

use crate::contract::{self, CONTRACT_VERSION, FLAG_CONFIDENCE, FrameHeader, Ipc, Point};

/// Publishes frames on the points service.
pub struct CapturePublisher {
    _node: Node<Ipc>,
    _service: contract::Service,
    publisher: Publisher<Ipc, [Point], FrameHeader>,
    sensor_id: u32,
    fps: f32,
    frame: u64,
}

impl CapturePublisher {
    /// A publisher on `service` in iceoryx2 `domain` (`""`: the default one).
    pub fn new(service: &str, domain: &str, sensor_id: u32, fps: f32) -> Result<Self, String> {
        let node = contract::node(&format!("noctiluca-capture-{}", std::process::id()), domain)?;
        let svc = contract::open_service(&node, service)?;
        let publisher = svc
            .publisher_builder()
            .initial_max_slice_len(65_536)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|e| {
                format!(
                    "cannot publish on {service:?}: {e:?} (at most {} publishers)",
                    contract::MAX_PUBLISHERS
                )
            })?;
        Ok(CapturePublisher {
            _node: node,
            _service: svc,
            publisher,
            sensor_id,
            fps,
            frame: 0,
        })
    }

    /// Sends one frame captured at `capture_ns` (0: now).
    pub fn publish(
        &mut self,
        points: &[Point],
        capture_ns: u64,
        confidence: bool,
    ) -> Result<(), String> {
        let mut sample = self
            .publisher
            .loan_slice_uninit(points.len())
            .map_err(|e| format!("cannot loan {} points: {e:?}", points.len()))?;
        *sample.user_header_mut() = FrameHeader {
            version: CONTRACT_VERSION,
            sensor_id: self.sensor_id,
            frame: self.frame,
            capture_ns: if capture_ns == 0 {
                contract::now_ns()
            } else {
                capture_ns
            },
            point_count: points.len() as u32,
            flags: if confidence { FLAG_CONFIDENCE } else { 0 },
            nominal_fps: self.fps,
            reserved: 0,
        };
        let sample = sample.write_from_slice(points);
        sample.send().map_err(|e| format!("send failed: {e:?}"))?;
        self.frame += 1;
        Ok(())
    }

    /// Frames sent so far.
    pub fn frames(&self) -> u64 {
        self.frame
    }
}

/// Scripted motions of the synthetic source.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Script {
    /// One hand circling in the water.
    Stir,
    /// One hand sweeping left and right.
    Swipe,
    /// One hand dipping in and out.
    Plunge,
    /// Two hands circling in opposite directions.
    TwoHands,
    /// A stick rotating about its end.
    Stick,
}

impl Script {
    pub fn parse(s: &str) -> Result<Script, String> {
        Ok(match s {
            "stir" => Script::Stir,
            "swipe" => Script::Swipe,
            "plunge" => Script::Plunge,
            "two-hands" => Script::TwoHands,
            "stick" => Script::Stick,
            _ => {
                return Err(format!(
                    "unknown script {s:?}: expected stir, swipe, plunge, two-hands or stick"
                ));
            }
        })
    }
}

/// A small deterministic generator (xorshift64*), so synthetic runs repeat exactly.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next_f32(&mut self) -> f32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 40) as f32) / 16_777_216.0
    }
    /// Approximately normal (sum of four uniforms), unit variance.
    pub fn normal(&mut self) -> f32 {
        (self.next_f32() + self.next_f32() + self.next_f32() + self.next_f32() - 2.0) * 1.732
    }
}

/// Synthetic hands and sticks: points on their surfaces, with noise and dropouts.
pub struct Synthetic {
    pub script: Script,
    /// Points per hand or stick per frame.
    pub points: usize,
    /// Standard deviation of the measurement noise (m).
    pub noise: f32,
    /// Fraction of points lost.
    pub dropout: f32,
    /// Centre of the motion (tank coordinates with the default calibration).
    pub center: Vec3,
    /// Radius of the motion (m).
    pub radius: f32,
    /// Period of the motion (s).
    pub period: f32,
    rng: Rng,
}

impl Synthetic {
    pub fn new(script: Script, points: usize, seed: u64) -> Self {
        Synthetic {
            script,
            points,
            noise: 0.002,
            dropout: 0.0,
            center: Vec3::new(0.6, 0.15, 0.2),
            radius: 0.15,
            period: 2.0,
            rng: Rng::new(seed),
        }
    }

    /// The hands' centres at time `t` (for tests: where the points are).
    pub fn hands(&self, t: f32) -> Vec<Vec3> {
        let w = std::f32::consts::TAU / self.period;
        let (c, r) = (self.center, self.radius);
        match self.script {
            Script::Stir | Script::Stick => {
                vec![c + Vec3::new(r * (w * t).cos(), 0.0, 0.5 * r * (w * t).sin())]
            }
            Script::Swipe => vec![c + Vec3::new(2.0 * r * (w * t).sin(), 0.0, 0.0)],
            Script::Plunge => vec![c + Vec3::new(0.0, r * (w * t).sin(), 0.0)],
            Script::TwoHands => vec![
                c + Vec3::new(
                    -2.0 * r + 0.6 * r * (w * t).cos(),
                    0.0,
                    0.5 * r * (w * t).sin(),
                ),
                c + Vec3::new(
                    2.0 * r + 0.6 * r * (w * t).cos(),
                    0.0,
                    -0.5 * r * (w * t).sin(),
                ),
            ],
        }
    }

    /// The frame at time `t` into `out` (cleared first).
    pub fn frame(&mut self, t: f32, out: &mut Vec<Point>) {
        out.clear();
        let w = std::f32::consts::TAU / self.period;
        for (h, centre) in self.hands(t).into_iter().enumerate() {
            for _ in 0..self.points {
                let p = match self.script {
                    Script::Stick => {
                        // A 2 cm thick stick from the centre of the tank top down to the
                        // circling point.
                        let top = self.center + Vec3::new(0.0, 0.4, 0.0);
                        let s = self.rng.next_f32();
                        let a = self.rng.next_f32() * std::f32::consts::TAU;
                        let axis = (centre - top).normalize_or_zero();
                        let side = axis.any_orthonormal_vector();
                        let up = axis.cross(side);
                        top + (centre - top) * s + 0.01 * (side * a.cos() + up * a.sin())
                    }
                    _ => {
                        // A hand: an ellipsoid palm 9 × 3 × 10 cm plus four fingers, turned
                        // with the motion (the second hand mirrored).
                        let k = self.rng.next_f32();
                        let (u, v) = (self.rng.next_f32(), self.rng.next_f32());
                        let theta = u * std::f32::consts::TAU;
                        let phi = (2.0 * v - 1.0).acos();
                        let dir =
                            Vec3::new(phi.sin() * theta.cos(), phi.cos(), phi.sin() * theta.sin());
                        let local = if k < 0.6 {
                            dir * Vec3::new(0.045, 0.015, 0.05)
                        } else {
                            let f = ((k - 0.6) / 0.1).floor().min(3.0);
                            let along = self.rng.next_f32() * 0.07;
                            Vec3::new(-0.03 + 0.02 * f, 0.0, 0.05 + along) + dir * 0.008
                        };
                        let angle = w * t * if h == 0 { 1.0 } else { -1.0 };
                        centre + glam::Quat::from_rotation_y(angle) * local
                    }
                };
                if self.dropout > 0.0 && self.rng.next_f32() < self.dropout {
                    continue;
                }
                let n =
                    Vec3::new(self.rng.normal(), self.rng.normal(), self.rng.normal()) * self.noise;
                let q = p + n;
                out.push(Point {
                    x: q.x,
                    y: q.y,
                    z: q.z,
                    confidence: 1.0,
                });
            }
        }
    }
}

/// Pinhole intrinsics of a depth camera (pixels) and its depth unit (m per count).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub depth_scale: f32,
}

/// A 16-bit depth image (`Z16`, little-endian, row pitch `pitch` bytes) to points:
/// z = d·scale, x = (u − cx) z / fx, y = (v − cy) z / fy (the pinhole model), every
/// `step`-th pixel in both directions; zero depth (no measurement) is skipped.
#[allow(clippy::too_many_arguments)]
pub fn deproject_z16(
    data: &[u8],
    width: usize,
    height: usize,
    pitch: usize,
    step: usize,
    k: &Intrinsics,
    max_depth: f32,
    out: &mut Vec<Point>,
) {
    out.clear();
    let step = step.max(1);
    for v in (0..height).step_by(step) {
        let row = v * pitch;
        for u in (0..width).step_by(step) {
            let i = row + 2 * u;
            let Some(b) = data.get(i..i + 2) else { return };
            let d = u16::from_le_bytes([b[0], b[1]]);
            if d == 0 {
                continue;
            }
            let z = d as f32 * k.depth_scale;
            if z > max_depth {
                continue;
            }
            out.push(Point {
                x: (u as f32 - k.cx) * z / k.fx,
                y: (v as f32 - k.cy) * z / k.fy,
                z,
                confidence: 1.0,
            });
        }
    }
}

/// A V4L2 depth camera streaming `Z16` (RealSense D4xx and other UVC depth cameras on
/// Linux), behind the `v4l2` cargo feature. Calls `on_frame` with each frame's points
/// until it returns false.
#[cfg(feature = "v4l2")]
pub fn run_v4l2(
    device: &Path,
    size: Option<(u32, u32)>,
    step: usize,
    k: &Intrinsics,
    max_depth: f32,
    mut on_frame: impl FnMut(&[Point]) -> Result<bool, String>,
) -> Result<(), String> {
    use v4l::buffer::Type;
    use v4l::io::traits::CaptureStream;
    use v4l::video::Capture;
    let mut dev = v4l::Device::with_path(device)
        .map_err(|e| format!("cannot open depth camera {}: {e}", device.display()))?;
    let mut fmt = dev
        .format()
        .map_err(|e| format!("{}: cannot read the format: {e}", device.display()))?;
    fmt.fourcc = v4l::FourCC::new(b"Z16 ");
    if let Some((w, h)) = size {
        fmt.width = w;
        fmt.height = h;
    }
    let fmt = dev
        .set_format(&fmt)
        .map_err(|e| format!("{}: cannot set Z16: {e}", device.display()))?;
    if fmt.fourcc != v4l::FourCC::new(b"Z16 ") {
        return Err(format!(
            "{} does not stream 16-bit depth (Z16); it offers {} (is it the depth node of the camera?)",
            device.display(),
            fmt.fourcc
        ));
    }
    let mut stream = v4l::io::mmap::Stream::with_buffers(&mut dev, Type::VideoCapture, 4)
        .map_err(|e| format!("{}: cannot start streaming: {e}", device.display()))?;
    let mut pts = Vec::new();
    loop {
        let (buf, _meta) = stream
            .next()
            .map_err(|e| format!("{}: capture failed: {e}", device.display()))?;
        deproject_z16(
            buf,
            fmt.width as usize,
            fmt.height as usize,
            fmt.stride as usize,
            step,
            k,
            max_depth,
            &mut pts,
        );
        if !on_frame(&pts)? {
            return Ok(());
        }
    }
}

/// PLY point files: binary little-endian, `x y z` floats and an optional `confidence`;
/// the capture time is kept in a `comment capture_ns N` line.
pub mod ply {
    use super::*;
    use std::io::{BufRead, BufReader, Read, Write};

    pub fn write(path: &Path, points: &[Point], capture_ns: u64) -> Result<(), String> {
        let f = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut w = std::io::BufWriter::new(f);
        let io = |e: std::io::Error| format!("{}: {e}", path.display());
        write!(
            w,
            "ply\nformat binary_little_endian 1.0\ncomment capture_ns {capture_ns}\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty float confidence\nend_header\n",
            points.len()
        )
        .map_err(io)?;
        for p in points {
            for v in [p.x, p.y, p.z, p.confidence] {
                w.write_all(&v.to_le_bytes()).map_err(io)?;
            }
        }
        w.flush().map_err(io)
    }

    /// Reads a PLY file (binary little-endian or ASCII) with float `x y z` and optionally
    /// `confidence` among its vertex properties.
    pub fn read(path: &Path) -> Result<(Vec<Point>, Option<u64>), String> {
        let err = |m: String| format!("{}: {m}", path.display());
        let f = std::fs::File::open(path).map_err(|e| err(e.to_string()))?;
        let mut r = BufReader::new(f);
        let mut line = String::new();
        let mut lines = 0;
        let mut next =
            |r: &mut BufReader<std::fs::File>, line: &mut String| -> Result<(), String> {
                line.clear();
                lines += 1;
                match r.read_line(line) {
                    Ok(0) => Err(format!("line {lines}: the header ends early")),
                    Ok(_) => Ok(()),
                    Err(e) => Err(format!("line {lines}: {e}")),
                }
            };
        next(&mut r, &mut line).map_err(err)?;
        if line.trim() != "ply" {
            return Err(err("line 1: not a PLY file (no `ply` magic)".into()));
        }
        let (mut binary, mut count, mut props, mut capture_ns) = (None, None, Vec::new(), None);
        let mut in_vertex = false;
        loop {
            next(&mut r, &mut line).map_err(err)?;
            let t: Vec<&str> = line.split_whitespace().collect();
            match t.as_slice() {
                ["format", "binary_little_endian", _] => binary = Some(true),
                ["format", "ascii", _] => binary = Some(false),
                ["format", other, _] => {
                    return Err(err(format!(
                        "format {other} is not supported (binary_little_endian or ascii)"
                    )));
                }
                ["comment", "capture_ns", n] => capture_ns = n.parse().ok(),
                ["element", "vertex", n] => {
                    count = Some(
                        n.parse::<usize>()
                            .map_err(|_| err(format!("element vertex {n}: not a count")))?,
                    );
                    in_vertex = true;
                }
                ["element", ..] => in_vertex = false,
                ["property", ty, name] if in_vertex => {
                    if *ty != "float" && *ty != "float32" {
                        return Err(err(format!(
                            "vertex property {name} is {ty}; only float is supported"
                        )));
                    }
                    props.push(name.to_string());
                }
                ["end_header"] => break,
                _ => {}
            }
        }
        let count = count.ok_or_else(|| err("no `element vertex`".into()))?;
        if count > contract::MAX_POINTS {
            return Err(err(format!(
                "{count} points; at most {}",
                contract::MAX_POINTS
            )));
        }
        let idx = |n: &str| props.iter().position(|p| p == n);
        let (ix, iy, iz) = match (idx("x"), idx("y"), idx("z")) {
            (Some(a), Some(b), Some(c)) => (a, b, c),
            _ => return Err(err("vertices need float properties x, y and z".into())),
        };
        let ic = idx("confidence");
        let mut out = Vec::with_capacity(count);
        let np = props.len();
        let mut vals = vec![0f32; np];
        for i in 0..count {
            if binary.unwrap_or(false) {
                let mut b = vec![0u8; 4 * np];
                r.read_exact(&mut b)
                    .map_err(|_| err(format!("vertex {i}: the file ends early")))?;
                for (k, v) in vals.iter_mut().enumerate() {
                    *v = f32::from_le_bytes(b[4 * k..4 * k + 4].try_into().expect("4 bytes"));
                }
            } else {
                next(&mut r, &mut line).map_err(err)?;
                for (k, tok) in line.split_whitespace().take(np).enumerate() {
                    vals[k] = tok
                        .parse()
                        .map_err(|_| err(format!("vertex {i}: {tok:?} is not a number")))?;
                }
            }
            out.push(Point {
                x: vals[ix],
                y: vals[iy],
                z: vals[iz],
                confidence: ic.map(|c| vals[c]).unwrap_or(1.0),
            });
        }
        Ok((out, capture_ns))
    }

    /// The `*.ply` files of a recording, in order.
    pub fn frames(dir: &Path) -> Result<Vec<PathBuf>, String> {
        let rd = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let mut v: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "ply"))
            .collect();
        v.sort();
        if v.is_empty() {
            return Err(format!("{}: no .ply frames", dir.display()));
        }
        Ok(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn synthetic_hands_are_where_the_script_says_with_noise_and_dropouts() {
        let mut s = Synthetic::new(Script::TwoHands, 1000, 7);
        s.dropout = 0.25;
        let mut pts = Vec::new();
        s.frame(0.3, &mut pts);
        assert!(pts.len() > 1300 && pts.len() < 1700, "{}", pts.len());
        let hands = s.hands(0.3);
        for p in &pts {
            let q = Vec3::new(p.x, p.y, p.z);
            let d = hands.iter().map(|h| h.distance(q)).fold(f32::MAX, f32::min);
            assert!(d < 0.15, "{q} is far from both hands");
        }
    }

    #[test]
    fn depth_pixels_deproject_through_the_pinhole() {
        let k = Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 1.0,
            cy: 1.0,
            depth_scale: 0.001,
        };
        // 3 × 2 image, pitch 8 bytes (one pixel of padding per row).
        let mut img = vec![0u8; 16];
        img[0..2].copy_from_slice(&1000u16.to_le_bytes()); // (0, 0): 1 m
        img[8 + 4..8 + 6].copy_from_slice(&2000u16.to_le_bytes()); // (2, 1): 2 m
        img[2..4].copy_from_slice(&9000u16.to_le_bytes()); // (1, 0): beyond max depth
        let mut out = Vec::new();
        deproject_z16(&img, 3, 2, 8, 1, &k, 5.0, &mut out);
        assert_eq!(out.len(), 2);
        assert_eq!((out[0].x, out[0].y, out[0].z), (-0.01, -0.01, 1.0));
        assert_eq!((out[1].x, out[1].y, out[1].z), (0.02, 0.0, 2.0));
        // Truncated data ends the frame instead of panicking.
        deproject_z16(&img[..5], 3, 2, 8, 1, &k, 5.0, &mut out);
        assert_eq!(out.len(), 1);
    }

    #[test]
    fn ply_round_trips_and_bad_files_say_why() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.ply");
        let pts = vec![
            Point {
                x: 1.0,
                y: 2.0,
                z: 3.0,
                confidence: 0.5
            };
            3
        ];
        ply::write(&p, &pts, 42).unwrap();
        let (back, ns) = ply::read(&p).unwrap();
        assert_eq!((back, ns), (pts, Some(42)));
        let a = dir.path().join("a.ply");
        std::fs::write(&a, "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 1 2\n3 4 five\n").unwrap();
        let e = ply::read(&a).unwrap_err();
        assert!(
            e.contains("a.ply") && e.contains("vertex 1") && e.contains("five"),
            "{e}"
        );
        std::fs::write(&a, "hello\n").unwrap();
        assert!(ply::read(&a).unwrap_err().contains("not a PLY"));
        std::fs::write(&a, "ply\nformat binary_little_endian 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\nend_header\n").unwrap();
        assert!(ply::read(&a).unwrap_err().contains("ends early"));
    }
}
