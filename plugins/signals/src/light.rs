//! Particle light: what the water emits this frame, for whoever shows or hears it.

use bevy_ecs::resource::Resource;
use glam::Vec4;

/// Per-slot emission, where its producer keeps it.
#[derive(Clone, Debug, Default)]
pub enum Emission {
    /// No light producer in this scene (the renderer falls back to its own colouring).
    #[default]
    None,
    /// Linear RGB (w = 1) per particle slot, in the water's current slot order.
    Cpu(Vec<Vec4>),
    /// `array<vec4<f32>>` of the same, on the water's GPU device.
    Gpu(wgpu::Buffer),
}

/// Statistics of the light levels of one frame (level 1 = a full flash on a full budget).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LightStats {
    /// Particles at or above the threshold asked for.
    pub count: u32,
    /// Σ level.
    pub sum: f64,
    /// Highest level.
    pub peak: f32,
}

/// The water's light, published by the glow every frame in `Phase::Effects`.
///
/// Level statistics are produced on demand: a consumer calls [`ParticleLight::want_stats`]
/// before `Phase::Effects` and reads [`ParticleLight::stats`] after it in the same frame.
/// A CPU producer answers with this frame's; a GPU producer reduces them on the GPU and
/// answers with the newest that has come back (a frame or two old), never waiting.
#[derive(Resource, Debug, Default)]
pub struct ParticleLight {
    pub emission: Emission,
    wanted: Option<f32>,
    stats: LightStats,
    fresh: bool,
}

impl ParticleLight {
    /// Asks for this frame's level statistics at `threshold` (before `Phase::Effects`).
    pub fn want_stats(&mut self, threshold: f32) {
        self.wanted = Some(threshold);
    }

    /// The producer's side: the threshold asked for this frame, if any.
    pub fn stats_wanted(&self) -> Option<f32> {
        self.wanted
    }

    /// The producer's side: the statistics answering the request.
    pub fn set_stats(&mut self, stats: LightStats) {
        self.stats = stats;
        self.wanted = None;
        self.fresh = true;
    }

    /// The producer's side, at the start of its update: last frame's statistics are stale.
    pub fn begin_frame(&mut self) {
        self.fresh = false;
    }

    /// This frame's answer: count at or above the threshold asked for, sum and peak of the
    /// levels; `None` if none was produced this frame (no producer, or nothing back yet).
    pub fn stats(&self) -> Option<LightStats> {
        self.fresh.then_some(self.stats)
    }
}

impl LightStats {
    /// The statistics of `levels` at `threshold`.
    pub fn of(levels: impl IntoIterator<Item = f32>, threshold: f32) -> LightStats {
        let mut s = LightStats::default();
        for l in levels {
            if l >= threshold {
                s.count += 1;
            }
            s.sum += l as f64;
            s.peak = s.peak.max(l);
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statistics_exist_only_in_the_frame_they_were_produced() {
        let mut light = ParticleLight::default();
        assert!(light.stats().is_none());
        light.want_stats(0.2);
        assert_eq!(light.stats_wanted(), Some(0.2));
        light.set_stats(LightStats::of([0.0, 0.2, 0.5], 0.2));
        assert!(light.stats_wanted().is_none());
        let s = light.stats().expect("statistics of this frame");
        assert_eq!(s.count, 2);
        assert!((s.sum - 0.7).abs() < 1e-6);
        assert_eq!(s.peak, 0.5);
        light.begin_frame();
        assert!(light.stats().is_none());
    }
}
