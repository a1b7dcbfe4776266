//! Noctiluca live control (effect `control`): the installation played from outside. A
//! lighting desk, TouchDesigner, Max or a script sends OSC to the address the scene's
//! `[control]` section names (only that address is bound; the loopback by default), and
//!
//! | address | arguments | does |
//! | --- | --- | --- |
//! | `/noctiluca/set/<section>/<key>` | a value (a number, a string, true/false), or several for a vector | sets that key as the scene file would, checked with the scene's rules |
//! | `/noctiluca/pattern` | a pattern file name (`.py` may be left out) | switches the glow pattern |
//! | `/noctiluca/touch` | x y z (m, tank coordinates), strength (× threshold)[, radius m] | touches the water for one frame |
//!
//! (`/noctiluca` is `[control] prefix`.) What may be set is what the plugins of the scene
//! declare in [`LiveKeys`]: every glow parameter, its switches, colour and pattern;
//! `render` exposure and bloom; `water` gravity and viscosity. The section's owner applies
//! a change and answers with a [`ParameterOutcome`]; this plugin logs every change, taken
//! or refused with its reason, and keeps counts (`control.*` in `--stats`, the HUD).
use std::net::{SocketAddr, UdpSocket};
use std::time::Instant;

use glam::Vec3;
use noctiluca_engine::key;
use noctiluca_engine::prelude::*;
use noctiluca_engine::scene::check_osc_prefix;
use noctiluca_engine::scene::schema::{self, Key, KeyDoc};
use noctiluca_signals::{LiveKeys, ParameterOutcome, SetParameter, Touch, TouchSource};
use rosc::{OscMessage, OscPacket, OscType};

/// What the scene's `[control]` section asks for.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlConfig {
    /// The local address to listen on, `ip:port` (port 0: any free port, logged).
    pub listen: String,
    /// OSC address prefix.
    pub prefix: String,
}

impl Default for ControlConfig {
    fn default() -> Self {
        ControlConfig {
            listen: "127.0.0.1:9100".into(),
            prefix: "/noctiluca".into(),
        }
    }
}

const KEYS: &[Key<ControlConfig>] = &[
    key!(string "listen" => listen, "", "local address to listen on, ip:port (an address of this machine; 0.0.0.0 listens on every network)"),
    key!(string "prefix" => prefix, "", "OSC address prefix"),
];

/// Datagrams read in one frame at most (the rest wait for the next frame).
pub const MAX_PACKETS_PER_FRAME: usize = 256;
/// Refusals logged per second at most (the rest are counted).
const MAX_LOGGED_PER_S: u32 = 10;
/// Changes and refusals kept in [`Control::recent`].
pub const RECENT: usize = 16;
/// A touch's radius when the message gives none (m).
const DEFAULT_TOUCH_RADIUS: f32 = 0.05;

/// The listening socket and what came in.
#[derive(Resource)]
pub struct Control {
    socket: UdpSocket,
    prefix: String,
    buf: Vec<u8>,
    /// Changes taken, refused, and touches made.
    pub applied: u64,
    pub refused: u64,
    pub touches: u64,
    /// The latest change or refusal, in words (the HUD).
    pub last: Option<String>,
    /// The latest [`RECENT`] changes and refusals, oldest first.
    pub recent: std::collections::VecDeque<String>,
    log_window: (Instant, u32),
}

impl Control {
    /// Binds `config.listen` (non-blocking).
    pub fn new(config: &ControlConfig) -> Result<Control, String> {
        let addr = parse_listen(&config.listen)?;
        let socket = UdpSocket::bind(addr).map_err(|e| {
            format!("cannot listen on {addr}: {e} (is another installation using it?)")
        })?;
        socket
            .set_nonblocking(true)
            .map_err(|e| format!("cannot listen on {addr}: {e}"))?;
        Ok(Control {
            socket,
            prefix: config.prefix.clone(),
            buf: vec![0; 65_536],
            applied: 0,
            refused: 0,
            touches: 0,
            last: None,
            recent: std::collections::VecDeque::with_capacity(RECENT),
            log_window: (Instant::now(), 0),
        })
    }

