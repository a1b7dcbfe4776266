//! Tracked hands: what a camera sees moving in front of the tank, per region.

use bevy_ecs::resource::Resource;
use glam::Vec3;

/// One tracked region (a hand, an arm, a prop held up to the camera).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hand {
    /// Mean position of its points (m, tank frame).
    pub centroid: Vec3,
    /// Smoothed velocity of the centroid (m/s).
    pub velocity: Vec3,
    /// Camera points in the region this frame.
    pub points: u32,
}

/// The hands a camera tracks this frame. Written by the producer (stereo) in
/// `Phase::Input`; empty with `presence` 0 when no camera is in the scene or none is seen.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct TrackedHands {
    pub hands: Vec<Hand>,
    /// 1 while the camera's frames arrive, fading to 0 over the producer's fade time after
    /// the last one.
    pub presence: f32,
}

impl TrackedHands {
    /// The hands, if the camera is present at all.
    pub fn present(&self) -> &[Hand] {
        if self.presence > 0.0 {
            &self.hands
        } else {
            &[]
        }
    }
}
