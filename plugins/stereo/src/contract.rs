//! The contract between a capture process and the engine (docs/stereo.md): one iceoryx2
//! publish-subscribe service whose payload is a slice of [`Point`]s with a
//! [`FrameHeader`] as user header. Both sides use these definitions (and the same service
//! settings, [`open_service`]); a capture program in Python or C++ declares the same
//! `#[repr(C)]` layouts and type names (README, "Stereo contract").
use iceoryx2::prelude::*;

/// The default service name.
pub const DEFAULT_SERVICE: &str = "noctiluca/stereo/points";
/// [`FrameHeader::version`] of this contract.
pub const CONTRACT_VERSION: u32 = 1;
/// [`FrameHeader::flags`]: `Point::confidence` is meaningful (else ignored).
pub const FLAG_CONFIDENCE: u32 = 1;
/// Largest number of points a frame may carry (a 640×480 depth image has 307,200).
pub const MAX_POINTS: usize = 1 << 20;

/// One measured point, camera coordinates, metres (x right, y down, z forward from the
/// camera, as OpenCV and most depth SDKs), `confidence` 0…1.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("noctiluca::StereoPoint")]
pub struct Point {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub confidence: f32,
}

/// Per frame. `point_count` repeats the slice length (the Python binding's `Slice.len()`
/// reports bytes, docs/pitfalls.md), so a mismatch is detected.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("noctiluca::StereoFrameHeader")]
pub struct FrameHeader {
    /// [`CONTRACT_VERSION`].
    pub version: u32,
    /// Which camera (two cameras publish with different ids).
    pub sensor_id: u32,
    /// Frame counter of this sensor.
    pub frame: u64,
    /// Capture time, nanoseconds since the Unix epoch (CLOCK_REALTIME).
    pub capture_ns: u64,
    pub point_count: u32,
    /// Bit set of `FLAG_*`.
    pub flags: u32,
    /// The capture's nominal frame rate (Hz).
    pub nominal_fps: f32,
    pub reserved: u32,
}

/// Service settings both sides must agree on (iceoryx2 refuses to open a service whose
/// settings do not fit). The subscriber buffer is small and overflow is safe, so a slow
/// engine never blocks the camera: the oldest frame is dropped. History 1: an engine that
/// (re)connects gets the latest frame at once.
pub const MAX_PUBLISHERS: usize = 4;
pub const MAX_SUBSCRIBERS: usize = 4;
pub const SUBSCRIBER_BUFFER: usize = 2;
pub const HISTORY: usize = 1;
pub const MAX_BORROWED: usize = 8;
pub const MAX_NODES: usize = 16;

/// The iceoryx2 service flavour: inter-process, with thread-safe ports (an ECS resource
/// may move between threads). Compatible on the wire with plain `ipc` of other programs.
pub type Ipc = ipc_threadsafe::Service;

pub type Service =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, [Point], FrameHeader>;

/// Opens (or creates) the points service with the contract's settings.
pub fn open_service(node: &Node<Ipc>, name: &str) -> Result<Service, String> {
    let service_name: ServiceName = name
        .try_into()
        .map_err(|e| format!("service name {name:?} is not valid: {e:?}"))?;
    node.service_builder(&service_name)
        .publish_subscribe::<[Point]>()
        .user_header::<FrameHeader>()
        .max_publishers(MAX_PUBLISHERS)
        .max_subscribers(MAX_SUBSCRIBERS)
        .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
        .history_size(HISTORY)
        .subscriber_max_borrowed_samples(MAX_BORROWED)
        .enable_safe_overflow(true)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| format!("cannot open iceoryx2 service {name:?}: {e:?} (is /dev/shm available? does a capture program use other service settings? see the README's stereo contract)"))
}

/// Checks a service name as iceoryx2 will (so a bad one is a scene error, not a failure
/// at start).
pub fn check_service_name(name: &str) -> Result<(), String> {
    if name.is_empty() || name.len() > 255 {
        return Err(format!("{name:?}: a service name has 1 to 255 characters"));
    }
    ServiceName::new(name)
        .map(|_| ())
        .map_err(|e| format!("{name:?} is not a valid iceoryx2 service name: {e:?}"))
}

