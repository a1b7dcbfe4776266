//! Noctiluca sound (effect `sound`): what the water and the light do, as parameters for
//! music tools (seed §5: sound that follows the number of glowing particles and their
//! speed). Sent as OSC bundles over UDP (SuperCollider, Max/MSP, Pure Data,
//! TouchDesigner, Ableton through a bridge) and optionally recorded as JSON Lines.
//!
//! Address space (prefix `/noctiluca` by default; README, "Sound"):
//!
//! | address | types | meaning |
//! | --- | --- | --- |
//! | `/time` | f | simulation time (s) |
//! | `/glow/count` | i | particles with light level ≥ `glow_level` |
//! | `/glow/fraction` | f | that count over all particles, 0…1 (smoothed) |
//! | `/glow/mean` | f | mean light level, 0…1 typical (smoothed) |
//! | `/glow/peak` | f | highest light level (smoothed) |
//! | `/glow/total` | f | sum of the light levels (smoothed) |
//! | `/flow/mean` | f | mean flow speed, m/s (smoothed) |
//! | `/flow/max` | f | highest flow speed, m/s (smoothed) |
//! | `/flow/energy` | f | mean kinetic energy per mass ½\|v\|², J/kg (smoothed) |
//! | `/touch/count` | i | touching regions (hands) this update |
//! | `/touch` | i f f f f i | per region: index, x, y, z normalised 0…1 over the tank, speed m/s, points |
//!
//! Smoothing is a first-order low-pass with time constant τ integrated exactly over the
//! update interval Δt: s ← s + (1 − e^{−Δt/τ}) (x − s).
use std::io::Write;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime};

use glam::Vec3;
use noctiluca_engine::key;
use noctiluca_engine::prelude::*;
use noctiluca_engine::scene::Bounds;
use noctiluca_engine::scene::check_osc_prefix;
use noctiluca_engine::scene::schema::{self, Key, KeyDoc};
use noctiluca_signals::{ParticleLight, PropImpact, TrackedHands};
use noctiluca_sph::Water;
use rosc::{OscBundle, OscMessage, OscPacket, OscTime, OscType};

/// What the scene's `[sound]` section asks for.
#[derive(Clone, Debug, PartialEq)]
pub struct SoundConfig {
    pub targets: Vec<SocketAddr>,
    /// Updates per second of simulated time.
    pub rate: f32,
    /// Time constant of the smoothing (s; 0: none).
    pub smoothing: f32,
    /// Light level from which a particle counts as glowing.
    pub glow_level: f32,
    pub prefix: String,
    /// JSON Lines file of every update.
    pub record: Option<PathBuf>,
}

impl Default for SoundConfig {
    fn default() -> Self {
        SoundConfig {
            targets: vec!["127.0.0.1:57120".parse().expect("address")],
            rate: 30.0,
            smoothing: 0.1,
            glow_level: 0.05,
            prefix: "/noctiluca".into(),
            record: None,
        }
    }
}

/// One touching region as sent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TouchParam {
    /// 0…1 over the tank on each axis.
    pub position: Vec3,
    pub speed: f32,
    pub points: u32,
}

/// The parameters of one update.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SoundParams {
    pub time: f64,
    pub glow_count: u32,
    pub glow_fraction: f32,
    pub glow_mean: f32,
    pub glow_peak: f32,
    pub glow_total: f32,
    pub flow_mean: f32,
    pub flow_max: f32,
    pub flow_energy: f32,
    pub touches: Vec<TouchParam>,
}

impl SoundParams {
    /// `self` moved towards `raw` by the low-pass over `dt` with time constant `tau`.
    fn smooth(&mut self, raw: &SoundParams, dt: f32, tau: f32) {
        let a = if tau > 0.0 {
            1.0 - (-dt / tau).exp()
        } else {
            1.0
        };
        let s = |x: &mut f32, y: f32| *x += a * (y - *x);
        s(&mut self.glow_fraction, raw.glow_fraction);
        s(&mut self.glow_mean, raw.glow_mean);
        s(&mut self.glow_peak, raw.glow_peak);
        s(&mut self.glow_total, raw.glow_total);
        s(&mut self.flow_mean, raw.flow_mean);
        s(&mut self.flow_max, raw.flow_max);
        s(&mut self.flow_energy, raw.flow_energy);
        // Counts and events are sent as they are.
        self.time = raw.time;
        self.glow_count = raw.glow_count;
        self.touches.clone_from(&raw.touches);
    }

