//! Image tests on the software Vulkan driver: what the visitor sees, checked by pixels.
//! Sample images are written to target/test-images/ (test output, not committed).

use noctiluca_engine::prelude::*;
use noctiluca_engine::scene::SourceFile;
use noctiluca_render::{RenderPlugin, Renderer};
use noctiluca_signals::VelocityInput;
use noctiluca_sph::{SphPlugin, Water};

fn registry() -> EffectRegistry {
    let mut r = EffectRegistry::new();
    r.register::<SphPlugin>()
        .register::<noctiluca_glow::GlowPlugin>()
        .register::<RenderPlugin>();
    r
}

/// Still water, seen from the front; `water_light = 0`: light only where the water moves.
const SCENE: &str = r#"
effects = ["water", "render"]
[tank]
max = [0.6, 0.3, 0.2]
[output]
width = 160
height = 90
[water]
spacing = 0.02
kinematic_viscosity = 0.01
[[water.block]]
min = [0, 0, 0]
max = [0.6, 0.1, 0.2]
[render]
water_light = 0.0
glow_speed = 0.5
[render.camera]
eye = [0.3, 0.15, 1.0]
target = [0.3, 0.1, 0.1]
fov_y_deg = 40
"#;

fn app(text: &str) -> App {
    let plan = ScenePlan::parse(SourceFile::new("images.toml", text), &registry()).unwrap();
    let mut app = plan.build_app(EngineOptions::default()).unwrap();
    let dir = out_dir();
    app.world_mut().resource_mut::<FrameCapture>().dir = Some(dir);
    app
}