/// Checks a domain name: 1 to 32 of `A–Z a–z 0–9 _ -` (it becomes part of file names).
pub fn check_domain(domain: &str) -> Result<(), String> {
    if domain.is_empty()
        || domain.len() > 32
        || !domain
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(format!(
            "domain {domain:?}: 1 to 32 letters, digits, '_' or '-' (it names the installation's shared-memory files)"
        ));
    }
    Ok(())
}

/// The iceoryx2 file prefix of `domain` (`iox2_` for the default domain, `""`): every
/// file and shared-memory segment of a node carries it, so nodes of two domains on one
/// machine never see each other's services.
pub fn domain_prefix(domain: &str) -> String {
    if domain.is_empty() {
        "iox2_".into()
    } else {
        format!("iox2_{domain}_")
    }
}

/// A node for `name` in `domain` (`""`: iceoryx2's default domain; no signal handlers:
/// the host program owns SIGINT/SIGTERM), after removing what dead processes left behind
/// (a `kill -9`ed capture keeps its entry).
pub fn node(name: &str, domain: &str) -> Result<Node<Ipc>, String> {
    let node = open_node(name, domain)?;
    node.try_cleanup_dead_nodes();
    Ok(node)
}

/// Removes what dead processes left in `domain`'s shared memory (`""`: the default
/// domain): the nodes of an engine or capture killed with -9, and the segments of their
/// services. Returns how many dead nodes were removed. The installation calls it at start
/// whatever its effects, so a crash never leaves memory behind for long.
pub fn remove_stale_nodes(domain: &str) -> Result<u64, String> {
    let config = domain_config(domain)?;
    let mut removed = 0;
    Node::<Ipc>::list(&config, |state| {
        if let NodeState::Dead(view) = state
            && view.try_remove_stale_resources().is_ok()
        {
            removed += 1;
        }
        CallbackProgression::Continue
    })
    .map_err(|e| format!("cannot list the iceoryx2 nodes: {e:?}"))?;
    Ok(removed)
}

/// iceoryx2's configuration for `domain` (its files named `iox2_<domain>_…`).
fn domain_config(domain: &str) -> Result<Config, String> {
    // iceoryx2 reports its own defaults (no config file) as warnings; keep errors only.
    set_log_level(LogLevel::Error);
    let mut config = Config::global_config().clone();
    if !domain.is_empty() {
        check_domain(domain)?;
        config.global.prefix = FileName::new(domain_prefix(domain).as_bytes())
            .map_err(|e| format!("domain {domain:?}: {e:?}"))?;
    }
    Ok(config)
}

fn open_node(name: &str, domain: &str) -> Result<Node<Ipc>, String> {
    let config = domain_config(domain)?;
    let node_name: NodeName = name
        .try_into()
        .map_err(|e| format!("node name {name:?}: {e:?}"))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| format!("cannot create iceoryx2 node: {e:?} (is /dev/shm writable?)"))
}

/// Nanoseconds since the Unix epoch now (the clock of [`FrameHeader::capture_ns`]).
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_match_the_documented_c_structs() {
        // The README's table and python/capture/noctiluca_capture/contract.py declare these.
        assert_eq!(std::mem::size_of::<Point>(), 16);
        assert_eq!(std::mem::align_of::<Point>(), 4);
        assert_eq!(std::mem::size_of::<FrameHeader>(), 40);
        assert_eq!(std::mem::align_of::<FrameHeader>(), 8);
        assert_eq!(std::mem::offset_of!(FrameHeader, frame), 8);
        assert_eq!(std::mem::offset_of!(FrameHeader, capture_ns), 16);
        assert_eq!(std::mem::offset_of!(FrameHeader, point_count), 24);
        assert_eq!(std::mem::offset_of!(FrameHeader, nominal_fps), 32);
        // SAFETY: type_name is a plain accessor of the derive.
        unsafe {
            assert_eq!(Point::type_name(), "noctiluca::StereoPoint");
            assert_eq!(FrameHeader::type_name(), "noctiluca::StereoFrameHeader");
        }
    }
}