    /// The OSC bundle of this update, stamped `when`.
    pub fn bundle(&self, prefix: &str, when: SystemTime) -> OscPacket {
        let m = |addr: &str, args: Vec<OscType>| {
            OscPacket::Message(OscMessage {
                addr: format!("{prefix}{addr}"),
                args,
            })
        };
        let f = OscType::Float;
        let mut content = vec![
            m("/time", vec![f(self.time as f32)]),
            m("/glow/count", vec![OscType::Int(self.glow_count as i32)]),
            m("/glow/fraction", vec![f(self.glow_fraction)]),
            m("/glow/mean", vec![f(self.glow_mean)]),
            m("/glow/peak", vec![f(self.glow_peak)]),
            m("/glow/total", vec![f(self.glow_total)]),
            m("/flow/mean", vec![f(self.flow_mean)]),
            m("/flow/max", vec![f(self.flow_max)]),
            m("/flow/energy", vec![f(self.flow_energy)]),
            m(
                "/touch/count",
                vec![OscType::Int(self.touches.len() as i32)],
            ),
        ];
        for (i, t) in self.touches.iter().enumerate() {
            content.push(m(
                "/touch",
                vec![
                    OscType::Int(i as i32),
                    f(t.position.x),
                    f(t.position.y),
                    f(t.position.z),
                    f(t.speed),
                    OscType::Int(t.points as i32),
                ],
            ));
        }
        OscPacket::Bundle(OscBundle {
            timetag: OscTime::try_from(when).unwrap_or(OscTime {
                seconds: 0,
                fractional: 1,
            }),
            content,
        })
    }

    /// One JSON object (a line of the recording).
    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "time": self.time,
            "glow_count": self.glow_count,
            "glow_fraction": self.glow_fraction,
            "glow_mean": self.glow_mean,
            "glow_peak": self.glow_peak,
            "glow_total": self.glow_total,
            "flow_mean": self.flow_mean,
            "flow_max": self.flow_max,
            "flow_energy": self.flow_energy,
            "touches": self.touches.iter().map(|t| serde_json::json!({
                "x": t.position.x, "y": t.position.y, "z": t.position.z,
                "speed": t.speed, "points": t.points,
            })).collect::<Vec<_>>(),
        })
    }
}

/// The raw parameters of this frame, from the water's flow statistics
/// ([`Water::request_flow_stats`]), its light's statistics (asked for with
/// [`ParticleLight::want_stats`] this frame; none without a light producer) and the tracked
/// hands. Nothing here reads a particle back. Figures that have not come back this frame
/// (GPU statistics in flight) keep their values in `last`.
pub fn aggregate(
    time: f64,
    water: &Water,
    light: &ParticleLight,
    hands: &TrackedHands,
    tank: &Tank,
    last: &SoundParams,
) -> SoundParams {
    let mut p = SoundParams {
        time,
        touches: Vec::new(),
        ..*last
    };
    let n = water.len().max(1) as f32;
    if let Some(stats) = light.stats() {
        p.glow_count = stats.count;
        p.glow_fraction = stats.count as f32 / n;
        p.glow_total = stats.sum as f32;
        p.glow_mean = (stats.sum / n as f64) as f32;
        p.glow_peak = stats.peak;
    }
    if let Some(flow) = water.report.flow {
        p.flow_mean = flow.mean_speed;
        p.flow_max = flow.max_speed;
        p.flow_energy = flow.mean_kinetic_energy;
    }
    let size = tank.size().max(Vec3::splat(1e-6));
    p.touches = hands
        .hands
        .iter()
        .map(|h| TouchParam {
            position: ((h.centroid - tank.min) / size).clamp(Vec3::ZERO, Vec3::ONE),
            speed: h.velocity.length(),
            points: h.points,
        })
        .collect();
    p
}

