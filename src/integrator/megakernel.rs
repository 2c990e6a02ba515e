//! The megakernel (shaders/integrator/megakernel.wgsl): one invocation per
//! pixel traces whole paths, all samples of the pass, in one dispatch.
//! Under adaptive sampling, where a pass may list few pixels, several
//! invocations share a pixel's samples (`sample_lanes`).

use super::{Integrator, IntegratorSetup, Pass, PassResources};
use crate::gpu::GpuContext;
use crate::gpu::shaders::{MEGAKERNEL, PipelineKey, ShaderDef, compute_pipeline};
use anyhow::Result;

/// Invocations a pass should have, about a 512x512 image's: passes over a
/// few tens of thousands of pixels ran the H100's megakernel markedly
/// slower per sample (docs/benchmarks.md, "On the GPU: checks in the
/// pass's submission, and the best share").
const PASS_INVOCATIONS: u32 = 1 << 18;
/// The most invocations sharing one pixel's samples.
const MAX_SAMPLE_LANES: u32 = 16;
/// Bytes of `lane_sums` per invocation (a PixelAccumulator).
const LANE_SUM_BYTES: u32 = 80;

pub struct Megakernel {
    pipeline: wgpu::ComputePipeline,
    /// Pixels per workgroup (width, height).
    tile: [u32; 2],
    /// Passes cover the active-pixel list (ADAPTIVE): samples may be shared.
    adaptive: bool,
}

impl Megakernel {
    pub fn new(ctx: &GpuContext, setup: &IntegratorSetup) -> Result<Self> {
        let tile = setup.tuning.megakernel_tile;
        anyhow::ensure!(
            tile[0] > 0
                && tile[1] > 0
                && tile[0] * tile[1] <= ctx.limits.max_compute_invocations_per_workgroup,
            "megakernel tile {}x{} exceeds the adapter's {} invocations per workgroup",
            tile[0],
            tile[1],
            ctx.limits.max_compute_invocations_per_workgroup
        );
        let adaptive = setup.variant.adaptive;
        anyhow::ensure!(
            !adaptive
                || tile[0] * tile[1] * LANE_SUM_BYTES
                    <= ctx.limits.max_compute_workgroup_storage_size,
            "under adaptive sampling the megakernel tile {}x{} needs {} bytes of workgroup memory, more than the adapter's {}",
            tile[0],
            tile[1],
            tile[0] * tile[1] * LANE_SUM_BYTES,
            ctx.limits.max_compute_workgroup_storage_size
        );
        let mut defs = setup.variant.shader_defs();
        defs.extend([
            ShaderDef::UInt("TILE_WIDTH", tile[0]),
            ShaderDef::UInt("TILE_HEIGHT", tile[1]),
        ]);
        let key = PipelineKey::new(&MEGAKERNEL, &defs, "render", "megakernel");
        let pipeline = ctx.pipelines.get_or_create(key, || {
            let layout = ctx.layouts.pipeline_layout(&ctx.device, "megakernel", &[]);
            compute_pipeline(&ctx.device, &MEGAKERNEL, &defs, "render", &layout)
        })?;
        Ok(Megakernel {
            pipeline,
            tile,
            adaptive,
        })
    }
}

impl Integrator for Megakernel {
    fn encode_pass(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        resources: &PassResources,
        pass: &Pass,
    ) {
        let mut cpass = resources.begin(encoder, "megakernel");
        cpass.set_pipeline(&self.pipeline);
        cpass.dispatch_workgroups(
            resources.film.width.div_ceil(self.tile[0]) * self.sample_lanes(pass),
            pass.band_rows.div_ceil(self.tile[1]),
            1,
        );
    }

    /// Under adaptive sampling, enough lanes per pixel that the pass has
    /// about PASS_INVOCATIONS: a power of two, at most the pass's samples
    /// and MAX_SAMPLE_LANES, dividing the workgroup.
    fn sample_lanes(&self, pass: &Pass) -> u32 {
        if !self.adaptive {
            return 1;
        }
        lanes_for(pass.pixels, pass.samples, self.tile[0] * self.tile[1])
    }
}

/// The lanes per pixel for a pass of `pixels` and `samples` in workgroups
/// of `group` invocations.
fn lanes_for(pixels: u32, samples: u32, group: u32) -> u32 {
    let wanted = (PASS_INVOCATIONS / pixels.max(1))
        .min(samples)
        .min(MAX_SAMPLE_LANES);
    let mut lanes = 1;
    while lanes * 2 <= wanted && group.is_multiple_of(lanes * 2) {
        lanes *= 2;
    }
    lanes
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lane_sums_hold_the_shaders_accumulator() {
        let wgsl = crate::gpu::reflect::Reflected::module("film/accumulate.wgsl", &[]);
        assert_eq!(
            wgsl.struct_layout(None, "PixelAccumulator").size,
            LANE_SUM_BYTES as usize
        );
    }

    #[test]
    fn lanes_fill_the_pass_within_the_samples_and_the_workgroup() {
        // A whole 512x512 image needs no help; a few stopped tiles neither.
        assert_eq!(lanes_for(512 * 512, 64, 64), 1);
        assert_eq!(lanes_for(200_000, 64, 64), 1);
        // Half the pixels listed: two lanes each; a sixteenth: sixteen.
        assert_eq!(lanes_for(1 << 17, 64, 64), 2);
        assert_eq!(lanes_for(1 << 14, 64, 64), 16);
        // Never more than MAX_SAMPLE_LANES, the pass's samples (a power
        // of two at most), or a divisor of the workgroup.
        assert_eq!(lanes_for(16, 64, 64), MAX_SAMPLE_LANES);
        assert_eq!(lanes_for(16, 3, 64), 2);
        assert_eq!(lanes_for(16, 1, 64), 1);
        assert_eq!(lanes_for(16, 64, 24), 8);
        assert_eq!(lanes_for(0, 64, 64), MAX_SAMPLE_LANES);
    }
}
