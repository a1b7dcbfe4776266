//! Scripted paths of kinematic props: keyframes of pose over time.

use glam::{Quat, Vec3};

/// A pose at a time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keyframe {
    pub time: f32,
    pub position: Vec3,
    pub rotation: Quat,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interpolation {
    /// Straight segments at constant velocity (velocity jumps at keys).
    Linear,
    /// Catmull–Rom through the keys (C¹: no velocity jumps, so no pressure spikes in the
    /// water at each key); rotation by slerp with smoothstep timing.
    Smooth,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Repeat {
    /// Hold the last key.
    Once,
    /// Start over after the last key (make the last key equal the first for no jump).
    Loop,
    /// Play forwards, then backwards.
    PingPong,
}

/// Keyframes with times strictly increasing from the first.
#[derive(Clone, Debug)]
pub struct KeyframePath {
    keys: Vec<Keyframe>,
    pub interpolation: Interpolation,
    pub repeat: Repeat,
}

impl KeyframePath {
    /// Errors say which key is wrong.
    pub fn new(
        keys: Vec<Keyframe>,
        interpolation: Interpolation,
        repeat: Repeat,
    ) -> Result<Self, String> {
        if keys.is_empty() {
            return Err("a kinematic prop needs at least one key".into());
        }
        for (i, w) in keys.windows(2).enumerate() {
            if w[1].time <= w[0].time {
                return Err(format!(
                    "key {}: time {} s is not after key {}'s {} s",
                    i + 1,
                    w[1].time,
                    i,
                    w[0].time
                ));
            }
        }
        Ok(KeyframePath {
            keys,
            interpolation,
            repeat,
        })
    }

    pub fn keys(&self) -> &[Keyframe] {
        &self.keys
    }

    fn span(&self) -> (f32, f32) {
        (self.keys[0].time, self.keys[self.keys.len() - 1].time)
    }

    /// The path's own time for scene time `t` (repeat applied).
    fn local_time(&self, t: f32) -> f32 {
        let (t0, t1) = self.span();
        let d = t1 - t0;
        if d <= 0.0 || t <= t0 {
            return t0;
        }
        match self.repeat {
            Repeat::Once => t.min(t1),
            Repeat::Loop => t0 + (t - t0).rem_euclid(d),
            Repeat::PingPong => {
                let u = (t - t0).rem_euclid(2.0 * d);
                t0 + if u <= d { u } else { 2.0 * d - u }
            }
        }
    }

    /// Position and rotation at scene time `t`.
    pub fn pose_at(&self, t: f32) -> (Vec3, Quat) {
        let t = self.local_time(t);
        let k = &self.keys;
        if k.len() == 1 {
            return (k[0].position, k[0].rotation);
        }
        // Segment i: keys i and i+1.
        let i = k
            .windows(2)
            .position(|w| t < w[1].time)
            .unwrap_or(k.len() - 2);
        let (a, b) = (&k[i], &k[i + 1]);
        let u = ((t - a.time) / (b.time - a.time)).clamp(0.0, 1.0);
        match self.interpolation {
            Interpolation::Linear => (
                a.position.lerp(b.position, u),
                a.rotation.slerp(b.rotation, u),
            ),
            Interpolation::Smooth => {
                // Catmull–Rom (centripetal form not needed: keys are poses of one stroke)
                // with end tangents from the neighbouring keys, or zero at the ends (the
                // prop starts and stops at rest).
                let p0 = if i > 0 { k[i - 1].position } else { a.position };
                let p3 = if i + 2 < k.len() {
                    k[i + 2].position
                } else {
                    b.position
                };
                let dt = b.time - a.time;
                let m1 = if i > 0 {
                    (b.position - p0) / (b.time - k[i - 1].time) * dt
                } else {
                    Vec3::ZERO
                };
                let m2 = if i + 2 < k.len() {
                    (p3 - a.position) / (k[i + 2].time - a.time) * dt
                } else {
                    Vec3::ZERO
                };
                let (u2, u3) = (u * u, u * u * u);
                let pos = a.position * (2.0 * u3 - 3.0 * u2 + 1.0)
                    + m1 * (u3 - 2.0 * u2 + u)
                    + b.position * (-2.0 * u3 + 3.0 * u2)
                    + m2 * (u3 - u2);
                let s = u2 * (3.0 - 2.0 * u);
                (pos, a.rotation.slerp(b.rotation, s))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(time: f32, x: f32) -> Keyframe {
        Keyframe {
            time,
            position: Vec3::new(x, 0.0, 0.0),
            rotation: Quat::IDENTITY,
        }
    }

    #[test]
    fn keys_are_hit_and_repeat_modes_fold_time() {
        for interp in [Interpolation::Linear, Interpolation::Smooth] {
            let p = KeyframePath::new(
                vec![key(0.0, 0.0), key(1.0, 1.0), key(2.0, 0.5)],
                interp,
                Repeat::Once,
            )
            .unwrap();
            for (t, x) in [(0.0, 0.0), (1.0, 1.0), (2.0, 0.5), (5.0, 0.5), (-1.0, 0.0)] {
                assert!((p.pose_at(t).0.x - x).abs() < 1e-5, "{interp:?} t={t}");
            }
        }
        let lp = KeyframePath::new(
            vec![key(0.0, 0.0), key(1.0, 1.0)],
            Interpolation::Linear,
            Repeat::Loop,
        )
        .unwrap();
        assert!((lp.pose_at(2.25).0.x - 0.25).abs() < 1e-5);
        let pp = KeyframePath::new(
            vec![key(0.0, 0.0), key(1.0, 1.0)],
            Interpolation::Linear,
            Repeat::PingPong,
        )
        .unwrap();
        assert!((pp.pose_at(1.25).0.x - 0.75).abs() < 1e-5);
        assert!((pp.pose_at(2.25).0.x - 0.25).abs() < 1e-5);
    }

    #[test]
    fn smooth_has_no_velocity_jump_at_inner_keys() {
        let p = KeyframePath::new(
            vec![key(0.0, 0.0), key(1.0, 1.0), key(2.0, 3.0)],
            Interpolation::Smooth,
            Repeat::Once,
        )
        .unwrap();
        let e = 1e-3;
        let before = (p.pose_at(1.0).0.x - p.pose_at(1.0 - e).0.x) / e;
        let after = (p.pose_at(1.0 + e).0.x - p.pose_at(1.0).0.x) / e;
        assert!((before - after).abs() < 0.02, "{before} vs {after}");
        // Tangent at key 1: (3 − 0)/2 = 1.5 m/s.
        assert!((before - 1.5).abs() < 0.02, "{before}");
        // Starts at rest.
        assert!(p.pose_at(e).0.x.abs() < 1e-4);
    }

    #[test]
    fn bad_keys_are_named() {
        let e = KeyframePath::new(
            vec![key(0.0, 0.0), key(0.0, 1.0)],
            Interpolation::Linear,
            Repeat::Once,
        )
        .unwrap_err();
        assert!(e.contains("key 1"), "{e}");
        assert!(KeyframePath::new(vec![], Interpolation::Linear, Repeat::Once).is_err());
    }
}