/// The sound output: sockets, the recorder, the smoothed state.
#[derive(Resource)]
pub struct Sound {
    config: SoundConfig,
    socket: Option<UdpSocket>,
    recorder: Option<std::io::BufWriter<std::fs::File>>,
    smoothed: SoundParams,
    last_update: Option<f64>,
    /// When the next bundle is due (simulated s).
    next_send: Option<f64>,
    /// The last raw figures (kept where new ones have not come back).
    last_raw: SoundParams,
    pub sent: u64,
    pub send_errors: u64,
    /// `/prop/impact` messages sent.
    pub impacts_sent: u64,
    last_error_log: Option<Instant>,
}

impl Sound {
    pub fn new(config: SoundConfig) -> Result<Sound, String> {
        let socket = if config.targets.is_empty() {
            None
        } else {
            let local = local_address(&config.targets);
            let s = UdpSocket::bind(local)
                .map_err(|e| format!("cannot open a UDP socket on {local}: {e}"))?;
            // A target that is down or slow must never stall a frame.
            s.set_nonblocking(true)
                .map_err(|e| format!("cannot make the UDP socket non-blocking: {e}"))?;
            Some(s)
        };
        let recorder = match &config.record {
            None => None,
            Some(p) => {
                if let Some(d) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(d).map_err(|e| format!("{}: {e}", d.display()))?;
                }
                Some(std::io::BufWriter::new(
                    std::fs::File::create(p)
                        .map_err(|e| format!("cannot write {}: {e}", p.display()))?,
                ))
            }
        };
        Ok(Sound {
            config,
            socket,
            recorder,
            smoothed: SoundParams::default(),
            last_update: None,
            next_send: None,
            last_raw: SoundParams::default(),
            sent: 0,
            send_errors: 0,
            impacts_sent: 0,
            last_error_log: None,
        })
    }

    pub fn config(&self) -> &SoundConfig {
        &self.config
    }

    /// The address the bundles are sent from.
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.socket.as_ref().and_then(|s| s.local_addr().ok())
    }

    /// The parameters of the last update.
    pub fn params(&self) -> &SoundParams {
        &self.smoothed
    }

    /// Whether an update is due at simulation time `time`.
    /// Whether a bundle is due at simulated `time`. Sends follow a schedule of one per
    /// 1/rate (not 1/rate after the last send), so frames of 1/60 s send at 45 Hz on
    /// average, not 30; at most one per frame (the figures change once a frame).
    pub fn due(&self, time: f64) -> bool {
        self.next_send.is_none_or(|t| time >= t - 1e-9)
    }

    /// Smooths `raw` in, sends the bundle to every target, records it.
    pub fn update(&mut self, raw: &SoundParams) {
        let dt = self
            .last_update
            .map(|t| (raw.time - t) as f32)
            .unwrap_or(0.0);
        if self.last_update.is_none() {
            self.smoothed = raw.clone();
        } else {
            self.smoothed.smooth(raw, dt, self.config.smoothing);
        }
        self.last_update = Some(raw.time);
        let period = 1.0 / self.config.rate as f64;
        // The next send on the schedule; a frame that came more than a period late starts
        // it afresh (no catching up: one bundle per frame at most).
        self.next_send = Some(match self.next_send {
            Some(t) if raw.time - t < period => t + period,
            _ => raw.time + period,
        });
        let packet = self.smoothed.bundle(&self.config.prefix, SystemTime::now());
        self.send(&packet);
        if let Some(w) = &mut self.recorder
            && let Err(e) = writeln!(w, "{}", self.smoothed.json()).and_then(|_| w.flush())
        {
            tracing::error!("sound: recording stopped: {e}");
            self.recorder = None;
        }
    }
}

