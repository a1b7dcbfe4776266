//! The `stereo` effect: subscribe, validate, calibrate, find touched cells and their
//! motion, and publish them as contract signals: velocity inputs (for the water), touches
//! (for the light) and tracked hands (for props and sound).
use std::time::{Duration, Instant};

use glam::Vec3;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use noctiluca_engine::key;
use noctiluca_engine::prelude::*;
use noctiluca_engine::scene::Bounds;
use noctiluca_engine::scene::schema::{self, Key, KeyDoc};
use noctiluca_signals::{Hand, SpeedStimulus, Touch, TouchSource, TrackedHands, VelocityInput};

use crate::contract::{self, FrameHeader, Point};
use crate::ingest::{self, Calibration, Counts, Limits};
use crate::touch::{TouchGrid, TouchSettings};

/// What the scene's `[stereo]` section asks for.
#[derive(Clone, Debug)]
pub struct StereoConfig {
    pub service: String,
    /// The iceoryx2 domain (`""`: the default).
    pub domain: String,
    pub limits: Limits,
    pub touch: TouchSettings,
    /// Calibration of sensors not listed in `sensors`.
    pub calibration: Calibration,
    pub sensors: Vec<(u32, Calibration)>,
    /// Seconds over which a hand's influence fades after its camera's last frame.
    pub fade: f32,
    /// How fast touched water takes on the hand's velocity (1/s; `VelocityInput::rate`).
    pub coupling: f32,
    /// Stimulus of a still touch, in multiples of the glow threshold.
    pub touch_strength: f32,
    /// Speed (m/s) at which the stimulus of a touch has doubled.
    pub speed_for_double: f32,
}

/// Most touches the camera sends per frame, shared evenly among the tracked regions (the
/// most populated cells of each).
pub const TOUCH_CELLS: usize = 64;

impl Default for StereoConfig {
    fn default() -> Self {
        StereoConfig {
            service: contract::DEFAULT_SERVICE.to_string(),
            domain: String::new(),
            limits: Limits::default(),
            touch: TouchSettings::default(),
            calibration: Calibration::default(),
            sensors: Vec::new(),
            fade: 0.5,
            coupling: 60.0,
            touch_strength: 2.0,
            speed_for_double: 0.5,
        }
    }
}

/// One camera's latest frame.
struct Sensor {
    id: u32,
    points: Vec<Vec3>,
    capture_ns: u64,
    seen: Instant,
}

/// Logs a kind of problem at most once a second, with how many were not logged.
#[derive(Default)]
struct RateLimited {
    last: Option<Instant>,
    suppressed: u64,
}

impl RateLimited {
    fn warn(&mut self, message: impl FnOnce() -> String) {
        let now = Instant::now();
        if self.last.is_none_or(|t| now - t >= Duration::from_secs(1)) {
            let more = if self.suppressed > 0 {
                format!(" ({} more since the last report)", self.suppressed)
            } else {
                String::new()
            };
            tracing::warn!("stereo: {}{more}", message());
            self.last = Some(now);
            self.suppressed = 0;
        } else {
            self.suppressed += 1;
        }
    }
}

/// The engine's end of the contract.
pub struct StereoLink {
    node: Node<contract::Ipc>,
    // Kept alive with the subscriber.
    _service: contract::Service,
    subscriber: Subscriber<contract::Ipc, [Point], FrameHeader>,
}

impl StereoLink {
    /// Subscribes to `service` in iceoryx2 `domain` (`""`: the default one).
    pub fn open(service: &str, domain: &str) -> Result<Self, String> {
        let node = contract::node(&format!("noctiluca-engine-{}", std::process::id()), domain)?;
        let svc = contract::open_service(&node, service)?;
        let subscriber = svc
            .subscriber_builder()
            .buffer_size(contract::SUBSCRIBER_BUFFER)
            .create()
            .map_err(|e| format!("cannot subscribe to {service:?}: {e:?}"))?;
        Ok(StereoLink {
            node,
            _service: svc,
            subscriber,
        })
    }
}

/// The stereo state: the link, the cameras' latest points, the touch grid, statistics.
#[derive(Resource)]
pub struct Stereo {
    config: StereoConfig,
    tank: Tank,
    link: StereoLink,
    sensors: Vec<Sensor>,
    merged: Vec<Vec3>,
    grid: TouchGrid,
    newest_ns: u64,
    last_data: Option<Instant>,
    last_cleanup: Instant,
    pub counts: Counts,
    /// Capture → touched cells ready, of the last frame with data (ms).
    pub latency_ms: f64,
    /// Engine time spent on the last frame with data (ms).
    pub ingest_ms: f64,
    header_log: RateLimited,
    point_log: RateLimited,
    receive_log: RateLimited,
    inputs: Vec<VelocityInput>,
    /// Scratch: cells of a region by point count.
    order: Vec<usize>,
}

