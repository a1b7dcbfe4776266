//! The contracts between Noctiluca's plugins: what one plugin tells another, and nothing
//! of how either works.
//!
//! A plugin that produces a signal and a plugin that consumes it both depend on this crate
//! and on nothing of each other, so removing one is a line in the installation's registry.
//! Each signal is either an engine message (many producers, read once per frame by each
//! consumer; the engine clears them) or a resource (one producer's per-frame state):
//!
//! | signal | kind | producers | consumers |
//! | --- | --- | --- | --- |
//! | [`Touch`] | message | stereo, props | glow |
//! | [`VelocityInput`] | message | stereo | water |
//! | [`TrackedHands`] | resource | stereo | props, sound |
//! | [`ParticleLight`] | resource | glow | render, sound |
//! | [`SetParameter`] | message | control | glow, render, water |
//! | [`ParameterOutcome`] | message | glow, render, water, control | control |
//! | [`LiveKeys`] | resource | glow, render, water (what they let change) | control |
//! | [`PropImpact`] | message | props | sound |
//! | [`PropSurfaces`] | resource | props | render |
//!
//! Frame order (docs/architecture.md): stereo writes in `Phase::Input`; in `Phase::Simulate`
//! the engine's `Step` schedule runs the props (impacts at every fixed step, touches at the
//! frame's last) before the water, which drains its velocity inputs at the frame's first
//! step; the glow reads touches and publishes light in `Phase::Effects`, sound and render
//! read in `Phase::Output` and `Phase::Render`.

pub mod control;
pub mod flow;
pub mod hands;
pub mod light;
pub mod props;
pub mod touch;

pub use control::{LiveKeys, ParameterOutcome, SetParameter};
pub use flow::VelocityInput;
pub use hands::{Hand, TrackedHands};
pub use light::{Emission, LightStats, ParticleLight};
pub use props::{PropImpact, PropSurfaces};
pub use touch::{SpeedStimulus, Touch, TouchSource};

use bevy_app::App;

/// Registers every signal's message queue and resource (idempotent). Producers and
/// consumers call it in their `build`, so whichever plugins a scene has find them.
pub fn register(app: &mut App) {
    app.add_message::<Touch>()
        .add_message::<VelocityInput>()
        .add_message::<SetParameter>()
        .add_message::<ParameterOutcome>()
        .add_message::<PropImpact>()
        .init_resource::<PropSurfaces>()
        .init_resource::<LiveKeys>()
        .init_resource::<TrackedHands>()
        .init_resource::<ParticleLight>();
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevy_ecs::message::Messages;

    #[test]
    fn registering_twice_keeps_one_queue_per_message() {
        let mut app = App::empty();
        register(&mut app);
        app.world_mut().write_message(Touch {
            center: glam::Vec3::ZERO,
            radius: 0.1,
            strength: 1.0,
            source: TouchSource::Camera,
        });
        register(&mut app);
        assert_eq!(app.world().resource::<Messages<Touch>>().len(), 1);
    }
}
