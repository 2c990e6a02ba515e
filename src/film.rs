//! The film: per-pixel running sums of radiance and of its square on the GPU
//! (shaders/film/accumulate.wgsl), plus counters of rays and of non-finite
//! samples. Readable at any time as a mean image with per-pixel variance.

use crate::gpu::GpuContext;
use crate::gpu::bindings::bind_buffers;
use crate::gpu::readback::{PendingRead, begin_read, map_read, read_buffers};
use crate::output::Image;
use anyhow::Result;
use bytemuck::pod_collect_to_vec;

const STAT_WORDS: u64 = 4;
const STAT_NON_FINITE: usize = 0;
const STAT_RAYS: usize = 1;
const STAT_SHADOW_RAYS: usize = 2;

pub struct Film {
    pub width: u32,
    pub height: u32,
    sum: wgpu::Buffer,
    sum_sq: wgpu::Buffer,
    stats: wgpu::Buffer,
    /// Where each pass's counters are copied for the CPU (MAP_READ).
    stats_readback: wgpu::Buffer,
    aov: wgpu::Buffer,
    pub bind_group: wgpu::BindGroup,
}

/// Counters since the last `encode_take_stats`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FilmStats {
    /// Every ray traced, shadow rays included.
    pub rays: u64,
    /// Next-event estimation shadow rays.
    pub shadow_rays: u64,
    pub non_finite: u64,
}

/// A CPU copy of the accumulation.
#[derive(Clone, Debug, PartialEq)]
pub struct FilmSnapshot {
    pub width: u32,
    pub height: u32,
    /// Sum of radiance per pixel; `w` is the number of samples.
    pub sum: Vec<[f32; 4]>,
    pub sum_sq: Vec<[f32; 4]>,
    /// Two per pixel: summed (albedo, depth) and (normal, 0); empty when not read.
    pub aov: Vec<[f32; 4]>,
}

impl FilmSnapshot {
    /// The estimate: mean radiance per pixel (black where no sample landed).
    pub fn mean(&self) -> Image {
        let pixels = self
            .sum
            .iter()
            .map(|s| {
                let n = s[3].max(1.0);
                [s[0] / n, s[1] / n, s[2] / n]
            })
            .collect();
        Image::new(self.width, self.height, pixels)
    }

    /// Per-pixel variance of the mean (sample variance / n), per channel.
    pub fn variance_of_mean(&self) -> Image {
        let pixels = self
            .sum
            .iter()
            .zip(&self.sum_sq)
            .map(|(s, q)| {
                let n = s[3] as f64;
                if n < 2.0 {
                    return [0.0; 3];
                }
                std::array::from_fn(|c| {
                    let mean = s[c] as f64 / n;
                    let var = ((q[c] as f64 - n * mean * mean) / (n - 1.0)).max(0.0);
                    (var / n) as f32
                })
            })
            .collect();
        Image::new(self.width, self.height, pixels)
    }

    fn aov_mean(&self, slot: usize, channels: [usize; 3]) -> Image {
        assert!(!self.aov.is_empty(), "the snapshot was taken without AOVs");
        let pixels = self
            .sum
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let n = s[3].max(1.0);
                let a = self.aov[2 * i + slot];
                channels.map(|c| a[c] / n)
            })
            .collect();
        Image::new(self.width, self.height, pixels)
    }

    /// Mean albedo of the first non-delta hit.
    pub fn albedo(&self) -> Image {
        self.aov_mean(0, [0, 1, 2])
    }

    /// Mean world-space normal of the first non-delta hit (not renormalised).
    pub fn normal(&self) -> Image {
        self.aov_mean(1, [0, 1, 2])
    }

    /// Mean distance to the first hit, in all three channels.
    pub fn depth(&self) -> Image {
        self.aov_mean(0, [3, 3, 3])
    }

    /// Fewest samples any pixel has.
    pub fn min_samples(&self) -> u32 {
        self.sum.iter().map(|s| s[3] as u32).min().unwrap_or(0)
    }
}