impl Stereo {
    pub fn new(config: StereoConfig, tank: Tank) -> Result<Self, String> {
        let link = StereoLink::open(&config.service, &config.domain)?;
        Ok(Stereo {
            grid: TouchGrid::new(&tank, config.touch),
            tank,
            link,
            sensors: Vec::new(),
            merged: Vec::with_capacity(config.limits.max_points),
            newest_ns: 0,
            last_data: None,
            last_cleanup: Instant::now(),
            counts: Counts::default(),
            latency_ms: 0.0,
            ingest_ms: 0.0,
            header_log: RateLimited::default(),
            point_log: RateLimited::default(),
            receive_log: RateLimited::default(),
            inputs: Vec::new(),
            order: Vec::new(),
            config,
        })
    }

    pub fn config(&self) -> &StereoConfig {
        &self.config
    }

    /// The latest points of every camera heard from, in tank coordinates.
    pub fn points(&self) -> &[Vec3] {
        &self.merged
    }

    pub fn grid(&self) -> &TouchGrid {
        &self.grid
    }

    /// Sensors heard from, with the age of their last frame.
    pub fn sensors(&self) -> Vec<(u32, Duration)> {
        self.sensors
            .iter()
            .map(|s| (s.id, s.seen.elapsed()))
            .collect()
    }

    /// 1 while frames arrive, falling to 0 over `fade` seconds after the last one.
    pub fn presence(&self) -> f32 {
        match self.last_data {
            None => 0.0,
            Some(t) => {
                (1.0 - t.elapsed().as_secs_f32() / self.config.fade.max(1e-6)).clamp(0.0, 1.0)
            }
        }
    }

    fn calibration(&self, sensor: u32) -> Calibration {
        self.config
            .sensors
            .iter()
            .find(|(id, _)| *id == sensor)
            .map(|(_, c)| *c)
            .unwrap_or(self.config.calibration)
    }

