//! The installation's effect registry: every effect this build ships.
//! The engine knows no plugin; this is the one place that names them all.

use noctiluca_engine::effect::EffectRegistry;

pub fn registry() -> EffectRegistry {
    let mut r = EffectRegistry::new();
    r.register::<noctiluca_sph::SphPlugin>()
        .register::<noctiluca_stereo::StereoPlugin>()
        .register::<noctiluca_glow::GlowPlugin>()
        .register::<noctiluca_sound::SoundPlugin>()
        .register::<noctiluca_props::PropsPlugin>()
        .register::<noctiluca_render::RenderPlugin>();
    r
}