impl Sound {
    /// Sends `packet` to every target (never blocking; failures counted, logged at most
    /// every 5 s).
    fn send(&mut self, packet: &OscPacket) {
        let Some(sock) = &self.socket else {
            return;
        };
        let bytes = match rosc::encoder::encode(packet) {
            Ok(b) => b,
            Err(e) => {
                tracing::error!("sound: cannot encode the OSC bundle: {e}");
                return;
            }
        };
        for t in &self.config.targets {
            match sock.send_to(&bytes, t) {
                Ok(_) => self.sent += 1,
                Err(e) => {
                    self.send_errors += 1;
                    let now = Instant::now();
                    if self
                        .last_error_log
                        .is_none_or(|l| now - l >= Duration::from_secs(5))
                    {
                        tracing::warn!(
                            "sound: cannot send to {t}: {e} ({} send errors so far)",
                            self.send_errors
                        );
                        self.last_error_log = Some(now);
                    }
                }
            }
        }
    }

    /// Sends this frame's prop impacts at once (events, not on the bundle schedule): one
    /// bundle of `/prop/impact` messages, `prop other speed x y z` with the position
    /// normalised over the tank as `/touch`'s is.
    pub fn send_impacts(&mut self, impacts: &[PropImpact], tank: &Tank) {
        if impacts.is_empty() {
            return;
        }
        let size = tank.size().max(Vec3::splat(1e-6));
        let content = impacts
            .iter()
            .take(MAX_IMPACTS_PER_FRAME)
            .map(|i| {
                let p = (i.position - tank.min) / size;
                OscPacket::Message(OscMessage {
                    addr: format!("{}/prop/impact", self.config.prefix),
                    args: vec![
                        OscType::String(i.prop.clone()),
                        OscType::String(i.other.clone()),
                        OscType::Float(i.speed),
                        OscType::Float(p.x),
                        OscType::Float(p.y),
                        OscType::Float(p.z),
                    ],
                })
            })
            .collect();
        let packet = OscPacket::Bundle(OscBundle {
            timetag: OscTime::try_from(SystemTime::now()).unwrap_or(OscTime {
                seconds: 0,
                fractional: 1,
            }),
            content,
        });
        self.impacts_sent += impacts.len().min(MAX_IMPACTS_PER_FRAME) as u64;
        self.send(&packet);
    }
}

impl Sound {
    /// Sends the health report (`/health fps lag errors camera uptime device_losses open`,
    /// camera −1 without the stereo effect, 0 missing, 1 seen; open 0 outside the opening
    /// hours), once per report.
    pub fn send_health(&mut self, h: &noctiluca_engine::health::HealthReport) {
        let message = OscPacket::Message(OscMessage {
            addr: format!("{}/health", self.config.prefix),
            args: vec![
                OscType::Float(h.fps as f32),
                OscType::Float(h.lag_s as f32),
                OscType::Int(h.errors.min(i32::MAX as u64) as i32),
                OscType::Int(match h.camera {
                    None => -1,
                    Some(false) => 0,
                    Some(true) => 1,
                }),
                OscType::Float(h.uptime_s as f32),
                OscType::Int(h.device_losses.min(i32::MAX as u64) as i32),
                OscType::Int(h.open as i32),
            ],
        });
        // A bundle of its own, as every packet the sound sends.
        let packet = OscPacket::Bundle(OscBundle {
            timetag: OscTime::try_from(SystemTime::now()).unwrap_or(OscTime {
                seconds: 0,
                fractional: 1,
            }),
            content: vec![message],
        });
        self.send(&packet);
    }
}

/// Impacts sent in one frame at most (a pile of props settling can make many).
pub const MAX_IMPACTS_PER_FRAME: usize = 32;

/// System sets of the sound plugin.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SoundSet {
    Send,
}

/// The sound effect.
pub struct SoundPlugin {
    pub config: SoundConfig,
}

