//! How frames are cut into substeps (`FrameSubsteps`), on both backends: even substeps end
//! on every frame; carried ones take their whole limit and let the water's clock lead the
//! frames' by less than one substep.

mod common;
use common::*;
use glam::Vec3;
use noctiluca_sph::params::{SolverKind, SphParams};
use noctiluca_sph::setup::Scenario;
use noctiluca_sph::{FrameSubsteps, StepReport};

/// Still water under PBF whose step limit is `dt_max` = 1/100 s throughout (nothing moves
/// fast enough for another condition to bind), a limit that does not divide a 60 Hz frame.
fn still_water(frame_substeps: FrameSubsteps) -> Scenario {
    let prm = SphParams {
        dt_max: 0.01,
        frame_substeps,
        ..SphParams::for_solver(SolverKind::Pbf)
    };
    Scenario::new(
        tank(0.2, 0.2, 0.1),
        SphParams {
            spacing: 0.02,
            ..prm
        },
    )
    .block(Vec3::ZERO, Vec3::new(0.2, 0.08, 0.1), Vec3::ZERO)
}

/// `frames` frames of `frame_dt`: the reports, and the lead after each (simulated − owed).
fn run(sc: &Scenario, backend: Backend, frame_dt: f32, frames: u32) -> Vec<(StepReport, f32)> {
    let mut s = build_sim(sc, backend);
    (0..frames)
        .map(|_| {
            let r = s.advance(frame_dt);
            (r, r.simulated_time - r.requested_time)
        })
        .collect()
}

fn carried_substeps_take_their_whole_limit_and_the_next_frame_owes_what_the_last_ran_past(
    backend: Backend,
) {
    let tag = backend.as_str();
    let frame = 1.0 / 60.0;
    let lim = 0.01;
    let carried = run(&still_water(FrameSubsteps::Carry), backend, frame, 30);
    let mut lead = 0.0f32;
    for (f, (r, new_lead)) in carried.iter().enumerate() {
        assert!(
            (r.requested_time - (frame - lead)).abs() < 1e-6,
            "{tag}: frame {f} owed {} after a lead of {lead}",
            r.requested_time
        );
        assert!(
            (r.dt_min - lim).abs() < 1e-6 && (r.dt_max - lim).abs() < 1e-6,
            "{tag}: frame {f}: substeps of {}–{} s, not the limit {lim}",
            r.dt_min,
            r.dt_max
        );
        assert!(
            (-1e-6..lim).contains(new_lead),
            "{tag}: frame {f} ran {new_lead} s past what it owed"
        );
        assert!(!r.capped, "{tag}: frame {f}");
        lead = new_lead.max(0.0);
    }
    // 0.5 s in 50 substeps of 1/100 s (5 per 3 frames), where even ones take 2 per frame.
    let substeps = |rs: &[(StepReport, f32)]| rs.iter().map(|(r, _)| r.substeps).sum::<u32>();
    assert_eq!(substeps(&carried), 50, "{tag}");
    let even = run(&still_water(FrameSubsteps::Even), backend, frame, 30);
    assert_eq!(substeps(&even), 60, "{tag}");
    for (f, (r, lead)) in even.iter().enumerate() {
        assert!(
            (r.simulated_time - frame).abs() < 1e-6 && lead.abs() < 1e-6,
            "{tag}: an even frame {f} ends on the frame: {r:?}"
        );
    }
    // Frames shorter than the lead (240 Hz) take no substep and owe the rest.
    let fast = run(&still_water(FrameSubsteps::Carry), backend, 1.0 / 240.0, 24);
    let idle = fast.iter().filter(|(r, _)| r.substeps == 0).count();
    assert!(idle >= 8, "{tag}: {idle} frames within the lead");
    let simulated: f32 = fast.iter().map(|(r, _)| r.simulated_time).sum();
    assert!(
        (simulated - 0.1).abs() < lim,
        "{tag}: 0.1 s of frames simulated {simulated} s"
    );
}

#[test]
fn carried_substeps_take_their_whole_limit_and_the_next_frame_owes_what_the_last_ran_past_cpu() {
    carried_substeps_take_their_whole_limit_and_the_next_frame_owes_what_the_last_ran_past(
        Backend::Cpu,
    );
}

#[test]
fn carried_substeps_take_their_whole_limit_and_the_next_frame_owes_what_the_last_ran_past_gpu() {
    carried_substeps_take_their_whole_limit_and_the_next_frame_owes_what_the_last_ran_past(
        Backend::Gpu,
    );
}

/// PBF and only PBF carries unless told otherwise: the SPH solvers' many substeps a frame
/// lose little to rounding up, and their tests and validation cases end on every frame.
#[test]
fn pbf_carries_its_substeps_across_frames_by_default() {
    for solver in SolverKind::ALL {
        let want = if solver == SolverKind::Pbf {
            FrameSubsteps::Carry
        } else {
            FrameSubsteps::Even
        };
        assert_eq!(
            SphParams::for_solver(solver).frame_substeps,
            want,
            "{solver}"
        );
    }
}

