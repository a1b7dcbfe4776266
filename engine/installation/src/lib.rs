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
        .register::<noctiluca_render::RenderPlugin>()
        .register::<noctiluca_control::ControlPlugin>();
    r
}

/// Every effect's section keys as Markdown, from the plugins' schema tables: the output of
/// `noctiluca effects --keys`, and the README's key tables (a test holds them equal).
pub fn key_tables() -> String {
    use noctiluca_engine::scene::schema::markdown_table;
    let mut out = String::new();
    for (section, rows) in noctiluca_engine::scene::common_keys() {
        if section.is_empty() {
            out.push_str("#### The top level\n\n");
        } else {
            out.push_str(&format!("#### `[{section}]`\n\n"));
        }
        out.push_str(&markdown_table(&rows));
        out.push('\n');
    }
    for spec in registry().specs() {
        let rows = (spec.keys)();
        if rows.is_empty() {
            continue;
        }
        out.push_str(&format!("#### `[{}]`\n\n", spec.name));
        out.push_str(&markdown_table(&rows));
        out.push('\n');
    }
    out
}
