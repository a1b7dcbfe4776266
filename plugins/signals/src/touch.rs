//! Touches: stimuli for the light, from whatever disturbs the water (a hand, a prop).

use bevy_ecs::message::Message;
use glam::Vec3;

/// A touch: water within `radius` of `center` gets stimulus `strength`, in multiples of the
/// glow's trigger threshold. Any number of producers may write touches in a frame; the
/// consumer (glow) keeps as many as it can evaluate, by [`TouchSource::priority`].
#[derive(Message, Clone, Copy, Debug, PartialEq)]
pub struct Touch {
    pub center: Vec3,
    pub radius: f32,
    pub strength: f32,
    pub source: TouchSource,
}

/// Where a touch came from (for `on_touch` hooks, priorities and diagnostics).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TouchSource {
    Camera,
    Prop,
    Script,
}

impl TouchSource {
    pub fn as_str(self) -> &'static str {
        match self {
            TouchSource::Camera => "camera",
            TouchSource::Prop => "prop",
            TouchSource::Script => "script",
        }
    }

    /// Lower first: a visitor's hand is what the piece answers before anything else, then
    /// the props it moves, then scripted touches.
    pub fn priority(self) -> u8 {
        match self {
            TouchSource::Camera => 0,
            TouchSource::Prop => 1,
            TouchSource::Script => 2,
        }
    }
}

/// The one rule by which a moving source's speed sets its touch's strength:
/// `strength(speed) = still + per_speed · speed` (multiples of the glow threshold).
///
/// Stereo and props both use it, with the two readings of their scenes' keys:
/// [`SpeedStimulus::doubling`] (a still hand already touches; its stimulus doubles at
/// `speed_for_double`) and [`SpeedStimulus::proportional`] (a prop at rest does not touch;
/// its stimulus is `strength` at `reference_speed`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpeedStimulus {
    /// Strength at rest.
    pub still: f32,
    /// Added strength per m/s.
    pub per_speed: f32,
}

impl SpeedStimulus {
    /// `strength` at rest, twice that at `speed_for_double` (m/s, > 0).
    pub fn doubling(strength: f32, speed_for_double: f32) -> Self {
        SpeedStimulus {
            still: strength,
            per_speed: strength / speed_for_double,
        }
    }

    /// 0 at rest, `strength` at `reference_speed` (m/s, > 0).
    pub fn proportional(strength: f32, reference_speed: f32) -> Self {
        SpeedStimulus {
            still: 0.0,
            per_speed: strength / reference_speed,
        }
    }

    /// The strength at `speed` (m/s).
    pub fn at(&self, speed: f32) -> f32 {
        self.still + self.per_speed * speed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_doubling_stimulus_doubles_at_its_speed() {
        let s = SpeedStimulus::doubling(2.0, 0.5);
        assert_eq!(s.at(0.0), 2.0);
        assert!((s.at(0.5) - 4.0).abs() < 1e-6);
    }

    #[test]
    fn a_proportional_stimulus_is_zero_at_rest_and_its_strength_at_the_reference_speed() {
        let s = SpeedStimulus::proportional(2.0, 0.5);
        assert_eq!(s.at(0.0), 0.0);
        assert!((s.at(0.5) - 2.0).abs() < 1e-6);
        assert!((s.at(0.25) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn camera_touches_come_before_props_and_scripts() {
        assert!(TouchSource::Camera.priority() < TouchSource::Prop.priority());
        assert!(TouchSource::Prop.priority() < TouchSource::Script.priority());
    }
}