    /// The address bound (with the port chosen when the scene said 0).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.socket.local_addr().ok()
    }

    fn refuse(&mut self, what: String) {
        self.refused += 1;
        let now = Instant::now();
        if now.duration_since(self.log_window.0).as_secs_f64() >= 1.0 {
            if self.log_window.1 > MAX_LOGGED_PER_S {
                tracing::warn!(
                    "control: {} more refusals in the last second (not logged)",
                    self.log_window.1 - MAX_LOGGED_PER_S
                );
            }
            self.log_window = (now, 0);
        }
        self.log_window.1 += 1;
        if self.log_window.1 <= MAX_LOGGED_PER_S {
            tracing::warn!("control: refused {what}");
        }
        self.remember(format!("refused {what}"));
    }

    fn remember(&mut self, line: String) {
        if self.recent.len() == RECENT {
            self.recent.pop_front();
        }
        self.recent.push_back(line.clone());
        self.last = Some(line);
    }
}

/// `ip:port`, a literal address (no name lookup: the socket binds exactly what is written).
pub fn parse_listen(s: &str) -> Result<SocketAddr, String> {
    s.parse().map_err(|_| {
        format!("{s:?} is not ip:port (e.g. \"127.0.0.1:9100\"; a literal address of this machine)")
    })
}

/// One OSC argument as a TOML literal (as the scene file would write it). A float goes
/// through its own shortest decimal: an f32 0.1 is `0.1`, not `0.10000000149011612`.
fn literal(a: &OscType) -> Result<String, String> {
    let v = match a {
        OscType::Float(x) => toml::Value::Float(x.to_string().parse().unwrap_or(f64::NAN)),
        OscType::Double(x) => toml::Value::Float(*x),
        OscType::Int(i) => toml::Value::Integer(*i as i64),
        OscType::Long(i) => toml::Value::Integer(*i),
        OscType::Bool(b) => toml::Value::Boolean(*b),
        OscType::String(s) => toml::Value::String(s.clone()),
        other => {
            return Err(format!(
                "an argument of type {other:?} (numbers, strings and booleans only)"
            ));
        }
    };
    Ok(v.to_string())
}

fn number(a: &OscType) -> Option<f32> {
    match a {
        OscType::Float(x) => Some(*x),
        OscType::Double(x) => Some(*x as f32),
        OscType::Int(i) => Some(*i as f32),
        OscType::Long(i) => Some(*i as f32),
        _ => None,
    }
}

/// What a message asks for.
#[derive(Debug, PartialEq)]
enum Request {
    Set(SetParameter),
    Touch(Touch),
}

