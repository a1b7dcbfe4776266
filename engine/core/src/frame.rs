//! The frame image a renderer produces, and writing it out as numbered PNG files and/or a
//! video file (through an `ffmpeg` process, when one is installed).

use bevy_ecs::prelude::*;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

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

/// Where frames go (`--out DIR`, `--video FILE`), and what was written.
#[derive(Resource, Default, Debug)]
pub struct FrameCapture {
    pub dir: Option<PathBuf>,
    /// The video being encoded, started with the first frame.
    pub video: Option<VideoOut>,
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
        self.dir.is_some() || self.video.is_some()
    }

    /// Closes the video (ffmpeg finishes the file). Returns the path on success.
    pub fn finish_video(&mut self) -> Option<Result<PathBuf, String>> {
        self.video.take().map(VideoOut::finish)
    }
}

/// A video file encoded by an `ffmpeg` child process fed raw RGBA frames on its stdin.
#[derive(Debug)]
pub struct VideoOut {
    pub path: PathBuf,
    pub fps: f64,
    child: Option<Child>,
    stdin: Option<ChildStdin>,
    size: Option<(u32, u32)>,
    pub frames: u64,
}

impl VideoOut {
    /// Checks that `ffmpeg` runs; the encoder itself starts with the first frame (when the
    /// frame size is known).
    pub fn new(path: PathBuf, fps: f64) -> Result<Self, String> {
        match Command::new("ffmpeg")
            .arg("-version")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
        {
            Ok(s) if s.success() => Ok(VideoOut {
                path,
                fps,
                child: None,
                stdin: None,
                size: None,
                frames: 0,
            }),
            _ => Err(format!(
                "--video {} needs ffmpeg on PATH (Debian: apt-get install ffmpeg); PNG frames need no ffmpeg (--out)",
                path.display()
            )),
        }
    }

    fn write(&mut self, width: u32, height: u32, rgba: &[u8]) -> Result<(), String> {
        if self.child.is_none() {
            let mut child = Command::new("ffmpeg")
                .args([
                    "-y",
                    "-loglevel",
                    "error",
                    "-f",
                    "rawvideo",
                    "-pix_fmt",
                    "rgba",
                    "-s",
                ])
                .arg(format!("{width}x{height}"))
                .arg("-r")
                .arg(format!("{}", self.fps))
                .args([
                    "-i",
                    "-",
                    "-c:v",
                    "libx264",
                    "-pix_fmt",
                    "yuv420p",
                    "-vf",
                    "pad=ceil(iw/2)*2:ceil(ih/2)*2",
                ])
                .arg(&self.path)
                .stdin(Stdio::piped())
                .stdout(Stdio::null())
                .spawn()
                .map_err(|e| format!("cannot start ffmpeg: {e}"))?;
            self.stdin = child.stdin.take();
            self.child = Some(child);
            self.size = Some((width, height));
        }
        if self.size != Some((width, height)) {
            return Err(format!(
                "the frame size changed to {width}×{height}; the video {} keeps its first size",
                self.path.display()
            ));
        }
        let stdin = self.stdin.as_mut().ok_or("ffmpeg has exited")?;
        stdin.write_all(rgba).map_err(|e| format!("ffmpeg: {e}"))?;
        self.frames += 1;
        Ok(())
    }

    fn finish(mut self) -> Result<PathBuf, String> {
        drop(self.stdin.take());
        match self.child.take() {
            None => Err(format!(
                "no frames were rendered for {}",
                self.path.display()
            )),
            Some(mut c) => match c.wait() {
                Ok(s) if s.success() => Ok(self.path.clone()),
                Ok(s) => Err(format!(
                    "ffmpeg failed ({s}) writing {}",
                    self.path.display()
                )),
                Err(e) => Err(format!("ffmpeg: {e}")),
            },
        }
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
    let Some(frame) = image.frame else { return };
    if capture.last_written == Some(frame) {
        return;
    }
    capture.last_written = Some(frame);
    let mut result = Ok(());
    if let Some(video) = capture.video.as_mut() {
        result = video.write(image.width, image.height, &image.rgba);
    }
    if let Some(dir) = capture.dir.clone() {
        let path = dir.join(format!("frame_{frame:06}.png"));
        match write_png(&path, image.width, image.height, &image.rgba) {
            Ok(()) => {
                capture.written += 1;
                capture.last_path = Some(path);
            }
            Err(e) => result = result.and(Err(e)),
        }
    }
    if let Err(e) = result {
        capture.errors += 1;
        // One line per failure would flood the log at 60 fps: report the first few.
        if capture.errors <= 3 {
            tracing::error!("cannot write frame: {e}");
        }
    }
}
