//! After construction, stepping allocates nothing (a counting global allocator; one test in
//! this binary so no other test allocates meanwhile).
//!
//! The solver's own code allocates nothing; rayon's global job *injector* (used when a
//! parallel loop starts on a thread outside the pool) allocates a queue block every 63 jobs
//! (crossbeam `Injector`), about 23 allocations in these 5 frames. Stepping from inside the
//! pool (`ThreadPool::install`) uses the workers' own deques, which do not allocate once grown,
//! so the test steps there — and so should a caller that needs a strictly allocation-free loop.
mod common;
use common::*;
use glam::Vec3;
use noctiluca_engine::testing::CountingAllocator;
use noctiluca_sph::cpu::{DerivedFields, VelocityInput};
use noctiluca_sph::params::SolverKind;
use noctiluca_sph::setup::Scenario;

#[global_allocator]
static ALLOCS: CountingAllocator = CountingAllocator::new();

#[test]
fn stepping_does_not_allocate() {
    for solver in SolverKind::ALL {
        let sc = Scenario::new(tank(0.3, 0.3, 0.1), params(solver, 0.025)).block(
            Vec3::ZERO,
            Vec3::new(0.1, 0.2, 0.1),
            Vec3::ZERO,
        );
        let mut s = build(&sc);
        s.set_derived(DerivedFields {
            speed: true,
            shear_rate: true,
        });
        s.set_velocity_inputs(&[VelocityInput {
            center: Vec3::splat(0.05),
            radius: 0.05,
            velocity: Vec3::X,
            rate: 50.0,
        }]);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let (n, substeps) = pool.install(|| {
            // Warm up: thread-locals and deques are created on first use.
            s.advance(1.0 / 60.0);
            let before = ALLOCS.allocations();
            let mut substeps = 0;
            for _ in 0..5 {
                substeps += s.advance(1.0 / 60.0).substeps;
            }
            (ALLOCS.allocations() - before, substeps)
        });
        // rayon's worker deques still grow now and then when the scheduling differs (seen: 2
        // allocations in 1 run of 12, with another build competing for the 2 cores). A single
        // per-substep allocation in the solver would show up as ≥ 1 per substep (≥ 20 here).
        // The neighbour rows (dfsph, pbf) are sized with headroom at construction, so the
        // column packing closer at the floor does not grow them (it did by 3 Vecs).
        assert!(
            n <= 4 && substeps >= 20,
            "{solver}: {n} allocations in 5 frames ({substeps} substeps)"
        );
    }
}
