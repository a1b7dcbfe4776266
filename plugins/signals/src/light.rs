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
/// Levels cost a readback on the GPU, so they are produced only on demand: a consumer calls
/// [`ParticleLight::want_levels`] before `Phase::Effects`, and reads
/// [`ParticleLight::stats`] after it in the same frame.
#[derive(Resource, Debug, Default)]
pub struct ParticleLight {
    pub emission: Emission,
    wanted: bool,
    levels: Vec<f32>,
    fresh: bool,
}

impl ParticleLight {
    /// Asks for this frame's per-particle levels (before `Phase::Effects`).
    pub fn want_levels(&mut self) {
        self.wanted = true;
    }

    /// The producer's side: were levels asked for this frame?
    pub fn levels_wanted(&self) -> bool {
        self.wanted
    }

    /// The producer's side: this frame's levels (particle id order), answering the request.
    /// `fill` writes into a buffer kept from frame to frame.
    pub fn set_levels(&mut self, fill: impl FnOnce(&mut Vec<f32>)) {
        fill(&mut self.levels);
        self.wanted = false;
        self.fresh = true;
    }

    /// The producer's side, at the start of its update: last frame's levels are stale.
    pub fn begin_frame(&mut self) {
        self.fresh = false;
    }

    /// This frame's levels, if they were asked for and produced.
    pub fn levels(&self) -> Option<&[f32]> {
        self.fresh.then_some(&self.levels[..])
    }

    /// Count at or above `threshold`, sum and peak of this frame's levels, if produced.
    pub fn stats(&self, threshold: f32) -> Option<LightStats> {
        let levels = self.levels()?;
        let mut s = LightStats::default();
        for &l in levels {
            if l >= threshold {
                s.count += 1;
            }
            s.sum += l as f64;
            s.peak = s.peak.max(l);
        }
        Some(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_exist_only_in_the_frame_they_were_produced() {
        let mut light = ParticleLight::default();
        assert!(light.stats(0.1).is_none());
        light.want_levels();
        assert!(light.levels_wanted());
        light.set_levels(|l| l.extend([0.0, 0.2, 0.5]));
        assert!(!light.levels_wanted());
        let s = light.stats(0.2).expect("levels of this frame");
        assert_eq!(s.count, 2);
        assert!((s.sum - 0.7).abs() < 1e-6);
        assert_eq!(s.peak, 0.5);
        light.begin_frame();
        assert!(light.levels().is_none());
    }
}
