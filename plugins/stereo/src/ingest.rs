//! Every frame from a camera is checked before it touches the water: the header must fit
//! the contract, each point must be finite, inside the sensor's range and (after the
//! calibration) inside the tank. What fails is dropped and counted, never a panic.
use glam::{Quat, Vec3};
use noctiluca_engine::scene::Tank;

use crate::contract::{CONTRACT_VERSION, FLAG_CONFIDENCE, FrameHeader, Point};

/// Camera → tank: p_tank = R·(s·p_camera) + t.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Calibration {
    pub rotation: Quat,
    pub translation: Vec3,
    pub scale: f32,
}

impl Default for Calibration {
    fn default() -> Self {
        Calibration {
            rotation: Quat::IDENTITY,
            translation: Vec3::ZERO,
            scale: 1.0,
        }
    }
}

impl Calibration {
    /// From Euler angles in degrees, applied x, then y, then z (extrinsic XYZ).
    pub fn from_degrees(rotation_deg: Vec3, translation: Vec3, scale: f32) -> Self {
        let r = rotation_deg * (std::f32::consts::PI / 180.0);
        Calibration {
            rotation: Quat::from_euler(glam::EulerRot::ZYX, r.z, r.y, r.x),
            translation,
            scale,
        }
    }

    pub fn apply(&self, p: Vec3) -> Vec3 {
        self.rotation * (self.scale * p) + self.translation
    }
}

/// What a frame may contain.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// More points than this: the frame is dropped.
    pub max_points: usize,
    /// |coordinate| in camera space above this (m): the point is dropped.
    pub max_range: f32,
    /// Points with a lower confidence (when the frame carries confidence) are dropped.
    pub min_confidence: f32,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_points: 400_000,
            max_range: 20.0,
            min_confidence: 0.0,
        }
    }
}

/// Why a whole frame was dropped.
#[derive(Clone, Debug, PartialEq)]
pub enum FrameError {
    Version(u32),
    CountMismatch { header: u32, slice: usize },
    TooManyPoints { count: usize, limit: usize },
    BadFrameRate(f32),
}

impl std::fmt::Display for FrameError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FrameError::Version(v) => write!(
                f,
                "header.version = {v}: this engine speaks contract version {CONTRACT_VERSION}"
            ),
            FrameError::CountMismatch { header, slice } => write!(
                f,
                "header.point_count = {header} but the payload holds {slice} points"
            ),
            FrameError::TooManyPoints { count, limit } => write!(
                f,
                "{count} points in one frame; the limit (stereo.max_points) is {limit}"
            ),
            FrameError::BadFrameRate(r) => {
                write!(f, "header.nominal_fps = {r}: must be finite and ≥ 0")
            }
        }
    }
}

/// Counts of what was dropped, since the start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    pub frames: u64,
    pub frames_dropped: u64,
    pub points: u64,
    pub non_finite: u64,
    pub out_of_range: u64,
    pub low_confidence: u64,
    pub outside_tank: u64,
}

/// Checks a frame's header against its payload.
pub fn check_header(h: &FrameHeader, slice_len: usize, limits: &Limits) -> Result<(), FrameError> {
    if h.version != CONTRACT_VERSION {
        return Err(FrameError::Version(h.version));
    }
    if h.point_count as usize != slice_len {
        return Err(FrameError::CountMismatch {
            header: h.point_count,
            slice: slice_len,
        });
    }
    if slice_len > limits.max_points {
        return Err(FrameError::TooManyPoints {
            count: slice_len,
            limit: limits.max_points,
        });
    }
    if !(h.nominal_fps.is_finite() && h.nominal_fps >= 0.0) {
        return Err(FrameError::BadFrameRate(h.nominal_fps));
    }
    Ok(())
}