impl Film {
    pub fn new(ctx: &GpuContext, width: u32, height: u32) -> Result<Self> {
        let bytes = width as u64 * height as u64 * 16;
        // The AOV buffer is the largest: two vec4 per pixel.
        if 2 * bytes > ctx.limits.max_storage_buffer_binding_size {
            anyhow::bail!(
                "a {width}x{height} film needs {} MiB in one buffer, more than the {} MiB {} binds",
                (2 * bytes) >> 20,
                ctx.limits.max_storage_buffer_binding_size >> 20,
                ctx.adapter_name()
            );
        }
        let usage = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::COPY_DST;
        let buffer = |label: &str, size: u64| {
            ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage,
                mapped_at_creation: false,
            })
        };
        let sum = buffer("film sum", bytes);
        let sum_sq = buffer("film sum of squares", bytes);
        let stats = buffer("film stats", STAT_WORDS * 4);
        let aov = buffer("film AOVs", 2 * bytes);
        let stats_readback = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("film stats readback"),
            size: STAT_WORDS * 4,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        let bind_group = bind_buffers(
            &ctx.device,
            "film",
            &ctx.layouts.film,
            &[&sum, &sum_sq, &stats, &aov],
        );
        Ok(Film {
            width,
            height,
            sum,
            sum_sq,
            stats,
            stats_readback,
            aov,
            bind_group,
        })
    }

    /// The per-pixel sums and sums of squares (adaptive sampling reads them).
    pub fn sums(&self) -> (&wgpu::Buffer, &wgpu::Buffer) {
        (&self.sum, &self.sum_sq)
    }

    pub fn pixel_count(&self) -> u64 {
        self.width as u64 * self.height as u64
    }

    /// Records, after a pass, copying the counters out and resetting them,
    /// so a pass needs one submission; `read_taken_stats` then reads them.
    pub fn encode_take_stats(&self, encoder: &mut wgpu::CommandEncoder) {
        encoder.copy_buffer_to_buffer(&self.stats, 0, &self.stats_readback, 0, STAT_WORDS * 4);
        encoder.clear_buffer(&self.stats, 0, None);
    }

    /// Records a reset of the whole film into `encoder`.
    pub fn clear(&self, encoder: &mut wgpu::CommandEncoder) {
        encoder.clear_buffer(&self.sum, 0, None);
        encoder.clear_buffer(&self.sum_sq, 0, None);
        encoder.clear_buffer(&self.stats, 0, None);
        encoder.clear_buffer(&self.aov, 0, None);
    }

    /// Waits for the submitted pass and returns the counters that
    /// `encode_take_stats` copied out.
    pub fn read_taken_stats(&self, ctx: &GpuContext) -> Result<FilmStats> {
        let words: Vec<u32> = pod_collect_to_vec(&map_read(ctx, &self.stats_readback)?);
        Ok(FilmStats {
            rays: words[STAT_RAYS] as u64,
            shadow_rays: words[STAT_SHADOW_RAYS] as u64,
            non_finite: words[STAT_NON_FINITE] as u64,
        })
    }

    /// The current estimate only (half the readback of `snapshot`).
    pub fn mean(&self, ctx: &GpuContext) -> Result<Image> {
        let data = read_buffers(ctx, &[(&self.sum, self.pixel_count() * 16)])?;
        let snapshot = FilmSnapshot {
            width: self.width,
            height: self.height,
            sum: pod_collect_to_vec(&data[0]),
            sum_sq: Vec::new(),
            aov: Vec::new(),
        };
        Ok(snapshot.mean())
    }

    /// Loads an accumulation taken by `snapshot` (with AOVs), so a job can
    /// go on from it after a restart.
    pub fn restore(&self, ctx: &GpuContext, snapshot: &FilmSnapshot) -> Result<()> {
        let pixels = self.pixel_count() as usize;
        anyhow::ensure!(
            (snapshot.width, snapshot.height) == (self.width, self.height)
                && snapshot.sum.len() == pixels
                && snapshot.sum_sq.len() == pixels
                && snapshot.aov.len() == 2 * pixels,
            "the saved accumulation is {}x{}, the film {}x{}",
            snapshot.width,
            snapshot.height,
            self.width,
            self.height
        );
        ctx.queue
            .write_buffer(&self.sum, 0, bytemuck::cast_slice(&snapshot.sum));
        ctx.queue
            .write_buffer(&self.sum_sq, 0, bytemuck::cast_slice(&snapshot.sum_sq));
        ctx.queue
            .write_buffer(&self.aov, 0, bytemuck::cast_slice(&snapshot.aov));
        ctx.queue.submit([]);
        Ok(())
    }

    pub fn snapshot(&self, ctx: &GpuContext) -> Result<FilmSnapshot> {
        self.begin_snapshot(ctx).wait(ctx)
    }

    /// Submits the copy of `snapshot`; the accumulation as the passes
    /// submitted so far leave it arrives with `PendingSnapshot::wait`.
    pub fn begin_snapshot(&self, ctx: &GpuContext) -> PendingSnapshot {
        let bytes = self.pixel_count() * 16;
        PendingSnapshot {
            width: self.width,
            height: self.height,
            read: begin_read(
                ctx,
                &[
                    (&self.sum, bytes),
                    (&self.sum_sq, bytes),
                    (&self.aov, 2 * bytes),
                ],
            ),
        }
    }
}

/// A film snapshot on its way back from the GPU (another thread may wait).
pub struct PendingSnapshot {
    width: u32,
    height: u32,
    read: PendingRead,
}

impl PendingSnapshot {
    pub fn wait(self, ctx: &GpuContext) -> Result<FilmSnapshot> {
        let data = self.read.wait(ctx)?;
        Ok(FilmSnapshot {
            width: self.width,
            height: self.height,
            sum: pod_collect_to_vec(&data[0]),
            sum_sq: pod_collect_to_vec(&data[1]),
            aov: pod_collect_to_vec(&data[2]),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statistics_words_match_the_shader() {
        let wgsl = crate::gpu::reflect::Reflected::module("film/accumulate.wgsl", &[]);
        wgsl.assert_constants(
            None,
            &crate::rust_constants![STAT_NON_FINITE, STAT_RAYS, STAT_SHADOW_RAYS],
        );
        assert!((STAT_SHADOW_RAYS as u64) < STAT_WORDS);
    }
}
