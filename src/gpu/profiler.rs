//! GPU time per kernel from timestamp queries (for `caustic bench`): each
//! profiled dispatch runs in its own compute pass whose beginning and end
//! write timestamps; after the submission the pairs are read back and summed
//! per kernel name. Only where the adapter has TIMESTAMP_QUERY.

use crate::gpu::GpuContext;
use crate::gpu::readback::map_read;
use anyhow::Result;
use std::collections::BTreeMap;
use std::sync::Mutex;

/// Timestamp pairs one submission can hold (wgpu caps a query set at 4096
/// queries); dispatches beyond it in one pass run unprofiled and are counted.
const PAIRS: u32 = 2048;

#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct KernelTime {
    pub seconds: f64,
    pub dispatches: u64,
}

pub struct KernelProfiler {
    queries: wgpu::QuerySet,
    resolved: wgpu::Buffer,
    readback: wgpu::Buffer,
    /// Nanoseconds per timestamp tick.
    period_ns: f64,
    /// Kernel of each pair written since the last `collect`.
    pending: Mutex<Vec<&'static str>>,
    totals: Mutex<BTreeMap<&'static str, KernelTime>>,
    unprofiled: Mutex<u64>,
}

impl KernelProfiler {
    /// None where the adapter cannot write timestamps.
    pub fn new(ctx: &GpuContext) -> Option<Self> {
        if !ctx.features.contains(wgpu::Features::TIMESTAMP_QUERY) {
            return None;
        }
        let queries = ctx.device.create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("kernel timestamps"),
            ty: wgpu::QueryType::Timestamp,
            count: 2 * PAIRS,
        });
        let bytes = 2 * PAIRS as u64 * 8;
        let buffer = |label, usage| {
            ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: bytes,
                usage,
                mapped_at_creation: false,
            })
        };
        Some(KernelProfiler {
            queries,
            resolved: buffer(
                "timestamps resolved",
                wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            ),
            readback: buffer(
                "timestamps readback",
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            ),
            period_ns: ctx.queue.get_timestamp_period() as f64,
            pending: Mutex::new(Vec::new()),
            totals: Mutex::new(BTreeMap::new()),
            unprofiled: Mutex::new(0),
        })
    }

    /// The timestamp writes for one compute pass running `kernel`, or None
    /// when this submission's pairs are used up.
    pub fn pass_writes(
        &self,
        kernel: &'static str,
    ) -> Option<wgpu::ComputePassTimestampWrites<'_>> {
        let mut pending = self.pending.lock().unwrap();
        if pending.len() as u32 >= PAIRS {
            *self.unprofiled.lock().unwrap() += 1;
            return None;
        }
        let pair = pending.len() as u32;
        pending.push(kernel);
        Some(wgpu::ComputePassTimestampWrites {
            query_set: &self.queries,
            beginning_of_pass_write_index: Some(2 * pair),
            end_of_pass_write_index: Some(2 * pair + 1),
        })
    }

    /// Records resolving this submission's timestamps for `collect`.
    pub fn encode_resolve(&self, encoder: &mut wgpu::CommandEncoder) {
        let pairs = self.pending.lock().unwrap().len() as u32;
        if pairs == 0 {
            return;
        }
        encoder.resolve_query_set(&self.queries, 0..2 * pairs, &self.resolved, 0);
        encoder.copy_buffer_to_buffer(&self.resolved, 0, &self.readback, 0, 2 * pairs as u64 * 8);
    }

    /// After the submission: adds its kernel times to the totals.
    pub fn collect(&self, ctx: &GpuContext) -> Result<()> {
        let kernels = std::mem::take(&mut *self.pending.lock().unwrap());
        if kernels.is_empty() {
            return Ok(());
        }
        let bytes = map_read(ctx, &self.readback)?;
        let ticks: Vec<u64> = bytemuck::pod_collect_to_vec(&bytes);
        let mut totals = self.totals.lock().unwrap();
        for (pair, kernel) in kernels.into_iter().enumerate() {
            let (begin, end) = (ticks[2 * pair], ticks[2 * pair + 1]);
            let t = totals.entry(kernel).or_default();
            t.seconds += end.saturating_sub(begin) as f64 * self.period_ns * 1e-9;
            t.dispatches += 1;
        }
        Ok(())
    }

    /// Time per kernel so far, and how many dispatches ran unprofiled.
    pub fn totals(&self) -> (BTreeMap<&'static str, KernelTime>, u64) {
        (
            self.totals.lock().unwrap().clone(),
            *self.unprofiled.lock().unwrap(),
        )
    }
}