    /// Takes what has arrived; returns whether the touch grid changed.
    pub fn receive(&mut self) -> bool {
        let t0 = Instant::now();
        let mut fresh = false;
        loop {
            let sample = match self.link.subscriber.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => {
                    self.receive_log.warn(|| format!("receive failed: {e:?}"));
                    break;
                }
            };
            self.counts.frames += 1;
            let header = *sample.user_header();
            let points = sample.payload();
            if let Err(e) = ingest::check_header(&header, points.len(), &self.config.limits) {
                self.counts.frames_dropped += 1;
                self.header_log.warn(|| {
                    format!(
                        "frame {} of sensor {} dropped: {e}",
                        header.frame, header.sensor_id
                    )
                });
                continue;
            }
            let cal = self.calibration(header.sensor_id);
            let k = match self.sensors.iter().position(|s| s.id == header.sensor_id) {
                Some(k) => k,
                None => {
                    tracing::info!("stereo: sensor {} connected", header.sensor_id);
                    self.sensors.push(Sensor {
                        id: header.sensor_id,
                        points: Vec::with_capacity(self.config.limits.max_points),
                        capture_ns: 0,
                        seen: Instant::now(),
                    });
                    self.sensors.len() - 1
                }
            };
            let before = self.counts;
            let s = &mut self.sensors[k];
            s.points.clear();
            ingest::ingest(
                points,
                &header,
                &cal,
                &self.tank,
                &self.config.limits,
                &mut s.points,
                &mut self.counts,
            );
            s.capture_ns = header.capture_ns;
            s.seen = Instant::now();
            let bad = (self.counts.non_finite - before.non_finite)
                + (self.counts.out_of_range - before.out_of_range);
            if bad > 0 {
                self.point_log.warn(|| {
                    format!(
                        "sensor {}: {bad} of {} points dropped (not finite or beyond {} m)",
                        header.sensor_id,
                        points.len(),
                        self.config.limits.max_range
                    )
                });
            }
            fresh = true;
        }
        let now = Instant::now();
        if fresh {
            // Every camera heard from within the fade time contributes its latest frame.
            let fade = Duration::from_secs_f32(self.config.fade);
            self.merged.clear();
            let mut newest = 0u64;
            for s in self.sensors.iter().filter(|s| now - s.seen <= fade) {
                self.merged.extend_from_slice(&s.points);
                newest = newest.max(s.capture_ns);
            }
            let dt = if self.newest_ns > 0 && newest > self.newest_ns {
                (newest - self.newest_ns) as f32 * 1e-9
            } else {
                0.0
            };
            self.newest_ns = newest;
            self.grid.update(&self.merged, dt);
            self.last_data = Some(now);
            self.latency_ms = (contract::now_ns().saturating_sub(newest)) as f64 * 1e-6;
            self.ingest_ms = t0.elapsed().as_secs_f64() * 1e3;
        } else if self.presence() == 0.0 && !self.grid.regions().is_empty() {
            self.grid.clear();
        }
        if !fresh && now - self.last_cleanup > Duration::from_secs(1) {
            // A capture process killed with -9 leaves its node behind; remove it so a
            // restarted one can take its place.
            self.link.node.try_cleanup_dead_nodes();
            self.last_cleanup = now;
        }
        fresh
    }

    /// The water's forcing from the touched cells, faded by [`Stereo::presence`].
    pub fn velocity_inputs(&mut self) -> &[VelocityInput] {
        self.inputs.clear();
        let fade = self.presence();
        if fade > 0.0 {
            let r = self.config.touch.cell * 0.75;
            for region in self.grid.regions() {
                for c in &self.grid.cells()[region.cells.0..region.cells.1] {
                    self.inputs.push(VelocityInput {
                        center: c.centroid,
                        radius: r,
                        velocity: region.velocity,
                        rate: self.config.coupling * fade,
                    });
                }
            }
        }
        &self.inputs
    }

    /// Stimuli for the light: the most populated cells of each region ([`TOUCH_CELLS`] in
    /// all), strength growing with the region's speed ([`SpeedStimulus::doubling`]).
    pub fn touches(&mut self, out: &mut Vec<Touch>) {
        let fade = self.presence();
        if fade == 0.0 {
            return;
        }
        let budget = TOUCH_CELLS;
        let start = out.len();
        let rule =
            SpeedStimulus::doubling(self.config.touch_strength, self.config.speed_for_double);
        let regions = self.grid.regions();
        let per_region = (budget / regions.len().max(1)).max(1);
        for region in regions {
            let strength = rule.at(region.velocity.length()) * fade;
            let cells = &self.grid.cells()[region.cells.0..region.cells.1];
            let idx = &mut self.order;
            idx.clear();
            idx.extend(0..cells.len());
            idx.sort_unstable_by_key(|&i| std::cmp::Reverse(cells[i].points));
            for &i in idx.iter().take(per_region) {
                if out.len() - start >= budget {
                    return;
                }
                out.push(Touch {
                    center: cells[i].centroid,
                    radius: self.config.touch.cell,
                    strength,
                    source: TouchSource::Camera,
                });
            }
        }
    }
}

impl Stereo {
    /// The tracked regions as contract [`Hand`]s, with the camera's presence.
    pub fn hands(&self, out: &mut TrackedHands) {
        out.hands.clear();
        out.hands.extend(self.grid.regions().iter().map(|r| Hand {
            centroid: r.centroid,
            velocity: r.velocity,
            points: r.points,
        }));
        out.presence = self.presence();
    }
}

/// System sets of the stereo plugin.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum StereoSet {
    Ingest,
}

/// The stereo effect.
pub struct StereoPlugin {
    pub config: StereoConfig,
}

/// A calibration as the scene writes it (`[stereo.calibration]`, each `[[stereo.sensor]]`).
#[derive(Clone, Copy, Debug)]
struct CalibrationKeys {
    /// The sensor it is for (`[[stereo.sensor]]` only).
    id: u32,
    rotation_deg: Vec3,
    translation: Vec3,
    scale: f32,
}

impl Default for CalibrationKeys {
    fn default() -> Self {
        CalibrationKeys {
            id: 0,
            rotation_deg: Vec3::ZERO,
            translation: Vec3::ZERO,
            scale: 1.0,
        }
    }
}

impl CalibrationKeys {
    fn read(r: &SectionReader, keys: &[Key<CalibrationKeys>]) -> CalibrationKeys {
        let mut c = CalibrationKeys::default();
        r.read_keys(keys, &mut c);
        r.finish();
        c
    }

    fn calibration(&self) -> Calibration {
        Calibration::from_degrees(self.rotation_deg, self.translation, self.scale)
    }
}

