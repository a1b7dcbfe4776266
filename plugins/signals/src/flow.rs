//! Velocity inputs: forcing of the water by whatever moves in it without being a body.

use bevy_ecs::message::Message;
use glam::Vec3;

/// A sphere in which fluid velocity is forced (the hand, a stirrer).
///
/// Each substep, every fluid particle with |x − center| < radius gets
/// v ← v + strength·(velocity − v), after the non-pressure forces and before the pressure
/// solve (DFSPH) or the position update (explicit solvers). `strength` ∈ [0, 1] is per
/// substep: 1 sets the velocity outright.
///
/// As a message: any number of producers write this frame's inputs; the water drains all of
/// them before it steps, so one producer never overwrites another's.
#[derive(Message, Clone, Copy, Debug, PartialEq)]
pub struct VelocityInput {
    pub center: Vec3,
    pub radius: f32,
    pub velocity: Vec3,
    pub strength: f32,
}
