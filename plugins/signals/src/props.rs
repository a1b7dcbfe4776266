//! What the props tell the rest: where their surfaces are (for drawing) and when they hit
//! something (for sound).
use bevy_ecs::prelude::*;
use glam::Vec3;

/// A prop struck the tank or another prop this frame.
#[derive(Message, Clone, Debug, PartialEq)]
pub struct PropImpact {
    /// The prop's name in the scene.
    pub prop: String,
    /// What it struck: another prop's name, or `"tank"`.
    pub other: String,
    /// Closing speed along the contact normal just before the contact (m/s).
    pub speed: f32,
    /// Where (m, tank coordinates).
    pub position: Vec3,
}

/// Points on the props' surfaces this frame (m, tank coordinates), about half a water
/// particle spacing apart; empty without props.
#[derive(Resource, Default, Debug, Clone)]
pub struct PropSurfaces {
    pub points: Vec<Vec3>,
}