/// An output path the scene names stays in the scene's folder: relative, without `..`, so
/// a scene cannot make the installation write (and truncate) a file anywhere else.
pub fn inside_the_scene_folder(path: &str) -> Result<(), String> {
    let p = std::path::Path::new(path);
    if path.is_empty()
        || p.is_absolute()
        || p.components()
            .any(|c| matches!(c, std::path::Component::ParentDir))
    {
        return Err(format!(
            "{path:?}: a recording is written inside the scene file's folder: give a relative path without `..` (e.g. \"recordings/sound.jsonl\")"
        ));
    }
    Ok(())
}

/// The local address to send from: the loopback for targets on this machine, else the
/// interface the system routes the targets through (the wildcard only when the targets
/// are reached through different interfaces), so the socket is never open on networks
/// it does not talk to.
pub fn local_address(targets: &[SocketAddr]) -> SocketAddr {
    let route = |t: &SocketAddr| -> Option<std::net::IpAddr> {
        let any: SocketAddr = if t.is_ipv4() {
            "0.0.0.0:0".parse().ok()?
        } else {
            "[::]:0".parse().ok()?
        };
        let probe = UdpSocket::bind(any).ok()?;
        probe.connect(t).ok()?;
        Some(probe.local_addr().ok()?.ip())
    };
    let ips: Vec<Option<std::net::IpAddr>> = targets.iter().map(route).collect();
    match ips.first() {
        Some(Some(ip)) if ips.iter().all(|i| i.as_ref() == Some(ip)) => SocketAddr::new(*ip, 0),
        _ => {
            let v6 = targets.iter().all(|t| t.is_ipv6());
            if v6 { "[::]:0" } else { "0.0.0.0:0" }
                .parse()
                .expect("a literal address")
        }
    }
}

/// Resolves `host:port`.
pub fn parse_target(t: &str) -> Result<SocketAddr, String> {
    let addrs = t
        .to_socket_addrs()
        .map_err(|e| format!("target {t:?}: {e} (expected host:port, e.g. \"127.0.0.1:57120\")"))?;
    let mut v: Vec<SocketAddr> = addrs.collect();
    v.sort_by_key(|a| !a.is_ipv4());
    v.into_iter()
        .next()
        .ok_or_else(|| format!("target {t:?}: the host has no address"))
}

/// The `[sound]` section's keys (`targets` and `record` are read in code).
const KEYS: &[Key<SoundConfig>] = &[
    key!(f32 "rate" => rate, Bounds::above_to(0.0, 1000.0), "Hz", "bundles per second of simulated time, at most one per frame (a rate above 1/clock.fixed_dt is warned at load)"),
    key!(f32 "smoothing" => smoothing, Bounds::between(0.0, 60.0), "s", "time constant of the smoothing (0: none)"),
    key!(f32 "glow_level" => glow_level, Bounds::between(0.0, 100.0), "", "light level from which a particle counts as glowing"),
    key!(string "prefix" => prefix, "", "OSC address prefix"),
];

impl Effect for SoundPlugin {
    fn keys() -> Vec<KeyDoc> {
        let mut rows = vec![KeyDoc::other(
            "targets",
            "a list of \"host:port\"",
            "where the bundles go (default: [\"127.0.0.1:57120\"])",
        )];
        rows.extend(schema::doc_rows(KEYS, &SoundConfig::default()));
        rows.push(KeyDoc::other(
            "record",
            "a relative path inside the scene file's folder (no `..`)",
            "also write every update to this JSON Lines file (replaced at each start)",
        ));
        rows
    }