/// The keys of `[stereo.calibration]`, and with [`SENSOR_KEYS`] of each `[[stereo.sensor]]`.
const CALIBRATION_KEYS: &[Key<CalibrationKeys>] = &[
    key!(vec3 "rotation_deg" => rotation_deg, Bounds::between(-360.0, 360.0), "°", "camera axes to tank axes: about x, then y, then z"),
    key!(vec3 "translation" => translation, Bounds::between(-100.0, 100.0), "m", "where the camera's origin is in the tank"),
    key!(f32 "scale" => scale, Bounds::above_to(0.0, 1000.0), "", "camera units to metres"),
];

const SENSOR_KEYS: &[Key<CalibrationKeys>] = &[
    key!(u32 "id" => id, 0..=u32::MAX, "", "the camera's sensor id (the frame header's)"),
    key!(vec3 "rotation_deg" => rotation_deg, Bounds::between(-360.0, 360.0), "°", "as calibration.rotation_deg, for this camera"),
    key!(vec3 "translation" => translation, Bounds::between(-100.0, 100.0), "m", "as calibration.translation"),
    key!(f32 "scale" => scale, Bounds::above_to(0.0, 1000.0), "", "as calibration.scale"),
];

/// The `[stereo]` section's own keys.
/// Touch-grid cells at most (about 160 MB at [`crate::touch::BYTES_PER_CELL`]).
pub const MAX_TOUCH_CELLS: u64 = 8_000_000;

const KEYS: &[Key<StereoConfig>] = &[
    key!(string "service" => service, "", "the iceoryx2 service the capture process publishes on"),
    key!(string "domain" => domain, "", "the iceoryx2 domain (\"\": the machine's default): installations on one machine with different domains share nothing; the capture process takes the same `--domain`"),
    key!(usize "max_points" => limits.max_points, 1..=contract::MAX_POINTS, "", "a frame with more points is dropped"),
    key!(f32 "max_range" => limits.max_range, Bounds::above_to(0.0, 1000.0), "m", "points farther from the camera are dropped"),
    key!(f32 "min_confidence" => limits.min_confidence, Bounds::between(0.0, 1.0), "", "points of lower confidence are dropped"),
    key!(f32 "cell" => touch.cell, Bounds::above_to(0.001, 1.0), "m", "edge of a touch-grid cell"),
    key!(u32 "min_points" => touch.min_points, 1..=100_000, "", "points that make a cell touched"),
    key!(f32 "max_jump" => touch.max_jump, Bounds::above_to(0.0, 10.0), "m", "farthest a region moves between frames and stays the same region"),
    key!(f32 "smoothing" => touch.smoothing, Bounds::above_to(0.0, 1.0), "", "weight α of a new velocity in the smoothed one"),
    key!(f32 "max_speed" => touch.max_speed, Bounds::above_to(0.0, 100.0), "m/s", "region velocities are clamped to this"),
    key!(f32 "fade" => fade, Bounds::above_to(0.0, 60.0), "s", "a hand's influence fades over this after its camera's last frame"),
    key!(f32 "coupling" => coupling, Bounds::between(0.0, 10_000.0), "1/s", "how fast touched water takes on the hand's velocity (60: 63 % of the difference in a 60 Hz frame)"),
    key!(f32 "touch_strength" => touch_strength, Bounds::between(0.0, 1e4), "× threshold", "light stimulus of a still hand"),
    key!(f32 "speed_for_double" => speed_for_double, Bounds::above_to(0.0, 100.0), "m/s", "hand speed at which the stimulus has doubled"),
];

