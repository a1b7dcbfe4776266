//! Velocity inputs: forcing of the water by whatever moves in it without being a body.

use bevy_ecs::message::Message;
use glam::Vec3;

/// A sphere in which fluid velocity is forced (the hand, a stirrer).
///
/// Every fluid particle with |x − center| < radius approaches `velocity` at `rate` (1/s):
/// each substep of dt it gets v ← v + (1 − e^(−rate·dt))(velocity − v), the exact solution
/// of dv/dt = rate·(velocity − v) over the substep, so the forcing over a frame is the same
/// however many substeps the solver takes (a rate of 60/s closes 63 % of the difference in
/// a 60 Hz frame; `f32::INFINITY` sets the velocity outright). It applies after the
/// non-pressure forces and before the pressure solve (DFSPH), the position update
/// (explicit solvers) or the prediction (PBF).
///
/// As a message: any number of producers write this frame's inputs; the water drains all of
/// them before it steps, so one producer never overwrites another's.
#[derive(Message, Clone, Copy, Debug, PartialEq)]
pub struct VelocityInput {
    pub center: Vec3,
    pub radius: f32,
    pub velocity: Vec3,
    /// 1/s, ≥ 0.
    pub rate: f32,
}

impl VelocityInput {
    /// The fraction of the difference to `velocity` closed in a substep of `dt` seconds.
    #[inline]
    pub fn blend(&self, dt: f32) -> f32 {
        let x = self.rate.max(0.0) * dt.max(0.0);
        if x.is_nan() { 0.0 } else { 1.0 - (-x).exp() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(rate: f32) -> VelocityInput {
        VelocityInput {
            center: Vec3::ZERO,
            radius: 1.0,
            velocity: Vec3::X,
            rate,
        }
    }

    /// Water at rest forced over one 60 Hz frame in 1, 2 or 40 substeps ends at the same
    /// velocity: 1 − e^(−rate·frame).
    #[test]
    fn the_forcing_over_a_frame_does_not_depend_on_the_substeps() {
        let inp = input(60.0);
        let frame = 1.0 / 60.0;
        for n in [1, 2, 40] {
            let dt = frame / n as f32;
            let mut v = 0.0f32;
            for _ in 0..n {
                v += (1.0 - v) * inp.blend(dt);
            }
            assert!(
                (v - (1.0 - (-1.0f32).exp())).abs() < 1e-5,
                "{n} substeps: {v}"
            );
        }
    }

    #[test]
    fn an_infinite_rate_sets_the_velocity_and_bad_rates_do_nothing() {
        assert_eq!(input(f32::INFINITY).blend(1e-4), 1.0);
        assert_eq!(input(0.0).blend(1e-2), 0.0);
        assert_eq!(input(-5.0).blend(1e-2), 0.0);
        assert_eq!(input(f32::NAN).blend(1e-2), 0.0);
    }
}