    const NAME: &'static str = "sound";
    const SUMMARY: &'static str =
        "sound parameters (glow, flow, touches) as OSC bundles for music tools, and a recorder";
    const REQUIRES: &'static [&'static str] = &["water"];

    fn from_scene(scene: &SceneCommon, r: &SectionReader) -> Self {
        let d = SoundConfig::default();
        let mut targets = Vec::new();
        if r.contains("targets") {
            for t in r.string_list("targets") {
                match parse_target(&t.value) {
                    Ok(a) => targets.push(a),
                    Err(e) => r.error("targets", e),
                }
            }
        } else {
            targets = d.targets.clone();
        }
        let mut config = SoundConfig { targets, ..d };
        r.read_keys(KEYS, &mut config);
        // One bundle per frame at most: a rate above the clock's steps per second is never
        // reached (and in a window, the frame rate caps it too).
        let steps_per_s = 1.0 / scene.clock.fixed_dt;
        if config.rate as f64 > steps_per_s + 1e-6 {
            r.warn(
                "rate",
                format!(
                    "{} Hz is more than one bundle per frame: the clock steps {steps_per_s:.0} times per simulated second (clock.fixed_dt), so at most {steps_per_s:.0} Hz is sent",
                    config.rate
                ),
            );
        }
        if let Err(e) = check_osc_prefix(&config.prefix) {
            r.error("prefix", e);
        }
        let record = r.contains("record").then(|| r.string("record", ""));
        if let Some(rel) = &record
            && let Err(e) = inside_the_scene_folder(rel)
        {
            r.error("record", e);
        }
        config.record = record.map(|rel| scene.info.resolve(rel));
        if let Some(p) = &config.record
            && p.is_dir()
        {
            r.error(
                "record",
                format!(
                    "{} is a folder: `record` names the file to write",
                    p.display()
                ),
            );
        }
        SoundPlugin { config }
    }
}

impl Plugin for SoundPlugin {
    fn build(&self, app: &mut App) {
        match Sound::new(self.config.clone()) {
            Ok(s) => {
                let to: Vec<String> = self.config.targets.iter().map(|t| t.to_string()).collect();
                tracing::info!("sound: OSC to {} at {} Hz", to.join(", "), self.config.rate);
                noctiluca_signals::register(app);
                app.insert_resource(s).add_systems(
                    Frame,
                    (
                        ask_for_light
                            .in_set(Phase::Simulate)
                            .before(EngineSet::Steps),
                        send_sound.in_set(SoundSet::Send).in_set(Phase::Output),
                        send_impacts.in_set(SoundSet::Send).in_set(Phase::Output),
                        // Also while closed (outside the opening hours).
                        send_health.in_set(EngineSet::Report),
                    ),
                );
            }
            Err(e) => startup_error(app, format!("sound: {e}")),
        }
    }
}

/// Asks, in frames that send, for the light's statistics at the glow level, and for the
/// water's flow statistics (reduced where the water lives; on the GPU they come back
/// without a wait, a frame or two old).
fn ask_for_light(
    sound: Res<Sound>,
    clock: Res<SimClock>,
    mut light: ResMut<ParticleLight>,
    mut water: ResMut<Water>,
    mut flow_asked: Local<bool>,
) {
    if !*flow_asked {
        water.request_flow_stats();
        *flow_asked = true;
    }
    if sound.due(clock.sim_time) {
        light.want_stats(sound.config.glow_level);
    }
}

fn send_impacts(
    mut sound: ResMut<Sound>,
    mut impacts: MessageReader<PropImpact>,
    tank: Res<Tank>,
    mut scratch: Local<Vec<PropImpact>>,
) {
    scratch.clear();
    scratch.extend(impacts.read().cloned());
    sound.send_impacts(&scratch, &tank);
}

/// Each new health report, once.
fn send_health(
    mut sound: ResMut<Sound>,
    health: Res<noctiluca_engine::health::Health>,
    mut sent: Local<u64>,
) {
    if health.serial != *sent {
        *sent = health.serial;
        sound.send_health(&health.latest);
    }
}