impl Effect for StereoPlugin {
    const NAME: &'static str = "stereo";
    const SUMMARY: &'static str = "a visitor's hand from a depth camera (separate capture process, iceoryx2) stirs and lights the water";
    const REQUIRES: &'static [&'static str] = &["water"];

    fn keys() -> Vec<KeyDoc> {
        let d = CalibrationKeys::default();
        let mut rows = schema::doc_rows(KEYS, &StereoConfig::default());
        rows.push(KeyDoc::other(
            "calibration",
            "a `[stereo.calibration]` table, keys below",
            "camera frame → tank frame, for sensors not listed in `sensor`",
        ));
        rows.extend(schema::doc_rows_in("calibration", CALIBRATION_KEYS, &d));
        rows.push(KeyDoc::other(
            "sensor",
            "`[[stereo.sensor]]` tables, keys below",
            "a calibration per camera",
        ));
        rows.extend(schema::doc_rows_in("sensor", SENSOR_KEYS, &d));
        rows
    }

    fn from_scene(scene: &SceneCommon, r: &SectionReader) -> Self {
        let mut config = StereoConfig::default();
        r.read_keys(KEYS, &mut config);
        let cells = crate::touch::TouchGrid::cell_count(&scene.tank, config.touch.cell);
        if cells > MAX_TOUCH_CELLS as f64 {
            let size = scene.tank.size();
            let at_least =
                ((size.x as f64 * size.y as f64 * size.z as f64) / MAX_TOUCH_CELLS as f64).cbrt();
            r.error(
                "cell",
                format!(
                    "{} m cells over the {}×{}×{} m tank make {:.3e} touch-grid cells ({:.1} GB); at most {MAX_TOUCH_CELLS} (use a cell of at least {at_least:.4} m)",
                    config.touch.cell,
                    size.x,
                    size.y,
                    size.z,
                    cells,
                    cells * crate::touch::BYTES_PER_CELL as f64 / 1e9
                ),
            );
        }
        if let Err(e) = contract::check_service_name(&config.service) {
            r.error("service", e);
        }
        if !config.domain.is_empty()
            && let Err(e) = contract::check_domain(&config.domain)
        {
            r.error("domain", e);
        }
        config.calibration =
            CalibrationKeys::read(&r.table("calibration"), CALIBRATION_KEYS).calibration();
        for s in r.tables("sensor") {
            let keys = CalibrationKeys::read(&s, SENSOR_KEYS);
            if config.sensors.iter().any(|(id, _)| *id == keys.id) {
                s.error("id", format!("a second sensor with id {}", keys.id));
            }
            config.sensors.push((keys.id, keys.calibration()));
        }
        StereoPlugin { config }
    }
}

impl Plugin for StereoPlugin {
    fn build(&self, app: &mut App) {
        let tank = *app.world().resource::<Tank>();
        match Stereo::new(self.config.clone(), tank) {
            Ok(s) => {
                tracing::info!(
                    "stereo: listening on iceoryx2 service {:?}",
                    self.config.service
                );
                noctiluca_signals::register(app);
                app.insert_resource(s).add_systems(
                    Frame,
                    ingest_stereo.in_set(StereoSet::Ingest).in_set(Phase::Input),
                );
            }
            Err(e) => startup_error(app, format!("stereo: {e}")),
        }
    }
}

fn ingest_stereo(
    mut stereo: ResMut<Stereo>,
    mut inputs: MessageWriter<VelocityInput>,
    mut touches: MessageWriter<Touch>,
    mut hands: ResMut<TrackedHands>,
    mut diag: ResMut<Diagnostics>,
    mut scratch: Local<Vec<Touch>>,
    mut was_present: Local<bool>,
    mut health: ResMut<noctiluca_engine::health::Health>,
) {
    let fresh = stereo.receive();
    // Seen: points arrived within the last second.
    health.camera = Some(
        stereo
            .last_data
            .is_some_and(|t| t.elapsed() < noctiluca_engine::health::PERIOD),
    );
    if fresh {
        diag.record("stereo.latency_ms", stereo.latency_ms);
        diag.record("stereo.ingest_ms", stereo.ingest_ms);
        diag.record("stereo.regions", stereo.grid.regions().len() as f64);
    }
    inputs.write_batch(stereo.velocity_inputs().iter().copied());
    scratch.clear();
    stereo.touches(&mut scratch);
    touches.write_batch(scratch.drain(..));
    stereo.hands(&mut hands);
    let c = stereo.counts;
    // The HUD line changes only with new frames or when the camera goes away.
    let present = stereo.presence() > 0.0;
    if fresh || present != *was_present || !diag.status.contains_key("camera") {
        *was_present = present;
        diag.set_status(
            "camera",
            if present {
                format!(
                    "{} sensor(s), {} hand(s), latency {:.1} ms, {} frames, {} points dropped",
                    stereo.sensors().len(),
                    stereo.grid().regions().len(),
                    stereo.latency_ms,
                    c.frames,
                    c.non_finite + c.out_of_range + c.low_confidence
                )
            } else {
                format!(
                    "waiting for {:?} ({} frames so far)",
                    stereo.config().service,
                    c.frames
                )
            },
        );
    }
    diag.set_count("stereo.frames", c.frames);
    diag.set_count("stereo.frames_dropped", c.frames_dropped);
    diag.set_count("stereo.points", c.points);
    diag.set_count(
        "stereo.points_dropped",
        c.non_finite + c.out_of_range + c.low_confidence,
    );
}