/// A validation case shows its observer the water at the water's own time: with substeps
/// carried past frames shorter than the step (the dam break's 5 ms against PBF's 1/120 s
/// at the release), that is the frames' time plus the lead, not the frames' alone.
#[test]
fn validation_cases_observe_the_water_at_its_own_time() {
    use noctiluca_sph::Snapshot;
    use noctiluca_sph::validation::{Case, Observer};
    struct Times(Vec<f32>);
    impl Observer for Times {
        fn frame(&mut self, t: f32, _: &Snapshot) {
            self.0.push(t);
        }
        fn error(&self) -> Option<f64> {
            None
        }
    }
    let case = Case {
        scenario: still_water(FrameSubsteps::Carry),
        duration: 0.05,
        frame: 1.0 / 200.0,
        observe_from: 0.0,
    };
    let mut times = Times(Vec::new());
    case.observe_on_cpu(&mut times).unwrap();
    // Substeps of 1/100 s from the first 5 ms frame on: 0.01, 0.01, 0.02, 0.02, ...
    let want: Vec<f32> = (0..=10u32).map(|k| 0.01 * k.div_ceil(2) as f32).collect();
    assert_eq!(times.0.len(), want.len());
    for (k, (t, w)) in times.0.iter().zip(&want).enumerate() {
        assert!(
            (t - w).abs() < 1e-6,
            "frame {k}: observed at {t} s, the water at {w} s"
        );
    }
}

/// A frame the engine runs in fixed-step parts (props coupled to the water:
/// `Water::advance_part`, then `Water::advance` for the last) is, to the bit, the water of
/// as many frames of a step each. It is reported as one frame over all its parts (the time
/// it owed is the frame's less the lead at its start), with the flow at its end, and its
/// derived fields are made at its end only.
#[test]
fn a_frame_advanced_in_parts_is_its_steps_advanced_alone_and_derives_its_fields_at_its_end() {
    use noctiluca_sph::{DerivedFields, Water};
    let derived = DerivedFields {
        speed: true,
        shear_rate: true,
    };
    let mut alone = falling_column(Backend::Cpu);
    let mut parts = falling_column(Backend::Cpu);
    for w in [&mut alone, &mut parts] {
        w.request_derived(derived);
        w.request_flow_stats();
    }
    let derived_of = |w: &Water| {
        let cpu = w.cpu().unwrap();
        (cpu.speed().to_vec(), cpu.shear_rate().to_vec())
    };
    let step = 1.0 / 60.0;
    let (mut lead, mut led) = (0.0, false);
    for frame in 0..6 {
        let reports: Vec<StepReport> = (0..4).map(|_| alone.advance(step)).collect();
        let before = derived_of(&parts);
        for _ in 0..3 {
            parts.advance_part(step);
            assert_eq!(
                derived_of(&parts),
                before,
                "frame {frame}: derived by a part"
            );
        }
        let p = parts.advance(step);
        let sum = |f: fn(&StepReport) -> f32| reports.iter().map(f).sum::<f32>();
        let max = |f: fn(&StepReport) -> f32| reports.iter().map(f).fold(0.0, f32::max);
        assert_eq!(p.substeps, reports.iter().map(|r| r.substeps).sum::<u32>());
        assert_eq!(
            p.iterations,
            reports.iter().map(|r| r.iterations).sum::<u32>()
        );
        assert!((p.simulated_time - sum(|r| r.simulated_time)).abs() < 1e-6);
        assert!(
            (p.requested_time - (4.0 * step - lead)).abs() < 1e-6,
            "frame {frame}: owed {} with a lead of {lead}",
            p.requested_time
        );
        lead = (p.simulated_time - p.requested_time).max(0.0);
        led |= lead > 0.0;
        assert_eq!(p.max_density_error, max(|r| r.max_density_error));
        assert_eq!(p.dt_max, max(|r| r.dt_max));
        assert_eq!(p.v_max, reports[3].v_max);
        assert_eq!(p.flow, reports[3].flow);
        assert!(p.flow.is_some_and(|f| f.max_speed > 0.1), "{p:?}");
        let (a, b) = (parts.cpu().unwrap(), alone.cpu().unwrap());
        assert_eq!(a.particle_ids(), b.particle_ids(), "frame {frame}");
        assert_eq!(a.positions(), b.positions(), "frame {frame}");
        assert_eq!(derived_of(&parts), derived_of(&alone), "frame {frame}");
        assert!(a.shear_rate().iter().any(|&g| g > 0.0));
    }
    assert!(led, "PBF carries its substeps: the water's clock led");
}

/// On the GPU the reports come back a frame late, so in a run of frames of several parts
/// the newest to arrive is often a part's: every part's report carries the flow sound asks
/// for.
#[test]
fn every_part_of_a_gpu_frame_reports_the_flow() {
    let mut w = falling_column(Backend::Gpu);
    w.request_flow_stats();
    for _ in 0..3 {
        for _ in 0..3 {
            w.advance_part(1.0 / 60.0);
            let r = w.solver_mut().sync();
            assert!(r.flow.is_some_and(|f| f.max_speed > 0.0), "{r:?}");
        }
        w.advance(1.0 / 60.0);
    }
}

/// PBF water in a column that falls and spreads, shear to derive.
fn falling_column(backend: Backend) -> noctiluca_sph::Water {
    use noctiluca_sph::{FluidBlock, Water, WaterConfig};
    let tank = noctiluca_engine::scene::Tank::new(Vec3::ZERO, Vec3::new(0.3, 0.3, 0.1));
    let config = WaterConfig {
        backend,
        // dt_max 1/100 s, which does not divide a fixed step: the parts' ends cut substeps,
        // and the water's clock leads.
        params: SphParams {
            spacing: 0.02,
            dt_max: 0.01,
            ..SphParams::for_solver(SolverKind::Pbf)
        },
        blocks: vec![FluidBlock {
            min: Vec3::ZERO,
            max: Vec3::new(0.1, 0.2, 0.1),
            velocity: Vec3::ZERO,
        }],
        ..Default::default()
    };
    let gpu = (backend == Backend::Gpu).then(gpu_context);
    Water::new(config, &tank, gpu.as_ref()).expect("water")
}
