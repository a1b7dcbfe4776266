//! Per-pass GPU times, for benchmarks (`bench sph`, `bench/gpu.sh`): where the adapter has
//! timestamps inside passes, a timed frame writes one after every dispatch, and each
//! interval is credited to the pass that recorded the dispatch ([`segment`]: sort, density,
//! forces, dfsph, pbf, …). Off unless asked for ([`super::GpuSolver::time_passes`]): each
//! timed frame is read back with a blocking wait.

use noctiluca_engine::gpu::GpuContext;
use noctiluca_engine::wgpu;
use std::cell::RefCell;
use std::collections::BTreeMap;

/// Timestamps per frame at most (dispatches beyond are not timed).
const CAPACITY: u32 = 4096;

struct Recording {
    query_set: wgpu::QuerySet,
    segment: &'static str,
    /// The pass of each timestamp after the first.
    labels: Vec<&'static str>,
}

thread_local! {
    /// The frame being recorded with timing on this thread, if any.
    static ACTIVE: RefCell<Option<Recording>> = const { RefCell::new(None) };
}

/// The pass the following dispatches belong to (a no-op unless a timed frame is recorded).
pub fn segment(label: &'static str) {
    ACTIVE.with(|a| {
        if let Some(r) = a.borrow_mut().as_mut() {
            r.segment = label;
        }
    });
}

/// After a dispatch: a timestamp, credited to the current segment.
pub fn after_dispatch(pass: &mut wgpu::ComputePass<'_>) {
    ACTIVE.with(|a| {
        if let Some(r) = a.borrow_mut().as_mut() {
            let k = r.labels.len() as u32 + 1;
            if k < CAPACITY {
                pass.write_timestamp(&r.query_set, k);
                r.labels.push(r.segment);
            }
        }
    });
}

/// The query set, its resolve and staging buffers, and the times summed so far.
pub struct PassTimer {
    query_set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    staging: wgpu::Buffer,
    period_ns: f64,
    labels: Vec<&'static str>,
    /// Seconds per pass, summed over the timed frames.
    pub times: BTreeMap<&'static str, f64>,
    pub frames: u32,
}

impl PassTimer {
    /// None where the device has no timestamps inside passes.
    pub fn new(ctx: &GpuContext) -> Option<PassTimer> {
        let f = ctx.device.features();
        if !f.contains(
            wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES,
        ) {
            return None;
        }
        ctx.validated("sph pass timer", || Self::build(ctx)).ok()
    }

    fn build(ctx: &GpuContext) -> PassTimer {
        let size = CAPACITY as u64 * 8;
        let buffer = |label, usage| {
            ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage,
                mapped_at_creation: false,
            })
        };
        use wgpu::BufferUsages as U;
        PassTimer {
            query_set: ctx.device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("sph pass timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count: CAPACITY,
            }),
            resolve: buffer(
                "sph pass timestamps resolve",
                U::QUERY_RESOLVE | U::COPY_SRC,
            ),
            staging: buffer("sph pass timestamps readback", U::MAP_READ | U::COPY_DST),
            period_ns: ctx.queue.get_timestamp_period() as f64,
            labels: Vec::new(),
            times: BTreeMap::new(),
            frames: 0,
        }
    }

    /// At the start of a timed frame's compute pass: the first timestamp, and timing on.
    pub fn begin(&self, pass: &mut wgpu::ComputePass<'_>) {
        pass.write_timestamp(&self.query_set, 0);
        ACTIVE.with(|a| {
            *a.borrow_mut() = Some(Recording {
                query_set: self.query_set.clone(),
                segment: "other",
                labels: Vec::new(),
            })
        });
    }

    /// After the pass: timing off; the timestamps resolved and copied for [`PassTimer::read`].
    pub fn end(&mut self, enc: &mut wgpu::CommandEncoder) {
        self.labels = ACTIVE
            .with(|a| a.borrow_mut().take())
            .map(|r| r.labels)
            .unwrap_or_default();
        let n = self.labels.len() as u32 + 1;
        enc.resolve_query_set(&self.query_set, 0..n, &self.resolve, 0);
        enc.copy_buffer_to_buffer(&self.resolve, 0, &self.staging, 0, n as u64 * 8);
    }

    /// After the submission: waits, and adds each interval to its pass.
    pub fn read(&mut self, ctx: &GpuContext) {
        let labels = std::mem::take(&mut self.labels);
        let period = self.period_ns;
        let times = &mut self.times;
        ctx.with_mapped(&self.staging, |bytes| {
            let ticks: Vec<u64> = bytes
                .chunks_exact(8)
                .take(labels.len() + 1)
                .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
                .collect();
            for (k, label) in labels.iter().enumerate() {
                if let (Some(&a), Some(&b)) = (ticks.get(k), ticks.get(k + 1)) {
                    *times.entry(label).or_default() += b.saturating_sub(a) as f64 * period * 1e-9;
                }
            }
        });
        self.frames += 1;
    }
}
