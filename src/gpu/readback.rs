//! Copying GPU buffers back to the CPU.

use crate::gpu::GpuContext;
use anyhow::{Context, Result, anyhow};

/// Waits for submitted work, then maps `buffer` (MAP_READ) and returns its bytes.
pub fn map_read(ctx: &GpuContext, buffer: &wgpu::Buffer) -> Result<Vec<u8>> {
    let (tx, rx) = std::sync::mpsc::channel();
    buffer.map_async(wgpu::MapMode::Read, .., move |r| {
        let _ = tx.send(r);
    });
    ctx.wait_idle()?;
    rx.recv()
        .context("the map callback never ran")?
        .map_err(|e| anyhow!("mapping a readback buffer: {e}"))?;
    let data = buffer
        .get_mapped_range(..)
        .context("reading a mapped buffer")?
        .to_vec();
    buffer.unmap();
    Ok(data)
}

/// Copies `size` bytes from the start of each source buffer (which need
/// COPY_SRC) and returns their contents, with one wait for the GPU.
pub fn read_buffers(ctx: &GpuContext, sources: &[(&wgpu::Buffer, u64)]) -> Result<Vec<Vec<u8>>> {
    begin_read(ctx, sources).wait(ctx)
}

/// Copies of GPU buffers submitted, on their way to the CPU: the copy
/// sees the buffers as the work submitted before it left them, so a
/// caller can go on submitting while another thread `wait`s.
pub struct PendingRead {
    staging: Vec<wgpu::Buffer>,
    submission: wgpu::SubmissionIndex,
    mapped: std::sync::mpsc::Receiver<(usize, Result<(), wgpu::BufferAsyncError>)>,
}

/// Submits the copies of `read_buffers` without waiting for them.
pub fn begin_read(ctx: &GpuContext, sources: &[(&wgpu::Buffer, u64)]) -> PendingRead {
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    let staging: Vec<wgpu::Buffer> = sources
        .iter()
        .map(|&(src, size)| {
            let dst = ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("readback"),
                size,
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            });
            encoder.copy_buffer_to_buffer(src, 0, &dst, 0, size);
            dst
        })
        .collect();
    let submission = ctx.queue.submit([encoder.finish()]);
    let (tx, mapped) = std::sync::mpsc::channel();
    for (i, buf) in staging.iter().enumerate() {
        let tx = tx.clone();
        buf.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send((i, r));
        });
    }
    PendingRead {
        staging,
        submission,
        mapped,
    }
}

impl PendingRead {
    /// Waits for the copies (not for work submitted after them) and
    /// returns the buffers' bytes.
    pub fn wait(self, ctx: &GpuContext) -> Result<Vec<Vec<u8>>> {
        ctx.device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(self.submission),
                timeout: None,
            })
            .context("waiting for the GPU")?;
        // Another thread's poll may run the callbacks; each sends once.
        for _ in 0..self.staging.len() {
            let (i, r) = self.mapped.recv().context("a map callback never ran")?;
            r.map_err(|e| anyhow!("mapping readback buffer {i}: {e}"))?;
        }
        self.staging
            .iter()
            .map(|b| {
                let data = b
                    .get_mapped_range(..)
                    .context("reading a mapped buffer")?
                    .to_vec();
                b.unmap();
                Ok(data)
            })
            .collect()
    }
}
