//! The frame image a renderer produces, and writing it out as numbered PNG files.

use bevy_ecs::prelude::*;
use std::path::{Path, PathBuf};

/// The latest rendered frame, RGBA8, row-major, top row first. A renderer fills it
/// only when [`FrameCapture::wants_frame`] says someone will read it.
#[derive(Resource, Default)]
pub struct FrameImage {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<u8>,
    /// Frame number the pixels belong to; `None` until a renderer wrote one.
    pub frame: Option<u64>,
}

/// Where frames go (`--out DIR`), and what was written.
#[derive(Resource, Default, Debug)]
pub struct FrameCapture {
    pub dir: Option<PathBuf>,
    pub written: u64,
    pub last_path: Option<PathBuf>,
    pub errors: u64,
    /// Frame numbers already written (so a frame is never written twice).
    last_written: Option<u64>,
}

impl FrameCapture {
    pub fn new(dir: Option<PathBuf>) -> Self {
        FrameCapture {
            dir,
            ..Default::default()
        }
    }

    /// True when the renderer should read its image back this frame.
    pub fn wants_frame(&self) -> bool {
        self.dir.is_some()
    }
}

/// Writes one RGBA8 image as PNG.
pub fn write_png(path: &Path, width: u32, height: u32, rgba: &[u8]) -> Result<(), String> {
    let file = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    enc.set_color(png::ColorType::Rgba);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc
        .write_header()
        .map_err(|e| format!("{}: {e}", path.display()))?;
    w.write_image_data(rgba)
        .map_err(|e| format!("{}: {e}", path.display()))
}

pub(crate) fn write_frame(image: Res<FrameImage>, mut capture: ResMut<FrameCapture>) {
    let (Some(dir), Some(frame)) = (capture.dir.clone(), image.frame) else {
        return;
    };
    if capture.last_written == Some(frame) {
        return;
    }
    capture.last_written = Some(frame);
    let path = dir.join(format!("frame_{frame:06}.png"));
    match write_png(&path, image.width, image.height, &image.rgba) {
        Ok(()) => {
            capture.written += 1;
            capture.last_path = Some(path);
        }
        Err(e) => {
            capture.errors += 1;
            // One line per failure would flood the log at 60 fps: report the first few.
            if capture.errors <= 3 {
                tracing::error!("cannot write frame: {e}");
            }
        }
    }
}