fn out_dir() -> std::path::PathBuf {
    let d = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("test-images");
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn luminance(img: &FrameImage, x0: u32, x1: u32) -> f64 {
    let mut sum = 0.0;
    let mut n = 0.0;
    for y in 0..img.height {
        for x in x0..x1 {
            let i = ((y * img.width + x) * 4) as usize;
            sum += img.rgba[i] as f64 * 0.2126
                + img.rgba[i + 1] as f64 * 0.7152
                + img.rgba[i + 2] as f64 * 0.0722;
            n += 1.0;
        }
    }
    sum / n
}

fn save(img: &FrameImage, name: &str) {
    let path = out_dir().join(name);
    noctiluca_engine::frame::write_png(&path, img.width, img.height, &img.rgba).unwrap();
}

/// Nothing moves fast enough to glow: the frame is black but for the faint tank edges.
#[test]
fn still_dark_water_gives_a_black_frame() {
    let mut app = app(SCENE);
    app.update();
    // Still: the settling of the initial lattice stays below the glow threshold (0.3 m/s).
    let v_max = app.world().resource::<Water>().report.v_max;
    assert!(v_max < 0.3, "the water is not still ({v_max} m/s)");
    let img = app.world().resource::<FrameImage>();
    save(img, "still.png");
    // Glowing = the emission's blue-green (blue well above red); the tank's faint grey
    // edges are not light from the water.
    let glowing = img
        .rgba
        .chunks(4)
        .filter(|p| p[2] > 60 && p[2] as i32 - p[0] as i32 > 30)
        .count();
    let edges = img.rgba.chunks(4).filter(|p| p[0] > 20).count();
    assert_eq!(glowing, 0, "{glowing} glowing pixels in still dark water");
    assert!(edges > 0, "the tank edges are drawn");
    assert_eq!((img.width, img.height), (160, 90));
}

/// A synthetic touch stirs the left third: the left of the frame is brighter than the right.
#[test]
fn a_touch_lights_the_water_where_it_stirs() {
    touch_lights(SCENE, "touch.png");
}

/// The same with the GPU water backend: the splats read the simulation's own buffers.
#[test]
fn a_touch_lights_the_water_where_it_stirs_gpu_backend() {
    touch_lights(
        &SCENE.replace("spacing = 0.02", "backend = \"gpu\"\nspacing = 0.02"),
        "touch_gpu.png",
    );
}

fn touch_lights(scene: &str, name: &str) {
    let mut app = app(scene);
    let touch = VelocityInput {
        center: Vec3::new(0.1, 0.05, 0.1),
        radius: 0.08,
        velocity: Vec3::new(0.0, 0.0, 1.5),
        rate: 100.0,
    };
    for _ in 0..4 {
        app.world_mut().write_message(touch);
        app.update();
    }
    let img = app.world().resource::<FrameImage>();
    save(img, name);
    let w = img.width;
    let (left, right) = (luminance(img, 0, w / 3), luminance(img, 2 * w / 3, w));
    eprintln!("mean luminance: left {left:.2}, right {right:.2}");
    assert!(left > 5.0, "the stirred region glows ({left})");
    assert!(
        left > 4.0 * right.max(0.5),
        "stirred left {left} vs still right {right}"
    );
}

/// A resized target renders at the new size.
#[test]
fn resized_targets_have_the_right_size() {
    let mut app = app(SCENE);
    let ctx = app.world().resource::<GpuContext>().clone();
    app.world_mut()
        .resource_mut::<Renderer>()
        .resize(&ctx, 97, 41);
    app.update();
    let img = app.world().resource::<FrameImage>();
    assert_eq!((img.width, img.height), (97, 41));
    assert_eq!(img.rgba.len(), 97 * 41 * 4);
}

/// The operator's debug views show the still water the visitor's view keeps dark, each
/// with its own colouring.
#[test]
fn debug_views_show_the_water() {
    let mut images = Vec::new();
    for view in ["speed", "density", "index"] {
        let text = SCENE.replace(
            "water_light = 0.0",
            &format!("water_light = 0.0\nview = \"{view}\""),
        );
        let mut app = app(&text);
        app.update();
        let img = app.world().resource::<FrameImage>();
        save(img, &format!("view_{view}.png"));
        let lit = img
            .rgba
            .chunks(4)
            .filter(|p| p[0].max(p[1]).max(p[2]) > 60)
            .count();
        assert!(lit > 500, "{view}: only {lit} lit pixels");
        images.push(img.rgba.clone());
    }
    assert!(
        images[0] != images[1] && images[1] != images[2],
        "the views differ"
    );
}

/// The HUD draws its text over the frame, top left, and only when shown.
#[test]
fn hud_text_is_drawn_when_shown() {
    let text = SCENE.replace("width = 160\nheight = 90", "width = 480\nheight = 270");
    let mut app = app(&text);
    let white = |img: &FrameImage| {
        img.rgba
            .chunks(4)
            .enumerate()
            .filter(|(i, p)| {
                (*i as u32 % img.width) < 240 && p[0] > 200 && p[1] > 200 && p[2] > 200
            })
            .count()
    };
    app.update();
    assert_eq!(
        white(app.world().resource::<FrameImage>()),
        0,
        "no HUD unless shown"
    );
    app.world_mut().resource_mut::<Renderer>().hud_visible = true;
    app.update();
    let img = app.world().resource::<FrameImage>();
    save(img, "hud.png");
    assert!(
        white(img) > 500,
        "HUD text drawn ({} white pixels)",
        white(img)
    );
}

/// Mean (r, g, b) over the frame.
fn mean_rgb(img: &FrameImage) -> [f64; 3] {
    let mut m = [0.0; 3];
    for p in img.rgba.chunks(4) {
        for c in 0..3 {
            m[c] += p[c] as f64;
        }
    }
    m.map(|x| x / (img.width * img.height) as f64)
}

/// With the glow effect the image shows the glow's emission (here still water lit by a
/// uniform `ambient` light of the scene's colour), on both water backends.
#[test]
fn the_glow_colours_the_image() {
    for backend in ["cpu", "gpu"] {
        let mut means = Vec::new();
        for colour in ["#ff0000", "#00ff00"] {
            let text = SCENE
                .replace(
                    r#"effects = ["water", "render"]"#,
                    r#"effects = ["water", "glow", "render"]"#,
                )
                .replace("[water]\n", &format!("[water]\nbackend = \"{backend}\"\n"))
                + &format!("[glow]\nshear = false\nambient = 0.5\ncolour = \"{colour}\"\n");
            let mut app = app(&text);
            app.update();
            let img = app.world().resource::<FrameImage>();
            save(img, &format!("glow_{backend}_{}.png", &colour[1..]));
            means.push(mean_rgb(img));
        }
        let (red, green) = (means[0], means[1]);
        assert!(
            red[0] > 5.0 && red[0] > 4.0 * red[1].max(red[2]),
            "{backend}: {red:?}"
        );
        assert!(
            green[1] > 5.0 && green[1] > 4.0 * green[0].max(green[2]),
            "{backend}: {green:?}"
        );
    }
}

/// Bright light keeps its colour: many particles' ambient light of a saturated blue sums
/// far past the display's range along each ray, and the brightest pixel is still that
/// blue, not the pale or grey a per-channel tone map makes of it.
#[test]
fn a_bright_glow_keeps_its_colour() {
    let text = SCENE.replace(
        r#"effects = ["water", "render"]"#,
        r#"effects = ["water", "glow", "render"]"#,
    ) + "[glow]\nshear = false\nambient = 5.0\ncolour = \"#2060ff\"\n";
    let mut app = app(&text);
    app.update();
    let img = app.world().resource::<FrameImage>();
    save(img, "glow_bright_blue.png");
    let p = img
        .rgba
        .chunks(4)
        .max_by_key(|p| p[0] as u32 + p[1] as u32 + p[2] as u32)
        .unwrap();
    let [r, g, b] = [p[0], p[1], p[2]].map(|x| x as f64);
    // "#2060ff": red 0.13 and green 0.38 of blue.
    assert!(b > 200.0, "{p:?}");
    assert!(r / b < 0.2 && (g / b - 96.0 / 255.0).abs() < 0.1, "{p:?}");
}

/// The props are on screen: a ball held above still, dark water shows as a dim cool-grey
/// disc where it is, and not at all with `prop_light = 0`.
#[test]
fn props_are_drawn_where_they_are() {
    let mut r = registry();
    r.register::<noctiluca_props::PropsPlugin>();
    let frame = |light: f32| {
        let text = SCENE
            .replace(
                r#"effects = ["water", "render"]"#,
                r#"effects = ["water", "props", "render"]"#,
            )
            .replace(
                "water_light = 0.0\n",
                &format!("water_light = 0.0\nprop_light = {light:?}\n"),
            )
            + "[[props.prop]]\nname = \"ball\"\nshape = \"ball\"\nradius = 0.04\ndensity = 500\n\
               position = [0.45, 0.2, 0.1]\nkind = \"kinematic\"\n\
               [[props.prop.key]]\nt = 0.0\nposition = [0.45, 0.2, 0.1]\n";
        let plan = ScenePlan::parse(SourceFile::new("props.toml", text), &r)
            .unwrap_or_else(|e| panic!("{e}"));
        let mut app = plan.build_app(EngineOptions::default()).unwrap();
        app.world_mut().resource_mut::<FrameCapture>().dir = Some(out_dir());
        app.update();
        let img = std::mem::take(&mut *app.world_mut().resource_mut::<FrameImage>());
        save(&img, &format!("props_light_{light}.png"));
        img
    };
    let (lit, dark) = (frame(1.0), frame(0.0));
    // The ball is right of centre (x = 0.45 of 0.6), the water below it dark.
    let w = lit.width;
    let (right, left) = ((w * 6 / 10, w * 9 / 10), (w / 10, w * 4 / 10));
    let on = luminance(&lit, right.0, right.1);
    let off = luminance(&dark, right.0, right.1);
    assert!(on > off + 1.0, "ball region: {on} lit vs {off} dark");
    assert!(
        (luminance(&lit, left.0, left.1) - luminance(&dark, left.0, left.1)).abs() < 0.5,
        "nothing drawn away from the ball"
    );
    let brightest = lit
        .rgba
        .chunks(4)
        .max_by_key(|p| p[0] as u32 + p[1] as u32 + p[2] as u32)
        .unwrap();
    assert!(brightest[2] > brightest[0], "cool grey: {brightest:?}");
}

/// A pattern whose hook fails: the HUD names the pattern and shows the error with its
/// file and line, while the frames go on.
#[test]
fn the_hud_shows_a_pattern_fault() {
    let dir = tempfile::tempdir().unwrap();
    let pat = dir.path().join("broken.py");
    std::fs::write(
        &pat,
        "import noctiluca as nl\npattern = nl.Pattern('broken')\n@pattern.on_frame\ndef f(frame):\n    raise RuntimeError('oops')\n",
    )
    .unwrap();
    let text = SCENE.replace(
        r#"effects = ["water", "render"]"#,
        r#"effects = ["water", "glow", "render"]"#,
    ) + &format!(
        "[glow]\npattern = {:?}\nhook_budget_ms = 500\n",
        pat.display().to_string()
    );
    let mut app = app(&text);
    app.world_mut().resource_mut::<Renderer>().hud_visible = true;
    app.update();
    app.update();
    let lines = app.world().resource::<Renderer>().hud_lines().join("\n");
    assert!(lines.contains("pattern: broken"), "{lines}");
    assert!(lines.contains("broken.py:5: RuntimeError: oops"), "{lines}");
}