fn send_sound(
    mut sound: ResMut<Sound>,
    water: Res<Water>,
    light: Res<ParticleLight>,
    hands: Res<TrackedHands>,
    tank: Res<Tank>,
    clock: Res<SimClock>,
    mut diag: ResMut<Diagnostics>,
) {
    let time = clock.sim_time;
    if !sound.due(time) {
        return;
    }
    let raw = aggregate(time, &water, &light, &hands, &tank, &sound.last_raw);
    sound.update(&raw);
    sound.last_raw = raw;
    diag.set_status(
        "sound",
        format!(
            "{} bundles sent, {} send errors, glow {:.3}, flow {:.2} m/s",
            sound.sent, sound.send_errors, sound.smoothed.glow_mean, sound.smoothed.flow_mean
        ),
    );
    diag.set_count("sound.bundles_sent", sound.sent);
    diag.set_count("sound.send_errors", sound.send_errors);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smoothing_is_the_exact_first_order_low_pass() {
        let mut s = SoundParams::default();
        let raw = SoundParams {
            flow_mean: 1.0,
            ..Default::default()
        };
        s.smooth(&raw, 0.1, 0.1);
        assert!((s.flow_mean - (1.0 - (-1.0f32).exp())).abs() < 1e-6);
        // Two half steps equal one whole step.
        let mut h = SoundParams::default();
        h.smooth(&raw, 0.05, 0.1);
        h.smooth(&raw, 0.05, 0.1);
        assert!((h.flow_mean - s.flow_mean).abs() < 1e-6);
    }

    #[test]
    fn bundles_to_this_machine_are_sent_from_the_loopback_only() {
        let s = Sound::new(SoundConfig {
            targets: vec!["127.0.0.1:57120".parse().unwrap()],
            ..SoundConfig::default()
        })
        .unwrap();
        assert!(
            s.local_addr().unwrap().ip().is_loopback(),
            "{:?}",
            s.local_addr()
        );
    }

    #[test]
    fn targets_and_prefixes_are_checked() {
        assert_eq!(parse_target("127.0.0.1:57120").unwrap().port(), 57120);
        assert!(parse_target("localhost:9000").is_ok());
        assert!(parse_target("127.0.0.1").unwrap_err().contains("host:port"));
        assert!(parse_target("127.0.0.1:99999").is_err());
        assert!(check_osc_prefix("/noctiluca").is_ok());
        assert!(check_osc_prefix("noctiluca").is_err());
        assert!(check_osc_prefix("/a b").unwrap_err().contains("' '"));
        assert!(check_osc_prefix("/x/").is_err());
    }

    #[test]
    fn bundles_keep_the_configured_rate_at_most_one_per_frame() {
        let sent_in_a_second = |rate: f32| {
            let mut s = Sound::new(SoundConfig {
                targets: Vec::new(),
                rate,
                ..SoundConfig::default()
            })
            .unwrap();
            let mut n = 0;
            for f in 0..60 {
                let time = f as f64 / 60.0;
                if s.due(time) {
                    s.update(&SoundParams {
                        time,
                        ..Default::default()
                    });
                    n += 1;
                }
            }
            n
        };
        assert_eq!(sent_in_a_second(30.0), 30);
        // Not 30 (a period after each send would round 1/45 s up to two frames).
        assert_eq!(sent_in_a_second(45.0), 45);
        assert_eq!(sent_in_a_second(60.0), 60);
        assert_eq!(sent_in_a_second(100.0), 60, "at most one bundle per frame");
    }

    #[test]
    fn the_bundle_has_the_documented_addresses_and_types() {
        let p = SoundParams {
            glow_count: 3,
            touches: vec![TouchParam {
                position: Vec3::splat(0.5),
                speed: 0.2,
                points: 40,
            }],
            ..Default::default()
        };
        let OscPacket::Bundle(b) = p.bundle("/n", SystemTime::now()) else {
            panic!("a bundle")
        };
        let addrs: Vec<_> = b
            .content
            .iter()
            .map(|c| match c {
                OscPacket::Message(m) => m.addr.clone(),
                _ => String::new(),
            })
            .collect();
        for a in [
            "/n/time",
            "/n/glow/count",
            "/n/flow/max",
            "/n/touch/count",
            "/n/touch",
        ] {
            assert!(addrs.iter().any(|x| x == a), "{a} missing from {addrs:?}");
        }
        let bytes = rosc::encoder::encode(&OscPacket::Bundle(b)).unwrap();
        assert!(rosc::decoder::decode_udp(&bytes).is_ok());
    }
}