fn parse(m: &OscMessage, prefix: &str, tank: &Tank, live: &LiveKeys) -> Result<Request, String> {
    let args = |m: &OscMessage| {
        m.args
            .iter()
            .map(|a| format!("{a:?}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let what = || format!("{} {}", m.addr, args(m));
    let Some(rest) = m
        .addr
        .strip_prefix(prefix)
        .and_then(|r| r.strip_prefix('/'))
    else {
        return Err(format!("{}: not under the prefix {prefix}", what()));
    };
    let parts: Vec<&str> = rest.split('/').collect();
    match parts.as_slice() {
        ["set", section, key] => {
            if !live.contains(section, key) {
                return Err(format!(
                    "{}: `{section}.{key}` cannot be set live in this scene (settable: {})",
                    what(),
                    live.names().join(", ")
                ));
            }
            let value = match m.args.as_slice() {
                [] => return Err(format!("{}: no value", what())),
                [a] => literal(a),
                many => many
                    .iter()
                    .map(literal)
                    .collect::<Result<Vec<_>, _>>()
                    .map(|v| format!("[{}]", v.join(", "))),
            }
            .map_err(|e| format!("{}: {e}", what()))?;
            Ok(Request::Set(SetParameter {
                section: section.to_string(),
                key: key.to_string(),
                value,
            }))
        }
        ["pattern"] => {
            if !live.contains("glow", "pattern") {
                return Err(format!("{}: this scene has no glow to switch", what()));
            }
            match m.args.as_slice() {
                [OscType::String(name)] => Ok(Request::Set(SetParameter {
                    section: "glow".into(),
                    key: "pattern".into(),
                    value: toml::Value::String(name.clone()).to_string(),
                })),
                _ => Err(format!(
                    "{}: expected one string, the pattern's file name",
                    what()
                )),
            }
        }
        ["touch"] => {
            let v: Option<Vec<f32>> = m.args.iter().map(number).collect();
            let v = match v {
                Some(v) if v.len() == 4 || v.len() == 5 => v,
                _ => {
                    return Err(format!(
                        "{}: expected x y z strength [radius], numbers",
                        what()
                    ));
                }
            };
            let center = Vec3::new(v[0], v[1], v[2]);
            let strength = v[3];
            let radius = v.get(4).copied().unwrap_or(DEFAULT_TOUCH_RADIUS);
            if !center.is_finite() || !tank.contains(center) {
                return Err(format!(
                    "{}: position {center} is outside the tank {} … {}",
                    what(),
                    tank.min,
                    tank.max
                ));
            }
            if !(strength.is_finite() && (0.0..=1000.0).contains(&strength)) {
                return Err(format!(
                    "{}: strength {strength} is out of range: expected [0, 1000] (× threshold)",
                    what()
                ));
            }
            if !(radius.is_finite() && radius > 0.0 && radius <= 1.0) {
                return Err(format!(
                    "{}: radius {radius} is out of range: expected (0, 1] m",
                    what()
                ));
            }
            Ok(Request::Touch(Touch {
                center,
                radius,
                strength,
                source: TouchSource::Script,
            }))
        }
        _ => Err(format!(
            "{}: unknown address (known: {prefix}/set/<section>/<key>, {prefix}/pattern, {prefix}/touch)",
            what()
        )),
    }
}

/// Every message of a packet, bundles opened.
fn messages(p: OscPacket, out: &mut Vec<OscMessage>) {
    match p {
        OscPacket::Message(m) => out.push(m),
        OscPacket::Bundle(b) => {
            for c in b.content {
                messages(c, out);
            }
        }
    }
}

/// Reads what arrived since the last frame and turns it into changes and touches.
fn receive(
    mut control: ResMut<Control>,
    tank: Res<Tank>,
    live: Res<LiveKeys>,
    mut sets: MessageWriter<SetParameter>,
    mut touches: MessageWriter<Touch>,
    mut scratch: Local<Vec<OscMessage>>,
) {
    let c = &mut *control;
    for _ in 0..MAX_PACKETS_PER_FRAME {
        let (n, from) = match c.socket.recv_from(&mut c.buf) {
            Ok(x) => x,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
            Err(e) => {
                tracing::warn!("control: receive failed: {e}");
                break;
            }
        };
        match rosc::decoder::decode_udp(&c.buf[..n]) {
            Ok((_, packet)) => messages(packet, &mut scratch),
            Err(e) => {
                c.refuse(format!("a packet from {from} that is not OSC: {e}"));
                continue;
            }
        }
        for m in scratch.drain(..) {
            match parse(&m, &c.prefix, &tank, &live) {
                Ok(Request::Set(s)) => {
                    sets.write(s);
                }
                Ok(Request::Touch(t)) => {
                    c.touches += 1;
                    tracing::debug!("control: touch at {} strength {}", t.center, t.strength);
                    touches.write(t);
                }
                Err(e) => c.refuse(e),
            }
        }
    }
}

/// Logs what the owners made of the changes (they answer in the frame they apply them).
fn report(
    mut control: ResMut<Control>,
    mut outcomes: MessageReader<ParameterOutcome>,
    mut diag: ResMut<Diagnostics>,
) {
    let mut any = false;
    for o in outcomes.read() {
        any = true;
        match &o.result {
            Ok(()) => {
                control.applied += 1;
                tracing::info!("control: {}.{} = {}", o.section, o.key, o.value);
                control.remember(format!("{}.{} = {}", o.section, o.key, o.value));
            }
            Err(e) => control.refuse(format!("{}.{} = {}: {e}", o.section, o.key, o.value)),
        }
    }
    if any || control.is_changed() {
        diag.record("control.applied", control.applied as f64);
        diag.record("control.refused", control.refused as f64);
        diag.record("control.touches", control.touches as f64);
        let line = format!(
            "listening on {}   last: {}",
            control
                .local_addr()
                .map(|a| a.to_string())
                .unwrap_or_default(),
            control.last.as_deref().unwrap_or("nothing yet")
        );
        if diag.status.get("control") != Some(&line) {
            diag.set_status("control", line);
        }
    }
}

/// The control effect.
pub struct ControlPlugin {
    pub config: ControlConfig,
}

impl Effect for ControlPlugin {
    const NAME: &'static str = "control";
    const SUMMARY: &'static str = "OSC in: a lighting desk, TouchDesigner or Max sets parameters, switches patterns, touches the water";

    fn keys() -> Vec<KeyDoc> {
        schema::doc_rows(KEYS, &ControlConfig::default())
    }

    fn from_scene(_scene: &SceneCommon, r: &SectionReader) -> Self {
        let mut config = ControlConfig::default();
        r.read_keys(KEYS, &mut config);
        if let Err(e) = parse_listen(&config.listen) {
            r.error("listen", e);
        }
        if let Err(e) = check_osc_prefix(&config.prefix) {
            r.error("prefix", e);
        }
        ControlPlugin { config }
    }
}

impl Plugin for ControlPlugin {
    fn build(&self, app: &mut App) {
        noctiluca_signals::register(app);
        match Control::new(&self.config) {
            Ok(c) => {
                if let Some(a) = c.local_addr() {
                    tracing::info!("control: listening on {a} for OSC under {}", c.prefix);
                }
                app.insert_resource(c)
                    .add_systems(Frame, (report, receive).chain().in_set(Phase::Input));
            }
            Err(e) => startup_error(app, format!("control: {e}")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(addr: &str, args: Vec<OscType>) -> OscMessage {
        OscMessage {
            addr: addr.into(),
            args,
        }
    }

    fn live() -> LiveKeys {
        let mut l = LiveKeys::default();
        l.add("glow", ["decay", "pattern", "colour"]);
        l.add("water", ["gravity"]);
        l
    }

    #[test]
    fn arguments_become_the_literals_a_scene_file_would_write() {
        let tank = Tank::new(Vec3::ZERO, Vec3::ONE);
        let set = |addr: &str, args| match parse(&msg(addr, args), "/noctiluca", &tank, &live()) {
            Ok(Request::Set(s)) => Ok(s.value),
            Ok(other) => panic!("{other:?}"),
            Err(e) => Err(e),
        };
        assert_eq!(
            set("/noctiluca/set/glow/decay", vec![OscType::Float(0.5)]),
            Ok("0.5".into())
        );
        assert_eq!(
            set("/noctiluca/set/glow/decay", vec![OscType::Int(2)]),
            Ok("2".into())
        );
        assert_eq!(
            set(
                "/noctiluca/set/water/gravity",
                vec![OscType::Float(0.0), OscType::Float(-9.81), OscType::Int(0)]
            ),
            Ok("[0.0, -9.81, 0]".into())
        );
        // A string reads back as itself, quotes and all.
        let lit = set(
            "/noctiluca/set/glow/colour",
            vec![OscType::String("#ff\"0000".into())],
        );
        let back: toml::Table = toml::from_str(&format!("v = {}", lit.unwrap())).unwrap();
        assert_eq!(back["v"].as_str(), Some("#ff\"0000"));
        assert!(
            set("/noctiluca/set/glow/decay", vec![])
                .unwrap_err()
                .contains("no value")
        );
        let e = set("/noctiluca/set/glow/nope", vec![OscType::Float(1.0)]).unwrap_err();
        assert!(
            e.contains("cannot be set live") && e.contains("glow.decay"),
            "{e}"
        );
        let e = set("/other/set/glow/decay", vec![OscType::Float(1.0)]).unwrap_err();
        assert!(e.contains("not under the prefix"), "{e}");
    }

    #[test]
    fn a_touch_outside_the_tank_or_out_of_range_is_refused() {
        let tank = Tank::new(Vec3::ZERO, Vec3::ONE);
        let touch = |args: Vec<f32>| {
            parse(
                &msg(
                    "/noctiluca/touch",
                    args.into_iter().map(OscType::Float).collect(),
                ),
                "/noctiluca",
                &tank,
                &live(),
            )
        };
        assert!(matches!(
            touch(vec![0.5, 0.5, 0.5, 20.0]),
            Ok(Request::Touch(t)) if t.radius == DEFAULT_TOUCH_RADIUS && t.source == TouchSource::Script
        ));
        assert!(
            touch(vec![2.0, 0.5, 0.5, 20.0])
                .unwrap_err()
                .contains("outside the tank")
        );
        assert!(
            touch(vec![0.5, 0.5, 0.5, -1.0])
                .unwrap_err()
                .contains("strength")
        );
        assert!(
            touch(vec![0.5, 0.5, 0.5, 1.0, 0.0])
                .unwrap_err()
                .contains("radius")
        );
        assert!(
            touch(vec![0.5, 0.5])
                .unwrap_err()
                .contains("expected x y z")
        );
    }

    #[test]
    fn listen_must_be_a_literal_address() {
        assert!(parse_listen("127.0.0.1:9100").is_ok());
        assert!(
            parse_listen("localhost:9100")
                .unwrap_err()
                .contains("not ip:port")
        );
        assert!(check_osc_prefix("/noctiluca").is_ok());
        assert!(check_osc_prefix("noctiluca/").is_err());
    }
}