/// Appends the frame's valid points, in tank coordinates, to `out` (which keeps its
/// capacity: no allocation once it has held the largest frame).
pub fn ingest(
    points: &[Point],
    header: &FrameHeader,
    cal: &Calibration,
    tank: &Tank,
    limits: &Limits,
    out: &mut Vec<Vec3>,
    counts: &mut Counts,
) {
    let use_confidence = header.flags & FLAG_CONFIDENCE != 0;
    let r = limits.max_range;
    for p in points {
        let v = Vec3::new(p.x, p.y, p.z);
        if !v.is_finite() || (use_confidence && !p.confidence.is_finite()) {
            counts.non_finite += 1;
            continue;
        }
        if v.abs().max_element() > r {
            counts.out_of_range += 1;
            continue;
        }
        if use_confidence && p.confidence < limits.min_confidence {
            counts.low_confidence += 1;
            continue;
        }
        let t = cal.apply(v);
        if !tank.contains(t) {
            counts.outside_tank += 1;
            continue;
        }
        out.push(t);
        counts.points += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(n: usize) -> FrameHeader {
        FrameHeader {
            version: CONTRACT_VERSION,
            point_count: n as u32,
            nominal_fps: 30.0,
            ..Default::default()
        }
    }

    #[test]
    fn bad_headers_are_refused_with_the_field() {
        let l = Limits::default();
        assert!(check_header(&header(3), 3, &l).is_ok());
        let e = check_header(&header(3), 4, &l).unwrap_err();
        assert!(
            e.to_string()
                .contains("point_count = 3 but the payload holds 4")
        );
        let h = FrameHeader {
            version: 9,
            ..header(1)
        };
        assert!(matches!(
            check_header(&h, 1, &l),
            Err(FrameError::Version(9))
        ));
        let h = FrameHeader {
            nominal_fps: f32::NAN,
            ..header(1)
        };
        assert!(
            check_header(&h, 1, &l)
                .unwrap_err()
                .to_string()
                .contains("nominal_fps")
        );
        let big = Limits { max_points: 2, ..l };
        assert!(matches!(
            check_header(&header(3), 3, &big),
            Err(FrameError::TooManyPoints { count: 3, limit: 2 })
        ));
    }

    #[test]
    fn bad_points_are_dropped_and_counted_good_ones_transformed() {
        let tank = Tank::new(Vec3::ZERO, Vec3::ONE);
        let cal =
            Calibration::from_degrees(Vec3::new(0.0, 90.0, 0.0), Vec3::new(0.5, 0.5, 0.5), 0.5);
        let pt = |x, y, z, c| Point {
            x,
            y,
            z,
            confidence: c,
        };
        let pts = [
            pt(0.0, 0.0, 0.2, 1.0), // → (0.6, 0.5, 0.5): rotated about y, scaled, moved
            pt(f32::NAN, 0.0, 0.0, 1.0), // non-finite
            pt(0.0, f32::INFINITY, 0.0, 1.0),
            pt(100.0, 0.0, 0.0, 1.0), // beyond the sensor's range
            pt(0.0, 0.0, 0.1, 0.1),   // low confidence
            pt(0.0, 1.5, 0.0, 1.0),   // outside the tank after calibration
        ];
        let h = FrameHeader {
            flags: FLAG_CONFIDENCE,
            ..header(pts.len())
        };
        let limits = Limits {
            min_confidence: 0.5,
            ..Limits::default()
        };
        let (mut out, mut c) = (Vec::new(), Counts::default());
        ingest(&pts, &h, &cal, &tank, &limits, &mut out, &mut c);
        assert_eq!(out.len(), 1);
        assert!(
            (out[0] - Vec3::new(0.6, 0.5, 0.5)).length() < 1e-6,
            "{}",
            out[0]
        );
        assert_eq!(
            (
                c.non_finite,
                c.out_of_range,
                c.low_confidence,
                c.outside_tank
            ),
            (2, 1, 1, 1)
        );
        // Without the confidence flag the confidence is ignored.
        let (mut out, mut c) = (Vec::new(), Counts::default());
        ingest(
            &pts[4..5],
            &header(1),
            &cal,
            &tank,
            &limits,
            &mut out,
            &mut c,
        );
        assert_eq!(out.len(), 1);
    }
}
