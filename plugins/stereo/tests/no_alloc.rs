//! Once warm, the engine's ingestion of a frame allocates nothing: receiving over iceoryx2
//! (zero-copy), validation, calibration, touched cells, regions, velocity inputs and glow
//! touches all reuse their buffers (a counting global allocator; one test in this binary).
use noctiluca_engine::testing::CountingAllocator;

use glam::Vec3;
use noctiluca_engine::scene::Tank;
use noctiluca_stereo::capture::{CapturePublisher, Script, Synthetic};
use noctiluca_stereo::{Stereo, StereoConfig};

#[global_allocator]
static ALLOCS: CountingAllocator = CountingAllocator::new();

#[test]
fn ingesting_a_frame_does_not_allocate() {
    let service = format!("noctiluca/test/{}/no-alloc", std::process::id());
    let tank = Tank::new(Vec3::ZERO, Vec3::new(1.2, 0.8, 0.4));
    let mut config = StereoConfig {
        service: service.clone(),
        ..StereoConfig::default()
    };
    config.limits.max_points = 120_000;
    let mut stereo = Stereo::new(config, tank).unwrap();
    let mut publisher = CapturePublisher::new(&service, "", 0, 30.0).unwrap();
    let mut src = Synthetic::new(Script::TwoHands, 50_000, 3);
    let (mut buf, mut touches) = (Vec::new(), Vec::with_capacity(64));
    let mut engine_allocs = 0;
    let mut frames = 0;
    for k in 0..40 {
        src.frame(k as f32 / 30.0, &mut buf);
        publisher.publish(&buf, 0, false).unwrap();
        let before = ALLOCS.allocations();
        let mut fresh = false;
        for _ in 0..1000 {
            if stereo.receive() {
                fresh = true;
                break;
            }
        }
        let n = stereo.velocity_inputs().len();
        touches.clear();
        stereo.touches(&mut touches);
        let after = ALLOCS.allocations();
        assert!(fresh, "frame {k} did not arrive");
        assert!(n > 0 && !touches.is_empty());
        // The first frames grow the buffers to their working size.
        if k >= 10 {
            engine_allocs += after - before;
            frames += 1;
        }
    }
    assert_eq!(stereo.grid().regions().len(), 2);
    assert_eq!(
        engine_allocs, 0,
        "{engine_allocs} allocations in {frames} frames"
    );
}
